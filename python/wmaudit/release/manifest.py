"""The release manifest (``wmaudit-release/2``, and the older ``/1``): its schema, and validation
of an untrusted one.

A manifest is data, never code: it is parsed as JSON with size and nesting limits, every field
is type-checked, every path must stay inside the release directory, and the work it may ask of
``verify`` is bounded before any is done. Anything else is a :class:`ManifestError` naming the
field. ``docs/release-format.md`` documents the format and ``release/schema.json`` is its JSON
Schema.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from wmaudit.errors import WmauditError
from wmaudit.gates import GATE_KINDS
from wmaudit.routing.policies import RULES
from wmaudit.stats.bootstrap import CROSSED, SCHEMES

FORMAT = "wmaudit-release/2"
FORMATS = ("wmaudit-release/1", FORMAT)
MAX_MANIFEST_BYTES = 16 * 2**20
MAX_FILES = 64
MAX_FILE_BYTES = 8 * 2**30
MAX_ENTRIES = 10_000
#: Resampled indices (plus matched-count draws × rows) ``verify`` may spend on one release, over
#: all its comparisons, robustness rows, break-even prices, sensitivity points and benchmark:
#: at most about 1 min (state-clustered) to 4 min (crossed) on this project's 2-core machine; the
#: largest shipped protocol's release (V104E, 3.2e10) needs 26 s (docs/release-format.md).
MAX_RESAMPLED_INDICES = 5 * 10**10
KEY_COLUMNS = ("bank", "checkpoint", "state", "task")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}$")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class ManifestError(WmauditError, ValueError):
    """The manifest (or a file it names) cannot be used; the message names the field."""


def _fail(where: str, problem: str) -> ManifestError:
    return ManifestError(f"{where}: {problem}")


def _object(where: str, value: Any, required: Collection[str], optional: Collection[str] = frozenset()) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(where, f"must be an object, got {type(value).__name__}")
    missing = sorted(set(required) - value.keys())
    if missing:
        raise _fail(where, f"missing key {missing[0]!r}")
    unknown = sorted(value.keys() - set(required) - set(optional))
    if unknown:
        raise _fail(where, f"unknown key {unknown[0]!r}")
    return value


def _str(where: str, value: Any, pattern: re.Pattern[str] | None = None, longest: int = 4096) -> str:
    if not isinstance(value, str):
        raise _fail(where, f"must be a string, got {type(value).__name__}")
    if len(value) > longest:
        raise _fail(where, f"is {len(value)} characters long, more than the limit of {longest}")
    if pattern is not None and not pattern.match(value):
        raise _fail(where, f"{value[:80]!r} is not allowed here")
    return value


def _int(where: str, value: Any, low: int = 0, high: int = 2**128 - 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, f"must be an integer, got {type(value).__name__}")
    if not low <= value <= high:
        raise _fail(where, f"{value} is outside [{low}, {high}]")
    return value


def _float(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, f"must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise _fail(where, f"must be finite, got {value}")
    return float(value)


def _optional_float(where: str, value: Any) -> float | None:
    return None if value is None else _float(where, value)


def _list(where: str, value: Any, limit: int = MAX_ENTRIES) -> list[Any]:
    if not isinstance(value, list):
        raise _fail(where, f"must be a list, got {type(value).__name__}")
    if len(value) > limit:
        raise _fail(where, f"has {len(value)} entries, more than the limit of {limit}")
    return value


def safe_path(root: Path, where: str, text: Any) -> Path:
    """A relative POSIX path inside ``root``: no absolute paths, no ``..``, no escaping links."""
    text = _str(where, text)
    pure = PurePosixPath(text)
    if not text or text != pure.as_posix() or pure.is_absolute() or "\\" in text or "\0" in text:
        raise _fail(where, f"{text[:80]!r} must be a plain relative path such as 'arrays/rows.parquet'")
    if any(part in ("..", ".", "") for part in pure.parts):
        raise _fail(where, f"{text[:80]!r} may not contain '.' or '..' components")
    resolved = (root / pure).resolve()
    if not resolved.is_relative_to(root.resolve()):
        raise _fail(where, f"{text[:80]!r} leads outside the release directory")
    return resolved


@dataclass(frozen=True)
class FileEntry:
    path: str
    bytes: int
    sha256: str


@dataclass(frozen=True)
class Policy:
    """A released policy. ``rule`` None: a ``/1``-style policy — a given ``cost`` column, or a
    threshold router whose cost is ``where(score > float32(threshold), escalated, default)``.
    Otherwise the policy is priced from the release's own columns (regrets of both capacities,
    its two paths' latencies, its mask or rate) and ``regret``, ``latency`` and ``cost`` are its
    released columns at the primary price."""

    name: str
    cost: str
    score: str | None = None
    #: One threshold for every row, or one per checkpoint (applied to that checkpoint's rows).
    threshold: str | tuple[str, ...] | None = None
    escalated: str | None = None
    default: str | None = None
    mask_sha256: str | None = None
    escalations: int | None = None
    rule: str | None = None
    regret: str | None = None
    latency: str | None = None
    default_ms: str | None = None
    escalated_ms: str | None = None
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
    #: Each task's weight profile, when the release records them (per-profile gates need them).
    profiles: tuple[str, ...] | None = None
    checkpoint_seeds: tuple[int, ...] | None = None
    price: float | None = None
    regrets: dict[str, str] | None = None
    sensitivity: tuple[Sensitivity, ...] = ()
    matched_count: MatchedCount | None = None
    seal: str | None = None
    protocol: str | None = None

    @property
    def states(self) -> int:
        return sum(n for _, n in self.banks)


def load_manifest(path: Path) -> Manifest:
    """Parse and validate ``path``; raises :class:`ManifestError` on anything unusable."""
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    try:
        size = path.stat().st_size
    except OSError as err:
        raise ManifestError(f"{path}: cannot read the manifest ({err.strerror or err})") from None
    if size > MAX_MANIFEST_BYTES:
        raise ManifestError(f"{path}: manifest is {size} bytes, more than the limit of {MAX_MANIFEST_BYTES}")
    try:
        raw = json.loads(path.read_bytes().decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as err:
        raise ManifestError(f"{path}: not a valid JSON manifest ({err})") from None
    try:
        return _validate(path.parent, raw)
    except ManifestError as err:
        raise ManifestError(f"{path}: {err}") from None


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not allowed in a manifest")


_V2_KEYS = {"price", "regrets", "sensitivity", "matched_count", "seal", "protocol"}


def _validate(root: Path, raw: Any) -> Manifest:
    top = _object("manifest", raw, {"format", "files", "rows", "design", "policies", "comparisons", "gates"},
                  {"study", "created_by"} | _V2_KEYS)
    fmt = top["format"]
    if fmt not in FORMATS:
        raise _fail("format", f"expected one of {', '.join(FORMATS)}, got {str(fmt)[:40]!r}")
    if fmt != FORMAT and _V2_KEYS & top.keys():
        raise _fail(sorted(_V2_KEYS & top.keys())[0], f"is not part of {fmt}")
    files = _files(root, top["files"])
    listed = [f.path for f in files]
    rows = _str("rows", top["rows"])
    if rows not in listed:
        raise _fail("rows", f"{rows[:80]!r} is not one of the listed files")
    design = _design(top["design"])
    policies = [_policy(k, p) for k, p in enumerate(_list("policies", top["policies"]))]
    names = [p.name for p in policies]
    if len(set(names)) != len(names):
        raise _fail("policies", "names a policy twice")
    _check_policy_links(policies, design["checkpoints"])
    comparisons = [_comparison(k, c, set(names)) for k, c in enumerate(_list("comparisons", top["comparisons"]))]
    compared = [c.name for c in comparisons]
    if len(set(compared)) != len(compared):
        raise _fail("comparisons", "names a comparison twice")
    gates = [_gate(k, g, set(compared)) for k, g in enumerate(_list("gates", top["gates"]))]
    extra = _version_2(top, root, listed, set(names), set(compared), policies)
    if any(p.rule is not None for p in policies) and extra["price"] is None:
        raise _fail("price", "missing: policies priced from their columns need the primary price")
    manifest = Manifest(root=root.resolve(), format=fmt, files=tuple(files), rows=rows, policies=tuple(policies),
                        comparisons=tuple(comparisons), gates=tuple(gates), study=_study(top.get("study", {})),
                        created_by=_created_by(top.get("created_by", {})), **design, **extra)
    _check_budget(manifest)
    return manifest


def _files(root: Path, raw: Any) -> list[FileEntry]:
    files = []
    for k, entry in enumerate(_list("files", raw, MAX_FILES)):
        entry = _object(f"files[{k}]", entry, {"path", "bytes", "sha256"})
        safe_path(root, f"files[{k}].path", entry["path"])
        files.append(FileEntry(entry["path"], _int(f"files[{k}].bytes", entry["bytes"], 0, MAX_FILE_BYTES),
                               _str(f"files[{k}].sha256", entry["sha256"], _SHA256)))
    listed = [f.path for f in files]
    if len(set(listed)) != len(listed):
        raise _fail("files", "lists a path twice")
    return files


def _design(raw: Any) -> dict[str, Any]:
    design = _object("design", raw, {"checkpoints", "tasks", "banks"}, {"profiles", "checkpoint_seeds"})
    banks = []
    for k, bank in enumerate(_list("design.banks", design["banks"], 1024)):
        bank = _object(f"design.banks[{k}]", bank, {"name", "states"})
        banks.append((_str(f"design.banks[{k}].name", bank["name"], _NAME), _int(f"design.banks[{k}].states", bank["states"], 1, 2**31)))
    if not banks:
        raise _fail("design.banks", "needs at least one bank")
    if len({b[0] for b in banks}) != len(banks):
        raise _fail("design.banks", "names a bank twice")
    checkpoints = _int("design.checkpoints", design["checkpoints"], 1, 1024)
    tasks = _int("design.tasks", design["tasks"], 1, 100_000)
    profiles = None
    if "profiles" in design:
        entries = _list("design.profiles", design["profiles"], 100_000)
        if len(entries) != tasks:
            raise _fail("design.profiles", f"lists {len(entries)} profiles for {tasks} tasks")
        profiles = tuple(_str(f"design.profiles[{k}]", v, _NAME) for k, v in enumerate(entries))
    seeds = None
    if "checkpoint_seeds" in design:
        entries = _list("design.checkpoint_seeds", design["checkpoint_seeds"], 1024)
        if len(entries) != checkpoints:
            raise _fail("design.checkpoint_seeds", f"lists {len(entries)} seeds for {checkpoints} checkpoints")
        seeds = tuple(_int(f"design.checkpoint_seeds[{k}]", v, 0, 2**63) for k, v in enumerate(entries))
    return {"banks": tuple(banks), "checkpoints": checkpoints, "tasks": tasks, "profiles": profiles, "checkpoint_seeds": seeds}


def _column(where: str, value: Any) -> str:
    name = _str(where, value, _NAME)
    if name in KEY_COLUMNS:
        raise _fail(where, f"{name!r} is a key column, not a value column")
    return name


def _threshold(where: str, value: Any) -> str | tuple[str, ...]:
    if isinstance(value, list):
        items = _list(where, value, 1024)
        if not items:
            raise _fail(where, "a per-checkpoint threshold list needs at least one entry")
        return tuple(_str(f"{where}[{k}]", v, longest=64) for k, v in enumerate(items))
    return _str(where, value, longest=64)


_ROUTED = {"score", "threshold", "escalated", "default", "mask_sha256", "escalations"}
_PRICED = {"rule", "regret", "latency", "default_ms", "escalated_ms"}
_PRICED_ROUTER = {"score", "threshold", "mask_sha256", "escalations"}


def _policy(k: int, raw: Any) -> Policy:
    where = f"policies[{k}]"
    if isinstance(raw, dict) and "rule" in raw:
        return _priced_policy(where, raw)
    p = _object(where, raw, {"name", "cost"}, _ROUTED)
    present = _ROUTED & p.keys()
    if present and present != _ROUTED:
        raise _fail(where, f"a threshold policy needs all of {sorted(_ROUTED)}; missing {sorted(_ROUTED - present)[0]!r}")
    if not present:
        return Policy(_str(f"{where}.name", p["name"], _NAME), _column(f"{where}.cost", p["cost"]))
    return Policy(
        name=_str(f"{where}.name", p["name"], _NAME),
        cost=_column(f"{where}.cost", p["cost"]),
        score=_column(f"{where}.score", p["score"]),
        threshold=_threshold(f"{where}.threshold", p["threshold"]),
        escalated=_column(f"{where}.escalated", p["escalated"]),
        default=_column(f"{where}.default", p["default"]),
        mask_sha256=_str(f"{where}.mask_sha256", p["mask_sha256"], _SHA256),
        escalations=_int(f"{where}.escalations", p["escalations"], 0, 2**63),
    )


def _priced_policy(where: str, raw: dict[str, Any]) -> Policy:
    rule = raw.get("rule")
    if rule not in RULES:
        raise _fail(f"{where}.rule", f"must be one of {', '.join(RULES)}, got {str(rule)[:40]!r}")
    required = {"name", "cost"} | _PRICED | (_PRICED_ROUTER if rule == "threshold" else set())
    required |= {"rate_of"} if rule == "matched" else set()
    optional = {"thresholds_by_price"} if rule == "threshold" else set()
    p = _object(where, raw, required, optional)
    by_price: dict[float, tuple[str, ...]] = {}
    raw_by_price = p.get("thresholds_by_price", {})
    if not isinstance(raw_by_price, dict):
        raise _fail(f"{where}.thresholds_by_price", f"must be an object, got {type(raw_by_price).__name__}")
    for key, value in raw_by_price.items():
        try:
            price = float(_str(f"{where}.thresholds_by_price key", key, longest=32))
        except ValueError:
            raise _fail(f"{where}.thresholds_by_price", f"key {key[:32]!r} is not a price") from None
        if not (math.isfinite(price) and price >= 0):
            raise _fail(f"{where}.thresholds_by_price", f"key {key[:32]!r} is not a price")
        texts = _threshold(f"{where}.thresholds_by_price[{key!r}]", value)
        by_price[price] = texts if isinstance(texts, tuple) else (texts,)
    if len(by_price) > 64:
        raise _fail(f"{where}.thresholds_by_price", "lists more than 64 prices")
    router = rule == "threshold"
    return Policy(
        name=_str(f"{where}.name", p["name"], _NAME), cost=_column(f"{where}.cost", p["cost"]), rule=rule,
        regret=_column(f"{where}.regret", p["regret"]), latency=_column(f"{where}.latency", p["latency"]),
        default_ms=_column(f"{where}.default_ms", p["default_ms"]), escalated_ms=_column(f"{where}.escalated_ms", p["escalated_ms"]),
        score=_column(f"{where}.score", p["score"]) if router else None,
        threshold=_threshold(f"{where}.threshold", p["threshold"]) if router else None,
        mask_sha256=_str(f"{where}.mask_sha256", p["mask_sha256"], _SHA256) if router else None,
        escalations=_int(f"{where}.escalations", p["escalations"], 0, 2**63) if router else None,
        rate_of=_str(f"{where}.rate_of", p["rate_of"], _NAME) if rule == "matched" else None,
        thresholds_by_price=by_price,
    )


def _check_policy_links(policies: list[Policy], checkpoints: int) -> None:
    by_name = {p.name: p for p in policies}
    for k, p in enumerate(policies):
        for where, value in ((f"policies[{k}].threshold", p.threshold),
                             *((f"policies[{k}].thresholds_by_price", v) for v in p.thresholds_by_price.values())):
            if isinstance(value, tuple) and len(value) != checkpoints:
                raise _fail(where, f"lists {len(value)} thresholds for {checkpoints} checkpoints")
        if p.rule == "matched":
            target = by_name.get(p.rate_of or "")
            if target is None or target.rule != "threshold":
                raise _fail(f"policies[{k}].rate_of", f"{str(p.rate_of)[:80]!r} is not a released threshold policy")


def _recorded_rows(where: str, raw: Any) -> dict[str, tuple[dict[str, Any], ...]]:
    rows = _object(where, raw, set(), {"per_checkpoint", "per_bank", "per_profile"})
    out = {}
    for key, label in (("per_checkpoint", "checkpoint"), ("per_bank", "bank"), ("per_profile", "profile")):
        if key not in rows:
            continue
        entries = []
        for j, row in enumerate(_list(f"{where}.{key}", rows[key], 100_000)):
            row = _object(f"{where}.{key}[{j}]", row, {label, "point", "low", "high"})
            value = _int(f"{where}.{key}[{j}].{label}", row[label], 0, 1023) if label == "checkpoint" \
                else _str(f"{where}.{key}[{j}].{label}", row[label], _NAME)
            entries.append({label: value, **{s: _float(f"{where}.{key}[{j}].{s}", row[s]) for s in ("point", "low", "high")}})
        out[key] = tuple(entries)
    return out


_BREAK_EVEN = {"regret_difference", "latency_difference_ms", "status", "price", "root", "low", "high",
               "replicates_slower", "replicates_crossing", "reps", "seed", "scheme"}


def _break_even(where: str, raw: Any) -> dict[str, Any] | None:
    if raw is None:
        return None
    b = _object(where, raw, _BREAK_EVEN)
    out: dict[str, Any] = {key: _float(f"{where}.{key}", b[key]) for key in ("regret_difference", "latency_difference_ms")}
    out |= {key: _optional_float(f"{where}.{key}", b[key]) for key in ("price", "root", "low", "high")}
    out |= {key: _int(f"{where}.{key}", b[key], 0, 10_000_000) for key in ("replicates_slower", "replicates_crossing", "reps")}
    out |= {"status": _str(f"{where}.status", b["status"], longest=128), "seed": _int(f"{where}.seed", b["seed"]),
            "scheme": _str(f"{where}.scheme", b["scheme"], longest=64)}
    return out


def _comparison(k: int, raw: Any, policies: set[str]) -> Comparison:
    where = f"comparisons[{k}]"
    c = _object(where, raw, {"name", "candidate", "reference", "scheme", "seed", "reps", "interval", "alpha", "family_size", "rng",
                             "recorded"}, {"rows", "break_even"})
    for role in ("candidate", "reference"):
        if _str(f"{where}.{role}", c[role]) not in policies:
            raise _fail(f"{where}.{role}", f"{c[role][:80]!r} is not a listed policy")
    if c["scheme"] not in SCHEMES:
        raise _fail(f"{where}.scheme", f"must be one of {', '.join(SCHEMES)}, got {str(c['scheme'])[:40]!r}")
    interval = _list(f"{where}.interval", c["interval"], 2)
    if len(interval) != 2:
        raise _fail(f"{where}.interval", "must be a pair [low, high]")
    recorded = _object(f"{where}.recorded", c["recorded"], {"point", "low", "high", "upper"})
    return Comparison(
        name=_str(f"{where}.name", c["name"], _NAME),
        candidate=c["candidate"],
        reference=c["reference"],
        scheme=c["scheme"],
        seed=_int(f"{where}.seed", c["seed"]),
        reps=_int(f"{where}.reps", c["reps"], 1, 10_000_000),
        interval=(_float(f"{where}.interval[0]", interval[0]), _float(f"{where}.interval[1]", interval[1])),
        alpha=_float(f"{where}.alpha", c["alpha"]),
        family_size=_int(f"{where}.family_size", c["family_size"], 1, 100_000),
        rng=_str(f"{where}.rng", c["rng"], _NAME),
        recorded={key: _float(f"{where}.recorded.{key}", recorded[key]) for key in ("point", "low", "high", "upper")},
        rows=_recorded_rows(f"{where}.rows", c.get("rows", {})),
        break_even=_break_even(f"{where}.break_even", c.get("break_even")),
    )


def _gate(k: int, raw: Any, comparisons: set[str]) -> Gate:
    where = f"gates[{k}]"
    g = _object(where, raw, {"name", "comparison", "kind", "bound", "verdict"})
    if _str(f"{where}.comparison", g["comparison"]) not in comparisons:
        raise _fail(f"{where}.comparison", f"{g['comparison'][:80]!r} is not a listed comparison")
    if g["kind"] not in GATE_KINDS:
        raise _fail(f"{where}.kind", f"must be one of {', '.join(GATE_KINDS)}, got {str(g['kind'])[:40]!r}")
    if g["verdict"] not in ("pass", "fail"):
        raise _fail(f"{where}.verdict", f"must be 'pass' or 'fail', got {str(g['verdict'])[:40]!r}")
    return Gate(_str(f"{where}.name", g["name"], _NAME), g["comparison"], g["kind"], _float(f"{where}.bound", g["bound"]), g["verdict"])


def _version_2(top: dict[str, Any], root: Path, listed: list[str], policies: set[str], comparisons: set[str],
               released: list[Policy]) -> dict[str, Any]:
    out: dict[str, Any] = {"price": None, "regrets": None, "sensitivity": (), "matched_count": None, "seal": None, "protocol": None}
    if "price" in top:
        out["price"] = _float("price", top["price"])
        if out["price"] < 0:
            raise _fail("price", "must be >= 0")
    if "regrets" in top:
        regrets = _object("regrets", top["regrets"], {"medium", "full"})
        out["regrets"] = {k: _column(f"regrets.{k}", regrets[k]) for k in ("medium", "full")}
    elif any(p.rule is not None for p in released):
        raise _fail("regrets", "missing: policies priced from their columns need both capacities' regret columns")
    for key in ("seal", "protocol"):
        if key in top:
            out[key] = _str(key, top[key])
            safe_path(root, key, out[key])
            if out[key] not in listed:
                raise _fail(key, f"{out[key][:80]!r} is not one of the listed files")
    points = []
    for k, raw in enumerate(_list("sensitivity", top.get("sensitivity", []), 256)):
        where = f"sensitivity[{k}]"
        pt = _object(where, raw, {"price", "thresholds", "costs", "differences"})
        if pt["thresholds"] not in ("frozen", "reselected"):
            raise _fail(f"{where}.thresholds", "must be 'frozen' or 'reselected'")
        costs = {_policy_name(f"{where}.costs", n, policies): _float(f"{where}.costs[{n!r}]", v)
                 for n, v in _object(f"{where}.costs", pt["costs"], set(), policies).items()}
        differences = {}
        for name, d in _object(f"{where}.differences", pt["differences"], set(), comparisons).items():
            d = _object(f"{where}.differences[{name!r}]", d, {"point", "low", "high"})
            differences[name] = {s: _float(f"{where}.differences[{name!r}].{s}", d[s]) for s in ("point", "low", "high")}
        price = _float(f"{where}.price", pt["price"])
        if price < 0:
            raise _fail(f"{where}.price", "must be >= 0")
        points.append(Sensitivity(price, pt["thresholds"], costs, differences))
    out["sensitivity"] = tuple(points)
    if top.get("matched_count") is not None:
        out["matched_count"] = _matched_count(top["matched_count"], policies)
    return out


def _policy_name(where: str, name: str, policies: set[str]) -> str:
    if name not in policies:
        raise _fail(where, f"{name[:80]!r} is not a listed policy")
    return name


def _matched_count(raw: Any, policies: set[str]) -> MatchedCount:
    m = _object("matched_count", raw, {"candidate", "policy", "draws", "seed", "counts", "candidate_cost", "random_mean", "p_bench"})
    return MatchedCount(
        candidate=_policy_name("matched_count.candidate", _str("matched_count.candidate", m["candidate"]), policies),
        policy=_policy_name("matched_count.policy", _str("matched_count.policy", m["policy"]), policies),
        draws=_int("matched_count.draws", m["draws"], 1, 10_000_000), seed=_int("matched_count.seed", m["seed"]),
        counts=tuple(_int(f"matched_count.counts[{k}]", v, 0, 2**40) for k, v in enumerate(_list("matched_count.counts", m["counts"], 1024))),
        candidate_cost=_float("matched_count.candidate_cost", m["candidate_cost"]),
        random_mean=_float("matched_count.random_mean", m["random_mean"]),
        p_bench=_float("matched_count.p_bench", m["p_bench"]),
    )


def _study(raw: Any) -> dict[str, str]:
    if not isinstance(raw, dict) or len(raw) > 256:
        raise _fail("study", "must be an object of at most 256 string entries")
    return {_str("study key", key, _NAME): _str(f"study.{key}", value) for key, value in raw.items()}


def _created_by(raw: Any) -> dict[str, str]:
    created = _object("created_by", raw, set(), {"package", "version"})
    return {k: _str(f"created_by.{k}", v, longest=256) for k, v in created.items()}


def resampled_indices(m: Manifest) -> int:
    """The work ``verify`` will do for ``m``, in resampled indices (plus matched-count draws ×
    rows), computed from the manifest alone before anything is read or allocated."""
    per_rep = {s: sum(n for _, n in m.banks) for s in SCHEMES}
    per_rep[CROSSED] += m.checkpoints
    total = 0
    profiles = len(set(m.profiles)) if m.profiles else 0
    for c in m.comparisons:
        runs = 1 + len(c.rows.get("per_checkpoint", ())) + len(c.rows.get("per_bank", ())) + len(c.rows.get("per_profile", ()))
        runs += 2 if c.break_even is not None else 0
        runs += sum(1 for pt in m.sensitivity if c.name in pt.differences)
        runs += profiles if any(g.comparison == c.name and g.kind.endswith("profile_interval_above") for g in m.gates) else 0
        runs += len(m.banks) if any(g.comparison == c.name and "bank" in g.kind for g in m.gates) else 0
        total += c.reps * per_rep.get(c.scheme, per_rep[CROSSED]) * runs
    if m.matched_count is not None:
        total += m.matched_count.draws * m.checkpoints * m.states * m.tasks
    return total


def _check_budget(m: Manifest) -> None:
    work = resampled_indices(m)
    if work > MAX_RESAMPLED_INDICES:
        raise _fail("comparisons", f"the release asks verify for {work:.3g} resampled indices, more than the "
                                   f"verification budget of {MAX_RESAMPLED_INDICES:.0e} per release")
