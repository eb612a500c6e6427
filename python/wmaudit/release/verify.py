"""``wmaudit verify``: re-audit a release from its arrays alone.

Every check prints what the manifest records, what was recomputed, and PASS or FAIL. The release
is hostile input and is read that way: the manifest by handle with a size limit, as strict
JSON; the work it implies scheduled and counted against the budget before any file is read
(:mod:`wmaudit.release.work`); every listed file opened inside the release as a regular file
and hashed from the bytes that are then parsed (:mod:`wmaudit.release.files`); files the
manifest does not list reported by name and never read; the rows table's layout checked from
its Parquet metadata before it is decoded (:mod:`wmaudit.release.rows`). When a file is not the
one the manifest hashes, nothing is recomputed from it. Unusable input is a
:class:`ManifestError` (one line naming the file and field, exit 2), never a traceback.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit import gates as gate_rules
from wmaudit._core import RNG_IDENTITY
from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.engines import Engine
from wmaudit.analysis.engines import engine as engine_named
from wmaudit.analysis.gain import SWEEP_METRICS
from wmaudit.analysis.jobs import Job
from wmaudit.release import work
from wmaudit.release.files import ReleaseDirectory, ReleaseFile
from wmaudit.release.manifest import Manifest, read_manifest
from wmaudit.release.preregistration import MAX_PROTOCOL_BYTES, MAX_SEAL_BYTES, check_preregistration
from wmaudit.release.recompute import (
    gain,
    release_analysis,
    robustness_rows,
    sensitivity_point,
    sweep_settings,
    value_column,
)
from wmaudit.release.rows import read_rows
from wmaudit.release.untrusted import ManifestError

SUMS_FILE = "SHA256SUMS"
MAX_SUMS_BYTES = 64 * 1024
MAX_ROWS_FILE_BYTES = 8 * 2**30
_SUM_LINE = re.compile(r"([0-9a-f]{64}) [ *](.+)")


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
    #: The jobs the release's work schedule lists and the ones that ran (they are the same
    #: unless verify stopped early).
    scheduled: list[Job] = field(default_factory=list, repr=False)
    executed: list[Job] = field(default_factory=list, repr=False)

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


def verify(path: str | os.PathLike[str], engine: str = "core") -> VerifyReport:
    """Recompute every recorded check of the release at ``path`` (its manifest, or its
    directory holding ``manifest.json``) with ``engine`` (``"core"``, the Rust core, or
    ``"reference"``, the plain NumPy scripts). Raises :class:`ManifestError` when the input is
    unusable."""
    path = Path(path)
    root, name = (path, "manifest.json") if path.is_dir() else (path.parent, path.name)
    calculator = engine_named(engine)
    with ReleaseDirectory(root) as directory:
        m, manifest_file = read_manifest(directory, name)
        plan = work.check_budget(m)
        report = VerifyReport(root / name, engine=calculator.name, scheduled=plan)
        _check_entries(m, directory, name)
        files = _check_files(m, directory, report)
        intact = all(c.ok for c in report.checks)
        _check_sums(m, directory, name, manifest_file, files, report)
        if not intact:
            report.notes.append("the release's files are not the ones its manifest hashes: nothing was recomputed from them")
            return report
        _recompute(m, files, calculator, plan, report)
        if m.seal is not None and m.protocol is not None:
            check_preregistration(m, files[m.seal], files[m.protocol], report)
        else:
            report.notes.append("no seal and protocol in this release: its arithmetic is checked, its preregistration is not")
    return report


def _recompute(m: Manifest, files: dict[str, ReleaseFile], calculator: Engine, plan: list[Job], report: VerifyReport) -> None:
    rows = read_rows(files[m.rows], m)
    report.add("rows keys", "complete design in canonical order", f"{rows.height} rows in canonical order", ok=True)
    try:
        analysis = release_analysis(m, rows, calculator, plan)
    except (ManifestError, ValueError, TypeError) as err:
        report.add("design", "recomputable", str(err), ok=False)
        return
    usable = _check_policies(m, rows, analysis, report)
    _check_comparisons(m, analysis, usable, report)
    _check_gates(m, analysis, usable, report)
    _attempt(report, "sensitivity", lambda: _check_sensitivity(m, analysis, report))
    if m.matched_count is not None:
        _attempt(report, "matched count", lambda: _check_matched_count(m, analysis, report))
    if m.gain is not None:
        _attempt(report, "gain", lambda: _check_gain(m, analysis, usable, report))
    report.executed = analysis.executed


def _attempt(report: VerifyReport, what: str, job: Callable[[], None]) -> bool:
    try:
        job()
        return True
    except (ManifestError, ValueError, TypeError) as err:
        report.add(what, "recomputable", str(err), ok=False)
        return False


# --- files -------------------------------------------------------------------------------------------


def _limit(m: Manifest, path: str) -> int | None:
    """How many bytes of a listed file verify holds in memory to parse (None: hashed only)."""
    return {m.rows: MAX_ROWS_FILE_BYTES, m.seal: MAX_SEAL_BYTES, m.protocol: MAX_PROTOCOL_BYTES}.get(path)


def _check_files(m: Manifest, directory: ReleaseDirectory, report: VerifyReport) -> dict[str, ReleaseFile]:
    """Size and SHA-256 of every listed file; the bytes of those verify parses (rows, seal,
    protocol), read once. A file of the wrong size is not read at all."""
    kept = {}
    for k, entry in enumerate(m.files):
        where = f"files[{k}].path"
        size = directory.size(where, entry.path)
        if not report.add(f"file {entry.path} bytes", entry.bytes, size):
            report.add(f"file {entry.path} sha256", entry.sha256, "not computed (size differs)", ok=False)
            continue
        limit = _limit(m, entry.path)
        if limit is None:
            digest = directory.digest(where, entry.path)[1]
        else:
            kept[entry.path] = directory.read(where, entry.path, limit)
            digest = kept[entry.path].sha256
        report.add(f"file {entry.path} sha256", entry.sha256, digest)
    return kept


def _check_sums(m: Manifest, directory: ReleaseDirectory, name: str, manifest: ReleaseFile,
                files: dict[str, ReleaseFile], report: VerifyReport) -> None:
    """``SHA256SUMS`` against the hashes of the files as read (nothing is read again)."""
    if not directory.has(SUMS_FILE):
        report.notes.append(f"no {SUMS_FILE} in this release")
        return
    sums = directory.read(SUMS_FILE, SUMS_FILE, MAX_SUMS_BYTES)
    listed: dict[str, str] = {}
    for k, line in enumerate(sums.data.decode("utf-8", errors="replace").splitlines()):
        match = _SUM_LINE.fullmatch(line)
        if match is None or match.group(2) in listed:
            report.add(f"{SUMS_FILE} line {k + 1}", "'<sha256>  <path>', each path once", repr(line[:80]), ok=False)
            continue
        listed[match.group(2)] = match.group(1)
    expected = {entry.path: entry.sha256 for entry in m.files}
    known = {path: (files[path].sha256 if path in files else expected[path]) for path in expected}
    known[name] = manifest.sha256
    for path, digest in known.items():
        report.add(f"{SUMS_FILE} {path}", listed.get(path, "missing"), digest)
    report.add(f"{SUMS_FILE} lists only the release's files", [], sorted(set(listed) - set(known)))


def _check_entries(m: Manifest, directory: ReleaseDirectory, name: str) -> None:
    """A release is exactly its listed files, its manifest and ``SHA256SUMS``, as regular files:
    anything else — another file, a link, a FIFO, a device — is named and refused, and nothing
    of the release is read."""
    extra = directory.irregular({entry.path for entry in m.files} | {name, SUMS_FILE})
    if extra:
        shown = ", ".join(extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        raise ManifestError(f"{directory.root}: holds {len(extra)} entr{'y' if len(extra) == 1 else 'ies'} that "
                            f"{'is' if len(extra) == 1 else 'are'} not one of its listed regular files: {shown} "
                            f"(nothing was read; a release is exactly its listed files, {name} and {SUMS_FILE})")


# --- numbers ---------------------------------------------------------------------------------------


def _bits(a: np.ndarray, b: np.ndarray) -> str:
    if a.shape != b.shape:
        return f"shape {b.shape}"
    differing = int(np.sum(a.view(np.uint64) != b.view(np.uint64)))
    return "identical" if differing == 0 else f"{differing} rows differ"


def _check_policies(m: Manifest, rows: Any, analysis: Analysis, report: VerifyReport) -> set[str]:
    """Replay every router's mask and re-price every policy; returns the policies that could be."""
    usable = set()
    for p in m.policies:
        try:
            if p.thresholded:
                digest = analysis.digest(p.name)
                report.add(f"policy {p.name} mask sha256", p.mask_sha256, digest["mask_sha256"])
                report.add(f"policy {p.name} escalations", p.escalations, digest["escalations"])
            priced = analysis.primary_pricing(p.name)
            for what, column, values in (("regret", p.regret, priced.regret), ("latency", p.latency, priced.latency),
                                         ("cost", p.cost, priced.cost)):
                outcome = _bits(values, value_column(rows, column))
                report.add(f"policy {p.name} {what}", f"column {column}", outcome, ok=outcome == "identical")
            check = _bits(value_column(rows, p.regret) + m.price * value_column(rows, p.latency), value_column(rows, p.cost))
            report.add(f"policy {p.name} cost = regret + λ·latency", "identical", check, ok=check == "identical")
            usable.add(p.name)
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"policy {p.name}", "recomputable", str(err), ok=False)
    return usable


