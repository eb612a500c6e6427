"""The work a release asks of ``verify``, scheduled from its manifest before any file is read.

Every recomputation is a :data:`Job` — a policy priced over every row at one price, one
bootstrap of a comparison's differences (the primary one, a robustness row, a row a gate reads,
a sensitivity point), a break-even price, the matched-count benchmark — and :func:`schedule`
lists the jobs a manifest implies, each once: a gate that reads a comparison's bank rows uses
the same jobs as the recorded per-bank rows. ``verify`` runs exactly these jobs (the executor
refuses any other), and the writer fills a release's recorded numbers from the same schedule of
its draft, so the budget below is the work that runs.

The gap shares are three bootstraps of per-row differences (``3 × (rows + reps × states +
rows)``, one pass to form each difference), a probability of improvement one bootstrap of one
value per state (``2 × rows`` to form the difference and its state means, ``reps × states +
states`` in the engine), a state profile the same per quantile level (and one pass over the
states to form each level's indicator); a stepdown ranks its family's replicates and steps
(:func:`stepdown_units`; the members' bootstraps are their own jobs).

Work is counted in units of one value a bootstrap replicate averages (a replicate of ``n``
states costs ``n``; of ``n`` states and ``R`` seeds in the crossed scheme ``R·n + R``), one row of a column pass
(pricing a policy, a difference, a bootstrap's input reduced to states) and one row drawn by the
matched-count benchmark (``draws × rows``). The memory verify needs is estimated from the same
manifest: the columns it reads and the per-row arrays it keeps.
"""

from __future__ import annotations

from collections.abc import Iterable

from wmaudit.analysis.design import ROMANO_WOLF, profile_names
from wmaudit.analysis.gain import aiq_chords, with_aiq_interval
from wmaudit.analysis.jobs import (
    ALL,
    FROZEN,
    Bootstrap,
    BreakEven,
    GainShares,
    Improvement,
    Job,
    MatchedCount,
    Part,
    Pricing,
    StateProfile,
    Stepdown,
    Sweep,
    pricing,
    row_job,
    sensitivity_job,
)
from wmaudit.gates import rows_resampled
from wmaudit.release.manifest import Comparison, Manifest
from wmaudit.release.untrusted import ManifestError
from wmaudit.stats.bootstrap import CROSSED

#: Work units ``verify`` may spend on one release: about 1 min (state-clustered) to 4 min
#: (crossed) on this project's 2-core machine (docs/release-format.md).
MAX_WORK_UNITS = 5 * 10**10
#: Memory verify may need for one release's per-row arrays.
MAX_MEMORY_BYTES = 8 * 2**30
#: Work units of one chord of RouterBench's hull (a Python loop step with an ``np.interp``:
#: about 5 µs here, where the core's bootstraps run at about 0.45 ns a unit).
AIQ_CHORD_UNITS = 10_000


def row_labels(m: Manifest, kind: str) -> list[int] | list[str]:
    """The labels a complete ``kind`` robustness row list has, in order: every checkpoint pair's
    seed, every bank, every task profile in first-seen order."""
    if kind == "per_checkpoint":
        return list(m.checkpoint_seeds)
    if kind == "per_bank":
        return [name for name, _ in m.banks]
    return profile_names(m.profiles)


def _row_job(m: Manifest, c: Comparison, kind: str, label: int | str) -> Bootstrap:
    return row_job(c.name, c.scheme, kind, label, [name for name, _ in m.banks], m.checkpoint_seeds)


def priced(m: Manifest) -> list[str]:
    """Every released policy (all are priced from their columns; a sensitivity point re-prices them)."""
    return [p.name for p in m.policies]


def sensitivity_comparisons(m: Manifest) -> list[str]:
    """The comparisons a sensitivity point records: every one but the crossed sensitivity's."""
    return [c.name for c in m.comparisons if c.scheme != CROSSED]


def recorded_rows(m: Manifest, c: Comparison) -> list[tuple[str, list[int] | list[str]]]:
    """The robustness row kinds ``c`` records with exactly the design's labels (a list of other
    labels is a failed check, not work)."""
    out = []
    for kind, rows in c.rows.items():
        if kind == "per_profile" and m.profiles is None:
            continue
        labels = row_labels(m, kind)
        if [row[kind.removeprefix("per_")] for row in rows] == labels:
            out.append((kind, labels))
    return out


