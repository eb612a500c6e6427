"""The release manifest (``wmaudit-release/1``): its schema, and validation of an untrusted one.

A manifest is data, never code: it is parsed as JSON with size and nesting limits, every field
is type-checked, and every path must stay inside the release directory. Anything else is a
:class:`ManifestError` naming the field.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from wmaudit.errors import WmauditError
from wmaudit.gates import GATE_KINDS
from wmaudit.stats.bootstrap import SCHEMES

FORMAT = "wmaudit-release/1"
MAX_MANIFEST_BYTES = 16 * 2**20
MAX_FILES = 64
MAX_FILE_BYTES = 8 * 2**30
MAX_ENTRIES = 10_000
# reps × states a comparison may ask verify to draw (about a minute of work on two cores).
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
    """A fixed policy (``cost`` column given) or a threshold router, whose cost is
    ``where(score > float32(threshold), escalated, default)``."""

    name: str
    cost: str
    score: str | None = None
    #: One threshold for every row, or one per checkpoint (applied to that checkpoint's rows).
    threshold: str | tuple[str, ...] | None = None
    escalated: str | None = None
    default: str | None = None
    mask_sha256: str | None = None
    escalations: int | None = None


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


@dataclass(frozen=True)
class Gate:
    name: str
    comparison: str
    kind: str
    bound: float
    verdict: str


@dataclass(frozen=True)
class Manifest:
    root: Path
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


def _validate(root: Path, raw: Any) -> Manifest:
    top = _object(
        "manifest", raw, {"format", "files", "rows", "design", "policies", "comparisons", "gates"}, {"study", "created_by"}
    )
    if top["format"] != FORMAT:
        raise _fail("format", f"expected {FORMAT!r}, got {str(top['format'])[:40]!r}")
    files = []
    for k, entry in enumerate(_list("files", top["files"], MAX_FILES)):
        entry = _object(f"files[{k}]", entry, {"path", "bytes", "sha256"})
        safe_path(root, f"files[{k}].path", entry["path"])
        files.append(
            FileEntry(
                entry["path"],
                _int(f"files[{k}].bytes", entry["bytes"], 0, MAX_FILE_BYTES),
                _str(f"files[{k}].sha256", entry["sha256"], _SHA256),
            )
        )
    listed = [f.path for f in files]
    if len(set(listed)) != len(listed):
        raise _fail("files", "lists a path twice")
    rows = _str("rows", top["rows"])
    if rows not in listed:
        raise _fail("rows", f"{rows[:80]!r} is not one of the listed files")

    design = _object("design", top["design"], {"checkpoints", "tasks", "banks"})
    banks = []
    for k, bank in enumerate(_list("design.banks", design["banks"], 1024)):
        bank = _object(f"design.banks[{k}]", bank, {"name", "states"})
        banks.append((_str(f"design.banks[{k}].name", bank["name"], _NAME), _int(f"design.banks[{k}].states", bank["states"], 1, 2**31)))
    if not banks:
        raise _fail("design.banks", "needs at least one bank")
    if len({b[0] for b in banks}) != len(banks):
        raise _fail("design.banks", "names a bank twice")

    policies = [_policy(k, p) for k, p in enumerate(_list("policies", top["policies"]))]
    names = [p.name for p in policies]
    if len(set(names)) != len(names):
        raise _fail("policies", "names a policy twice")
    comparisons = [_comparison(k, c, set(names)) for k, c in enumerate(_list("comparisons", top["comparisons"]))]
    compared = [c.name for c in comparisons]
    if len(set(compared)) != len(compared):
        raise _fail("comparisons", "names a comparison twice")
    gates = [_gate(k, g, set(compared)) for k, g in enumerate(_list("gates", top["gates"]))]
    checkpoints = _int("design.checkpoints", design["checkpoints"], 1, 1024)
    for k, p in enumerate(policies):
        if isinstance(p.threshold, tuple) and len(p.threshold) != checkpoints:
            raise _fail(f"policies[{k}].threshold", f"lists {len(p.threshold)} thresholds for {checkpoints} checkpoints")
    states = sum(b[1] for b in banks)
    for k, c in enumerate(comparisons):
        if c.reps * states > MAX_RESAMPLED_INDICES:
            raise _fail(f"comparisons[{k}].reps", f"{c.reps} replicates of {states} states exceed the verification budget of {MAX_RESAMPLED_INDICES:.0e} draws")

    study_raw = top.get("study", {})
    if not isinstance(study_raw, dict) or len(study_raw) > 256:
        raise _fail("study", "must be an object of at most 256 string entries")
    study = {_str("study key", key, _NAME): _str(f"study.{key}", value) for key, value in study_raw.items()}
    created_raw = _object("created_by", top.get("created_by", {}), set(), {"package", "version"})
    created_by = {k: _str(f"created_by.{k}", v, longest=256) for k, v in created_raw.items()}
    return Manifest(
        root=root.resolve(),
        files=tuple(files),
        rows=rows,
        checkpoints=checkpoints,
        tasks=_int("design.tasks", design["tasks"], 1, 100_000),
        banks=tuple(banks),
        policies=tuple(policies),
        comparisons=tuple(comparisons),
        gates=tuple(gates),
        study=study,
        created_by=created_by,
    )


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


def _policy(k: int, raw: Any) -> Policy:
    where = f"policies[{k}]"
    routed_keys = {"score", "threshold", "escalated", "default", "mask_sha256", "escalations"}
    p = _object(where, raw, {"name", "cost"}, routed_keys)
    present = routed_keys & p.keys()
    if present and present != routed_keys:
        raise _fail(where, f"a threshold policy needs all of {sorted(routed_keys)}; missing {sorted(routed_keys - present)[0]!r}")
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


def _comparison(k: int, raw: Any, policies: set[str]) -> Comparison:
    where = f"comparisons[{k}]"
    c = _object(where, raw, {"name", "candidate", "reference", "scheme", "seed", "reps", "interval", "alpha", "family_size", "rng", "recorded"})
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
