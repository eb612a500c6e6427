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
from dataclasses import dataclass
from typing import Any
from typing import Protocol as TypingProtocol

import numpy as np
import polars as pl

from wmaudit import gates
from wmaudit._core import RNG_IDENTITY, __version__
from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.design import ROMANO_WOLF, Compared, ComparisonSpec, Design
from wmaudit.analysis.engines import CORE, Engine
from wmaudit.analysis.gain import Gain, Resampling
from wmaudit.analysis.jobs import FROZEN, RESELECTED, GainShares, Sweep
from wmaudit.pipeline.audit_design import audit_design, compared_policies, threshold_keys
from wmaudit.protocol import Comparison, Gate, Protocol
from wmaudit.results import FORMAT
from wmaudit.routing.policies import LABELS, KINDS, THRESHOLD_POLICIES, component_totals
from wmaudit.stats import replay_divergence
from wmaudit.stats.bootstrap import CROSSED


def _interval(result: Any) -> dict[str, float]:
    return {"point": result.point, "low": result.low, "high": result.high, "upper": result.upper}


class Declared(TypingProtocol):
    """What inference reads of a protocol (a simulator's, :class:`wmaudit.protocol.Protocol`, or
    a table audit's, :class:`wmaudit.table_protocol.TableProtocol`)."""

    @property
    def id(self) -> str: ...
    @property
    def price_grid(self) -> tuple[float, ...]: ...
    @property
    def primary_price(self) -> float: ...
    @property
    def scheme(self) -> str: ...
    @property
    def reps(self) -> int: ...
    @property
    def bootstrap_seed(self) -> int: ...
    @property
    def interval(self) -> tuple[float, float]: ...
    @property
    def alpha(self) -> float: ...
    @property
    def family_size(self) -> int: ...
    def family_fields(self, comparison: Comparison) -> dict[str, Any]: ...
    @property
    def crossed_sensitivity(self) -> bool: ...
    @property
    def matched_count_draws(self) -> int: ...
    @property
    def router_candidate(self) -> str: ...
    @property
    def comparisons(self) -> tuple[Comparison, ...]: ...
    @property
    def gates(self) -> tuple[Gate, ...]: ...
    @property
    def checkpoint_seeds(self) -> tuple[int, ...]: ...


@dataclass(frozen=True)
class Context:
    """What the results report beside the analysis of the audit's design: the protocol's summary,
    the latency ledger (totals per checkpoint seed), the frozen models and their quality on the
    audit states, the threshold replay audit, each policy's label and kind, and the design priced
    at p90 latencies with its totals (the p90 sensitivity; None when not measured)."""

    protocol: dict[str, Any]
    latency: dict[str, Any]
    latency_check: dict[str, Any] | None
    models: list[dict[str, Any]]
    model_quality: Any
    serialization_audit: list[dict[str, Any]]
    labels: Mapping[str, str]
    kinds: Mapping[str, str]
    p90: tuple[Design, dict[str, Any]] | None = None
    #: Per score router, the validation grid development chose its thresholds from: each setting
    #: one threshold string per checkpoint pair (None: not recorded, a run written before it was).
    threshold_grid: Mapping[str, tuple[tuple[str, ...], ...]] | None = None


def comparison_specs(protocol: Declared) -> list[ComparisonSpec]:
    """The protocol's comparisons as the analysis takes them."""
    return [ComparisonSpec(c.name, c.candidate, c.reference, protocol.scheme, protocol.bootstrap_seed, protocol.reps,
                           tuple(protocol.interval), protocol.alpha, **protocol.family_fields(c))  # type: ignore[arg-type]
            for c in protocol.comparisons]


def compared(protocol: Declared, order: Sequence[str]) -> list[str]:
    """Every policy a comparison names, in ``order``."""
    names = {c.candidate for c in protocol.comparisons} | {c.reference for c in protocol.comparisons}
    return [name for name in order if name in names]


