"""``wmaudit plan``: before the seal, how likely each declared comparison and gate is to pass at
audit sizes N, from development states nothing was fitted or selected on.

One implementation for both kinds of protocol. A *pool* holds the planning states' rows as the
audit stage would write them for audit states (canonical order: bank, checkpoint pair, state,
task), scored by the frozen development. A *pseudo-audit* of size N draws N states per bank from
the pool, with replacement, keeping every checkpoint pair and task of each state, and is analysed
as the audit would be — the declared scheme, replicates and seed, the Bonferroni family, every
gate and the joint decision rule — through the same analysis
(:class:`wmaudit.analysis.compute.Analysis`) as ``infer``. Over ``pseudo_audits`` draws per N the
pass rates are estimates of power, with a 95% Wilson interval for the finite number of draws.

How a pool's rows become a :class:`~wmaudit.analysis.design.Design` is the only part that depends
on the protocol's kind: a table audit's through :func:`wmaudit.table.design.table_design`
(:mod:`wmaudit.table.plan`), a simulator audit's through
:func:`wmaudit.pipeline.audit_design.audit_design` priced with the development's latency ledger
(:func:`plan_simulator`).

The minimum detectable effect at the declared N is a normal approximation, stated as such:
``(z(upper quantile) + z(0.8)) × sd`` of the pseudo-audits' point estimates, the difference a
comparison would need for an 80% chance that its one-sided upper bound is below zero.

Draws are deterministic in ``seed``: the pseudo-audit ``k`` of size ``N`` uses
``SeedSequence([seed, N, k])``. A pool smaller than N repeats states within a pseudo-audit more
often than a real audit of fresh states would, which the plan records (``pool_states``).

``wmaudit plan --record`` writes the plan to ``DIR/plan.json`` (atomically, before the seal
only); the seal then records its SHA-256, its inputs' digests and the audit size N
(:func:`plan_seal_entry`), so a release shows the sample size was planned before the audit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np
import polars as pl

from wmaudit import gates
from wmaudit._files import sha256_file
from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.design import Design
from wmaudit.analysis.engines import CORE
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.pipeline.infer import comparison_specs

FORMAT = "wmaudit-plan/1"
#: The power targets the plan reports the smallest N for.
TARGETS = (0.8, 0.95)
#: The plan ``wmaudit plan --record`` writes into the development's run directory; the seal records it.
PLAN_FILE = "plan.json"

#: A pseudo-audit's design: from its rows (positions into the pool's columns) and N per bank.
DesignOf = Callable[[np.ndarray, int], Design]


class PlanError(WmauditError, ValueError):
    """A plan that cannot be drawn: no planning states, or a development of another protocol."""


@dataclass(frozen=True)
class Pool:
    """The planning states' scored rows (canonical order) and each bank's pool size."""

    columns: dict[str, Any]
    banks: tuple[tuple[str, int], ...]
    checkpoints: int
    tasks: int

    def subset(self, states: slice | np.ndarray) -> Pool:
        """The pool of each bank's ``states`` (positions within its pool, a slice or an index
        array), in that order."""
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


#: How a pseudo-audit draws its states: from the pool as it is (power at the pool's own effect),
#: or from a bootstrap copy of the pool drawn first (power averaged over the uncertainty of that
#: effect: "predictive power", or assurance).
DRAWS = ("conditional", "predictive")


def pseudo_audit_rows(pool: Pool, n: int, rng: np.random.Generator, draws: str = "conditional") -> np.ndarray:
    """Row positions (into the pool's columns) of a pseudo-audit of ``n`` states per bank, drawn
    with replacement within each bank, in canonical order (banks, checkpoint pairs, states, tasks).
    ``draws="predictive"`` first resamples each bank's pool (its size, with replacement) and
    draws the ``n`` states from that copy, so the pseudo-audits' spread also carries the
    uncertainty of the pool's mean effect."""
    if draws not in DRAWS:
        raise ArgumentError(f"draws: {draws!r} is not one of {', '.join(DRAWS)}")
    out, at = [], 0
    tasks = np.arange(pool.tasks)
    for _, size in pool.banks:
        if draws == "predictive":
            states = rng.integers(0, size, size=size)[rng.integers(0, size, size=n)]
        else:
            states = rng.integers(0, size, size=n)
        for r in range(pool.checkpoints):
            start = at + r * size * pool.tasks
            out.append((start + states[:, None] * pool.tasks + tasks[None, :]).ravel())
        at += pool.checkpoints * size * pool.tasks
    return np.concatenate(out)


def outcome(protocol: Any, design: Design) -> tuple[dict[str, tuple[float, float]], dict[str, bool], bool | None]:
    """One pseudo-audit's design analysed as the audit would be: each comparison's (point,
    upper), each gate's verdict and the decision (None when no gate is required)."""
    analysis = Analysis(design, CORE, comparison_specs(protocol))
    specs = analysis.comparisons
    analysis.bootstrap_together([analysis.primary_job(specs[c.name]) for c in protocol.comparisons]
                                + [job for g in protocol.gates for name in g.comparisons
                                   for job in analysis.gate_jobs(specs[name], g.kind)])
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


def size_summary(protocol: Any, design_of: DesignOf, n: int, row_sets: Iterable[np.ndarray]) -> dict[str, Any]:
    """Pass rates over the pseudo-audits ``row_sets`` (row positions into the pool, turned into
    designs by ``design_of``) of ``n`` states per bank: the decision, every gate, every
    comparison's upper bound below zero, and each comparison's mean point, its spread and the
    minimum detectable effect at this size."""
    points: dict[str, list[float]] = {c.name: [] for c in protocol.comparisons}
    below = {c.name: 0 for c in protocol.comparisons}
    gate_passes = {g.name: 0 for g in protocol.gates}
    decisions = draws = 0
    for rows in row_sets:
        comparisons, verdicts, decision = outcome(protocol, design_of(rows, n))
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

    def mde(name: str) -> float | None:
        sd = spread(name)
        return None if sd is None else (upper_z[name] + NormalDist().inv_cdf(0.8)) * sd

    return {
        "states_per_bank": n,
        "decision": _rate(decisions, draws) if any(g.required for g in protocol.gates) else None,
        "gates": {name: _rate(count, draws) for name, count in gate_passes.items()},
        "comparisons": {name: {"upper_below_zero": _rate(below[name], draws), "point_mean": float(np.mean(points[name])),
                               "point_sd": spread(name), "mde_80": mde(name),
                               "n_80": extrapolated_size(n, float(np.mean(points[name])), mde(name))}
                        for name in points}}


def extrapolated_size(n: int, point_mean: float, mde_80: float | None, bound: float = 0.0) -> int | None:
    """The N per bank at which an effect of ``point_mean`` would have an 80% chance of an upper
    bound below ``bound``, from its 80% MDE at size ``n`` with the spread shrinking as 1/sqrt(N)
    (the normal approximation of ``mde_80``): ``n (mde_80 / (bound - point_mean))²``. None when
    the effect is not below the bound (no N does) or there is no spread to scale."""
    margin = bound - point_mean
    if mde_80 is None or not margin > 0:
        return None
    return max(2, math.ceil(n * (mde_80 / margin) ** 2))


def needed_sizes(protocol: Any, at: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Beyond the grid: from one size's summary ``at``, the extrapolated N for 80% power of each
    comparison's upper bound below zero and of each ``upper_below`` gate (at least its members'
    largest; None when a member's mean effect is not below the gate's bound, named in
    ``limited_by``). Gates of other kinds are not extrapolated; the decision is where its
    required gates allow (:func:`needed_decision`)."""
    out: dict[str, dict[str, Any]] = {}
    for name, c in at["comparisons"].items():
        out[f"comparison {name}"] = {"n_80": c["n_80"], "point_mean": c["point_mean"], "limited_by": name}
    n = at["states_per_bank"]
    for g in protocol.gates:
        if g.kind != "upper_below":
            continue
        members = [(name, extrapolated_size(n, at["comparisons"][name]["point_mean"], at["comparisons"][name]["mde_80"],
                                            g.bound)) for name in g.comparisons]
        unreachable = [name for name, size in members if size is None]
        limited_by, size = ((unreachable[0], None) if unreachable else max(members, key=lambda m: m[1]))  # type: ignore[arg-type,return-value]
        out[f"gate {g.name}"] = {"n_80": size, "point_mean": at["comparisons"][limited_by]["point_mean"],
                                 "limited_by": limited_by}
    decision = needed_decision([out.get(f"gate {g.name}") for g in protocol.gates if g.required])
    return out if decision is None else out | {"decision": decision}


def needed_decision(required: Sequence[dict[str, Any] | None]) -> dict[str, Any] | None:
    """The decision's extrapolated size from its required gates' (None where a gate was not
    extrapolated): no N when one of them has none, else the largest of theirs when every one was
    extrapolated (a lower bound: all of them must pass together), else not extrapolated (None)."""
    given = [e for e in required if e is not None]
    unreachable = [e for e in given if e["n_80"] is None]
    if unreachable:
        return dict(unreachable[0])
    if not required or len(given) < len(required):
        return None
    return dict(max(given, key=lambda e: int(e["n_80"])))


def default_sizes(declared: int) -> list[int]:
    """The default grid around the declared N per bank: × 1/4, 1/2, 1, 2, 4."""
    return sorted({max(2, declared // 4), max(2, declared // 2), declared, 2 * declared, 4 * declared})


def check_grid(declared: int, sizes: Sequence[int] | None, pseudo_audits: int) -> list[int]:
    """The size grid (the default around ``declared``, or ``sizes``), checked with ``pseudo_audits``."""
    grid = sorted(set(default_sizes(declared) if sizes is None else sizes))
    if not grid or grid[0] < 2:
        raise ArgumentError("sizes: every audit size must be at least 2 states per bank")
    if not 1 <= pseudo_audits <= 100_000:
        raise ArgumentError(f"pseudo_audits: must be in 1 .. 100000, got {pseudo_audits}")
    return grid


def draw_sizes(protocol: Any, pool: Pool, design_of: DesignOf, grid: Sequence[int], pseudo_audits: int, seed: int,
               progress: Callable[[str], None], draws: str = "conditional") -> list[dict[str, Any]]:
    """Each size of ``grid`` summarized over ``pseudo_audits`` pseudo-audits, one progress line per size."""
    at_sizes = []
    step = max(1, pseudo_audits // 4)

    def row_sets(n: int) -> Iterable[np.ndarray]:
        for k in range(pseudo_audits):
            if k and k % step == 0:
                progress(f"plan: N = {n} states per bank: {k}/{pseudo_audits} pseudo-audits")
            yield pseudo_audit_rows(pool, n, np.random.default_rng(np.random.SeedSequence([seed, n, k])), draws)

    for n in grid:
        at_sizes.append(size_summary(protocol, design_of, n, row_sets(n)))
        decision = at_sizes[-1]["decision"]
        progress(f"plan: N = {n} states per bank: {pseudo_audits} pseudo-audits drawn"
                 + (f", decision passes {decision['rate']:.0%}" if decision is not None else ""))
    return at_sizes


def smallest(at_sizes: Sequence[dict[str, Any]], protocol: Any) -> dict[str, dict[str, int | None]]:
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
    lines = [f"plan of {plan['protocol']}: {plan['pseudo_audits']} {plan.get('draws', 'conditional')} pseudo-audits per "
             f"size, {plan['scheme']} ({plan['reps']} reps), seed {plan['seed']}; pool {plan['pool_states']} states per bank",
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
    needed = plan.get("needed_80")
    if needed is not None:
        lines += ["", f"N for 80% power if the planning states' mean effects hold (1/sqrt(N) spread from N = "
                      f"{needed['from_states_per_bank']}, normal approximation):"]
        lines += [f"{what}: {needed_text(what, n)}" for what, n in needed["sizes"].items()]
    return "\n".join(lines)


def needed_text(what: str, needed: dict[str, Any]) -> str:
    """The extrapolated size of ``what`` (:func:`needed_sizes`) in words."""
    if needed["n_80"] is not None:
        return ("at least " if what == "decision" else "") + f"about N = {needed['n_80']:,} states per bank" + (
            "" if what == f"comparison {needed['limited_by']}" else f" (set by {needed['limited_by']})")
    return (f"no N: the mean effect of {needed['limited_by']} on the planning states is {needed['point_mean']:+.6g}, "
            "not below the bound")


def _cell(rate: dict[str, Any]) -> str:
    return f"{rate['rate']:.0%} [{rate['low']:.0%}, {rate['high']:.0%}]"


def plan_record(protocol: Any, declared: int, pool: Pool, grid: Sequence[int], pseudo_audits: int, seed: int,
                split: str, inputs: dict[str, str], design_of: DesignOf,
                progress: Callable[[str], None], draws: str = "conditional") -> dict[str, Any]:
    """The plan (``wmaudit-plan/1``): every size of ``grid`` drawn from ``pool``; ``inputs`` are
    the digests of what it was drawn from (the seal compares them with what it seals)."""
    at_sizes = draw_sizes(protocol, pool, design_of, grid, pseudo_audits, seed, progress, draws)
    basis = min(at_sizes, key=lambda s: (abs(s["states_per_bank"] - declared), -s["states_per_bank"]))
    return {
        "format": FORMAT, "protocol": protocol.id, "declared_states_per_bank": declared,
        "pool_states": dict(pool.banks), "pseudo_audits": pseudo_audits, "seed": seed, "reps": protocol.reps,
        "scheme": protocol.scheme, "family_size": protocol.family_size, "split": split, "inputs": inputs,
        "sizes": at_sizes, "smallest_sizes": smallest(at_sizes, protocol),
        "needed_80": {"from_states_per_bank": basis["states_per_bank"], "sizes": needed_sizes(protocol, basis)},
    } | ({} if draws == "conditional" else {"draws": draws})  # conditional plans stay as they were


def with_reps(protocol: Any, reps: int | None) -> Any:
    """``protocol`` with its bootstrap replicates replaced by ``reps`` (None: as declared). A plan
    at fewer replicates is cheaper and noisier in each pseudo-audit's bound; the plan records them."""
    if reps is None:
        return protocol
    if not 100 <= reps <= 1_000_000:
        raise ArgumentError(f"reps: the plan's bootstrap replicates must be in 100 .. 1000000, got {reps}")
    return dataclasses.replace(protocol, reps=reps)


# --- the simulator's pool and design -------------------------------------------------------------


def development_record(protocol: Any, run_dir: Path, field: str) -> dict[str, Any]:
    """The finished development under ``run_dir`` that a plan of ``protocol`` may draw from
    (``develop.json``): refused in one line when the protocol holds no planning states
    (``field``), when the run was developed under another text of it, or when it has none."""
    if protocol.planning_states == 0:
        raise PlanError(f"{protocol.path}: {field} is 0; declare how many development states per bank the "
                        "planner may use (held out from fitting and selection), then develop again")
    copy = run_dir / "protocol.toml"
    if copy.is_file() and copy.read_bytes() != protocol.path.read_bytes():
        raise PlanError(f"{run_dir}: was developed under another text of {protocol.path.name}; develop again "
                        f"(`wmaudit develop {protocol.path} --out {run_dir}`)")
    if not (run_dir / "develop" / "develop.json").is_file():
        raise PlanError(f"{run_dir}: no finished development (run `wmaudit develop PROTOCOL --out {run_dir}` first)")
    return json.loads((run_dir / "develop" / "develop.json").read_text())  # type: ignore[no-any-return]


def _simulator_pool(protocol: Any, run_dir: Path) -> tuple[Pool, dict[str, Any], dict[str, str]]:
    """The planning rows develop wrote under ``run_dir`` (checked against its record), the
    development record, and the plan's inputs' digests."""
    from wmaudit.pipeline import PLANNING_ROWS

    record = development_record(protocol, run_dir, "shards.planning_states")
    develop = run_dir / "develop"
    planning = record.get("planning")
    held = 0 if planning is None else planning["states"][1] - planning["states"][0]
    if held != protocol.planning_states:
        raise PlanError(f"{run_dir}: its development held out {held} planning states per bank, the protocol "
                        f"(shards.planning_states) declares {protocol.planning_states}; develop again")
    path = develop / PLANNING_ROWS
    sha = sha256_file(path)
    if sha != record["artifacts"].get(PLANNING_ROWS):
        raise PlanError(f"{path}: changed since the development recorded it; develop again")
    rows = pl.read_parquet(path)
    banks = tuple((str(name), protocol.planning_states) for name in dict.fromkeys(rows["bank"].to_list()))
    columns = {name: rows[name].to_numpy().astype(str) if rows[name].dtype == pl.String else rows[name].to_numpy()
               for name in rows.columns}
    inputs = {"protocol_sha256": hashlib.sha256(protocol.path.read_bytes()).hexdigest(),
              "develop_sha256": sha256_file(develop / "develop.json"), "planning_rows_sha256": sha}
    return Pool(columns, banks, len(protocol.checkpoint_seeds), protocol.task_count), record, inputs


def simulator_planning(protocol: Any, run_dir: Path) -> tuple[Pool, Callable[[Pool], DesignOf], dict[str, str]]:
    """The planning pool of the development under ``run_dir``, how a pseudo-audit's design is
    built from any pool of its rows (the pool, or a part of it) as ``infer`` builds the audit's
    (:func:`~wmaudit.pipeline.audit_design.audit_design` with the development's latency ledger
    and frozen thresholds, the comparisons' policies), and the plan's inputs' digests."""
    from wmaudit.pipeline.audit_design import audit_design, compared_policies, threshold_keys

    pool, record, inputs = _simulator_pool(protocol, run_dir)
    thresholds = threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text()))
    components, policies = record["latency"], compared_policies(protocol)
    wanted = ["checkpoint", "task", "profile", "regret_medium", "regret_full",
              *(name for name in pool.columns if name.startswith("score."))]

    def designs(of: Pool) -> DesignOf:
        # The pool's design once; a pseudo-audit's design is its rows of it (every per-row input
        # of a row depends on that row alone).
        frame = pl.DataFrame({k: of.columns[k] for k in wanted})
        whole = audit_design(protocol, frame, {"banks": [{"name": name, "states": n} for name, n in of.banks]},
                             components, thresholds, policies)

        def design_of(rows: np.ndarray, n: int) -> Design:
            return whole.take(rows, tuple((name, n) for name, _ in of.banks))

        return design_of

    return pool, designs, inputs


