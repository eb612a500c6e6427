"""The release stage: the compact per-state/per-task arrays at the primary price.

Threshold policies ship their float32 scores, per-checkpoint threshold strings and both path
costs; the other policies (fixed, matched random, clairvoyant) ship their cost column. The
comparisons (each also under the crossed sensitivity scheme when the protocol declares it) and
gates are the protocol's, recomputed by ``wmaudit verify`` from these arrays.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl

from wmaudit._files import sha256_file
from wmaudit.pipeline.audit_rows import AuditRows, PricedPolicies
from wmaudit.pipeline.infer import compared_policies
from wmaudit.protocol import Protocol
from wmaudit.release.write import ComparisonSpec, FixedPolicy, GateSpec, ThresholdPolicy, write_release
from wmaudit.routing.policies import THRESHOLD_POLICIES
from wmaudit.stats.bootstrap import CROSSED


def write_run_release(protocol: Protocol, run_dir: Path, out: Path, seal_sha256: str) -> Path:
    rows = pl.read_parquet(run_dir / "audit" / "rows.parquet")
    audit_record = json.loads((run_dir / "audit" / "audit.json").read_text())
    develop = json.loads((run_dir / "develop" / "develop.json").read_text())
    thresholds = json.loads((run_dir / "develop" / "thresholds.json").read_text())
    audit = AuditRows.read(protocol, rows, audit_record)
    banks, tasks = audit.banks, audit.tasks
    price = protocol.primary_price
    by_key = {(t["policy"], int(t["checkpoint"]), float(t["price"])): t["threshold"] for t in thresholds}
    policies = compared_policies(protocol)
    priced = PricedPolicies(audit, price, by_key, develop["latency"], policies, protocol.router_candidate)

    columns: dict[str, np.ndarray] = {"regret_medium": audit.lm, "regret_full": audit.lf}
    released: list[FixedPolicy | ThresholdPolicy] = []
    for name in policies:
        if name in THRESHOLD_POLICIES:
            columns[f"score.{name}"] = audit.score(name)
            columns[f"{name}.default"] = priced.default[name]
            columns[f"{name}.escalated"] = priced.escalated[name]
            released.append(ThresholdPolicy(name, f"score.{name}", [by_key[(name, s, price)] for s in audit.seeds],
                                            f"{name}.escalated", f"{name}.default"))
        else:
            columns[f"{name}.cost"] = priced.cost[name]
            released.append(FixedPolicy(name, f"{name}.cost"))

    comparisons = []
    for c in protocol.comparisons:
        family = protocol.family_size if c.primary else 1
        schemes = [(c.name, protocol.scheme)]
        if protocol.crossed_sensitivity:  # released too, so verify recomputes the sensitivity quantiles
            schemes.append((f"{c.name}.crossed", CROSSED))
        comparisons += [ComparisonSpec(name, c.candidate, c.reference, scheme, protocol.bootstrap_seed, protocol.reps,
                                       protocol.interval, protocol.alpha, family) for name, scheme in schemes]
    gates = [GateSpec(f"{g.name}.{name}", name, g.kind, g.bound) for g in protocol.gates for name in g.comparisons]
    study = {"protocol": protocol.id, "protocol_sha256": sha256_file(run_dir / "protocol.toml"), "seal_sha256": seal_sha256,
             "price": repr(price), "results_sha256": sha256_file(run_dir / "infer" / "results.json")}
    return write_release(out, banks=banks, checkpoints=len(audit.seeds), tasks=tasks, columns=columns, policies=released,
                         comparisons=comparisons, gates=gates, study=study)