def results(protocol: Declared, design: Design, context: Context, policies: Sequence[str], log: Any) -> dict[str, Any]:
    """``wmaudit-results/1`` of an audit's design: every statistic through the analysis, the
    ``policies`` (those the comparisons name, in table order) described by ``context``."""
    analysis = Analysis(design, CORE, comparison_specs(protocol))
    comparisons = [_comparison(protocol, analysis, c, log) for c in protocol.comparisons]
    recorded_gates = _gates(protocol, comparisons)
    return {
        "format": FORMAT,
        "created_by": {"package": "wmaudit", "version": __version__, "rng": RNG_IDENTITY},
        "protocol": context.protocol,
        "design": {"states": design.states, "tasks": design.tasks, "checkpoints": list(protocol.checkpoint_seeds),
                   "banks": [{"name": n, "states": s} for n, s in design.banks],
                   "task_profiles": list(dict.fromkeys(design.profiles or ()))},
        "primary_price": protocol.primary_price,
        "price_grid": list(protocol.price_grid),
        "latency": context.latency,
        "latency_check": context.latency_check,
        "policies": _policy_rows(protocol, analysis, policies, context),
        "candidate": protocol.router_candidate,
        "comparisons": comparisons,
        "gates": recorded_gates,
        "decision": _decision(recorded_gates),
        "price_sensitivity": _price_sensitivity(protocol, analysis, policies, RESELECTED),
        "frozen_price_sensitivity": _price_sensitivity(protocol, analysis, policies, FROZEN),
        "p90_sensitivity": _p90_sensitivity(protocol, context, policies),
        "matched_count": _matched_count(protocol, analysis),
        "capacity": _capacity(analysis),
        "model_quality": context.model_quality,
        "clairvoyant": _clairvoyant(analysis, protocol.router_candidate),
        "gain": gain_record(protocol, analysis, context.threshold_grid),
        "serialization_audit": context.serialization_audit,
        "models": context.models,
    }


def _units(protocol: Protocol) -> str:
    """The task family's loss units, in words (``TaskFamily.units``)."""
    from wmaudit.adapters import adapter

    return adapter(protocol.environment, protocol.task_family).family.units


#: Policies inference prices beside the compared ones: Fixed Medium's paths (capacity
#: reversals), the clairvoyant bound (its gap) and matched random (the benchmark's paths).
_DESCRIPTIVE = ("fixed-medium", "clairvoyant", "matched-random")


def _design(protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, Any], components: Mapping[str, Any],
            by_key: Mapping[tuple[str, int, float], str]) -> Design:
    policies = compared_policies(protocol)
    extra = [p for p in _DESCRIPTIVE if p != "matched-random" or protocol.router_candidate in THRESHOLD_POLICIES]
    return audit_design(protocol, rows, audit_record, components, by_key, list(dict.fromkeys(policies + extra)))


def infer(protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, Any], develop_record: Mapping[str, Any],
          thresholds: Sequence[Mapping[str, Any]], protocol_sha256: str, log: Any) -> dict[str, Any]:
    """The results of a simulator audit: its sealed audit rows priced with the latency ledger."""
    components = develop_record["latency"]
    by_key = threshold_keys(thresholds)
    design = _design(protocol, rows, audit_record, components, by_key)
    p90 = develop_record.get("latency_p90")
    context = Context(
        protocol={"id": protocol.id, "description": protocol.description, "environment": protocol.environment,
                  "backend": protocol.backend, "sha256": protocol_sha256, "candidates": protocol.candidates,
                  "task_family": protocol.task_family, "units": _units(protocol)},
        latency={seed: component_totals(components[seed]) for seed in components},
        latency_check=latency_check(develop_record),
        models=[{k: m[k] for k in ("capacity", "architecture", "parameters", "macs_per_candidate", "checkpoints", "training",
                                   "frozen")
                 if k in m} for m in develop_record["models"]],
        model_quality=audit_record.get("model_quality"),
        serialization_audit=serialization_audit(protocol, rows, design, thresholds),
        labels=LABELS, kinds=KINDS,
        p90=(_design(protocol, rows, audit_record, p90, by_key), {seed: component_totals(p90[seed]) for seed in p90})
        if p90 else None,
        threshold_grid=validation_grid(develop_record, protocol.checkpoint_seeds))
    return results(protocol, design, context, compared_policies(protocol), log)


