"""``wmaudit plan`` for a table audit: before the seal, how likely each declared comparison and
gate is to pass at audit sizes N, from development states nothing was fitted or selected on.

The planning pool is each bank's ``planning_states`` (``[data]``): the development states just
before the validation states, which neither fit the routers nor choose thresholds. The frozen
development (routers, thresholds) scores them exactly as the audit stage scores audit rows. A
*pseudo-audit* of size N draws N states per bank from the pool, with replacement, and is
analysed as the audit would be — the declared scheme, replicates and seed, the Bonferroni
family, every gate and the joint decision rule — through the same analysis
(:class:`wmaudit.analysis.compute.Analysis`) as ``infer``. Over ``pseudo_audits`` draws per N the
pass rates are estimates of power, with a 95% Wilson interval for the finite number of draws.

The minimum detectable effect at the declared N is a normal approximation, stated as such:
``(z(upper quantile) + z(0.8)) × sd`` of the pseudo-audits' point estimates, the difference a
comparison would need for an 80% chance that its one-sided upper bound is below zero.

Draws are deterministic in ``seed``: the pseudo-audit ``k`` of size ``N`` uses
``SeedSequence([seed, N, k])``. A pool smaller than N repeats states within a pseudo-audit more
often than a real audit of fresh states would, which the plan records (``pool_states``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np

from wmaudit import gates
from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.engines import CORE
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.pipeline.audit_design import threshold_keys
from wmaudit.pipeline.infer import comparison_specs
from wmaudit.table.data import Table, read_table
from wmaudit.table.design import table_design
from wmaudit.table.run import DEVELOPMENT_COPY, development_splits, scored_columns, scored_frame
from wmaudit.table_protocol import TableProtocol

FORMAT = "wmaudit-plan/1"
#: The power targets the plan reports the smallest N for.
TARGETS = (0.8, 0.95)


class PlanError(WmauditError, ValueError):
    """A plan that cannot be drawn: no planning states, or a development of another protocol."""


@dataclass(frozen=True)
class Pool:
    """The planning states' scored rows (canonical order) and each bank's pool size."""

    columns: dict[str, Any]
    banks: tuple[tuple[str, int], ...]
    checkpoints: int
    tasks: int

    def subset(self, states: slice) -> Pool:
        """The pool of each bank's ``states`` (positions within its pool), same order."""
        rows, at, sizes = [], 0, []
        for _, size in self.banks:
            picked = np.arange(size)[states]
            for r in range(self.checkpoints):
                start = at + r * size * self.tasks
                rows.append((start + picked[:, None] * self.tasks + np.arange(self.tasks)[None, :]).ravel())
            at += self.checkpoints * size * self.tasks
            sizes.append(picked.size)
        take = np.concatenate(rows)
        return Pool({k: v[take] for k, v in self.columns.items()}, tuple((name, n) for (name, _), n in zip(self.banks, sizes)),
                    self.checkpoints, self.tasks)


def planning_pool(protocol: TableProtocol, run_dir: Path) -> Pool:
    """The planning states of the development under ``run_dir``, scored by its frozen routers."""
    if protocol.planning_states == 0:
        raise PlanError(f"{protocol.path}: data.planning_states is 0; declare how many development states per bank the "
                        "planner may use (held out from fitting and selection), then develop again")
    develop = run_dir / "develop"
    copy = run_dir / "protocol.toml"
    if copy.is_file() and copy.read_bytes() != protocol.path.read_bytes():
        raise PlanError(f"{run_dir}: was developed under another text of {protocol.path.name}; develop again "
                        f"(`wmaudit develop {protocol.path} --out {run_dir}`)")
    if not (develop / "develop.json").is_file():
        raise PlanError(f"{run_dir}: no finished development (run `wmaudit develop PROTOCOL --out {run_dir}` first)")
    record = json.loads((develop / "develop.json").read_text())
    if record.get("splits", {}).get("planning_states") != protocol.planning_states:
        raise PlanError(f"{run_dir}: its development held out {record.get('splits', {}).get('planning_states', 0)} "
                        f"planning states per bank, the protocol declares {protocol.planning_states}; develop again")
    table: Table = read_table(develop / DEVELOPMENT_COPY, protocol)
    _, plan, _ = development_splits(protocol, table)
    rows = table.rows_of(plan)
    return Pool(scored_columns(protocol, table, develop, rows), tuple((name, protocol.planning_states) for name, _ in
                                                                     table.banks), len(protocol.checkpoint_seeds),
                protocol.task_count)


