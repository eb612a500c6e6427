"""Sealing (``wmaudit-seal/1``): hash everything an audit is fixed on before any audit outcome
exists, and refuse to run audit or inference when any of it changed.

A seal records the protocol file, every frozen artifact (routers, calibrators, projection,
latency ledger, ...), the thresholds as serialized strings, the fresh audit-state seed
manifest, the bootstrap seed and the code version (package version plus a hash of the
installed sources). Audit outputs carry the seal's digest, so outputs that predate the seal, or
belong to another one, are refused too.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmaudit._core import __version__
from wmaudit._files import sha256_file, write_text_atomically
from wmaudit._json import loads_strict
from wmaudit.errors import AlreadyWritten, ArgumentError, ArgumentTypeError, WmauditError

FORMAT = "wmaudit-seal/1"
OUTPUT_MARKER = "sealed-by.json"


class SealError(WmauditError, RuntimeError):
    """The seal does not hold: the message names the artifact that changed."""


def code_fingerprint() -> dict[str, str]:
    """The installed package's version and a SHA-256 over its source and extension files."""
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in {".py", ".pyi", ".so", ".pyd"}):
        if "__pycache__" in path.parts:
            continue
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + sha256_file(path).encode() + b"\n")
    return {"package": "wmaudit", "version": __version__, "sources_sha256": digest.hexdigest()}


@dataclass(frozen=True)
class Threshold:
    policy: str
    checkpoint: int
    price: float
    threshold: str


@dataclass(frozen=True)
class Seal:
    path: Path
    digest: str
    record: dict[str, Any]


def _relative(run_dir: Path, path: Path, what: str) -> str:
    resolved = Path(path).resolve()
    if not resolved.is_relative_to(run_dir.resolve()):
        raise ArgumentError(f"{what}: {path} is outside the run directory {run_dir}")
    return resolved.relative_to(run_dir.resolve()).as_posix()


def write_seal(
    run_dir: str | os.PathLike[str],
    *,
    protocol: str | os.PathLike[str],
    artifacts: Mapping[str, str | os.PathLike[str]],
    thresholds: Sequence[Threshold],
    audit_seeds: Mapping[str, Any],
    bootstrap: Mapping[str, Any],
    plan: Mapping[str, Any] | None = None,
) -> Seal:
    """Write ``run_dir/seal.json`` (atomically). Every path must lie inside ``run_dir``.
    ``plan`` is what ``wmaudit plan --record`` left (:func:`wmaudit.pipeline.plan.plan_seal_entry`:
    the plan file's path and SHA-256, its inputs' digests, the audit size); recorded only when
    given, and re-hashed by :func:`check_seal` like an artifact."""
    run_dir = Path(run_dir)
    record = {
        "format": FORMAT,
        "protocol": {"path": _relative(run_dir, Path(protocol), "protocol"), "sha256": sha256_file(Path(protocol))},
        "artifacts": [
            {"name": name, "path": _relative(run_dir, Path(path), f"artifacts[{name!r}]"), "bytes": Path(path).stat().st_size,
             "sha256": sha256_file(Path(path))}
            for name, path in sorted(artifacts.items())
        ],
        "thresholds": [
            {"policy": t.policy, "checkpoint": t.checkpoint, "price": t.price, "threshold": t.threshold} for t in thresholds
        ],
        "audit_seeds": dict(audit_seeds),
        "bootstrap": dict(bootstrap),
        "code": code_fingerprint(),
    }
    if plan is not None:
        record["plan"] = dict(plan)
    for t in thresholds:
        if not isinstance(t.threshold, str):
            raise ArgumentTypeError(f"thresholds: {t.policy} checkpoint {t.checkpoint} must be a serialized string")
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    target = run_dir / "seal.json"
    if target.exists():
        raise AlreadyWritten(f"{target}: already sealed; a seal is written once")
    write_text_atomically(target, text)
    return Seal(target, hashlib.sha256(text.encode()).hexdigest(), record)


def check_seal(seal_path: str | os.PathLike[str], *, thresholds: Sequence[Threshold] | None = None, check_code: bool = True) -> Seal:
    """Re-hash everything the seal names; raise :class:`SealError` naming the first change."""
    seal_path = Path(seal_path)
    try:
        text = seal_path.read_text()
        record = loads_strict(text)
    except (OSError, ValueError) as err:
        raise SealError(f"{seal_path}: cannot read the seal ({err})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise SealError(f"{seal_path}: not a {FORMAT} seal")
    run_dir = seal_path.parent

    def rehash(what: str, entry: Mapping[str, Any]) -> None:
        path = run_dir / entry["path"]
        if not path.resolve().is_relative_to(run_dir.resolve()):
            raise SealError(f"{seal_path}: {what} ({entry['path']}) points outside the run directory")
        if not path.is_file():
            raise SealError(f"{seal_path}: {what} ({entry['path']}) is missing since the seal")
        if sha256_file(path) != entry["sha256"]:
            raise SealError(f"{seal_path}: {what} ({entry['path']}) changed since the seal")

    rehash("protocol", record["protocol"])
    for entry in record["artifacts"]:
        rehash(f"artifact {entry['name']}", entry)
    if "plan" in record:
        rehash("plan", record["plan"])
    if thresholds is not None:
        sealed = {(t["policy"], t["checkpoint"], t["price"]): t["threshold"] for t in record["thresholds"]}
        for t in thresholds:
            key = (t.policy, t.checkpoint, t.price)
            if key not in sealed:
                raise SealError(f"{seal_path}: threshold {t.policy} checkpoint {t.checkpoint} price {t.price} was not sealed")
            if sealed[key] != t.threshold:
                raise SealError(
                    f"{seal_path}: threshold {t.policy} checkpoint {t.checkpoint} price {t.price} changed since the seal "
                    f"({sealed[key]!r} sealed, {t.threshold!r} now)"
                )
    if check_code and record["code"] != code_fingerprint():
        raise SealError(f"{seal_path}: code (wmaudit sources) changed since the seal")
    return Seal(seal_path, hashlib.sha256(text.encode()).hexdigest(), record)


def claim_outputs(seal: Seal, out_dir: str | os.PathLike[str]) -> Path:
    """Create ``out_dir`` for outputs produced under ``seal``; refuse one that already exists
    unless it was created under this very seal (a rerun)."""
    out_dir = Path(out_dir)
    marker = out_dir / OUTPUT_MARKER
    if out_dir.exists():
        try:
            owner = json.loads(marker.read_text())["seal_sha256"]
        except (OSError, ValueError, KeyError, TypeError):
            raise SealError(f"{out_dir}: audit outputs exist that were not produced under a seal") from None
        if owner != seal.digest:
            raise SealError(f"{out_dir}: audit outputs belong to another seal ({owner[:12]}…, this one is {seal.digest[:12]}…)")
        return out_dir
    out_dir.mkdir(parents=True)
    write_text_atomically(marker, json.dumps({"seal": str(seal.path), "seal_sha256": seal.digest}) + "\n")
    return out_dir