def _comparison(protocol: Declared, analysis: Analysis, c: Comparison, log: Any) -> dict[str, Any]:
    spec = analysis.comparisons[c.name]
    result = analysis.primary(spec)
    crossed = _interval(analysis.under(spec, CROSSED)) if protocol.crossed_sensitivity else None
    rows = analysis.rows(spec, ["per_checkpoint", "per_bank", "per_profile"])
    log(f"infer: {c.name}: {result.point:+.6f} [{result.low:+.6f}, {result.high:+.6f}], upper {result.upper:+.6f}")
    stepdown = _stepdown(analysis, spec, protocol.crossed_sensitivity) if spec.correction == ROMANO_WOLF else None
    return {
        "name": c.name, "candidate": c.candidate, "reference": c.reference, "primary": c.primary, "scheme": result.scheme,
        "reps": protocol.reps, "seed": protocol.bootstrap_seed, "family_size": spec.family_size,
        "upper_quantile": stepdown["level"] if stepdown else 1 - protocol.alpha / spec.family_size,
        **({"correction": spec.correction, "stepdown": stepdown} if stepdown else {}),
        **_interval(result), "crossed": crossed, **rows,
        "state_effects": analysis.state_effects(spec),
        "break_even": analysis.break_even(spec) if c.primary else None,
    }


def _stepdown(analysis: Analysis, spec: Compared, crossed: bool) -> dict[str, Any]:
    """A Romano–Wolf member's stepdown: the bound it tests, the step that decided it, its upper
    bound's quantile level, and the same under the crossed sensitivity."""
    def entry(scheme: str) -> dict[str, Any]:
        s = analysis.stepped(spec, scheme)
        return {"level": s.level, "step": s.step, "rejected": s.rejected}

    return {"hypothesis_bound": spec.hypothesis_bound, "bonferroni_upper_quantile": 1 - spec.alpha / spec.family_size,
            **entry(spec.scheme), "crossed": entry(CROSSED) if crossed else None}


def _gate_detail(kind: str, by_name: Mapping[str, Mapping[str, Any]], names: Sequence[str]) -> str:
    if kind == "upper_below":
        return ", ".join(f"{n} upper {by_name[n]['upper']:+.6f}" for n in names)
    if kind == "point_below":
        return ", ".join(f"{n} point {by_name[n]['point']:+.6f}" for n in names)
    unit, key = {"checkpoint": ("checkpoint", "per_checkpoint"), "bank": ("bank", "per_bank"),
                 "profile": ("profile", "per_profile")}[gates.NEEDS[kind]]
    field = "low" if kind.startswith("no_") else "point"
    return ", ".join(f"{n} {unit} {row[unit]} {field} {row[field]:+.6f}" for n in names for row in by_name[n][key])