def pseudo_audit_rows(pool: Pool, n: int, rng: np.random.Generator) -> np.ndarray:
    """Row positions (into the pool's columns) of a pseudo-audit of ``n`` states per bank, drawn
    with replacement within each bank, in canonical order (banks, checkpoint pairs, states, tasks)."""
    out, at = [], 0
    tasks = np.arange(pool.tasks)
    for _, size in pool.banks:
        states = rng.integers(0, size, size=n)
        for r in range(pool.checkpoints):
            start = at + r * size * pool.tasks
            out.append((start + states[:, None] * pool.tasks + tasks[None, :]).ravel())
        at += pool.checkpoints * size * pool.tasks
    return np.concatenate(out)


def _outcome(protocol: TableProtocol, thresholds: dict[tuple[str, int, float], str], pool: Pool, rows: np.ndarray,
             n: int) -> tuple[dict[str, tuple[float, float]], dict[str, bool], bool | None]:
    """One pseudo-audit analysed as the audit would be: each comparison's (point, upper), each
    gate's verdict and the decision (None when no gate is required)."""
    frame = scored_frame({k: v[rows] for k, v in pool.columns.items()})
    design = table_design(protocol, frame, {"banks": [{"name": name, "states": n} for name, _ in pool.banks]}, thresholds)
    analysis = Analysis(design, CORE, comparison_specs(protocol))
    comparisons = {}
    for c in protocol.comparisons:
        s = analysis.primary(analysis.comparisons[c.name])
        comparisons[c.name] = (s.point, s.upper)
    verdicts = {g.name: gates.verdict(g.kind, g.bound, [analysis.gate_statistics(analysis.comparisons[name], g.kind)
                                                        for name in g.comparisons]) == "pass"
                for g in protocol.gates}
    required = [g.name for g in protocol.gates if g.required]
    return comparisons, verdicts, (all(verdicts[name] for name in required) if required else None)


