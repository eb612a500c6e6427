"""Every statistic of an audit, computed once from its :class:`~wmaudit.analysis.design.Design`:
the one implementation inference records with, the release writer records with and ``verify``
checks against.

:class:`Analysis` prices policies through the decision ledger
(:func:`wmaudit.routing.policies.price_rows`; masks replayed from the sealed threshold strings),
forms each comparison's paired differences ``D[r, i, t]`` (candidate minus reference cost) per
bank, and runs every bootstrap, break-even price and the matched-count benchmark on an
:class:`~wmaudit.analysis.engines.Engine` (the Rust core, or the plain NumPy reference). Each
unit of work is a :data:`~wmaudit.analysis.jobs.Job` and runs once; given ``allowed`` (a work
schedule), any other job is refused, so a caller that budgeted the schedule runs exactly it.
Per-row arrays are kept for the primary price and for one other price at a time
(:meth:`Analysis.forget`).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from wmaudit import gates as gate_rules
from wmaudit.analysis.design import ROMANO_WOLF, Compared, Design, PolicyColumns, profile_names
from wmaudit.analysis.engines import Engine, Stepped, Summary
from wmaudit.analysis.gain import PROFILE_LEVELS, Gain, Resampling
from wmaudit.analysis.jobs import Stepdown as StepdownJob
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
    Sweep,
    pricing,
    row_job,
    sensitivity_job,
)
from wmaudit.errors import WmauditError
from wmaudit.routing.policies import PricedRows, price_rows

F64 = NDArray[np.float64]
T = TypeVar("T")
#: The robustness row kinds, in the order they are recorded.
ROW_KINDS = ("per_checkpoint", "per_bank", "per_profile")


class AnalysisError(WmauditError, ValueError):
    """A statistic the design cannot give (a missing threshold, a policy that is not priced)."""


def checkpoint_points(banks: list[F64]) -> list[float]:
    """Per checkpoint pair: the mean over banks of the task-then-state mean of ``D``."""
    return [float(np.mean([b[r].mean(axis=1).mean() for b in banks])) for r in range(banks[0].shape[0])]


def bank_points(banks: list[F64]) -> list[float]:
    """Per bank: the task-, state- then checkpoint-averaged mean of ``D``."""
    return [float(b.mean(axis=2).mean(axis=1).mean()) for b in banks]


class Analysis:
    def __init__(self, design: Design, engine: Engine, comparisons: Sequence[Compared],
                 allowed: Collection[Job] | None = None):
        self.design, self.engine = design, engine
        self.comparisons = {c.name: c for c in comparisons}
        self._allowed = None if allowed is None else set(allowed)
        #: Jobs in the order they ran (each once).
        self.executed: list[Job] = []
        self._results: dict[Job, Any] = {}
        self._prices: dict[Pricing, PricedRows] = {}
        #: ``D`` per comparison at the primary price (every one kept: gates and rows read them in
        #: turn), and the last one at another price.
        self._primary_differences: dict[str, list[F64]] = {}
        self._difference: tuple[tuple[str, float | None, str], list[F64]] | None = None

    def _once(self, job: Job, compute: Callable[[], T]) -> T:
        if job not in self._results:
            if self._allowed is not None and job not in self._allowed:
                raise AssertionError(f"unscheduled work: {job}")
            self.executed.append(job)
            self._results[job] = compute()
        return self._results[job]  # type: ignore[no-any-return]

    def pricing_job(self, policy: str, price: float | None, thresholds: str) -> Pricing:
        return pricing(policy, price, thresholds, self.design.price)

    # --- pricing -------------------------------------------------------------------------------

    def _policy(self, name: str) -> PolicyColumns:
        if name not in self.design.policies:
            raise AnalysisError(f"policy {name}: not among the design's priced policies")
        return self.design.policies[name]

    def thresholds(self, p: PolicyColumns, job: Pricing) -> tuple[str, ...]:
        price = self.design.price if job.price is None or job.thresholds == FROZEN else job.price
        if price not in p.thresholds:
            raise AnalysisError(f"policy {p.name}: no re-selected thresholds for price {price!r}")
        return p.thresholds[price]

    def mask(self, p: PolicyColumns, texts: Sequence[str]) -> NDArray[np.bool_]:
        """``score > float32(texts[r])`` on checkpoint pair ``r``'s rows."""
        assert p.score is not None
        mask = np.zeros(p.score.shape, dtype=np.bool_)
        for rows, text in zip(self.design.checkpoint_rows, texts):
            mask[rows] = self.engine.replay(np.ascontiguousarray(p.score[rows]), text)
        return mask

    def pricing(self, job: Pricing) -> PricedRows:
        """``job``'s policy priced over every row."""
        if job not in self._prices:
            self._prices[job] = self._once(job, lambda: self._price(self._policy(job.policy), job))
        return self._prices[job]

    def _price(self, p: PolicyColumns, job: Pricing) -> PricedRows:
        d = self.design
        mask: NDArray[np.bool_] | None = None
        rate: F64 | None = None
        if p.rule == "threshold":
            mask = self.mask(p, self.thresholds(p, job))
        elif p.rule == "matched":
            candidate = self.pricing(Pricing(p.rate_of or "", job.price, job.thresholds))
            assert candidate.mask is not None
            rate = np.array(d.checkpoint_means(candidate.mask))[d.checkpoint]
        price = d.price if job.price is None else job.price
        return price_rows(p.rule, d.regret_medium, d.regret_full, p.default_ms, p.escalated_ms, price, mask=mask, rate=rate)

    def cost(self, job: Pricing) -> F64:
        return self.pricing(job).cost

    def primary_pricing(self, policy: str) -> PricedRows:
        return self.pricing(Pricing(policy, None, FROZEN))

    def forget(self) -> None:
        """Drop the per-row arrays of every price but the primary one."""
        self._prices = {job: value for job, value in self._prices.items() if job.price is None}
        self._difference = None

    def digest(self, policy: str) -> dict[str, Any]:
        """A threshold router's mask digest and escalation count at the primary price."""
        mask = self.primary_pricing(policy).mask
        assert mask is not None
        return {"mask_sha256": self.engine.digest(mask), "escalations": int(mask.sum())}

    # --- differences and bootstraps --------------------------------------------------------------

    def differences(self, comparison: str, price: float | None = None, thresholds: str = FROZEN) -> list[F64]:
        """``D`` of ``comparison`` at ``price``, one ``(checkpoints, states, tasks)`` array per bank."""
        key = (comparison, price, thresholds)
        primary = self.pricing_job("", price, thresholds).price is None
        if primary and comparison in self._primary_differences:
            return self._primary_differences[comparison]
        if self._difference is None or self._difference[0] != key:
            c = self.comparisons[comparison]
            candidate, reference = (self.cost(self.pricing_job(name, price, thresholds)) for name in (c.candidate, c.reference))
            difference = self.design.bank_arrays(candidate - reference)
            if primary:
                self._primary_differences[comparison] = difference
                return difference
            self._difference = (key, difference)
        return self._difference[1]

    def _part(self, diff: list[F64], part: Part) -> list[F64]:
        if part[0] == "checkpoint":
            r = int(part[-1])
            return [b[r:r + 1] for b in diff]
        if part[0] == "bank":
            return [diff[int(part[-1])]]
        if part[0] == "profile":
            tasks = np.asarray(self.design.profiles) == part[-1]
            return [b[:, :, tasks] for b in diff]
        return diff

    def bootstrap(self, job: Bootstrap) -> Summary:
        c = self.comparisons[job.comparison]
        if self._stepped_down(c, job):
            return self._once(job, lambda: self.stepped(c, job.scheme).summary)

        def run() -> Summary:
            diff = self._part(self.differences(job.comparison, job.price, job.thresholds), job.part)
            return self.engine.bootstrap(job.scheme, diff, reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha,
                                         family_size=job.family_size)

        return self._once(job, run)

    def bootstrap_together(self, jobs: Sequence[Bootstrap]) -> None:
        """Run those of ``jobs`` at the primary price not run yet, each group sharing a resample
        (scheme, seed, replicates, interval, level) in one engine call: every result is what
        :meth:`bootstrap` gives it alone, at one draw of resamples per group."""
        groups: dict[tuple[Any, ...], list[Bootstrap]] = {}
        for job in dict.fromkeys(jobs):
            c = self.comparisons[job.comparison]
            if job in self._results or job.price is not None or self._stepped_down(c, job):
                continue
            if self._allowed is not None and job not in self._allowed:
                raise AssertionError(f"unscheduled work: {job}")
            groups.setdefault((job.scheme, c.seed, c.reps, tuple(c.interval), c.alpha), []).append(job)
        for (scheme, seed, reps, interval, alpha), members in groups.items():
            arrays = [self._part(self.differences(j.comparison, j.price, j.thresholds), j.part) for j in members]
            out = self.engine.bootstrap_shared(scheme, arrays, [j.family_size for j in members], reps=reps, seed=seed,
                                               interval=interval, alpha=alpha)
            for job, summary in zip(members, out):
                self.executed.append(job)
                self._results[job] = summary

    def primary_job(self, c: Compared) -> Bootstrap:
        return Bootstrap(c.name, c.scheme, ALL, None, FROZEN, c.family_size)

    def gate_jobs(self, c: Compared, kind: str) -> list[Bootstrap]:
        """The bootstraps :meth:`gate_statistics` of ``kind`` runs for ``c``."""
        needs = gate_rules.rows_resampled(kind)
        if needs is None or (needs == "per_profile" and self.design.profiles is None):
            return [self.primary_job(c)]
        d = self.design
        return [self.primary_job(c)] + [row_job(c.name, c.scheme, needs, label, [name for name, _ in d.banks],
                                                d.checkpoints) for label in self.row_labels(needs)]

    @staticmethod
    def _stepped_down(c: Compared, job: Bootstrap) -> bool:
        """Whether ``job`` is a Romano–Wolf member's family bootstrap (all rows, primary price)."""
        return c.correction == ROMANO_WOLF and job.part == ALL and job.price is None and job.family_size == c.family_size

    def family(self, c: Compared) -> tuple[str, ...]:
        """The Romano–Wolf family ``c`` belongs to: the members declared with ``c``'s scheme, in order."""
        members = tuple(name for name, m in self.comparisons.items() if m.correction == ROMANO_WOLF and m.scheme == c.scheme)
        if len(members) != c.family_size:
            raise AnalysisError(f"the Romano–Wolf family of {c.name} under {c.scheme} has {len(members)} member(s), its "
                                f"family_size says {c.family_size}")
        for field in ("seed", "reps", "interval", "alpha", "family_size"):
            values = {name: getattr(self.comparisons[name], field) for name in members}
            if len({repr(v) for v in values.values()}) > 1:  # one resample per replicate needs one seed and count
                raise AnalysisError(f"the Romano–Wolf family of {c.name} under {c.scheme} mixes {field}s: "
                                    + ", ".join(f"{name} {v!r}" for name, v in values.items()))
        return members

    def stepdown_job(self, c: Compared, scheme: str) -> StepdownJob:
        return StepdownJob(scheme, self.family(c))

    def stepped(self, c: Compared, scheme: str) -> Stepped:
        """``c`` after the stepdown of its family bootstrapped under ``scheme``."""
        job = self.stepdown_job(c, scheme)

        def run() -> dict[str, Stepped]:
            members = [self.comparisons[name] for name in job.members]
            differences = [self.differences(m.name) for m in members]
            out = self.engine.stepdown(scheme, differences, [m.hypothesis_bound for m in members], reps=c.reps, seed=c.seed,
                                       interval=c.interval, alpha=c.alpha)
            return dict(zip(job.members, out))

        return self._once(job, run)[c.name]

    def primary(self, c: Compared) -> Summary:
        return self.bootstrap(self.primary_job(c))

    def under(self, c: Compared, scheme: str) -> Summary:
        """``c`` bootstrapped under another ``scheme`` (the crossed sensitivity)."""
        return self.bootstrap(Bootstrap(c.name, scheme, ALL, None, FROZEN, c.family_size))

    def row_labels(self, kind: str) -> list[int] | list[str]:
        """The labels of a complete list of ``kind`` rows, in order."""
        if kind == "per_checkpoint":
            return list(self.design.checkpoints)
        if kind == "per_bank":
            return [name for name, _ in self.design.banks]
        return profile_names(self.design.profiles)

    def row_kinds(self) -> list[str]:
        return [kind for kind in ROW_KINDS if kind != "per_profile" or self.design.profiles is not None]

    def row(self, c: Compared, kind: str, label: int | str) -> dict[str, Any]:
        """One robustness row: its point and unadjusted interval."""
        d = self.design
        job = row_job(c.name, c.scheme, kind, label, [name for name, _ in d.banks], d.checkpoints)
        one = self.bootstrap(job)
        diff = self.differences(c.name)
        if kind == "per_checkpoint":
            point = checkpoint_points(diff)[int(job.part[-1])]
        elif kind == "per_bank":
            point = bank_points(diff)[int(job.part[-1])]
        else:
            point = float(np.mean([b.mean() for b in self._part(diff, job.part)]))
        return {kind.removeprefix("per_"): label, "point": point, "low": one.low, "high": one.high}

    def rows(self, c: Compared, kinds: Sequence[str] | None = None) -> dict[str, list[dict[str, Any]]]:
        """Robustness rows of ``c`` (every kind the design has, unless ``kinds`` names some)."""
        chosen = self.row_kinds() if kinds is None else kinds
        return {kind: [self.row(c, kind, label) for label in self.row_labels(kind)] for kind in chosen}

    def break_even(self, c: Compared) -> dict[str, Any]:
        """``λ*`` of ``c`` with the thresholds frozen at the primary price: ``D(λ) = ΔR + λ·ΔL``."""
        def run() -> dict[str, Any]:
            candidate, reference = self.primary_pricing(c.candidate), self.primary_pricing(c.reference)
            return self.engine.break_even(c.scheme, self.design.bank_arrays(candidate.regret - reference.regret),
                                          self.design.bank_arrays(candidate.latency - reference.latency),
                                          reps=c.reps, seed=c.seed, interval=c.interval)

        return self._once(BreakEven(c.name), run)

    def gate_statistics(self, c: Compared, kind: str) -> gate_rules.GateStatistics:
        """What gate ``kind`` reads of ``c``: computed from the same jobs as its robustness rows."""
        primary = self.primary(c)
        needs = gate_rules.rows_read(kind)
        if needs == "per_checkpoint":
            return gate_rules.GateStatistics(primary.point, primary.upper, checkpoint_points(self.differences(c.name)))
        if needs == "per_bank":
            rows = self.rows(c, ["per_bank"])["per_bank"]
            return gate_rules.GateStatistics(primary.point, primary.upper, bank_points=[r["point"] for r in rows],
                                             bank_lows=[r["low"] for r in rows])
        if needs == "per_profile":
            if self.design.profiles is None:
                raise AnalysisError(f"gate kind {kind}: needs the task profiles (design.profiles)")
            rows = self.rows(c, ["per_profile"])["per_profile"]
            return gate_rules.GateStatistics(primary.point, primary.upper, profile_points=[r["point"] for r in rows],
                                             profile_lows=[r["low"] for r in rows])
        return gate_rules.GateStatistics(primary.point, primary.upper)

    def state_effects(self, c: Compared) -> list[float]:
        """Per physical state (banks in order): the task- and checkpoint-averaged difference."""
        return [float(v) for v in np.concatenate([b.mean(axis=(0, 2)) for b in self.differences(c.name)])]

    # --- what the candidate recovers (descriptive) -------------------------------------------------

    def gain_shares(self, job: GainShares, resampling: Resampling) -> dict[str, Any]:
        """The candidate's shares of the Medium-to-clairvoyant and Medium-to-Full gaps at the
        primary price (:meth:`wmaudit.analysis.gain.Gain.gap_recovered`)."""
        def run() -> dict[str, Any]:
            g = Gain(self.design, self.engine, resampling, job.medium)
            return g.gap_recovered(self.primary_pricing(job.candidate).cost, self.primary_pricing(job.clairvoyant).cost)

        return self._once(job, run)

    def improvement(self, c: Compared) -> dict[str, Any]:
        """``c``'s paired probability of improvement over its per-state effects, under its scheme."""
        def run() -> dict[str, Any]:
            g = Gain(self.design, self.engine, Resampling(c.scheme, c.reps, c.seed, tuple(c.interval)))  # type: ignore[arg-type]
            return g.improvement(self.bank_state_effects(c))

        return self._once(Improvement(c.name), run)

    def state_profile(self, c: Compared, levels: Sequence[float] = PROFILE_LEVELS) -> dict[str, Any]:
        """``c``'s per-state effect CDF at the quantile ``levels`` of its per-state effects, with
        its pointwise band, under its scheme (:meth:`wmaudit.analysis.gain.Gain.state_profile`)."""
        def run() -> dict[str, Any]:
            g = Gain(self.design, self.engine, Resampling(c.scheme, c.reps, c.seed, tuple(c.interval)))  # type: ignore[arg-type]
            return g.state_profile(self.bank_state_effects(c), levels)

        return self._once(StateProfile(c.name, tuple(levels)), run)

    def sweep(self, job: Sweep, resampling: Resampling) -> dict[str, Any]:
        """The candidate's curve on ``job``'s settings and its sweep metrics
        (:meth:`wmaudit.analysis.gain.Gain.sweep`)."""
        def run() -> dict[str, Any]:
            g = Gain(self.design, self.engine, resampling, job.medium)
            return g.sweep(job.candidate, self.mask, job.grid, intervals=job.intervals, settings=job.settings)

        return self._once(job, run)

    def bank_state_effects(self, c: Compared) -> list[F64]:
        """Per bank, each state's task- and checkpoint-averaged difference (:meth:`state_effects`)."""
        return [b.mean(axis=(0, 2)) for b in self.differences(c.name)]

    # --- prices and the benchmark ----------------------------------------------------------------

    def sensitivity_point(self, price: float, thresholds: str, policies: Sequence[str],
                          comparisons: Sequence[str]) -> dict[str, Any]:
        """At ``price`` (thresholds frozen at the primary price, or re-selected at ``price``): the
        mean cost of each of ``policies`` and each of ``comparisons``' point and unadjusted
        interval. The per-row arrays of this price are dropped afterwards."""
        costs = {name: float(self.cost(self.pricing_job(name, price, thresholds)).mean()) for name in policies}
        differences = {}
        for name in comparisons:
            c = self.comparisons[name]
            s = self.bootstrap(sensitivity_job(name, c.scheme, c.family_size, self.pricing_job(c.candidate, price, thresholds)))
            differences[name] = {"point": s.point, "low": s.low, "high": s.high}
        self.forget()
        return {"costs": costs, "differences": differences}

    def matched_count(self, candidate: str, policy: str, draws: int, seed: int) -> dict[str, Any]:
        """The matched-count benchmark of ``candidate`` with ``policy``'s two paths at the primary
        price: random routings escalating exactly the candidate's count per checkpoint pair."""
        def run() -> dict[str, Any]:
            d, paths = self.design, self._policy(policy)
            medium = d.regret_medium + d.price * paths.default_ms
            full = d.regret_full + d.price * paths.escalated_ms
            priced = self.primary_pricing(candidate)
            assert priced.mask is not None
            parts = d.checkpoint_rows
            counts = [int(priced.mask[rows].sum()) for rows in parts]
            cost = float(np.mean(d.checkpoint_means(priced.cost)))
            mean, tail = self.engine.matched_count([medium[rows] for rows in parts], [full[rows] for rows in parts], counts,
                                                   cost, draws, seed)
            return {"counts": counts, "candidate_cost": cost, "random_mean": mean, "p_bench": tail}

        return self._once(MatchedCount(candidate), run)


__all__ = ["Analysis", "AnalysisError", "ROW_KINDS", "bank_points", "checkpoint_points"]