def _gates(protocol: Declared, comparisons: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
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


def _policy_rows(protocol: Declared, analysis: Analysis, policies: Sequence[str], context: Context) -> list[dict[str, Any]]:
    d = analysis.design
    out = []
    for name in policies:
        p = analysis.primary_pricing(name)
        rates: list[float | None] = [None] * len(d.checkpoints)
        rate = None
        column = d.policies[name]
        if column.rule in ("threshold", "matched"):
            mask = p.mask if column.rule == "threshold" else analysis.primary_pricing(column.rate_of or "").mask
            assert mask is not None
            rates, rate = list(d.checkpoint_means(mask)), float(mask.mean())
        per = [{"checkpoint": seed, "regret": regret, "latency_ms": latency, "cost": cost, "escalation_rate": r}
               for seed, regret, latency, cost, r in zip(d.checkpoints, d.checkpoint_means(p.regret),
                                                         d.checkpoint_means(p.latency), d.checkpoint_means(p.cost), rates)]
        out.append({"name": name, "label": context.labels[name], "kind": context.kinds[name],
                    "regret": float(p.regret.mean()), "latency_ms": float(p.latency.mean()), "cost": float(p.cost.mean()),
                    "escalation_rate": rate, "per_checkpoint": per})
    return out


def _price_sensitivity(protocol: Declared, analysis: Analysis, policies: Sequence[str], thresholds: str,
                       prices: Sequence[float] | None = None) -> list[dict[str, Any]]:
    names = [c.name for c in protocol.comparisons]
    return [{"price": price, "thresholds_reselected": thresholds == RESELECTED,
             **analysis.sensitivity_point(price, thresholds, policies, names)}
            for price in (protocol.price_grid if prices is None else prices)]


def _p90_sensitivity(protocol: Declared, context: Context, policies: Sequence[str]) -> dict[str, Any] | None:
    """Costs and differences at the primary price and thresholds with every component at its
    p90 latency instead of its median (the protocol's sealed sensitivity)."""
    if context.p90 is None:
        return None
    design, totals = context.p90
    analysis = Analysis(design, CORE, comparison_specs(protocol))
    point = _price_sensitivity(protocol, analysis, policies, FROZEN, [protocol.primary_price])[0]
    return {**point, "latency": totals}


def _matched_count(protocol: Declared, analysis: Analysis) -> dict[str, Any] | None:
    candidate = analysis.design.policies.get(protocol.router_candidate)
    if not protocol.matched_count_draws or candidate is None or candidate.rule != "threshold" \
            or "matched-random" not in analysis.design.policies:
        return None
    bench = analysis.matched_count(candidate.name, "matched-random", protocol.matched_count_draws, protocol.bootstrap_seed)
    return {"draws": protocol.matched_count_draws, **{k: bench[k] for k in ("candidate_cost", "random_mean", "p_bench", "counts")}}


def serialization_audit(protocol: Declared, rows: pl.DataFrame, design: Design,
                        thresholds: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """For every sealed threshold of a router whose scores the audit recorded: score–threshold
    equalities and the decisions the float64 path would flip."""
    out = []
    for t in thresholds:
        if f"score.{t['policy']}" not in rows.columns:
            continue
        scores = rows[f"score.{t['policy']}"].to_numpy()
        part = design.checkpoint_rows[protocol.checkpoint_seeds.index(int(t["checkpoint"]))]
        d = replay_divergence(np.ascontiguousarray(scores[part]), t["threshold"])
        out.append({"policy": t["policy"], "checkpoint": int(t["checkpoint"]), "price": float(t["price"]),
                    "threshold": t["threshold"], "rows": d.rows, "equalities": d.equalities, "float64_flips": d.flips})
    return out


def _capacity(analysis: Analysis) -> dict[str, Any]:
    """Capacity reversals over (checkpoint, state, task) rows on regret, and per unique state
    (tasks and checkpoint pairs averaged) on decision cost at the primary price."""
    d = analysis.design
    full_better, medium_better = d.regret_full < d.regret_medium, d.regret_medium < d.regret_full
    fixed = d.policies["fixed-medium"]
    medium_cost, full_cost = d.regret_medium + d.price * fixed.default_ms, d.regret_full + d.price * fixed.escalated_ms
    effects = np.concatenate([b.mean(axis=2).mean(axis=0) for b in d.bank_arrays(full_cost - medium_cost)])
    return {
        "full_better_rate": float(full_better.mean()), "medium_better_rate": float(medium_better.mean()),
        "tie_rate": float(1 - full_better.mean() - medium_better.mean()),
        "per_checkpoint": [{"checkpoint": seed, "full_better_rate": f, "medium_better_rate": m}
                           for seed, f, m in zip(d.checkpoints, d.checkpoint_means(full_better),
                                                 d.checkpoint_means(medium_better))],
        "state_level": {"states": int(effects.size), "full_better_rate": float(np.mean(effects < 0)),
                        "medium_better_rate": float(np.mean(effects > 0)), "tie_rate": float(np.mean(effects == 0))},
    }


def _clairvoyant(analysis: Analysis, candidate: str) -> dict[str, float]:
    cost = float(analysis.primary_pricing("clairvoyant").cost.mean())
    return {"cost": cost, "gap": float(analysis.primary_pricing(candidate).cost.mean()) - cost}


def validation_grid(develop_record: Mapping[str, Any], seeds: Sequence[int]) -> dict[str, tuple[tuple[str, ...], ...]] | None:
    """The develop record's validation threshold grid per score router, setting ``k`` holding the
    ``k``-th candidate of every checkpoint pair (in ``seeds`` order); None when not recorded."""
    entries = develop_record.get("threshold_grid")
    if not entries:
        return None
    by_key = {(e["policy"], int(e["checkpoint"])): list(e["candidates"]) for e in entries}
    out = {}
    for policy in dict.fromkeys(e["policy"] for e in entries):
        lists = [by_key.get((policy, int(seed))) for seed in seeds]
        if all(v is not None for v in lists) and len({len(v) for v in lists if v is not None}) == 1:
            out[policy] = tuple(zip(*lists))  # type: ignore[arg-type]
    return out


def gain_resampling(protocol: Declared) -> Resampling:
    """How every gain interval resamples: as the comparisons do."""
    return Resampling(protocol.scheme, protocol.reps, protocol.bootstrap_seed, tuple(protocol.interval))  # type: ignore[arg-type]


def sweep_jobs(protocol: Declared, design: Design, engine: Engine,
               grid: Mapping[str, tuple[tuple[str, ...], ...]] | None) -> tuple[Sweep, Sweep] | None:
    """The router candidate's two sweeps (:meth:`wmaudit.analysis.gain.Gain.sweep_jobs`): None
    when it is not a score router with thresholds."""
    candidate = protocol.router_candidate
    column = design.policies.get(candidate)
    if column is None or column.rule != "threshold" or column.score is None:
        return None
    g = Gain(design, engine, gain_resampling(protocol))
    return g.sweep_jobs(candidate, (grid or {}).get(candidate), sweep_quantiles(protocol))


def sweep_quantiles(protocol: Declared) -> int:
    """The audit-score quantiles of the optimism sweep: the protocol's threshold quantiles."""
    return int(getattr(protocol, "threshold_quantiles", 101))


def gain_record(protocol: Declared, analysis: Analysis,
                grid: Mapping[str, tuple[tuple[str, ...], ...]] | None = None) -> dict[str, Any] | None:
    """What the candidate recovers (descriptive, never a gate; :mod:`wmaudit.analysis.gain`): the
    shares of the Medium-to-clairvoyant and Medium-to-Full gaps, the sweep metrics on the
    validation grid development recorded (the thresholds selected at each declared price where it
    recorded none) and on audit-score quantiles (the optimism gap), and per
    primary comparison the paired probability of improvement and the per-state profile. Null
    when the design has no Fixed Medium paths or no clairvoyant bound."""
    d = analysis.design
    candidate = protocol.router_candidate
    if "fixed-medium" not in d.policies or "clairvoyant" not in d.policies or candidate not in d.policies:
        return None
    r = gain_resampling(protocol)
    gaps = analysis.gain_shares(GainShares(candidate, "fixed-medium", "clairvoyant"), r)
    jobs = sweep_jobs(protocol, d, analysis.engine, grid)
    sweeps = None if jobs is None else {"validation": analysis.sweep(jobs[0], r), "audit": analysis.sweep(jobs[1], r)}
    primary = [c for c in protocol.comparisons if c.primary]
    specs = {c.name: analysis.comparisons[c.name] for c in primary}
    return {
        "candidate": candidate, "scheme": r.scheme, "reps": r.reps, "seed": r.seed,
        "gap_recovered": gaps["clairvoyant"], "full_gap_recovered": gaps["full"],
        "sweep": None if sweeps is None else sweeps["validation"],
        "optimism": None if sweeps is None else sweeps["audit"],
        "improvement": [{"comparison": c.name, **analysis.improvement(specs[c.name])} for c in primary],
        "profiles": [{"comparison": c.name, **analysis.state_profile(specs[c.name])} for c in primary],
    }