def _pricing(m: Manifest, policy: str, price: float | None, thresholds: str) -> Pricing:
    return pricing(policy, price, thresholds, m.price)


def pricing_needs(m: Manifest, job: Pricing) -> list[Pricing]:
    """The pricings ``job`` reads: a matched policy follows its rate policy's mask."""
    p = {p.name: p for p in m.policies}[job.policy]
    return [Pricing(p.rate_of or "", job.price, job.thresholds)] if p.rule == "matched" else []


def schedule(m: Manifest) -> list[Job]:
    """Every job ``verify`` runs for manifest ``m``, each once, in the order it runs them."""
    jobs: list[Job] = []
    seen: set[Job] = set()
    by_name = {c.name: c for c in m.comparisons}

    def add(job: Job) -> None:
        if isinstance(job, Pricing):
            for need in pricing_needs(m, job):
                add(need)
        if job not in seen:
            seen.add(job)
            jobs.append(job)

    for p in m.policies:
        add(Pricing(p.name, None, FROZEN))
    for c in m.comparisons:
        if c.correction == ROMANO_WOLF:
            add(stepdown_job(m, c))
        add(Bootstrap(c.name, c.scheme, ALL, None, FROZEN, c.family_size))
        for kind, labels in recorded_rows(m, c):
            for label in labels:
                add(_row_job(m, c, kind, label))
        if c.break_even is not None:
            add(BreakEven(c.name))
    for g in m.gates:
        c = by_name[g.comparison]
        gate_rows = rows_resampled(g.kind)
        if gate_rows is not None and not (gate_rows == "per_profile" and m.profiles is None):
            for label in row_labels(m, gate_rows):
                add(_row_job(m, c, gate_rows, label))
    names, eligible = set(priced(m)), set(sensitivity_comparisons(m))
    for pt in m.sensitivity:
        for name in pt.costs:
            if name in names:
                add(_pricing(m, name, pt.price, pt.thresholds))
        for name in pt.differences:
            if name in eligible:
                c = by_name[name]
                for policy in (c.candidate, c.reference):
                    add(_pricing(m, policy, pt.price, pt.thresholds))
                add(sensitivity_job(name, c.scheme, c.family_size, _pricing(m, c.candidate, pt.price, pt.thresholds)))
    if m.matched_count is not None:
        add(MatchedCount(m.matched_count.candidate))
    if m.gain is not None:
        gain = m.gain
        for policy in (gain.candidate, gain.medium, gain.clairvoyant):
            add(Pricing(policy, None, FROZEN))
        add(gain_job(m))
        names = set(by_name)
        for row in gain.improvement:
            if row.comparison in names:
                add(Improvement(row.comparison))
        for curve in gain.profiles:
            if curve.comparison in names:
                add(StateProfile(curve.comparison, tuple(curve.levels)))
        for job in sweep_jobs(m):
            add(job)
    return jobs


def sweep_jobs(m: Manifest) -> list[Sweep]:
    """The recorded sweeps of the candidate, each on its recorded settings."""
    assert m.gain is not None
    g = m.gain
    return [Sweep(g.candidate, g.medium, s.grid, tuple((x.label, tuple(x.thresholds)) for x in s.settings), s.intervals)
            for s in g.sweeps]


def stepdown_job(m: Manifest, c: Comparison) -> Stepdown:
    """The stepdown of ``c``'s family: every Romano–Wolf comparison of its scheme, in order."""
    return Stepdown(c.scheme, tuple(x.name for x in m.comparisons if x.correction == ROMANO_WOLF and x.scheme == c.scheme))


def stepdown_units(m: Manifest, job: Stepdown) -> int:
    """The stepdown beside its members' bootstraps (which their own jobs count): ranking each
    member's replicates (``R·⌈log2 R⌉``) and, at each of at most ``m`` steps, the family minima
    of ``m`` members and their sort."""
    by_name = {c.name: c for c in m.comparisons}
    members = len(job.members)
    reps = max((by_name[name].reps for name in job.members if name in by_name), default=0)
    log = max(1, (reps - 1).bit_length())
    return members * reps * (log + 1) + members * (members * reps + reps * log)


