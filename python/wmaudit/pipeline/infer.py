"""The infer stage: priced costs of every policy at every declared price, the comparison
family through the core's bootstraps, gates, and every descriptive row of the protocol.

Differences are candidate minus reference per (checkpoint, state, task); negative means the
candidate is cheaper. The primary interval resamples physical states (PushT) or states within
each fixed bank (PyBullet) after averaging tasks and the fixed checkpoint pairs within state;
the crossed sensitivity also resamples checkpoint positions. Upper bounds of primary
comparisons use the Bonferroni quantile ``1 − α/m``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

import wmaudit
from wmaudit.protocol import Protocol
from wmaudit.release import compute
from wmaudit.routing.policies import KINDS, LABELS, SCORE_ROUTERS, component_totals, paths, policy_cost
from wmaudit.stats import (
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_stratified,
    matched_count_benchmark,
    replay_divergence,
    replay_thresholds,
)
from wmaudit.stats.bootstrap import BootstrapResult

FORMAT = "wmaudit-results/1"
THRESHOLD_POLICIES = (*SCORE_ROUTERS, "medium-margin-router")


class Audit:
    """The audit rows with per-row views by checkpoint."""

    def __init__(self, protocol: Protocol, rows: pl.DataFrame, banks: list[tuple[str, int]], tasks: int):
        self.protocol, self.rows, self.banks, self.tasks = protocol, rows, banks, tasks
        self.checkpoint = rows["checkpoint"].to_numpy()
        self.lm = rows["regret_medium"].to_numpy()
        self.lf = rows["regret_full"].to_numpy()
        self.seeds = protocol.checkpoint_seeds

    def score(self, policy: str) -> NDArray[np.float32]:
        return self.rows[f"score.{policy}"].to_numpy()

    def per_checkpoint(self, values: Mapping[int, float]) -> NDArray[np.float64]:
        """Broadcast a per-checkpoint value (by seed) to rows."""
        table = np.array([values[s] for s in self.seeds], dtype=np.float64)
        return table[self.checkpoint]

    def path_columns(self, policy: str, price: float, components: Mapping[str, Mapping[str, float]]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Per row: the default and escalated priced costs and their latencies (ms) of ``policy``."""
        p = {seed: paths(policy, components[str(seed)]) for seed in self.seeds}
        default_ms = self.per_checkpoint({s: p[s].default_ms for s in self.seeds})
        escalated_ms = self.per_checkpoint({s: p[s].escalated_ms for s in self.seeds})
        return self.lm + price * default_ms, self.lf + price * escalated_ms, default_ms, escalated_ms

    def diff_banks(self, candidate: NDArray[np.float64], reference: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        return compute.difference_banks(candidate, reference, self.banks, len(self.seeds), self.tasks)


class PricedPolicies:
    """Every policy's per-row cost and latency at one price."""

    def __init__(self, audit: Audit, price: float, thresholds: Mapping[tuple[str, int, float], str],
                 components: Mapping[str, Mapping[str, float]], policies: list[str], candidate: str):
        self.price = price
        self.cost: dict[str, NDArray[np.float64]] = {}
        self.latency: dict[str, NDArray[np.float64]] = {}
        self.mask: dict[str, NDArray[np.bool_]] = {}
        self.regret: dict[str, NDArray[np.float64]] = {}
        self.rate: dict[str, float | None] = {}
        self.default: dict[str, NDArray[np.float64]] = {}
        self.escalated: dict[str, NDArray[np.float64]] = {}
        order = [candidate] + [p for p in policies if p != candidate]
        for policy in order:
            default, escalated, default_ms, escalated_ms = audit.path_columns(policy, price, components)
            self.default[policy], self.escalated[policy] = default, escalated
            if policy in THRESHOLD_POLICIES:
                mask = np.zeros(audit.lm.shape, dtype=np.bool_)
                scores = audit.score(policy)
                for r, seed in enumerate(audit.seeds):
                    rows = audit.checkpoint == r
                    mask[rows] = replay_thresholds(np.ascontiguousarray(scores[rows]), thresholds[(policy, seed, price)])
                self.mask[policy] = mask
                self.cost[policy] = policy_cost(policy, default, escalated, mask=mask)
                self.latency[policy] = np.where(mask, escalated_ms, default_ms)
            elif policy == "matched-random":
                cand = self.mask[candidate]
                rate = np.zeros(audit.lm.shape)
                for r in range(len(audit.seeds)):
                    rows = audit.checkpoint == r
                    rate[rows] = cand[rows].mean()
                self.cost[policy] = rate * escalated + (1 - rate) * default
                self.latency[policy] = rate * escalated_ms + (1 - rate) * default_ms
                self.regret[policy] = rate * audit.lf + (1 - rate) * audit.lm
                self.rate[policy] = float(cand.mean())
                continue
            elif policy == "clairvoyant":
                take_full = escalated < default
                self.mask[policy] = take_full
                self.cost[policy] = np.where(take_full, escalated, default)
                self.latency[policy] = np.where(take_full, escalated_ms, default_ms)
            else:
                self.cost[policy] = policy_cost(policy, default, escalated)
                self.latency[policy] = escalated_ms.copy() if policy == "fixed-full" else default_ms.copy()
                self.mask[policy] = np.full(audit.lm.shape, policy == "fixed-full")
            self.regret[policy] = np.where(self.mask[policy], audit.lf, audit.lm)
            self.rate[policy] = float(self.mask[policy].mean()) if policy in THRESHOLD_POLICIES else None


def _bootstrap(protocol: Protocol, banks: list[NDArray[np.float64]], family_size: int, crossed: bool = False) -> BootstrapResult:
    kwargs = dict(reps=protocol.reps, seed=protocol.bootstrap_seed, interval=protocol.interval, alpha=protocol.alpha,
                  family_size=family_size)
    if crossed:
        return bootstrap_crossed(banks, **kwargs)  # type: ignore[arg-type]
    if protocol.scheme == "state-clustered":
        return bootstrap_clustered(banks[0], **kwargs)  # type: ignore[arg-type]
    return bootstrap_stratified(banks, **kwargs)  # type: ignore[arg-type]


def _interval(result: BootstrapResult) -> dict[str, float]:
    return {"point": result.point, "low": result.low, "high": result.high, "upper": result.upper}


def infer(protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, Any], develop_record: Mapping[str, Any],
          thresholds: Sequence[Mapping[str, Any]], protocol_sha256: str, log: Any) -> dict[str, Any]:
    banks = [(b["name"], int(b["states"])) for b in audit_record["banks"]]
    tasks = int(rows["task"].to_numpy().max()) + 1
    audit = Audit(protocol, rows, banks, tasks)
    components = develop_record["latency"]
    by_key = {(t["policy"], int(t["checkpoint"]), float(t["price"])): t["threshold"] for t in thresholds}
    policies = sorted({c.candidate for c in protocol.comparisons} | {c.reference for c in protocol.comparisons},
                      key=list(KINDS).index)
    candidate = protocol.router_candidate
    priced = {price: PricedPolicies(audit, price, by_key, components, policies, candidate) for price in protocol.price_grid}
    primary = priced[protocol.primary_price]
    profiles = rows["profile"].to_numpy()[:tasks]
    unique_profiles = list(dict.fromkeys(profiles.tolist()))

    comparisons: list[dict[str, Any]] = []
    differences: dict[str, list[NDArray[np.float64]]] = {}
    for c in protocol.comparisons:
        family = protocol.family_size if c.primary else 1
        diff = audit.diff_banks(primary.cost[c.candidate], primary.cost[c.reference])
        differences[c.name] = diff
        result = _bootstrap(protocol, diff, family)
        crossed = _interval(_bootstrap(protocol, diff, family, crossed=True)) if protocol.crossed_sensitivity else None
        per_checkpoint = []
        for r, seed in enumerate(protocol.checkpoint_seeds):
            one = _bootstrap(protocol, [b[r:r + 1] for b in diff], 1)
            per_checkpoint.append({"checkpoint": seed, "point": one.point, "low": one.low, "high": one.high})
        per_bank = [{"bank": name, "point": float(b.mean(axis=2).mean(axis=1).mean())} for (name, _), b in zip(banks, diff)]
        per_profile = [{"profile": prof, "point": float(np.mean([b[:, :, profiles == prof].mean() for b in diff]))}
                       for prof in unique_profiles]
        state_effects = np.concatenate([b.mean(axis=(0, 2)) for b in diff])
        comparisons.append({
            "name": c.name, "candidate": c.candidate, "reference": c.reference, "primary": c.primary, "scheme": result.scheme,
            "reps": protocol.reps, "seed": protocol.bootstrap_seed, "family_size": family, "upper_quantile": 1 - protocol.alpha / family,
            **_interval(result), "crossed": crossed, "per_checkpoint": per_checkpoint, "per_bank": per_bank,
            "per_profile": per_profile, "state_effects": [float(v) for v in state_effects],
        })
        log(f"infer: {c.name}: {result.point:+.6f} [{result.low:+.6f}, {result.high:+.6f}], upper {result.upper:+.6f}")
    by_name = {c["name"]: c for c in comparisons}

    gates = []
    for g in protocol.gates:
        if g.kind == "upper_below":
            values = {n: by_name[n]["upper"] for n in g.comparisons}
            ok = all(v < g.bound for v in values.values())
            detail = ", ".join(f"{n} upper {v:+.6f}" for n, v in values.items())
        elif g.kind == "point_below":
            values = {n: by_name[n]["point"] for n in g.comparisons}
            ok = all(v < g.bound for v in values.values())
            detail = ", ".join(f"{n} point {v:+.6f}" for n, v in values.items())
        else:
            checks = [(n, pc["checkpoint"], pc["point"]) for n in g.comparisons for pc in by_name[n]["per_checkpoint"]]
            ok = all(v < g.bound for _, _, v in checks)
            detail = ", ".join(f"{n} checkpoint {s} point {v:+.6f}" for n, s, v in checks)
        gates.append({"name": g.name, "kind": g.kind, "comparisons": list(g.comparisons), "bound": g.bound,
                      "verdict": "pass" if ok else "fail", "detail": f"{detail} (bound {g.bound:g})"})

    def policy_rows(p: PricedPolicies) -> list[dict[str, Any]]:
        out = []
        for name in policies:
            per = []
            for r, seed in enumerate(protocol.checkpoint_seeds):
                rows_r = audit.checkpoint == r
                rate_r = None
                if name in THRESHOLD_POLICIES:
                    rate_r = float(p.mask[name][rows_r].mean())
                elif name == "matched-random":
                    rate_r = float(p.mask[candidate][rows_r].mean())
                per.append({"checkpoint": seed, "regret": float(p.regret[name][rows_r].mean()),
                            "latency_ms": float(p.latency[name][rows_r].mean()), "cost": float(p.cost[name][rows_r].mean()),
                            "escalation_rate": rate_r})
            out.append({"name": name, "label": LABELS[name], "kind": KINDS[name], "regret": float(p.regret[name].mean()),
                        "latency_ms": float(p.latency[name].mean()), "cost": float(p.cost[name].mean()),
                        "escalation_rate": p.rate[name], "per_checkpoint": per})
        return out

    sensitivity = []
    for price, p in priced.items():
        diffs = {}
        for c in protocol.comparisons:
            result = _bootstrap(protocol, audit.diff_banks(p.cost[c.candidate], p.cost[c.reference]), 1)
            diffs[c.name] = {"point": result.point, "low": result.low, "high": result.high}
        sensitivity.append({"price": price, "thresholds_reselected": True,
                            "costs": {n: float(p.cost[n].mean()) for n in policies}, "differences": diffs})

    matched = None
    if protocol.matched_count_draws and candidate in primary.mask:
        medium_in, full_in, counts = [], [], []
        medium_cost, full_cost, _, _ = audit.path_columns("matched-random", primary.price, components)
        for r in range(len(protocol.checkpoint_seeds)):
            rows_r = audit.checkpoint == r
            medium_in.append(medium_cost[rows_r])
            full_in.append(full_cost[rows_r])
            counts.append(int(primary.mask[candidate][rows_r].sum()))
        cand_cost = float(np.mean([primary.cost[candidate][audit.checkpoint == r].mean() for r in range(len(protocol.checkpoint_seeds))]))
        bench = matched_count_benchmark(medium_in, full_in, counts, cand_cost, draws=protocol.matched_count_draws,
                                        seed=protocol.bootstrap_seed)
        matched = {"draws": protocol.matched_count_draws, "candidate_cost": cand_cost, "random_mean": float(np.mean(bench.draw_costs)),
                   "p_bench": float(bench.tail_fraction), "counts": counts}

    serialization = []
    for t in thresholds:
        if t["policy"] not in THRESHOLD_POLICIES or f"score.{t['policy']}" not in rows.columns:
            continue
        r = protocol.checkpoint_seeds.index(int(t["checkpoint"]))
        scores = np.ascontiguousarray(audit.score(t["policy"])[audit.checkpoint == r])
        d = replay_divergence(scores, t["threshold"])
        serialization.append({"policy": t["policy"], "checkpoint": int(t["checkpoint"]), "price": float(t["price"]),
                              "threshold": t["threshold"], "rows": d.rows, "equalities": d.equalities, "float64_flips": d.flips})

    full_better = audit.lf < audit.lm
    medium_better = audit.lm < audit.lf
    capacity = {
        "full_better_rate": float(full_better.mean()), "medium_better_rate": float(medium_better.mean()),
        "tie_rate": float(1 - full_better.mean() - medium_better.mean()),
        "per_checkpoint": [{"checkpoint": seed, "full_better_rate": float(full_better[audit.checkpoint == r].mean()),
                            "medium_better_rate": float(medium_better[audit.checkpoint == r].mean())}
                           for r, seed in enumerate(protocol.checkpoint_seeds)],
    }
    clairvoyant_cost = float(policy_cost("clairvoyant", *audit.path_columns("clairvoyant", primary.price, components)[:2]).mean())
    return {
        "format": FORMAT,
        "created_by": {"package": "wmaudit", "version": wmaudit.__version__, "rng": wmaudit.RNG_IDENTITY},
        "protocol": {"id": protocol.id, "description": protocol.description, "environment": protocol.environment,
                     "backend": protocol.backend, "sha256": protocol_sha256},
        "design": {"states": sum(n for _, n in banks), "tasks": tasks, "checkpoints": list(protocol.checkpoint_seeds),
                   "banks": [{"name": n, "states": s} for n, s in banks], "task_profiles": unique_profiles},
        "primary_price": protocol.primary_price,
        "price_grid": list(protocol.price_grid),
        "latency": {seed: component_totals(components[seed]) for seed in components},
        "policies": policy_rows(primary),
        "candidate": candidate,
        "comparisons": comparisons,
        "gates": gates,
        "price_sensitivity": sensitivity,
        "matched_count": matched,
        "capacity": capacity,
        "clairvoyant": {"cost": clairvoyant_cost, "gap": float(primary.cost[candidate].mean()) - clairvoyant_cost},
        "serialization_audit": serialization,
        "models": [{k: m[k] for k in ("capacity", "architecture", "parameters", "macs_per_candidate", "checkpoints")}
                   for m in develop_record["models"]],
    }

