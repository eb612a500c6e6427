"""The infer stage: priced costs of every policy at every declared price, the comparison
family through the core's bootstraps, gates, and every descriptive row of the protocol.

Differences are candidate minus reference per (checkpoint, state, task); negative means the
candidate is cheaper. The primary interval resamples physical states (PushT) or states within
each fixed bank (PyBullet) after averaging tasks and the fixed checkpoint pairs within state;
the crossed sensitivity also resamples checkpoint positions. Upper bounds of primary
comparisons use the Bonferroni quantile ``1 − α/m``. The results follow ``wmaudit-results/1``
(:mod:`wmaudit.results`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit import gates
from wmaudit._core import RNG_IDENTITY, __version__
from wmaudit.pipeline.audit_rows import AuditRows, PricedPolicies
from wmaudit.protocol import Comparison, Protocol
from wmaudit.release import compute
from wmaudit.results import FORMAT
from wmaudit.routing.policies import (
    KINDS,
    LABELS,
    THRESHOLD_POLICIES,
    component_totals,
    policy_cost,
)
from wmaudit.stats import (
    bootstrap,
    break_even,
    matched_count_benchmark,
    replay_divergence,
)
from wmaudit.stats.bootstrap import CROSSED, BootstrapResult

F64 = NDArray[np.float64]


def _bootstrap(protocol: Protocol, banks: list[F64], family_size: int, scheme: str | None = None) -> BootstrapResult:
    return bootstrap(scheme or protocol.scheme, banks, reps=protocol.reps, seed=protocol.bootstrap_seed,
                     interval=protocol.interval, alpha=protocol.alpha, family_size=family_size)


def _interval(result: BootstrapResult) -> dict[str, float]:
    return {"point": result.point, "low": result.low, "high": result.high, "upper": result.upper}


def compared_policies(protocol: Protocol) -> list[str]:
    """Every policy a comparison names, in table order."""
    return sorted({c.candidate for c in protocol.comparisons} | {c.reference for c in protocol.comparisons}, key=list(KINDS).index)


def _units(protocol: Protocol) -> str:
    """The task family's loss units, in words (``TaskFamily.units``)."""
    from wmaudit.adapters import adapter

    return adapter(protocol.environment, protocol.task_family).family.units


def infer(protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, Any], develop_record: Mapping[str, Any],
          thresholds: Sequence[Mapping[str, Any]], protocol_sha256: str, log: Any) -> dict[str, Any]:
    audit = AuditRows.read(protocol, rows, audit_record)
    components = develop_record["latency"]
    by_key = {(t["policy"], int(t["checkpoint"]), float(t["price"])): t["threshold"] for t in thresholds}
    policies = compared_policies(protocol)
    priced = {price: PricedPolicies(audit, price, by_key, components, policies, protocol.router_candidate)
              for price in protocol.price_grid}
    primary = priced[protocol.primary_price]
    frozen = _frozen_thresholds(protocol, by_key)
    frozen_priced = {price: PricedPolicies(audit, price, frozen, components, policies, protocol.router_candidate)
                     for price in protocol.price_grid}
    profiles = rows["profile"].to_numpy()[: audit.tasks]
    comparisons = [_comparison(protocol, audit, primary, c, profiles, log) for c in protocol.comparisons]
    recorded_gates = _gates(protocol, comparisons)
    return {
        "format": FORMAT,
        "created_by": {"package": "wmaudit", "version": __version__, "rng": RNG_IDENTITY},
        "protocol": {"id": protocol.id, "description": protocol.description, "environment": protocol.environment,
                     "backend": protocol.backend, "sha256": protocol_sha256, "candidates": protocol.candidates,
                     "task_family": protocol.task_family, "units": _units(protocol)},
        "design": {"states": sum(n for _, n in audit.banks), "tasks": audit.tasks, "checkpoints": list(protocol.checkpoint_seeds),
                   "banks": [{"name": n, "states": s} for n, s in audit.banks],
                   "task_profiles": list(dict.fromkeys(profiles.tolist()))},
        "primary_price": protocol.primary_price,
        "price_grid": list(protocol.price_grid),
        "latency": {seed: component_totals(components[seed]) for seed in components},
        "latency_check": latency_check(develop_record),
        "policies": _policy_rows(protocol, audit, primary, policies),
        "candidate": protocol.router_candidate,
        "comparisons": comparisons,
        "gates": recorded_gates,
        "decision": _decision(recorded_gates),
        "price_sensitivity": _price_sensitivity(protocol, audit, priced, policies),
        "frozen_price_sensitivity": _price_sensitivity(protocol, audit, frozen_priced, policies, reselected=False),
        "p90_sensitivity": _p90_sensitivity(protocol, audit, by_key, develop_record, policies),
        "matched_count": _matched_count(protocol, audit, primary, components),
        "capacity": _capacity(protocol, audit, primary, components),
        "model_quality": audit_record.get("model_quality"),
        "clairvoyant": _clairvoyant(audit, primary, components, protocol.router_candidate),
        "serialization_audit": _serialization_audit(protocol, audit, thresholds),
        "models": [{k: m[k] for k in ("capacity", "architecture", "parameters", "macs_per_candidate", "checkpoints", "training")
                    if k in m} for m in develop_record["models"]],
    }