def gain_job(m: Manifest) -> GainShares:
    assert m.gain is not None
    return GainShares(m.gain.candidate, m.gain.medium, m.gain.clairvoyant)


# --- what a job costs ------------------------------------------------------------------------------


def rows(m: Manifest) -> int:
    return m.checkpoints * sum(n for _, n in m.banks) * m.tasks


def _part_size(m: Manifest, part: Part) -> tuple[int, int, int]:
    """(states resampled, seeds resampled, values read) of a part of the differences."""
    states = [n for _, n in m.banks]
    seeds, tasks = m.checkpoints, m.tasks
    if part[0] == "bank":
        k = int(part[-1])
        return states[k], seeds, seeds * states[k] * tasks
    if part[0] == "checkpoint":
        return sum(states), 1, sum(states) * tasks
    if part[0] == "profile":
        width = list(m.profiles or ()).count(str(part[-1]))
        return sum(states), seeds, seeds * sum(states) * width
    return sum(states), seeds, seeds * sum(states) * tasks


def bootstrap_units(m: Manifest, scheme: str, part: Part, reps: int) -> int:
    """What the engine is handed: per replicate, every value it averages (a state mean per
    resampled state; in the crossed scheme a seed-by-state mean for each of the resampled seeds
    at each resampled state) and every seed index it draws; plus the values reduced to states
    once."""
    states, seeds, values = _part_size(m, part)
    per_replicate = seeds * states + seeds if scheme == CROSSED else states
    return reps * per_replicate + values


def cost(m: Manifest, job: Job) -> int:
    """Work units of ``job``."""
    by_name = {c.name: c for c in m.comparisons}
    if isinstance(job, Pricing):
        return rows(m)
    if isinstance(job, Stepdown):
        return stepdown_units(m, job)
    if isinstance(job, Bootstrap):
        return rows(m) + bootstrap_units(m, job.scheme, job.part, by_name[job.comparison].reps)
    if isinstance(job, BreakEven):
        c = by_name[job.comparison]
        return 2 * (rows(m) + bootstrap_units(m, c.scheme, ALL, c.reps))
    if isinstance(job, StateProfile):
        return 2 * rows(m) + len(job.levels) * sum(n for _, n in m.banks) + engine_units(m, job)
    if isinstance(job, (GainShares, Improvement)):
        return rows(m) * (3 if isinstance(job, GainShares) else 2) + engine_units(m, job)
    if isinstance(job, Sweep):
        return sweep_units(m, job)
    assert m.matched_count is not None
    return m.matched_count.draws * rows(m) + rows(m)


def engine_units(m: Manifest, job: Job) -> int:
    """The part of :func:`cost` that runs in the engine (what a test can count from the calls)."""
    by_name = {c.name: c for c in m.comparisons}
    if isinstance(job, Bootstrap):
        return bootstrap_units(m, job.scheme, job.part, by_name[job.comparison].reps)
    if isinstance(job, BreakEven):
        c = by_name[job.comparison]
        return 2 * bootstrap_units(m, c.scheme, ALL, c.reps)
    if isinstance(job, MatchedCount):
        assert m.matched_count is not None
        return m.matched_count.draws * rows(m)
    if isinstance(job, GainShares):
        assert m.gain is not None
        return 3 * bootstrap_units(m, m.gain.scheme, ALL, m.gain.reps)
    if isinstance(job, Improvement):
        c = by_name[job.comparison]
        states = sum(n for _, n in m.banks)
        return c.reps * states + states
    if isinstance(job, Stepdown):
        return stepdown_units(m, job)
    if isinstance(job, StateProfile):
        c = by_name[job.comparison]
        states = sum(n for _, n in m.banks)
        return len(job.levels) * (c.reps * states + states)
    if isinstance(job, Sweep):
        assert m.gain is not None
        return sweep_bootstraps(m, job) * bootstrap_units(m, m.gain.scheme, ALL, m.gain.reps)
    return 0


