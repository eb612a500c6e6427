"""The release stage: the compact per-state/per-task arrays a third party re-audits.

Every compared policy is released priced from its own columns (both capacities' regrets, the
latency of its two paths, its float32 scores and per-checkpoint threshold strings for every
declared price), so ``wmaudit verify`` re-prices it at the primary price and at every
sensitivity point, recomputes the comparisons with their per-checkpoint, per-bank and
per-profile rows and break-even prices, the matched-count benchmark and the gates, and checks
all of it against the study's seal and protocol, which the release carries.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import polars as pl

from wmaudit._files import sha256_file
from wmaudit.pipeline.audit_rows import AuditRows, PricedPolicies
from wmaudit.pipeline.infer import compared_policies
from wmaudit.protocol import Protocol
from wmaudit.release.write import ComparisonSpec, GateSpec, MatchedCountSpec, PricedPolicy, SensitivitySpec, write_release
from wmaudit.routing.policies import POLICIES
from wmaudit.stats.bootstrap import CROSSED


def write_run_release(protocol: Protocol, run_dir: Path, out: Path, seal_sha256: str) -> Path:
    rows = pl.read_parquet(run_dir / "audit" / "rows.parquet")
    audit = AuditRows.read(protocol, rows, json.loads((run_dir / "audit" / "audit.json").read_text()))
    develop = json.loads((run_dir / "develop" / "develop.json").read_text())
    thresholds = json.loads((run_dir / "develop" / "thresholds.json").read_text())
    price = protocol.primary_price
    by_key = {(t["policy"], int(t["checkpoint"]), float(t["price"])): t["threshold"] for t in thresholds}
    policies = compared_policies(protocol)
    priced = PricedPolicies(audit, price, by_key, develop["latency"], policies, protocol.router_candidate)
    columns: dict[str, Any] = {"regret_medium": audit.lm, "regret_full": audit.lf}
    released = []
    for name in policies:
        rule = POLICIES[name].rule
        columns[f"{name}.default_ms"], columns[f"{name}.escalated_ms"] = priced.default_ms[name], priced.escalated_ms[name]
        options: dict[str, Any] = {}
        if rule == "threshold":
            columns[f"score.{name}"] = audit.score(name)
            options = {"score": f"score.{name}", "threshold": [by_key[(name, s, price)] for s in audit.seeds],
                       "thresholds_by_price": {p: [by_key[(name, s, p)] for s in audit.seeds]
                                               for p in protocol.price_grid if p != price}}
        elif rule == "matched":
            options = {"rate_of": protocol.router_candidate}
        released.append(PricedPolicy(name, rule, f"{name}.default_ms", f"{name}.escalated_ms", **options))
    return write_release(
        out, banks=audit.banks, checkpoints=len(audit.seeds), tasks=audit.tasks, columns=columns, policies=released,
        comparisons=_comparisons(protocol), gates=[GateSpec(f"{g.name}.{name}", name, g.kind, g.bound)
                                                   for g in protocol.gates for name in g.comparisons],
        study={"protocol": protocol.id, "protocol_sha256": sha256_file(run_dir / "protocol.toml"), "seal_sha256": seal_sha256,
               "price": repr(price), "results_sha256": sha256_file(run_dir / "infer" / "results.json")},
        profiles=rows["profile"].to_list()[:audit.tasks], price=price,
        sensitivity=[SensitivitySpec(p, mode) for mode in ("reselected", "frozen") for p in protocol.price_grid],
        matched_count=(MatchedCountSpec(protocol.router_candidate, "matched-random", protocol.matched_count_draws,
                                        protocol.bootstrap_seed) if "matched-random" in policies and protocol.matched_count_draws
                       else None),
        checkpoint_seeds=list(audit.seeds), seal=run_dir / "seal.json", protocol=run_dir / "protocol.toml",
    )


def _comparisons(protocol: Protocol) -> list[ComparisonSpec]:
    out = []
    for c in protocol.comparisons:
        family = protocol.family_size if c.primary else 1
        common = dict(seed=protocol.bootstrap_seed, reps=protocol.reps, interval=protocol.interval, alpha=protocol.alpha,
                      family_size=family)
        out.append(ComparisonSpec(c.name, c.candidate, c.reference, protocol.scheme, rows=True, break_even=c.primary,
                                  **common))  # type: ignore[arg-type]
        if protocol.crossed_sensitivity:  # released too, so verify recomputes the sensitivity quantiles
            out.append(ComparisonSpec(f"{c.name}.crossed", c.candidate, c.reference, CROSSED, **common))  # type: ignore[arg-type]
    return out


__all__ = ["write_run_release"]
