"""``wmaudit verify``: re-audit a release from its arrays alone.

Every check prints what the manifest records, what was recomputed, and PASS or FAIL. Unusable
input — a malformed or hostile manifest, a rows table whose row count or key types do not match
the design, work beyond the release-wide budget, an unreadable file — is a
:class:`ManifestError` (one line naming the file and field), never a traceback, and nothing
proportional to the claimed design is allocated before the rows table is known to match it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wmaudit._core import RNG_IDENTITY
from wmaudit._files import sha256_file
from wmaudit.release import compute
from wmaudit.release.engines import engine as engine_named
from wmaudit.release.manifest import KEY_COLUMNS, Manifest, ManifestError, load_manifest, safe_path
from wmaudit.release.preregistration import check_preregistration
from wmaudit.release.recompute import Released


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
    engine: str = "core"
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def add(self, name: str, expected: Any, recomputed: Any, ok: bool | None = None) -> bool:
        passed = expected == recomputed if ok is None else ok
        self.checks.append(Check(name, str(expected), str(recomputed), bool(passed)))
        return bool(passed)

    def same(self, name: str, expected: Any, recomputed: Any) -> bool:
        """Numbers compared exactly, by their shortest round-trip text (``repr``)."""
        return self.add(name, repr(expected), repr(recomputed))

    def to_dict(self) -> dict[str, Any]:
        return {"manifest": str(self.manifest), "ok": self.ok, "engine": self.engine, "notes": self.notes,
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


_KEY_TYPES = {"bank": pl.String, "checkpoint": pl.Int64, "state": pl.Int64, "task": pl.Int64}


def _read_rows(m: Manifest) -> pl.DataFrame:
    """The rows table, after its metadata shows the design's row count and key types."""
    path = safe_path(m.root, "rows", m.rows)
    try:
        schema = pl.read_parquet_schema(path)
        height = pl.scan_parquet(path).select(pl.len()).collect().item()
    except Exception as err:  # polars raises several types for corrupt files
        raise ManifestError(f"rows: {m.rows!r} is not a readable Parquet table ({type(err).__name__})") from None
    for key in KEY_COLUMNS:
        if key not in schema:
            raise ManifestError(f"{m.rows}: missing key column {key!r}")
        if schema[key] != _KEY_TYPES[key]:
            raise ManifestError(f"{m.rows}: key column {key!r} is {schema[key]}, the format needs {_KEY_TYPES[key]}")
    need = m.checkpoints * m.states * m.tasks
    if height != need:
        raise ManifestError(f"{m.rows}: has {height} rows, design (banks, checkpoints, tasks) needs {need}")
    try:
        return pl.read_parquet(path)
    except Exception as err:
        raise ManifestError(f"rows: {m.rows!r} is not a readable Parquet table ({type(err).__name__})") from None


def verify(path: str | os.PathLike[str], engine: str = "core") -> VerifyReport:
    """Recompute every recorded check of the release at ``path`` (its ``manifest.json`` or its
    directory) with ``engine`` (``"core"``, the Rust core, or ``"reference"``, the plain NumPy
    scripts). Raises :class:`ManifestError` when the input is unusable."""
    m = load_manifest(Path(path))
    report = VerifyReport(m.root / "manifest.json", engine=engine)
    calculator = engine_named(engine)
    _check_files(m, report)
    _check_sums(m, report)
    rows = _read_rows(m)
    try:
        compute.check_keys(rows, m.banks, m.checkpoints, m.tasks)
    except ManifestError as err:
        report.add("rows keys", "complete design in canonical order", str(err), ok=False)
        return report
    report.add("rows keys", f"{rows.height} rows", f"{rows.height} rows", ok=True)
    released = Released(m, rows, calculator)
    usable = _check_policies(m, released, report)
    _check_comparisons(m, released, usable, report)
    _check_gates(m, released, usable, report)
    _attempt(report, "sensitivity", lambda: _check_sensitivity(m, released, report))
    if m.matched_count is not None:
        _attempt(report, "matched count", lambda: _check_matched_count(m, released, report))
    if m.seal is not None and m.protocol is not None:
        check_preregistration(m, report)
    else:
        report.notes.append("no seal and protocol in this release: its arithmetic is checked, its preregistration is not")
    return report


def _attempt(report: VerifyReport, what: str, work: Callable[[], None]) -> bool:
    try:
        work()
        return True
    except (ManifestError, ValueError, TypeError) as err:
        report.add(what, "recomputable", str(err), ok=False)
        return False


def _check_sums(m: Manifest, report: VerifyReport) -> None:
    sums = m.root / "SHA256SUMS"
    if not sums.is_file():
        return
    listed = {}
    for line in sums.read_text(errors="replace").splitlines()[:MAX_SUM_LINES]:
        digest, _, name = line.partition("  ")
        listed[name] = digest
    for name in [f.path for f in m.files] + ["manifest.json"]:
        target = safe_path(m.root, "SHA256SUMS", name)
        report.add(f"SHA256SUMS {name}", listed.get(name, "missing"), sha256_file(target) if target.is_file() else "no file")


MAX_SUM_LINES = 128