def sweep_bootstraps(m: Manifest, job: Sweep) -> int:
    """The bootstraps a sweep runs: with intervals, each setting's cost and escalation rate (and
    its regret and latency when AIQ gets an interval) and Fixed Medium's and Fixed Full's cost."""
    assert m.gain is not None
    if not job.intervals:
        return 0
    n = len(job.settings)
    return 2 + n * (4 if with_aiq_interval(n, m.gain.reps) else 2)


def sweep_units(m: Manifest, job: Sweep) -> int:
    """A sweep: per setting a replay and three priced columns over every row and its points;
    Fixed Medium's and Fixed Full's costs and, for a grid of audit-score quantiles, the quantiles
    (a few passes over the rows); the curve's metrics (per replicate with intervals); RouterBench's hull, ``C(n, 3)`` chords
    of :data:`AIQ_CHORD_UNITS` each, once and per replicate when AIQ gets an interval; and the
    engine's bootstraps (:func:`sweep_bootstraps`)."""
    assert m.gain is not None
    n, reps = len(job.settings), m.gain.reps
    curves = 1 + (reps if job.intervals else 0)
    hulls = 1 + (reps if job.intervals and with_aiq_interval(n, reps) else 0)
    return (8 * n * rows(m) + 4 * rows(m) + 8 * n * curves + AIQ_CHORD_UNITS * aiq_chords(n) * hulls
            + engine_units(m, job))


def sweep_memory(m: Manifest) -> int:
    """Bytes a sweep's replicates need: per setting up to four bootstraps' replicates, stacked again."""
    assert m.gain is not None
    return max((8 * m.gain.reps * len(s.settings) * 6 for s in m.gain.sweeps if s.intervals), default=0)


def work_units(m: Manifest, jobs: Iterable[Job] | None = None) -> int:
    """The work verify does for ``m`` (every job of its schedule)."""
    return sum(cost(m, job) for job in (schedule(m) if jobs is None else jobs))


def columns_read(m: Manifest) -> set[str]:
    """The value columns verify reads (keys apart)."""
    out = set(m.regrets.values())
    for p in m.policies:
        out |= {c for c in (p.cost, p.score, p.regret, p.latency, p.default_ms, p.escalated_ms) if c is not None}
    return out


def memory_bytes(m: Manifest) -> int:
    """Per-row memory verify needs at most: the columns it reads (8 bytes each, keys 40), the
    regret, latency and cost it keeps per policy at the primary price and the costs of one
    sensitivity point, each comparison's difference at the primary price, and a few working
    arrays; and a stepdown's replicates (sorted, and their ranks) of its whole family."""
    families = {stepdown_job(m, c) for c in m.comparisons if c.correction == ROMANO_WOLF}
    stepdown = max((24 * len(f.members) * c.reps + 8 * c.reps for f in families for c in m.comparisons
                    if c.name in f.members), default=0)
    sweeps = 0 if m.gain is None else sweep_memory(m)
    return rows(m) * (40 + 8 * (len(columns_read(m)) + 4 * len(m.policies) + len(m.comparisons) + 6)) + stepdown + sweeps


def check_budget(m: Manifest, jobs: Iterable[Job] | None = None) -> list[Job]:
    """The schedule of ``m``, refused (a :class:`ManifestError` naming what is over) when its work
    or memory is over the limits."""
    plan = schedule(m) if jobs is None else list(jobs)
    work = work_units(m, plan)
    if work > MAX_WORK_UNITS:
        raise ManifestError(f"comparisons: the release asks verify for {work:.3g} units of work (resampled indices and row "
                            f"passes), more than the verification budget of {MAX_WORK_UNITS:.0e} per release")
    memory = memory_bytes(m)
    if memory > MAX_MEMORY_BYTES:
        raise ManifestError(f"design: verifying a release of {rows(m)} rows and {len(m.policies)} policies needs about "
                            f"{memory / 2**30:.1f} GiB, more than the limit of {MAX_MEMORY_BYTES / 2**30:.0f} GiB")
    return plan


__all__ = ["MAX_MEMORY_BYTES", "MAX_WORK_UNITS", "check_budget", "columns_read", "cost", "engine_units", "memory_bytes",
           "priced", "recorded_rows", "row_labels", "schedule", "sensitivity_comparisons", "stepdown_job", "stepdown_units",
           "work_units"]