def wilson(passes: int, draws: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95% Wilson score interval of a pass rate."""
    if draws == 0:
        return (0.0, 1.0)
    p = passes / draws
    centre = (p + z * z / (2 * draws)) / (1 + z * z / draws)
    half = z * math.sqrt(p * (1 - p) / draws + z * z / (4 * draws * draws)) / (1 + z * z / draws)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate(passes: int, draws: int) -> dict[str, Any]:
    low, high = wilson(passes, draws)
    return {"rate": passes / draws, "low": low, "high": high, "passes": passes}


def size_summary(protocol: TableProtocol, thresholds: dict[tuple[str, int, float], str], pool: Pool, n: int,
                 row_sets: Iterable[np.ndarray]) -> dict[str, Any]:
    """Pass rates over the pseudo-audits ``row_sets`` (row positions into ``pool``) of ``n``
    states per bank: the decision, every gate, every comparison's upper bound below zero, and
    each comparison's mean point, its spread and the minimum detectable effect at this size."""
    points: dict[str, list[float]] = {c.name: [] for c in protocol.comparisons}
    below = {c.name: 0 for c in protocol.comparisons}
    gate_passes = {g.name: 0 for g in protocol.gates}
    decisions = draws = 0
    for rows in row_sets:
        comparisons, verdicts, decision = _outcome(protocol, thresholds, pool, rows, n)
        for name, (point, upper) in comparisons.items():
            points[name].append(point)
            below[name] += upper < 0
        for name, ok in verdicts.items():
            gate_passes[name] += ok
        decisions += bool(decision)
        draws += 1
    if draws == 0:
        raise ArgumentError("row_sets: no pseudo-audit to summarize")
    upper_z = {c.name: NormalDist().inv_cdf(1 - protocol.alpha / (protocol.family_size if c.primary else 1))
               for c in protocol.comparisons}

    def spread(name: str) -> float | None:
        return float(np.std(points[name], ddof=1)) if draws > 1 else None

    return {
        "states_per_bank": n,
        "decision": _rate(decisions, draws) if any(g.required for g in protocol.gates) else None,
        "gates": {name: _rate(count, draws) for name, count in gate_passes.items()},
        "comparisons": {name: {"upper_below_zero": _rate(below[name], draws), "point_mean": float(np.mean(points[name])),
                               "point_sd": spread(name),
                               "mde_80": None if (sd := spread(name)) is None
                               else (upper_z[name] + NormalDist().inv_cdf(0.8)) * sd}
                        for name in points}}


def default_sizes(protocol: TableProtocol) -> list[int]:
    n = protocol.audit_states
    return sorted({max(2, n // 4), max(2, n // 2), n, 2 * n, 4 * n})


def plan_table(protocol: TableProtocol, run_dir: Path, *, sizes: Sequence[int] | None = None, pseudo_audits: int = 200,
               seed: int | None = None, progress: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """The plan (``wmaudit-plan/1``) of ``protocol`` from the development under ``run_dir``."""
    grid = sorted(set(default_sizes(protocol) if sizes is None else sizes))
    if not grid or grid[0] < 2:
        raise ArgumentError("sizes: every audit size must be at least 2 states per bank")
    if not 1 <= pseudo_audits <= 100_000:
        raise ArgumentError(f"pseudo_audits: must be in 1 .. 100000, got {pseudo_audits}")
    seed = protocol.bootstrap_seed if seed is None else seed
    pool = planning_pool(protocol, run_dir)
    thresholds = threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text()))
    at_sizes = []
    for n in grid:
        draws = (pseudo_audit_rows(pool, n, np.random.default_rng(np.random.SeedSequence([seed, n, k])))
                 for k in range(pseudo_audits))
        at_sizes.append(size_summary(protocol, thresholds, pool, n, draws))
        decision = at_sizes[-1]["decision"]
        progress(f"plan: N = {n} states per bank: {pseudo_audits} pseudo-audits drawn"
                 + (f", decision passes {decision['rate']:.0%}" if decision is not None else ""))
    return {
        "format": FORMAT, "protocol": protocol.id, "declared_states_per_bank": protocol.audit_states,
        "pool_states": dict(pool.banks), "pseudo_audits": pseudo_audits, "seed": seed, "reps": protocol.reps,
        "scheme": protocol.scheme, "family_size": protocol.family_size,
        "split": (f"per bank: the {protocol.planning_states} development states before the last {protocol.validation_states} "
                  "(which choose thresholds); the states before those fit the routers"),
        "sizes": at_sizes,
        "smallest_sizes": _smallest(at_sizes, protocol),
    }


def _smallest(at_sizes: Sequence[dict[str, Any]], protocol: TableProtocol) -> dict[str, dict[str, int | None]]:
    """Per target power, the smallest grid size whose pass-rate estimate reaches it, for the
    decision, every gate and every comparison's upper bound (None: no size of the grid does)."""
    def first(rate_of: Callable[[dict[str, Any]], dict[str, Any] | None]) -> dict[str, int | None]:
        out: dict[str, int | None] = {}
        for target in TARGETS:
            hits = [s["states_per_bank"] for s in at_sizes if (r := rate_of(s)) is not None and r["rate"] >= target]
            out[f"{target:.0%}"] = hits[0] if hits else None
        return out

    result = {"decision": first(lambda s: s["decision"])}
    for g in protocol.gates:
        result[f"gate {g.name}"] = first(lambda s, name=g.name: s["gates"][name])  # type: ignore[misc]
    for c in protocol.comparisons:
        result[f"comparison {c.name}"] = first(lambda s, name=c.name: s["comparisons"][name]["upper_below_zero"])  # type: ignore[misc]
    return result


def plan_text(plan: dict[str, Any]) -> str:
    """The plan as a short table for the terminal."""
    lines = [f"plan of {plan['protocol']}: {plan['pseudo_audits']} pseudo-audits per size, {plan['scheme']} "
             f"({plan['reps']} reps), seed {plan['seed']}; pool {plan['pool_states']} states per bank",
             f"split: {plan['split']}", ""]
    header = ["N per bank", "decision"] + list(plan["sizes"][0]["gates"])
    lines.append(" | ".join(header))
    for s in plan["sizes"]:
        cells = [f"{s['states_per_bank']}{' (declared)' if s['states_per_bank'] == plan['declared_states_per_bank'] else ''}",
                 "—" if s["decision"] is None else _cell(s["decision"])]
        cells += [_cell(r) for r in s["gates"].values()]
        lines.append(" | ".join(cells))
    lines.append("")
    for what, targets in plan["smallest_sizes"].items():
        lines.append(f"{what}: 80% power at N = {targets['80%'] or 'beyond the grid'}, "
                     f"95% at N = {targets['95%'] or 'beyond the grid'}")
    declared = next((s for s in plan["sizes"] if s["states_per_bank"] == plan["declared_states_per_bank"]), None)
    if declared is not None:
        for name, c in declared["comparisons"].items():
            if c["mde_80"] is not None:
                lines.append(f"{name}: at the declared N an effect of {-c['mde_80']:+.6g} or below has 80% power (normal "
                             f"approximation); the pseudo-audits' mean point is {c['point_mean']:+.6g}")
    return "\n".join(lines)


def _cell(rate: dict[str, Any]) -> str:
    return f"{rate['rate']:.0%} [{rate['low']:.0%}, {rate['high']:.0%}]"


__all__ = ["FORMAT", "PlanError", "Pool", "default_sizes", "plan_table", "plan_text", "planning_pool",
           "pseudo_audit_rows", "size_summary", "wilson"]