def _comparison(protocol: Protocol, audit: AuditRows, primary: PricedPolicies, c: Comparison, profiles: NDArray[Any],
                log: Any) -> dict[str, Any]:
    family = protocol.family_size if c.primary else 1
    diff = audit.diff_banks(primary.cost[c.candidate], primary.cost[c.reference])
    result = _bootstrap(protocol, diff, family)
    crossed = _interval(_bootstrap(protocol, diff, family, CROSSED)) if protocol.crossed_sensitivity else None
    points = compute.checkpoint_points(diff)
    per_checkpoint = []
    for r, seed in enumerate(protocol.checkpoint_seeds):
        one = _bootstrap(protocol, [b[r:r + 1] for b in diff], 1)
        per_checkpoint.append({"checkpoint": seed, "point": points[r], "low": one.low, "high": one.high})
    reps, seed, interval = protocol.reps, protocol.bootstrap_seed, protocol.interval
    per_bank = [{"bank": name, **row}
                for (name, _), row in zip(audit.banks, compute.bank_intervals(diff, reps=reps, seed=seed, interval=interval))]
    per_profile = compute.profile_intervals(protocol.scheme, diff, profiles.tolist(), reps=reps, seed=seed, interval=interval)
    state_effects = np.concatenate([b.mean(axis=(0, 2)) for b in diff])
    log(f"infer: {c.name}: {result.point:+.6f} [{result.low:+.6f}, {result.high:+.6f}], upper {result.upper:+.6f}")
    return {
        "name": c.name, "candidate": c.candidate, "reference": c.reference, "primary": c.primary, "scheme": result.scheme,
        "reps": protocol.reps, "seed": protocol.bootstrap_seed, "family_size": family, "upper_quantile": 1 - protocol.alpha / family,
        **_interval(result), "crossed": crossed, "per_checkpoint": per_checkpoint, "per_bank": per_bank,
        "per_profile": per_profile, "state_effects": [float(v) for v in state_effects],
        "break_even": _break_even(protocol, audit, primary, c) if c.primary else None,
    }


def _gate_detail(kind: str, by_name: Mapping[str, Mapping[str, Any]], names: Sequence[str]) -> str:
    if kind == "upper_below":
        return ", ".join(f"{n} upper {by_name[n]['upper']:+.6f}" for n in names)
    if kind == "point_below":
        return ", ".join(f"{n} point {by_name[n]['point']:+.6f}" for n in names)
    unit, key = {"checkpoint": ("checkpoint", "per_checkpoint"), "bank": ("bank", "per_bank"),
                 "profile": ("profile", "per_profile")}[gates.NEEDS[kind]]
    field = "low" if kind.startswith("no_") else "point"
    return ", ".join(f"{n} {unit} {row[unit]} {field} {row[field]:+.6f}" for n in names for row in by_name[n][key])