def _check_comparisons(m: Manifest, analysis: Analysis, usable: set[str], report: VerifyReport) -> None:
    for c in m.comparisons:
        if c.candidate not in usable or c.reference not in usable:
            report.add(f"comparison {c.name}", "recomputable", "a policy it compares failed", ok=False)
            continue
        if not report.add(f"comparison {c.name} rng", c.rng, RNG_IDENTITY):
            continue
        try:
            got = analysis.primary(c)
            rows = robustness_rows(m, analysis, c)
            break_even = analysis.break_even(c) if c.break_even is not None else None
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"comparison {c.name}", "recomputable", f"comparison {c.name}: {err}", ok=False)
            continue
        if not report.add(f"comparison {c.name} scheme", c.scheme, got.scheme):
            continue
        for key in ("point", "low", "high", "upper"):
            report.same(f"comparison {c.name} {key}", c.recorded[key], getattr(got, key))
        for kind, recorded in c.rows.items():
            label_key = kind.removeprefix("per_")
            shown = [row[label_key] for row in recorded]
            if kind not in rows:
                report.add(f"comparison {c.name} {kind} rows", shown, work.row_labels(m, kind), ok=False)
                continue
            report.add(f"comparison {c.name} {kind} rows", len(recorded), len(rows[kind]))
            for row, again in zip(recorded, rows[kind]):
                for key in ("point", "low", "high"):
                    report.same(f"comparison {c.name} {kind} {row[label_key]} {key}", row[key], again[key])
        if c.break_even is not None and break_even is not None:
            for key, value in c.break_even.items():
                report.same(f"comparison {c.name} break-even {key}", value, break_even[key])


