"""``wmaudit verify``: re-audit a release from its arrays alone.

Every check prints what the manifest records, what was recomputed, and PASS or FAIL.
Unusable input (a malformed or hostile manifest, an unreadable rows table) is a
:class:`ManifestError`, never a traceback.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wmaudit._core import RNG_IDENTITY
from wmaudit._files import sha256_file
from wmaudit.gates import passes
from wmaudit.release import compute
from wmaudit.release.manifest import Manifest, ManifestError, load_manifest, safe_path
from wmaudit.routing.policies import routed_cost
from wmaudit.stats import mask_digest
from wmaudit.stats.bootstrap import BootstrapResult, bootstrap
from wmaudit.stats.thresholds import replay_per_checkpoint


@dataclass(frozen=True)
class Check:
    name: str
    expected: str
    recomputed: str
    ok: bool

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: expected {self.expected}, recomputed {self.recomputed}"


@dataclass
class VerifyReport:
    manifest: Path
    checks: list[Check] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def add(self, name: str, expected: Any, recomputed: Any, ok: bool | None = None) -> bool:
        passed = expected == recomputed if ok is None else ok
        self.checks.append(Check(name, str(expected), str(recomputed), bool(passed)))
        return bool(passed)

    def to_dict(self) -> dict[str, Any]:
        return {"manifest": str(self.manifest), "ok": self.ok,
                "checks": [{"name": c.name, "expected": c.expected, "recomputed": c.recomputed, "ok": c.ok} for c in self.checks]}


def _check_files(m: Manifest, report: VerifyReport) -> None:
    for k, entry in enumerate(m.files):
        path = safe_path(m.root, f"files[{k}].path", entry.path)
        if not path.is_file():
            raise ManifestError(f"files[{k}].path: {entry.path!r} is not a regular file in the release")
        size = path.stat().st_size
        if report.add(f"file {entry.path} bytes", entry.bytes, size):
            report.add(f"file {entry.path} sha256", entry.sha256, sha256_file(path))
        else:
            report.add(f"file {entry.path} sha256", entry.sha256, "not computed (size differs)", ok=False)


def _read_rows(m: Manifest) -> pl.DataFrame:
    path = safe_path(m.root, "rows", m.rows)
    try:
        return pl.read_parquet(path)
    except Exception as err:  # polars raises several types for corrupt files
        raise ManifestError(f"rows: {m.rows!r} is not a readable Parquet table ({type(err).__name__})") from None


def verify(path: str | os.PathLike[str]) -> VerifyReport:
    """Recompute every recorded check of the release at ``path`` (its ``manifest.json`` or
    its directory). Raises :class:`ManifestError` when the input is unusable."""
    m = load_manifest(Path(path))
    report = VerifyReport(m.root / "manifest.json")
    _check_files(m, report)
    rows = _read_rows(m)
    try:
        compute.check_keys(rows, m.banks, m.checkpoints, m.tasks)
    except ManifestError as err:
        report.add("rows keys", "complete design in canonical order", str(err), ok=False)
        return report
    report.add("rows keys", f"{rows.height} rows", f"{rows.height} rows", ok=True)
    costs = _check_policies(m, rows, report)
    results = _check_comparisons(m, costs, report)
    _check_gates(m, results, report)
    return report


def _check_policies(m: Manifest, rows: pl.DataFrame, report: VerifyReport) -> dict[str, np.ndarray]:
    """Replay every router's mask and routed cost; returns each policy's released cost column."""
    costs: dict[str, np.ndarray] = {}
    for p in m.policies:
        try:
            released = compute.value_column(rows, p.cost, np.float64)
            if p.score is not None and p.threshold is not None and p.escalated is not None and p.default is not None:
                mask = replay_per_checkpoint(compute.value_column(rows, p.score, np.float32), p.threshold,
                                             rows["checkpoint"].cast(pl.Int64).to_numpy())
                report.add(f"policy {p.name} mask sha256", p.mask_sha256, mask_digest(mask))
                report.add(f"policy {p.name} escalations", p.escalations, int(mask.sum()))
                routed = routed_cost(mask, compute.value_column(rows, p.escalated, np.float64),
                                     compute.value_column(rows, p.default, np.float64))
                same = bool(np.array_equal(routed.view(np.uint64), released.view(np.uint64)))
                differing = int(np.sum(routed.view(np.uint64) != released.view(np.uint64)))
                report.add(f"policy {p.name} cost", f"column {p.cost}", "identical" if same else f"{differing} rows differ", ok=same)
            else:
                report.add(f"policy {p.name} cost", f"column {p.cost}", f"column {p.cost}", ok=True)
            costs[p.name] = released
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"policy {p.name}", "recomputable", str(err), ok=False)
    return costs


def _check_comparisons(
    m: Manifest, costs: dict[str, np.ndarray], report: VerifyReport
) -> dict[str, tuple[BootstrapResult, list[np.ndarray]]]:
    results = {}
    for c in m.comparisons:
        if c.candidate not in costs or c.reference not in costs:
            report.add(f"comparison {c.name}", "recomputable", "a policy it compares failed", ok=False)
            continue
        if not report.add(f"comparison {c.name} rng", c.rng, RNG_IDENTITY):
            continue
        diff = compute.difference_banks(costs[c.candidate], costs[c.reference], m.banks, m.checkpoints, m.tasks)
        try:
            result = bootstrap(c.scheme, diff, reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha,
                               family_size=c.family_size)
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"comparison {c.name}", "recomputable", f"comparison {c.name}: {err}", ok=False)
            continue
        if not report.add(f"comparison {c.name} scheme", c.scheme, result.scheme):
            continue
        for key in ("point", "low", "high", "upper"):
            report.add(f"comparison {c.name} {key}", repr(c.recorded[key]), repr(getattr(result, key)))
        results[c.name] = (result, diff)
    return results


def _check_gates(m: Manifest, results: dict[str, tuple[BootstrapResult, list[np.ndarray]]], report: VerifyReport) -> None:
    for g in m.gates:
        if g.comparison not in results:
            report.add(f"gate {g.name}", g.verdict, "not recomputable (its comparison failed)", ok=False)
            continue
        ok = passes(g.kind, g.bound, compute.gate_statistics(*results[g.comparison]))
        report.add(f"gate {g.name} ({g.kind} {g.bound!r})", g.verdict, "pass" if ok else "fail")