def _bits(a: np.ndarray, b: np.ndarray) -> str:
    if a.shape != b.shape:
        return f"shape {b.shape}"
    differing = int(np.sum(a.view(np.uint64) != b.view(np.uint64)))
    return "identical" if differing == 0 else f"{differing} rows differ"


def _check_policies(m: Manifest, released: Released, report: VerifyReport) -> set[str]:
    """Replay every router's mask and re-price every policy; returns the policies that could be."""
    usable = set()
    digests = {}
    if _attempt(report, "policies", lambda: digests.update(released.policies())):
        for p in m.policies:
            if p.name in digests:
                report.add(f"policy {p.name} mask sha256", p.mask_sha256, digests[p.name]["mask_sha256"])
                report.add(f"policy {p.name} escalations", p.escalations, digests[p.name]["escalations"])
    for p in m.policies:
        try:
            if p.rule is not None:
                assert m.price is not None and p.regret and p.latency
                priced = released.priced(p, m.price)
                for what, column, values in (("regret", p.regret, priced.regret), ("latency", p.latency, priced.latency),
                                             ("cost", p.cost, priced.cost)):
                    outcome = _bits(values, released.column(column))
                    report.add(f"policy {p.name} {what}", f"column {column}", outcome, ok=outcome == "identical")
                check = _bits(released.column(p.regret) + m.price * released.column(p.latency), released.column(p.cost))
                report.add(f"policy {p.name} cost = regret + λ·latency", "identical", check, ok=check == "identical")
            elif p.thresholded:
                outcome = _bits(released.cost(p), released.column(p.cost))
                report.add(f"policy {p.name} cost", f"column {p.cost}", outcome, ok=outcome == "identical")
            else:
                released.column(p.cost)
                report.notes.append(f"policy {p.name}: cost column {p.cost} is given, not recomputable from the release")
            usable.add(p.name)
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"policy {p.name}", "recomputable", str(err), ok=False)
    return usable


def _check_comparisons(m: Manifest, released: Released, usable: set[str], report: VerifyReport) -> None:
    for c in m.comparisons:
        if c.candidate not in usable or c.reference not in usable:
            report.add(f"comparison {c.name}", "recomputable", "a policy it compares failed", ok=False)
            continue
        if not report.add(f"comparison {c.name} rng", c.rng, RNG_IDENTITY):
            continue
        try:
            got = released.comparison(c, bool(c.rows), c.break_even is not None)
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"comparison {c.name}", "recomputable", f"comparison {c.name}: {err}", ok=False)
            continue
        if not report.add(f"comparison {c.name} scheme", c.scheme, got["scheme"]):
            continue
        for key in ("point", "low", "high", "upper"):
            report.same(f"comparison {c.name} {key}", c.recorded[key], got["recorded"][key])
        for kind, rows in c.rows.items():
            again = got["rows"].get(kind, [])
            report.add(f"comparison {c.name} {kind} rows", len(rows), len(again))
            for row, other in zip(rows, again):
                label = next(iter(row))
                for key in ("point", "low", "high"):
                    report.same(f"comparison {c.name} {kind} {row[label]} {key}", row[key], other[key])
        if c.break_even is not None:
            for key, value in c.break_even.items():
                report.same(f"comparison {c.name} break-even {key}", value, got["break_even"][key])


def _check_gates(m: Manifest, released: Released, usable: set[str], report: VerifyReport) -> None:
    from wmaudit.gates import passes

    by_name = {c.name: c for c in m.comparisons}
    for g in m.gates:
        c = by_name[g.comparison]
        if c.candidate not in usable or c.reference not in usable:
            report.add(f"gate {g.name}", g.verdict, "not recomputable (its comparison failed)", ok=False)
            continue
        try:
            ok = passes(g.kind, g.bound, released.gate_statistics(c, g.kind))
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"gate {g.name}", g.verdict, f"not recomputable ({err})", ok=False)
            continue
        report.add(f"gate {g.name} ({g.kind} {g.bound!r})", g.verdict, "pass" if ok else "fail")


def _check_sensitivity(m: Manifest, released: Released, report: VerifyReport) -> None:
    for pt, got in zip(m.sensitivity, released.sensitivity()):
        where = f"sensitivity λ={pt.price!r} ({pt.thresholds} thresholds)"
        report.add(f"{where} policies", sorted(pt.costs), sorted(got["costs"]))
        for name, value in pt.costs.items():
            if name in got["costs"]:
                report.same(f"{where} cost {name}", value, got["costs"][name])
        report.add(f"{where} comparisons", sorted(pt.differences), sorted(got["differences"]))
        for name, d in pt.differences.items():
            for key in ("point", "low", "high"):
                if name in got["differences"]:
                    report.same(f"{where} {name} {key}", d[key], got["differences"][name][key])


def _check_matched_count(m: Manifest, released: Released, report: VerifyReport) -> None:
    mc = m.matched_count
    assert mc is not None
    got = released.matched_count()
    report.add("matched count counts", list(mc.counts), got["counts"])
    for key in ("candidate_cost", "random_mean", "p_bench"):
        report.same(f"matched count {key}", getattr(mc, key), got[key])