def _check_gates(m: Manifest, analysis: Analysis, usable: set[str], report: VerifyReport) -> None:
    by_name = {c.name: c for c in m.comparisons}
    for g in m.gates:
        c = by_name[g.comparison]
        if c.candidate not in usable or c.reference not in usable:
            report.add(f"gate {g.name}", g.verdict, "not recomputable (its comparison failed)", ok=False)
            continue
        try:
            ok = gate_rules.passes(g.kind, g.bound, analysis.gate_statistics(c, g.kind))
        except (ManifestError, ValueError, TypeError) as err:
            report.add(f"gate {g.name}", g.verdict, f"not recomputable ({err})", ok=False)
            continue
        report.add(f"gate {g.name} ({g.kind} {g.bound!r})", g.verdict, "pass" if ok else "fail")


def _check_sensitivity(m: Manifest, analysis: Analysis, report: VerifyReport) -> None:
    policies, comparisons = work.priced(m), work.sensitivity_comparisons(m)
    for k, pt in enumerate(m.sensitivity):
        where = f"sensitivity λ={pt.price!r} ({pt.thresholds} thresholds)"
        report.add(f"{where} policies", sorted(pt.costs), sorted(policies))
        report.add(f"{where} comparisons", sorted(pt.differences), sorted(comparisons))
        got = sensitivity_point(m, analysis, k)
        for name, value in pt.costs.items():
            if name in got["costs"]:
                report.same(f"{where} cost {name}", value, got["costs"][name])
        for name, d in pt.differences.items():
            if name in got["differences"]:
                for key in ("point", "low", "high"):
                    report.same(f"{where} {name} {key}", d[key], got["differences"][name][key])