def simulator_states_per_bank(protocol: Any) -> int:
    """The declared audit size N of a simulator protocol: its audit shards' states, per bank."""
    return len(protocol.audit_shards) * protocol.states_per_shard


def plan_simulator(protocol: Any, run_dir: Path, *, sizes: Sequence[int] | None = None, pseudo_audits: int = 200,
                   seed: int | None = None, reps: int | None = None, draws: str = "conditional",
                   progress: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """The plan (``wmaudit-plan/1``) of a simulator ``protocol`` from the development under
    ``run_dir`` (``develop/planning/rows.parquet``), each pseudo-audit's design built as
    ``infer`` builds the audit's (:func:`simulator_planning`); ``reps`` replaces the declared
    bootstrap replicates (:func:`with_reps`)."""
    protocol = with_reps(protocol, reps)
    declared = simulator_states_per_bank(protocol)
    grid = check_grid(declared, sizes, pseudo_audits)
    seed = protocol.bootstrap_seed if seed is None else seed
    pool, designs, inputs = simulator_planning(protocol, run_dir)
    s = protocol.planning
    split = (f"per bank: development states {s.start}-{s.stop - 1} (shard order), after router training "
             f"(0-{protocol.training_states - 1}: whatever the protocol fits — predictors, calibrators, PCA, projection, "
             "routers) and router validation "
             f"({protocol.training_states}-{s.start - 1}: thresholds, epoch selection); nothing was fit or selected on them")
    return plan_record(protocol, declared, pool, grid, pseudo_audits, seed, split, inputs, designs(pool), progress, draws)


# --- what the seal records -----------------------------------------------------------------------


def plan_seal_entry(run_dir: Path, inputs: dict[str, str], declared: int) -> dict[str, Any] | None:
    """What a seal records of ``run_dir/plan.json`` (None when there is none): its SHA-256, the
    plan's inputs' digests and the audit size N the seal fixes, with the plan's smallest N for the
    decision. A plan drawn from other ``inputs`` (another protocol text or development) is refused."""
    path = run_dir / PLAN_FILE
    if not path.is_file():
        return None
    data = path.read_bytes()
    try:
        plan = json.loads(data)
    except ValueError:
        raise PlanError(f"{path}: not a {FORMAT} plan (not JSON); remove it or plan again with --record") from None
    if not isinstance(plan, dict) or plan.get("format") != FORMAT:
        raise PlanError(f"{path}: format: not a {FORMAT} plan; remove it or plan again with --record")
    recorded = plan.get("inputs", {})
    for key, value in inputs.items():
        if recorded.get(key) != value:
            raise PlanError(f"{path}: inputs.{key}: the plan was drawn from another {key.removesuffix('_sha256')} than "
                            "the one being sealed; plan again with --record (or remove the plan)")
    return {"path": PLAN_FILE, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data), "inputs": recorded,
            "states_per_bank": declared, "planned_sizes": [s["states_per_bank"] for s in plan["sizes"]],
            "smallest_sizes": plan["smallest_sizes"]["decision"], "pseudo_audits": plan["pseudo_audits"],
            "seed": plan["seed"]}