def _gates(protocol: Protocol, comparisons: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    by_name = {c["name"]: c for c in comparisons}
    out = []
    for g in protocol.gates:
        statistics = [gates.recorded_statistics(by_name[n]) for n in g.comparisons]
        out.append({"name": g.name, "kind": g.kind, "comparisons": list(g.comparisons), "bound": g.bound,
                    "required": g.required, "verdict": gates.verdict(g.kind, g.bound, statistics),
                    "detail": f"{_gate_detail(g.kind, by_name, g.comparisons)} (bound {g.bound:g})"})
    return out


DRIFT_FLAG = 0.10


def latency_check(develop_record: Mapping[str, Any]) -> dict[str, Any]:
    """Components of the same architecture (one per checkpoint pair) whose medians differ by
    more than :data:`DRIFT_FLAG`, each component's round spread, and how it was measured."""
    per_seed = develop_record["latency"]
    flags = []
    for component in sorted({k for seed in per_seed for k in per_seed[seed]} - {"task", "margin"}):
        medians = {seed: float(per_seed[seed][component]) for seed in per_seed if component in per_seed[seed]}
        low, high = min(medians.values()), max(medians.values())
        if len(medians) > 1 and low > 0 and high / low - 1 > DRIFT_FLAG:
            flags.append({"component": component, "medians_ms": medians, "ratio": high / low})
    return {"threshold": DRIFT_FLAG, "flags": flags, "round_spread": dict(develop_record.get("latency_spread") or {}),
            "measurement": develop_record.get("latency_measurement")}


def _decision(recorded: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """The protocol's decision rule: every required gate, jointly."""
    required = [g for g in recorded if g["required"]]
    if not required:
        return None
    return {"requires": [g["name"] for g in required],
            "verdict": "pass" if all(g["verdict"] == "pass" for g in required) else "fail"}


def _policy_rows(protocol: Protocol, audit: AuditRows, p: PricedPolicies, policies: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for name in policies:
        rates: list[float | None] = [None] * len(audit.seeds)
        if name in THRESHOLD_POLICIES:
            rates = list(audit.checkpoint_means(p.mask[name]))
        elif name == "matched-random":
            rates = list(audit.checkpoint_means(p.mask[protocol.router_candidate]))
        per = [{"checkpoint": seed, "regret": regret, "latency_ms": latency, "cost": cost, "escalation_rate": rate}
               for seed, regret, latency, cost, rate in zip(audit.seeds, audit.checkpoint_means(p.regret[name]),
                                                            audit.checkpoint_means(p.latency[name]),
                                                            audit.checkpoint_means(p.cost[name]), rates)]
        out.append({"name": name, "label": LABELS[name], "kind": KINDS[name], "regret": float(p.regret[name].mean()),
                    "latency_ms": float(p.latency[name].mean()), "cost": float(p.cost[name].mean()),
                    "escalation_rate": p.rate[name], "per_checkpoint": per})
    return out


def _frozen_thresholds(protocol: Protocol, by_key: Mapping[tuple[str, int, float], str]) -> dict[tuple[str, int, float], str]:
    """Every price mapped to the primary price's thresholds (the V107 fixed-threshold sensitivity)."""
    primary = protocol.primary_price
    return {(policy, seed, price): text for (policy, seed, at), text in by_key.items() if at == primary
            for price in protocol.price_grid}


def _break_even(protocol: Protocol, audit: AuditRows, primary: PricedPolicies, c: Comparison) -> dict[str, Any]:
    """``λ*`` with the thresholds frozen at the primary price: ``D(λ) = ΔRegret + λ·ΔLatency``."""
    regret = audit.diff_banks(primary.regret[c.candidate], primary.regret[c.reference])
    latency = audit.diff_banks(primary.latency[c.candidate], primary.latency[c.reference])
    return break_even(protocol.scheme, regret, latency, reps=protocol.reps, seed=protocol.bootstrap_seed,
                      interval=protocol.interval).to_dict()


def _p90_sensitivity(protocol: Protocol, audit: AuditRows, by_key: Mapping[tuple[str, int, float], str],
                     develop_record: Mapping[str, Any], policies: Sequence[str]) -> dict[str, Any] | None:
    """Costs and differences at the primary price and thresholds with every component at its
    p90 latency instead of its median (the protocol's sealed sensitivity)."""
    p90 = develop_record.get("latency_p90")
    if not p90:
        return None
    p = PricedPolicies(audit, protocol.primary_price, by_key, p90, policies, protocol.router_candidate)
    point = _price_sensitivity(protocol, audit, {protocol.primary_price: p}, policies, reselected=False)[0]
    return {**point, "latency": {seed: component_totals(p90[seed]) for seed in p90}}


def _price_sensitivity(protocol: Protocol, audit: AuditRows, priced: Mapping[float, PricedPolicies],
                       policies: Sequence[str], reselected: bool = True) -> list[dict[str, Any]]:
    sensitivity = []
    for price, p in priced.items():
        diffs = {}
        for c in protocol.comparisons:
            result = _bootstrap(protocol, audit.diff_banks(p.cost[c.candidate], p.cost[c.reference]), 1)
            diffs[c.name] = {"point": result.point, "low": result.low, "high": result.high}
        sensitivity.append({"price": price, "thresholds_reselected": reselected,
                            "costs": {n: float(p.cost[n].mean()) for n in policies}, "differences": diffs})
    return sensitivity


def _matched_count(protocol: Protocol, audit: AuditRows, primary: PricedPolicies,
                   components: Mapping[str, Mapping[str, float]]) -> dict[str, Any] | None:
    candidate = protocol.router_candidate
    if not protocol.matched_count_draws or candidate not in primary.mask:
        return None
    medium_cost, full_cost, _, _ = audit.path_columns("matched-random", primary.price, components)
    rows = [audit.checkpoint == r for r in range(len(audit.seeds))]
    counts = [int(primary.mask[candidate][rows_r].sum()) for rows_r in rows]
    cand_cost = float(np.mean(audit.checkpoint_means(primary.cost[candidate])))
    bench = matched_count_benchmark([medium_cost[r] for r in rows], [full_cost[r] for r in rows], counts, cand_cost,
                                    draws=protocol.matched_count_draws, seed=protocol.bootstrap_seed)
    return {"draws": protocol.matched_count_draws, "candidate_cost": cand_cost, "random_mean": float(np.mean(bench.draw_costs)),
            "p_bench": float(bench.tail_fraction), "counts": counts}


def _serialization_audit(protocol: Protocol, audit: AuditRows, thresholds: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for t in thresholds:
        if t["policy"] not in THRESHOLD_POLICIES or f"score.{t['policy']}" not in audit.rows.columns:
            continue
        r = protocol.checkpoint_seeds.index(int(t["checkpoint"]))
        d = replay_divergence(np.ascontiguousarray(audit.score(t["policy"])[audit.checkpoint == r]), t["threshold"])
        out.append({"policy": t["policy"], "checkpoint": int(t["checkpoint"]), "price": float(t["price"]),
                    "threshold": t["threshold"], "rows": d.rows, "equalities": d.equalities, "float64_flips": d.flips})
    return out


def _capacity(protocol: Protocol, audit: AuditRows, primary: PricedPolicies,
              components: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    """Capacity reversals over (checkpoint, state, task) rows on regret, and per unique state
    (tasks and checkpoint pairs averaged) on decision cost at the primary price."""
    full_better, medium_better = audit.lf < audit.lm, audit.lm < audit.lf
    medium_cost, full_cost, _, _ = audit.path_columns("fixed-medium", primary.price, components)
    effects = np.concatenate([b.mean(axis=2).mean(axis=0) for b in audit.diff_banks(full_cost, medium_cost)])
    return {
        "full_better_rate": float(full_better.mean()), "medium_better_rate": float(medium_better.mean()),
        "tie_rate": float(1 - full_better.mean() - medium_better.mean()),
        "per_checkpoint": [{"checkpoint": seed, "full_better_rate": f, "medium_better_rate": m}
                           for seed, f, m in zip(audit.seeds, audit.checkpoint_means(full_better),
                                                 audit.checkpoint_means(medium_better))],
        "state_level": {"states": int(effects.size), "full_better_rate": float(np.mean(effects < 0)),
                        "medium_better_rate": float(np.mean(effects > 0)), "tie_rate": float(np.mean(effects == 0))},
    }


def _clairvoyant(audit: AuditRows, primary: PricedPolicies, components: Mapping[str, Mapping[str, float]],
                 candidate: str) -> dict[str, float]:
    cost = float(policy_cost("clairvoyant", *audit.path_columns("clairvoyant", primary.price, components)[:2]).mean())
    return {"cost": cost, "gap": float(primary.cost[candidate].mean()) - cost}
