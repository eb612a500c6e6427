"""The release stage: the compact per-state/per-task arrays a third party re-audits.

Every compared policy is released priced from its own columns (both capacities' regrets, the
latency of its two paths, its float32 scores and per-checkpoint threshold strings for every
declared price), so ``wmaudit verify`` re-prices it at the primary price and at every
sensitivity point, recomputes the comparisons with their per-checkpoint, per-bank and
per-profile rows and break-even prices, the matched-count benchmark, the gates and the gain
statistics (the router candidate's sweeps on the settings inference swept), and checks all of
it against the study's seal and protocol, which the release carries.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from wmaudit._files import sha256_file
from wmaudit.analysis.design import Design
from wmaudit.analysis.engines import CORE
from wmaudit.analysis.gain import AUDIT_GRID
from wmaudit.pipeline.audit_design import audit_design, compared_policies, threshold_keys
from wmaudit.pipeline.infer import Declared, sweep_jobs, sweep_quantiles, validation_grid
from wmaudit.protocol import Protocol
from wmaudit.release.write import (
    ComparisonSpec,
    GainSpec,
    GateSpec,
    MatchedCountSpec,
    PricedPolicy,
    SensitivitySpec,
    SweepSpec,
    write_release,
)
from wmaudit.stats.bootstrap import CROSSED


def write_run_release(protocol: Protocol, run_dir: Path, out: Path, seal_sha256: str) -> Path:
    """The release of a simulator run: its audit rows priced with the run's latency ledger."""
    rows = pl.read_parquet(run_dir / "audit" / "rows.parquet")
    develop = json.loads((run_dir / "develop" / "develop.json").read_text())
    thresholds = threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text()))
    policies = compared_policies(protocol)
    design = audit_design(protocol, rows, json.loads((run_dir / "audit" / "audit.json").read_text()), develop["latency"],
                          thresholds, policies)
    return write_design_release(protocol, design, policies, run_dir, out, seal_sha256,
                                validation_grid(develop, protocol.checkpoint_seeds))


def write_design_release(protocol: Declared, design: Design, policies: Sequence[str], run_dir: Path, out: Path,
                         seal_sha256: str, threshold_grid: Mapping[str, tuple[tuple[str, ...], ...]] | None = None) -> Path:
    """The release of an audit's ``design``: the ``policies`` priced from their own columns, the
    protocol's comparisons and gates, the run directory's seal, protocol and results, and the
    router candidate's sweeps on the settings inference swept (``threshold_grid``: the
    validation grid development recorded)."""
    price = protocol.primary_price
    columns: dict[str, Any] = {"regret_medium": design.regret_medium, "regret_full": design.regret_full}
    released = []
    for name in policies:
        p = design.policies[name]
        columns[f"{name}.default_ms"], columns[f"{name}.escalated_ms"] = p.default_ms, p.escalated_ms
        options: dict[str, Any] = {}
        if p.rule == "threshold":
            assert p.score is not None
            columns[f"score.{name}"] = p.score
            options = {"score": f"score.{name}", "threshold": list(p.thresholds[price]),
                       "thresholds_by_price": {at: list(texts) for at, texts in p.thresholds.items() if at != price}}
        elif p.rule == "matched":
            options = {"rate_of": p.rate_of}
        released.append(PricedPolicy(name, p.rule, f"{name}.default_ms", f"{name}.escalated_ms", **options))
    return write_release(
        out, banks=design.banks, checkpoints=design.checkpoints, tasks=design.tasks, columns=columns, policies=released,
        comparisons=_comparisons(protocol), gates=[GateSpec(f"{g.name}.{name}", name, g.kind, g.bound)
                                                   for g in protocol.gates for name in g.comparisons],
        study={"protocol": protocol.id, "protocol_sha256": sha256_file(run_dir / "protocol.toml"), "seal_sha256": seal_sha256,
               "price": repr(price), "results_sha256": sha256_file(run_dir / "infer" / "results.json")},
        profiles=design.profiles, price=price,
        sensitivity=[SensitivitySpec(p, mode) for mode in ("reselected", "frozen") for p in protocol.price_grid],
        matched_count=(MatchedCountSpec(protocol.router_candidate, "matched-random", protocol.matched_count_draws,
                                        protocol.bootstrap_seed) if "matched-random" in policies and protocol.matched_count_draws
                       else None),
        seal=run_dir / "seal.json", protocol=run_dir / "protocol.toml",
        gain=(GainSpec(protocol.router_candidate, "fixed-medium", "clairvoyant", protocol.scheme, protocol.bootstrap_seed,
                       protocol.reps, tuple(protocol.interval), tuple(c.name for c in protocol.comparisons if c.primary),  # type: ignore[arg-type]
                       _sweeps(protocol, design, threshold_grid))
              if {"fixed-medium", "clairvoyant", protocol.router_candidate} <= set(policies) else None),
    )


def _sweeps(protocol: Declared, design: Design,
            grid: Mapping[str, tuple[tuple[str, ...], ...]] | None) -> tuple[SweepSpec, ...]:
    """The router candidate's sweeps as inference records them (:func:`wmaudit.pipeline.infer.sweep_jobs`)."""
    jobs = sweep_jobs(protocol, design, CORE, grid)
    return () if jobs is None else tuple(
        SweepSpec(job.grid, job.settings, job.intervals, sweep_quantiles(protocol) if job.grid == AUDIT_GRID else None)
        for job in jobs)


def _comparisons(protocol: Declared) -> list[ComparisonSpec]:
    out = []
    for c in protocol.comparisons:
        common = dict(seed=protocol.bootstrap_seed, reps=protocol.reps, interval=protocol.interval, alpha=protocol.alpha,
                      **protocol.family_fields(c))
        out.append(ComparisonSpec(c.name, c.candidate, c.reference, protocol.scheme, rows=True, break_even=c.primary,
                                  **common))  # type: ignore[arg-type]
        if protocol.crossed_sensitivity:  # released too, so verify recomputes the sensitivity quantiles
            out.append(ComparisonSpec(f"{c.name}.crossed", c.candidate, c.reference, CROSSED, **common))  # type: ignore[arg-type]
    return out


__all__ = ["write_design_release", "write_run_release"]
