"""A release's arrays as an analysis :class:`~wmaudit.analysis.design.Design`, and every number
its manifest records, computed by :mod:`wmaudit.analysis.compute` — the functions inference
records with. The writer fills its draft with :func:`record`; ``verify`` compares the manifest
with the same analysis, run under the release's work schedule (:mod:`wmaudit.release.work`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit import gates as gate_rules
from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.design import Design, PolicyColumns
from wmaudit.analysis.engines import Engine
from wmaudit.analysis.gain import VALIDATION_CANDIDATES, Gain, Resampling
from wmaudit.analysis.jobs import Job
from wmaudit.release import work
from wmaudit.release.manifest import Comparison, Manifest
from wmaudit.release.untrusted import ManifestError


def value_column(rows: pl.DataFrame, name: str, dtype: type = np.float64) -> NDArray[Any]:
    """A value column of the rows table as a finite NumPy array of the format's type."""
    if name not in rows.columns:
        raise ManifestError(f"rows: missing column {name!r}")
    values = rows[name].to_numpy()
    if values.dtype != np.dtype(dtype):
        raise ManifestError(f"rows: column {name!r} must be {np.dtype(dtype).name}, got {values.dtype}")
    if not np.all(np.isfinite(values)):
        raise ManifestError(f"rows: column {name!r} contains NaN or infinite values")
    return values


def release_design(m: Manifest, rows: pl.DataFrame) -> Design:
    """The design a release's rows table and manifest describe."""
    policies = {}
    for p in m.policies:
        thresholds = {} if p.threshold is None else {m.price: p.threshold, **p.thresholds_by_price}
        policies[p.name] = PolicyColumns(p.name, p.rule, value_column(rows, p.default_ms), value_column(rows, p.escalated_ms),
                                         value_column(rows, p.score, np.float32) if p.score else None, thresholds, p.rate_of)
    return Design(m.banks, m.checkpoint_seeds, m.tasks, value_column(rows, m.regrets["medium"]),
                  value_column(rows, m.regrets["full"]), policies, m.price, m.profiles)


def release_analysis(m: Manifest, rows: pl.DataFrame, engine: Engine, plan: Sequence[Job] | None = None) -> Analysis:
    """The analysis of a release, allowed exactly its work schedule."""
    return Analysis(release_design(m, rows), engine, m.comparisons, work.schedule(m) if plan is None else plan)


def priced_columns(m: Manifest, analysis: Analysis) -> dict[str, NDArray[np.float64]]:
    """The columns a writer adds: every policy's regret, latency and cost at the primary price."""
    out: dict[str, NDArray[np.float64]] = {}
    for p in m.policies:
        priced = analysis.primary_pricing(p.name)
        out |= {p.regret: priced.regret, p.latency: priced.latency, p.cost: priced.cost}
    return out


def robustness_rows(m: Manifest, analysis: Analysis, c: Comparison) -> dict[str, list[dict[str, Any]]]:
    """The recorded kinds of robustness rows of ``c`` that have the design's labels."""
    return analysis.rows(c, [kind for kind, _ in work.recorded_rows(m, c)])


def sensitivity_point(m: Manifest, analysis: Analysis, k: int) -> dict[str, Any]:
    """The recorded costs and differences of sensitivity point ``k`` that can be recomputed."""
    pt = m.sensitivity[k]
    names, eligible = set(work.priced(m)), set(work.sensitivity_comparisons(m))
    return analysis.sensitivity_point(pt.price, pt.thresholds, [n for n in pt.costs if n in names],
                                      [n for n in pt.differences if n in eligible])


def gain(m: Manifest, analysis: Analysis) -> dict[str, Any] | None:
    """The gap shares, probabilities of improvement and state profiles the manifest records, recomputed."""
    g = m.gain
    if g is None:
        return None
    resampling = gain_resampling(m)
    shares = analysis.gain_shares(work.gain_job(m), resampling)
    by_name = {c.name: c for c in m.comparisons}
    return {"gap_recovered": shares["clairvoyant"], "full_gap_recovered": shares["full"],
            "improvement": [{"comparison": row.comparison, **analysis.improvement(by_name[row.comparison])}
                            for row in g.improvement if row.comparison in by_name],
            "profiles": [{"comparison": row.comparison, **analysis.state_profile(by_name[row.comparison], row.levels)}
                         for row in g.profiles if row.comparison in by_name],
            "sweeps": [analysis.sweep(job, resampling) for job in work.sweep_jobs(m)]}


def gain_resampling(m: Manifest) -> Resampling:
    g = m.gain
    assert g is not None
    return Resampling(g.scheme, g.reps, g.seed, tuple(g.interval))  # type: ignore[arg-type]


def sweep_settings(m: Manifest, analysis: Analysis, k: int) -> list[tuple[str, tuple[str, ...]]] | None:
    """The settings sweep ``k``'s grid gives on the release's own arrays (audit-score quantiles,
    or the thresholds the candidate lists per price); None for a validation grid of candidates,
    which development chose and the release does not hold."""
    g = m.gain
    assert g is not None
    sweep = g.sweeps[k]
    if sweep.grid == VALIDATION_CANDIDATES:
        return None
    return Gain(analysis.design, analysis.engine, gain_resampling(m), g.medium).grid_points(
        g.candidate, sweep.grid, sweep.quantiles or 0)


def record(m: Manifest, analysis: Analysis) -> dict[str, Any]:
    """Every number the manifest records, recomputed (the writer fills its draft with these)."""
    comparisons = {}
    for c in m.comparisons:
        s = analysis.primary(c)
        entry: dict[str, Any] = {"scheme": s.scheme, "recorded": {"point": s.point, "low": s.low, "high": s.high,
                                                                  "upper": s.upper}}
        if c.rows:
            entry["rows"] = robustness_rows(m, analysis, c)
        if c.break_even is not None:
            entry["break_even"] = analysis.break_even(c)
        comparisons[c.name] = entry
    by_name = {c.name: c for c in m.comparisons}
    verdicts = {g.name: "pass" if gate_rules.passes(g.kind, g.bound, analysis.gate_statistics(by_name[g.comparison], g.kind))
                else "fail" for g in m.gates}
    mc = m.matched_count
    return {
        "policies": {p.name: analysis.digest(p.name) for p in m.policies if p.thresholded},
        "comparisons": comparisons,
        "gates": verdicts,
        "sensitivity": [sensitivity_point(m, analysis, k) for k in range(len(m.sensitivity))],
        "matched_count": analysis.matched_count(mc.candidate, mc.policy, mc.draws, mc.seed) if mc is not None else None,
        "gain": gain(m, analysis),
    }


__all__ = ["gain", "gain_resampling", "priced_columns", "sweep_settings", "record", "release_analysis", "release_design", "robustness_rows", "sensitivity_point",
           "value_column"]