def _check_matched_count(m: Manifest, analysis: Analysis, report: VerifyReport) -> None:
    mc = m.matched_count
    assert mc is not None
    got = analysis.matched_count(mc.candidate, mc.policy, mc.draws, mc.seed)
    report.add("matched count counts", list(mc.counts), got["counts"])
    for key in ("candidate_cost", "random_mean", "p_bench"):
        report.same(f"matched count {key}", getattr(mc, key), got[key])


def _check_gain(m: Manifest, analysis: Analysis, usable: set[str], report: VerifyReport) -> None:
    """The gap shares, probabilities of improvement and state profiles, recomputed under their resampling."""
    g = m.gain
    assert g is not None
    missing = sorted({g.candidate, g.medium, g.clairvoyant} - usable)
    if missing:
        report.add("gain", "recomputable", f"a policy it prices failed: {', '.join(missing)}", ok=False)
        return
    got = gain(m, analysis)
    assert got is not None
    for name in ("gap_recovered", "full_gap_recovered"):
        recorded = getattr(g, name)
        for key in ("point", "low", "high", "numerator", "denominator", "replicates_defined"):
            report.same(f"gain {name} {key}", recorded[key], got[name][key])
    again = {row["comparison"]: row for row in got["improvement"]}
    for row in g.improvement:
        if row.comparison not in again:
            report.add(f"gain improvement {row.comparison}", "a listed comparison", "missing", ok=False)
            continue
        for key in ("point", "low", "high", "tie_rate"):
            report.same(f"gain improvement {row.comparison} {key}", row[key], again[row.comparison][key])
    curves = {row["comparison"]: row for row in got["profiles"]}
    for curve in g.profiles:
        if curve.comparison not in curves:
            report.add(f"gain profile {curve.comparison}", "a listed comparison", "missing", ok=False)
            continue
        for key in ("x", "cdf", "low", "high"):
            for level, recorded, again in zip(curve.levels, curve[key], curves[curve.comparison][key]):
                report.same(f"gain profile {curve.comparison} {key} at {level:g}", recorded, again)
    for k, (sweep, again) in enumerate(zip(g.sweeps, got["sweeps"])):
        _check_sweep(m, analysis, k, sweep, again, report)


def _check_sweep(m: Manifest, analysis: Analysis, k: int, sweep: Any, again: dict[str, Any], report: VerifyReport) -> None:
    """A sweep's settings (where the release's own arrays give them) and every number it records."""
    where = f"gain sweep {sweep.grid}"
    expected = sweep_settings(m, analysis, k)
    recorded = [(s.label, tuple(s.thresholds)) for s in sweep.settings]
    if expected is None:
        report.notes.append(f"{where}: its {len(recorded)} settings were chosen in development (not in the release); "
                            "they are replayed as recorded")
    else:
        report.add(f"{where} settings", f"{len(recorded)} recorded", f"{len(expected)} from the release's arrays",
                   ok=recorded == expected)
    report.add(f"{where} points", len(sweep.points), len(again["points"]))
    for key in ("weak_cost", "strong_cost", "random_apgr", "replicates_defined"):
        report.same(f"{where} {key}", sweep[key], again[key])
    for key in SWEEP_METRICS:
        for part in ("point", "low", "high"):
            report.same(f"{where} {key} {part}", sweep[key][part], again[key][part])
    for point, point_again in zip(sweep.points, again["points"]):
        for key in ("escalation_rate", "cost", "regret", "latency_ms"):
            report.same(f"{where} {point.label} {key}", point[key], point_again[key])