def sealed_plan(run_dir: Path, seal_record: dict[str, Any]) -> dict[str, Any] | None:
    """The plan the seal recorded, at the sealed size, as results record it (``Plan``); None
    when the seal records no plan. The seal's check has re-hashed ``plan.json`` already."""
    entry = seal_record.get("plan")
    if entry is None:
        return None
    plan = json.loads((run_dir / entry["path"]).read_text())
    declared = int(entry["states_per_bank"])
    at = next((s for s in plan["sizes"] if s["states_per_bank"] == declared), None)
    return {
        "sha256": entry["sha256"], "states_per_bank": declared, "pseudo_audits": plan["pseudo_audits"], "seed": plan["seed"],
        "split": plan["split"], "decision": None if at is None else at["decision"],
        "gates": {} if at is None else at["gates"],
        "comparisons": {} if at is None else {name: {"upper_below_zero": c["upper_below_zero"], "mde_80": c["mde_80"]}
                                              for name, c in at["comparisons"].items()},
        "smallest_sizes": {what: {"at_80": t["80%"], "at_95": t["95%"]} for what, t in plan["smallest_sizes"].items()},
    } | ({} if "needed_80" not in plan else {"reps": plan["reps"], "needed_from": plan["needed_80"]["from_states_per_bank"],
                                              "needed_80": plan["needed_80"]["sizes"]}) | (
        {"draws": plan["draws"]} if "draws" in plan else {})


__all__ = ["DRAWS", "FORMAT", "PLAN_FILE", "PlanError", "Pool", "check_grid", "default_sizes", "draw_sizes", "outcome",
           "extrapolated_size", "needed_decision", "needed_sizes", "needed_text", "plan_record", "plan_seal_entry", "plan_simulator", "plan_text",
           "pseudo_audit_rows", "sealed_plan", "simulator_planning", "simulator_states_per_bank", "size_summary", "smallest",
           "wilson", "with_reps"]
