"""The release manifest (``wmaudit-release/2``, and the older ``/1``): its schema, and validation
of an untrusted one.

A manifest is data, never code: it is read by handle with a size limit and parsed as strict JSON
(:mod:`wmaudit.release.untrusted`), every field is type-checked before it is used, every path
is a plain relative path (opened later by :mod:`wmaudit.release.files`, inside the release
only), and the design, the policies, comparisons and gates are bounded in number. Anything
else is a :class:`ManifestError` naming the file and field. The work it asks of ``verify`` is
counted by :mod:`wmaudit.release.work` before any is done. ``docs/release-format.md`` documents
the format and ``release/schema.json`` is its JSON Schema.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmaudit.gates import GATE_KINDS
from wmaudit.release.files import ReleaseDirectory, ReleaseFile, check_relative
from wmaudit.release.untrusted import (
    NAME,
    SHA256,
    ManifestError,
    check_float,
    check_int,
    check_list,
    check_object,
    check_optional_float,
    check_string,
    fail,
    parse_json,
)
from wmaudit.routing.policies import RULES
from wmaudit.stats.bootstrap import SCHEMES
from wmaudit.stats.reference import parse_threshold

FORMAT = "wmaudit-release/3"
MAX_MANIFEST_BYTES = 4 * 2**20
MAX_FILES = 64
MAX_FILE_BYTES = 8 * 2**30
MAX_POLICIES = 64
MAX_COMPARISONS = 256
MAX_GATES = 1024
#: Rows of the rows table (checkpoints × states × tasks): the largest shipped protocol's release,
#: V104E, has 2,916,000.
MAX_ROWS = 2**25
KEY_COLUMNS = ("bank", "checkpoint", "state", "task")
_PRICE = re.compile(r"[0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?")


@dataclass(frozen=True)
class FileEntry:
    path: str
    bytes: int
    sha256: str


@dataclass(frozen=True)
class Policy:
    """A released policy, priced from the release's own columns: both capacities' regrets, its
    two paths' latencies (``default_ms``, ``escalated_ms``) and, by its ``rule``, its mask
    (``threshold``: its float32 ``score`` column against one threshold string per checkpoint
    pair) or rate (``matched``: that of the threshold policy ``rate_of``). ``regret``,
    ``latency`` and ``cost`` are its released columns at the primary price."""

    name: str
    rule: str
    cost: str
    regret: str
    latency: str
    default_ms: str
    escalated_ms: str
    score: str | None = None
    #: One threshold string per checkpoint pair, at the primary price.
    threshold: tuple[str, ...] | None = None
    mask_sha256: str | None = None
    escalations: int | None = None
    rate_of: str | None = None
    #: Per-checkpoint thresholds at other declared prices (the re-selected sensitivity).
    thresholds_by_price: dict[float, tuple[str, ...]] = field(default_factory=dict)

    @property
    def thresholded(self) -> bool:
        return self.threshold is not None


@dataclass(frozen=True)
class Comparison:
    name: str
    candidate: str
    reference: str
    scheme: str
    seed: int
    reps: int
    interval: tuple[float, float]
    alpha: float
    family_size: int
    rng: str
    recorded: dict[str, float]
    #: Recorded robustness rows: ``per_checkpoint``, ``per_bank``, ``per_profile``.
    rows: dict[str, tuple[dict[str, Any], ...]] = field(default_factory=dict)
    break_even: dict[str, Any] | None = None


@dataclass(frozen=True)
class Gate:
    name: str
    comparison: str
    kind: str
    bound: float
    verdict: str


@dataclass(frozen=True)
class Sensitivity:
    price: float
    thresholds: str  # "frozen" (primary-price thresholds) or "reselected"
    costs: dict[str, float]
    differences: dict[str, dict[str, float]]


@dataclass(frozen=True)
class MatchedCount:
    candidate: str
    policy: str
    draws: int
    seed: int
    counts: tuple[int, ...]
    candidate_cost: float
    random_mean: float
    p_bench: float


@dataclass(frozen=True)
class Manifest:
    root: Path
    format: str
    files: tuple[FileEntry, ...]
    rows: str
    checkpoints: int
    tasks: int
    banks: tuple[tuple[str, int], ...]
    policies: tuple[Policy, ...]
    comparisons: tuple[Comparison, ...]
    gates: tuple[Gate, ...]
    study: dict[str, str]
    created_by: dict[str, str]
    #: The checkpoint pairs' seeds: how rows, thresholds and the seal name them.
    checkpoint_seeds: tuple[int, ...]
    #: The primary compute price (per ms), and the columns of Medium's and Full's regrets.
    price: float
    regrets: dict[str, str]
    #: Each task's weight profile, when the release records them (per-profile rows and gates need them).
    profiles: tuple[str, ...] | None = None
    sensitivity: tuple[Sensitivity, ...] = ()
    matched_count: MatchedCount | None = None
    seal: str | None = None
    protocol: str | None = None

    @property
    def states(self) -> int:
        return sum(n for _, n in self.banks)


def read_manifest(directory: ReleaseDirectory, name: str = "manifest.json") -> tuple[Manifest, ReleaseFile]:
    """Read, parse and validate the manifest ``name`` of the release ``directory``: the manifest
    and the bytes it was parsed from. Raises :class:`ManifestError` on anything unusable."""
    where = str(directory.root / name)
    data = directory.read(where, name, MAX_MANIFEST_BYTES)
    raw = parse_json(data.data, where)
    try:
        return _validate(directory.root, raw), data
    except ManifestError as err:
        raise ManifestError(f"{where}: {err}") from None


def validate_manifest(raw: Any, root: Path = Path(".")) -> Manifest:
    """A manifest from its parsed JSON (``root``: the release directory it describes)."""
    return _validate(root, raw)


def load_manifest(path: str | Path) -> Manifest:
    """The validated manifest at ``path`` (the file, or the release directory holding
    ``manifest.json``)."""
    path = Path(path)
    root, name = (path, "manifest.json") if path.is_dir() else (path.parent, path.name)
    with ReleaseDirectory(root) as directory:
        return read_manifest(directory, name)[0]


def _validate(root: Path, raw: Any) -> Manifest:
    top = check_object("manifest", raw, {"format", "files", "rows", "design", "policies", "comparisons", "gates", "price",
                                         "regrets"},
                       {"study", "created_by", "sensitivity", "matched_count", "seal", "protocol"})
    if top["format"] != FORMAT:
        raise fail("format", f"expected {FORMAT}, got {str(top['format'])[:40]!r}")
    files = _files(top["files"])
    listed = [f.path for f in files]
    rows = check_string("rows", top["rows"])
    if rows not in listed:
        raise fail("rows", f"{rows[:80]!r} is not one of the listed files")
    design = _design(top["design"])
    policies = [_policy(k, p) for k, p in enumerate(check_list("policies", top["policies"], MAX_POLICIES))]
    names = [p.name for p in policies]
    if len(set(names)) != len(names):
        raise fail("policies", "names a policy twice")
    _check_policy_links(policies, design["checkpoints"])
    comparisons = [_comparison(k, c, set(names), design["checkpoint_seeds"])
                   for k, c in enumerate(check_list("comparisons", top["comparisons"], MAX_COMPARISONS))]
    compared = [c.name for c in comparisons]
    if len(set(compared)) != len(compared):
        raise fail("comparisons", "names a comparison twice")
    gates = [_gate(k, g, set(compared)) for k, g in enumerate(check_list("gates", top["gates"], MAX_GATES))]
    regrets = check_object("regrets", top["regrets"], {"medium", "full"})
    return Manifest(root=root.resolve(), format=FORMAT, files=tuple(files), rows=rows, policies=tuple(policies),
                    comparisons=tuple(comparisons), gates=tuple(gates), study=_study(top.get("study", {})),
                    created_by=_created_by(top.get("created_by", {})), price=check_float("price", top["price"], 0.0),
                    regrets={k: _column(f"regrets.{k}", regrets[k]) for k in ("medium", "full")},
                    **design, **_optional_parts(top, listed, set(names), set(compared)))


def _files(raw: Any) -> list[FileEntry]:
    files = []
    for k, entry in enumerate(check_list("files", raw, MAX_FILES)):
        entry = check_object(f"files[{k}]", entry, {"path", "bytes", "sha256"})
        check_relative(f"files[{k}].path", entry["path"])
        files.append(FileEntry(entry["path"], check_int(f"files[{k}].bytes", entry["bytes"], 0, MAX_FILE_BYTES),
                               check_string(f"files[{k}].sha256", entry["sha256"], SHA256)))
    listed = [f.path for f in files]
    if len(set(listed)) != len(listed):
        raise fail("files", "lists a path twice")
    return files


def _design(raw: Any) -> dict[str, Any]:
    design = check_object("design", raw, {"checkpoints", "tasks", "banks", "checkpoint_seeds"}, {"profiles"})
    banks = []
    for k, bank in enumerate(check_list("design.banks", design["banks"], 1024)):
        bank = check_object(f"design.banks[{k}]", bank, {"name", "states"})
        banks.append((check_string(f"design.banks[{k}].name", bank["name"], NAME), check_int(f"design.banks[{k}].states", bank["states"], 1, 2**31)))
    if not banks:
        raise fail("design.banks", "needs at least one bank")
    if len({b[0] for b in banks}) != len(banks):
        raise fail("design.banks", "names a bank twice")
    checkpoints = check_int("design.checkpoints", design["checkpoints"], 1, 1024)
    tasks = check_int("design.tasks", design["tasks"], 1, 100_000)
    rows = checkpoints * sum(n for _, n in banks) * tasks
    if rows > MAX_ROWS:
        raise fail("design", f"needs a rows table of {rows} rows (checkpoints × states × tasks), more than the limit of "
                             f"{MAX_ROWS}")
    profiles = None
    if "profiles" in design:
        entries = check_list("design.profiles", design["profiles"], 100_000)
        if len(entries) != tasks:
            raise fail("design.profiles", f"lists {len(entries)} profiles for {tasks} tasks")
        profiles = tuple(check_string(f"design.profiles[{k}]", v, NAME) for k, v in enumerate(entries))
    entries = check_list("design.checkpoint_seeds", design["checkpoint_seeds"], 1024)
    if len(entries) != checkpoints:
        raise fail("design.checkpoint_seeds", f"lists {len(entries)} seeds for {checkpoints} checkpoints")
    seeds = tuple(check_int(f"design.checkpoint_seeds[{k}]", v, 0, 2**63) for k, v in enumerate(entries))
    if len(set(seeds)) != len(seeds):
        raise fail("design.checkpoint_seeds", "names a seed twice")
    return {"banks": tuple(banks), "checkpoints": checkpoints, "tasks": tasks, "profiles": profiles, "checkpoint_seeds": seeds}


def _column(where: str, value: Any) -> str:
    name = check_string(where, value, NAME)
    if name in KEY_COLUMNS:
        raise fail(where, f"{name!r} is a key column, not a value column")
    return name


def _threshold_text(where: str, value: Any) -> str:
    text = check_string(where, value, longest=64)
    try:
        parse_threshold(text)
    except ValueError:
        raise fail(where, f"{text!r} is not a threshold (a decimal number or inf, optionally signed; "
                          "docs/release-format.md gives the grammar)") from None
    return text


def _thresholds(where: str, value: Any) -> tuple[str, ...]:
    """One threshold string per checkpoint pair."""
    items = check_list(where, value, 1024)
    if not items:
        raise fail(where, "needs one threshold string per checkpoint pair")
    return tuple(_threshold_text(f"{where}[{k}]", v) for k, v in enumerate(items))


_PRICED = {"name", "rule", "cost", "regret", "latency", "default_ms", "escalated_ms"}
_ROUTER = {"score", "threshold", "mask_sha256", "escalations"}


def _policy(k: int, raw: Any) -> Policy:
    where = f"policies[{k}]"
    rule = raw.get("rule") if isinstance(raw, dict) else None
    if rule not in RULES:
        raise fail(f"{where}.rule", f"must be one of {', '.join(RULES)}, got {str(rule)[:40]!r}")
    router = rule == "threshold"
    required = _PRICED | (_ROUTER if router else set()) | ({"rate_of"} if rule == "matched" else set())
    p = check_object(where, raw, required, {"thresholds_by_price"} if router else set())
    by_price: dict[float, tuple[str, ...]] = {}
    raw_by_price = check_object(f"{where}.thresholds_by_price", p.get("thresholds_by_price", {}), set(), strict=False)
    if len(raw_by_price) > 64:
        raise fail(f"{where}.thresholds_by_price", "lists more than 64 prices")
    for key, value in raw_by_price.items():
        if not _PRICE.fullmatch(key):
            raise fail(f"{where}.thresholds_by_price", f"key {key[:32]!r} is not a price (a non-negative decimal number)")
        price = float(key)
        if price in by_price:
            raise fail(f"{where}.thresholds_by_price", f"key {key[:32]!r} names a price listed already")
        by_price[price] = _thresholds(f"{where}.thresholds_by_price[{key!r}]", value)
    return Policy(
        name=check_string(f"{where}.name", p["name"], NAME), rule=rule, cost=_column(f"{where}.cost", p["cost"]),
        regret=_column(f"{where}.regret", p["regret"]), latency=_column(f"{where}.latency", p["latency"]),
        default_ms=_column(f"{where}.default_ms", p["default_ms"]), escalated_ms=_column(f"{where}.escalated_ms", p["escalated_ms"]),
        score=_column(f"{where}.score", p["score"]) if router else None,
        threshold=_thresholds(f"{where}.threshold", p["threshold"]) if router else None,
        mask_sha256=check_string(f"{where}.mask_sha256", p["mask_sha256"], SHA256) if router else None,
        escalations=check_int(f"{where}.escalations", p["escalations"], 0, 2**63) if router else None,
        rate_of=check_string(f"{where}.rate_of", p["rate_of"], NAME) if rule == "matched" else None,
        thresholds_by_price=by_price,
    )


def _check_policy_links(policies: list[Policy], checkpoints: int) -> None:
    by_name = {p.name: p for p in policies}
    for k, p in enumerate(policies):
        for where, value in ((f"policies[{k}].threshold", p.threshold),
                             *((f"policies[{k}].thresholds_by_price", v) for v in p.thresholds_by_price.values())):
            if value is not None and len(value) != checkpoints:
                raise fail(where, f"lists {len(value)} thresholds for {checkpoints} checkpoints")
        if p.rule == "matched":
            target = by_name.get(p.rate_of or "")
            if target is None or target.rule != "threshold":
                raise fail(f"policies[{k}].rate_of", f"{str(p.rate_of)[:80]!r} is not a released threshold policy")


def _recorded_rows(where: str, raw: Any, seeds: tuple[int, ...]) -> dict[str, tuple[dict[str, Any], ...]]:
    rows = check_object(where, raw, set(), {"per_checkpoint", "per_bank", "per_profile"})
    out = {}
    for key, label in (("per_checkpoint", "checkpoint"), ("per_bank", "bank"), ("per_profile", "profile")):
        if key not in rows:
            continue
        entries = []
        for j, row in enumerate(check_list(f"{where}.{key}", rows[key], 100_000)):
            row = check_object(f"{where}.{key}[{j}]", row, {label, "point", "low", "high"})
            value = check_int(f"{where}.{key}[{j}].{label}", row[label], 0, 2**63) if label == "checkpoint" \
                else check_string(f"{where}.{key}[{j}].{label}", row[label], NAME)
            entries.append({label: value, **{s: check_float(f"{where}.{key}[{j}].{s}", row[s]) for s in ("point", "low", "high")}})
        out[key] = tuple(entries)
    return out


_BREAK_EVEN = {"regret_difference", "latency_difference_ms", "status", "price", "root", "low", "high",
               "replicates_slower", "replicates_crossing", "reps", "seed", "scheme"}


def _break_even(where: str, raw: Any) -> dict[str, Any] | None:
    if raw is None:
        return None
    b = check_object(where, raw, _BREAK_EVEN)
    out: dict[str, Any] = {key: check_float(f"{where}.{key}", b[key]) for key in ("regret_difference", "latency_difference_ms")}
    out |= {key: check_optional_float(f"{where}.{key}", b[key]) for key in ("price", "root", "low", "high")}
    out |= {key: check_int(f"{where}.{key}", b[key], 0, 10_000_000) for key in ("replicates_slower", "replicates_crossing", "reps")}
    out |= {"status": check_string(f"{where}.status", b["status"], longest=128), "seed": check_int(f"{where}.seed", b["seed"]),
            "scheme": check_string(f"{where}.scheme", b["scheme"], longest=64)}
    return out


def _comparison(k: int, raw: Any, policies: set[str], seeds: tuple[int, ...]) -> Comparison:
    where = f"comparisons[{k}]"
    c = check_object(where, raw, {"name", "candidate", "reference", "scheme", "seed", "reps", "interval", "alpha", "family_size", "rng",
                             "recorded"}, {"rows", "break_even"})
    for role in ("candidate", "reference"):
        if check_string(f"{where}.{role}", c[role]) not in policies:
            raise fail(f"{where}.{role}", f"{c[role][:80]!r} is not a listed policy")
    if c["scheme"] not in SCHEMES:
        raise fail(f"{where}.scheme", f"must be one of {', '.join(SCHEMES)}, got {str(c['scheme'])[:40]!r}")
    interval = check_list(f"{where}.interval", c["interval"], 2)
    if len(interval) != 2:
        raise fail(f"{where}.interval", "must be a pair [low, high]")
    levels = (check_float(f"{where}.interval[0]", interval[0]), check_float(f"{where}.interval[1]", interval[1]))
    if not 0 <= levels[0] <= levels[1] <= 1:
        raise fail(f"{where}.interval", f"must be quantile levels 0 <= low <= high <= 1, got {list(levels)}")
    alpha = check_float(f"{where}.alpha", c["alpha"])
    if not 0 < alpha < 1:
        raise fail(f"{where}.alpha", f"must lie in (0, 1), got {alpha!r}")
    recorded = check_object(f"{where}.recorded", c["recorded"], {"point", "low", "high", "upper"})
    return Comparison(
        name=check_string(f"{where}.name", c["name"], NAME),
        candidate=c["candidate"],
        reference=c["reference"],
        scheme=c["scheme"],
        seed=check_int(f"{where}.seed", c["seed"]),
        reps=check_int(f"{where}.reps", c["reps"], 1, 10_000_000),
        interval=levels,
        alpha=alpha,
        family_size=check_int(f"{where}.family_size", c["family_size"], 1, 100_000),
        rng=check_string(f"{where}.rng", c["rng"], NAME),
        recorded={key: check_float(f"{where}.recorded.{key}", recorded[key]) for key in ("point", "low", "high", "upper")},
        rows=_recorded_rows(f"{where}.rows", c.get("rows", {}), seeds),
        break_even=_break_even(f"{where}.break_even", c.get("break_even")),
    )


def _gate(k: int, raw: Any, comparisons: set[str]) -> Gate:
    where = f"gates[{k}]"
    g = check_object(where, raw, {"name", "comparison", "kind", "bound", "verdict"})
    if check_string(f"{where}.comparison", g["comparison"]) not in comparisons:
        raise fail(f"{where}.comparison", f"{g['comparison'][:80]!r} is not a listed comparison")
    if g["kind"] not in GATE_KINDS:
        raise fail(f"{where}.kind", f"must be one of {', '.join(GATE_KINDS)}, got {str(g['kind'])[:40]!r}")
    if g["verdict"] not in ("pass", "fail"):
        raise fail(f"{where}.verdict", f"must be 'pass' or 'fail', got {str(g['verdict'])[:40]!r}")
    return Gate(check_string(f"{where}.name", g["name"], NAME), g["comparison"], g["kind"], check_float(f"{where}.bound", g["bound"]), g["verdict"])


def _optional_parts(top: dict[str, Any], listed: list[str], policies: set[str], comparisons: set[str]) -> dict[str, Any]:
    """The seal and protocol the release carries, its sensitivity points and its benchmark."""
    out: dict[str, Any] = {"sensitivity": (), "matched_count": None, "seal": None, "protocol": None}
    for key in ("seal", "protocol"):
        if key in top:
            out[key] = check_string(key, top[key])
            check_relative(key, out[key])
            if out[key] not in listed:
                raise fail(key, f"{out[key][:80]!r} is not one of the listed files")
    points = []
    for k, raw in enumerate(check_list("sensitivity", top.get("sensitivity", []), 256)):
        where = f"sensitivity[{k}]"
        pt = check_object(where, raw, {"price", "thresholds", "costs", "differences"})
        if pt["thresholds"] not in ("frozen", "reselected"):
            raise fail(f"{where}.thresholds", "must be 'frozen' or 'reselected'")
        costs = {_policy_name(f"{where}.costs", n, policies): check_float(f"{where}.costs[{n!r}]", v)
                 for n, v in check_object(f"{where}.costs", pt["costs"], set(), policies).items()}
        differences = {}
        for name, d in check_object(f"{where}.differences", pt["differences"], set(), comparisons).items():
            d = check_object(f"{where}.differences[{name!r}]", d, {"point", "low", "high"})
            differences[name] = {s: check_float(f"{where}.differences[{name!r}].{s}", d[s]) for s in ("point", "low", "high")}
        price = check_float(f"{where}.price", pt["price"])
        if price < 0:
            raise fail(f"{where}.price", "must be >= 0")
        points.append(Sensitivity(price, pt["thresholds"], costs, differences))
    out["sensitivity"] = tuple(points)
    if top.get("matched_count") is not None:
        out["matched_count"] = _matched_count(top["matched_count"], policies)
    return out


def _policy_name(where: str, name: str, policies: set[str]) -> str:
    if name not in policies:
        raise fail(where, f"{name[:80]!r} is not a listed policy")
    return name


def _matched_count(raw: Any, policies: set[str]) -> MatchedCount:
    m = check_object("matched_count", raw, {"candidate", "policy", "draws", "seed", "counts", "candidate_cost", "random_mean", "p_bench"})
    return MatchedCount(
        candidate=_policy_name("matched_count.candidate", check_string("matched_count.candidate", m["candidate"]), policies),
        policy=_policy_name("matched_count.policy", check_string("matched_count.policy", m["policy"]), policies),
        draws=check_int("matched_count.draws", m["draws"], 1, 10_000_000), seed=check_int("matched_count.seed", m["seed"]),
        counts=tuple(check_int(f"matched_count.counts[{k}]", v, 0, 2**40) for k, v in enumerate(check_list("matched_count.counts", m["counts"], 1024))),
        candidate_cost=check_float("matched_count.candidate_cost", m["candidate_cost"]),
        random_mean=check_float("matched_count.random_mean", m["random_mean"]),
        p_bench=check_float("matched_count.p_bench", m["p_bench"]),
    )


def _study(raw: Any) -> dict[str, str]:
    if not isinstance(raw, dict) or len(raw) > 256:
        raise fail("study", "must be an object of at most 256 string entries")
    return {check_string("study key", key, NAME): check_string(f"study.{key}", value) for key, value in raw.items()}


def _created_by(raw: Any) -> dict[str, str]:
    created = check_object("created_by", raw, set(), {"package", "version"})
    return {k: check_string(f"created_by.{k}", v, longest=256) for k, v in created.items()}
