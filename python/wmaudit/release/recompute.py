"""Every number a release records, computed from its rows table: the one implementation the
writer records with and ``verify`` checks against.

:class:`Released` runs the jobs of the release's work schedule (:mod:`wmaudit.release.work`)
and refuses any other, so what runs is what the budget counted. Policies priced from their
columns go through the decision ledger (:func:`wmaudit.routing.policies.price_rows`);
``/1``-style policies keep their given cost column. Bootstraps, break-even prices and the
matched-count benchmark run on an :class:`~wmaudit.release.engines.Engine` (the Rust core, or
the plain NumPy reference). Per-row arrays are kept for the primary price and for one
sensitivity point at a time (:meth:`Released.forget`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cached_property
from typing import Any, TypeVar

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit import gates as gate_rules
from wmaudit.release import compute, work
from wmaudit.release.engines import Engine, Summary
from wmaudit.release.manifest import Comparison, Manifest, Policy, Sensitivity
from wmaudit.release.untrusted import ManifestError
from wmaudit.release.work import ALL, FROZEN, RESELECTED, Bootstrap, BreakEven, Job, MatchedCount, Pricing
from wmaudit.routing.policies import PricedRows, price_rows
from wmaudit.stats.bootstrap import CLUSTERED

F64 = NDArray[np.float64]
T = TypeVar("T")


class Released:
    def __init__(self, manifest: Manifest, rows: pl.DataFrame, engine: Engine, plan: Sequence[Job] | None = None):
        self.m, self.rows, self.engine = manifest, rows, engine
        self.by_name = {p.name: p for p in manifest.policies}
        self.comparisons = {c.name: c for c in manifest.comparisons}
        self.plan = list(work.schedule(manifest) if plan is None else plan)
        self._scheduled = set(self.plan)
        #: Jobs in the order they ran (each once).
        self.executed: list[Job] = []
        self._results: dict[Job, Any] = {}
        self._prices: dict[Pricing, PricedRows | F64] = {}
        self._difference: tuple[tuple[str, float | None, str], list[F64]] | None = None

    def _once(self, job: Job, compute_it: Callable[[], T]) -> T:
        if job not in self._results:
            if job not in self._scheduled:
                raise AssertionError(f"unscheduled work: {job}")
            self.executed.append(job)
            self._results[job] = compute_it()
        return self._results[job]  # type: ignore[no-any-return]

    # --- columns -------------------------------------------------------------------------------

    def column(self, name: str, dtype: type = np.float64) -> NDArray[Any]:
        return compute.value_column(self.rows, name, dtype)

    @cached_property
    def checkpoint(self) -> NDArray[np.int64]:
        return self.rows["checkpoint"].to_numpy()

    @cached_property
    def checkpoint_rows(self) -> list[NDArray[np.int64]]:
        """Each checkpoint's row positions, from the canonical order (no pass over the column)."""
        out: list[list[NDArray[np.int64]]] = [[] for _ in range(self.m.checkpoints)]
        at = 0
        for _, states in self.m.banks:
            block = states * self.m.tasks
            for r in range(self.m.checkpoints):
                out[r].append(np.arange(at + r * block, at + (r + 1) * block, dtype=np.int64))
            at += self.m.checkpoints * block
        return [np.concatenate(parts) for parts in out]

    def _replay(self, scores: NDArray[np.float32], thresholds: str | Sequence[str]) -> NDArray[np.bool_]:
        if isinstance(thresholds, str):
            return self.engine.replay(scores, thresholds)
        mask = np.zeros(scores.shape, dtype=np.bool_)
        for rows, text in zip(self.checkpoint_rows, thresholds):
            mask[rows] = self.engine.replay(np.ascontiguousarray(scores[rows]), text)
        return mask

    def thresholds(self, p: Policy, job: Pricing) -> str | Sequence[str]:
        assert p.threshold is not None
        if job.price is None or job.thresholds == FROZEN:
            return p.threshold
        if job.price not in p.thresholds_by_price:
            raise ManifestError(f"policy {p.name}: no re-selected thresholds for price {job.price!r}")
        return p.thresholds_by_price[job.price]

    # --- pricing -------------------------------------------------------------------------------

    def _at(self, job: Pricing) -> float:
        price = self.m.price if job.price is None else job.price
        if price is None:
            raise ManifestError(f"policy {job.policy}: the release records no primary price")
        return price

    def pricing(self, job: Pricing) -> PricedRows | F64:
        """``job``'s policy over every row: its priced rows, or (``/1`` style) its cost column."""
        if job in self._prices:
            return self._prices[job]
        p = self.by_name[job.policy]
        value = self._once(job, lambda: self._price(p, job))
        self._prices[job] = value
        return value

    def _price(self, p: Policy, job: Pricing) -> PricedRows | F64:
        if p.rule is None:
            if job.price is not None:
                raise ManifestError(f"policy {p.name}: a given cost column cannot be re-priced at {job.price!r}")
            if not p.thresholded:
                return self.column(p.cost)
            assert p.score is not None and p.threshold is not None and p.escalated is not None and p.default is not None
            routed = self._replay(self.column(p.score, np.float32), p.threshold)
            return np.where(routed, self.column(p.escalated), self.column(p.default))
        assert p.default_ms is not None and p.escalated_ms is not None
        if self.m.regrets is None:
            raise ManifestError("regrets: the release names no regret columns")
        lm, lf = self.column(self.m.regrets["medium"]), self.column(self.m.regrets["full"])
        mask: NDArray[np.bool_] | None = None
        rate: F64 | None = None
        if p.rule == "threshold":
            assert p.score is not None
            mask = self._replay(self.column(p.score, np.float32), self.thresholds(p, job))
        elif p.rule == "matched":
            candidate = self.pricing(Pricing(p.rate_of or "", job.price, job.thresholds))
            assert isinstance(candidate, PricedRows) and candidate.mask is not None
            means = np.array([candidate.mask[rows].mean() for rows in self.checkpoint_rows])
            rate = means[self.checkpoint]
        return price_rows(p.rule, lm, lf, self.column(p.default_ms), self.column(p.escalated_ms), self._at(job),
                          mask=mask, rate=rate)

    def cost(self, job: Pricing) -> F64:
        value = self.pricing(job)
        return value.cost if isinstance(value, PricedRows) else value

    def forget(self) -> None:
        """Drop the per-row arrays of every price but the primary one (after a sensitivity point)."""
        self._prices = {job: value for job, value in self._prices.items() if job.price is None}
        self._difference = None

    def policy_digests(self) -> dict[str, dict[str, Any]]:
        """Each router's mask digest and escalation count at the primary price."""
        out = {}
        for p in self.m.policies:
            if p.thresholded:
                if p.rule is not None:
                    value = self.pricing(Pricing(p.name, None, FROZEN))
                    assert isinstance(value, PricedRows) and value.mask is not None
                    mask = value.mask
                else:
                    mask = self._replay(self.column(p.score or "", np.float32), p.threshold or "")
                out[p.name] = {"mask_sha256": self.engine.digest(mask), "escalations": int(mask.sum())}
        return out

    # --- differences and bootstraps ----------------------------------------------------------------

    def differences(self, comparison: str, price: float | None = None, thresholds: str = FROZEN) -> list[F64]:
        """``D`` of ``comparison`` at ``price``, one ``(checkpoints, states, tasks)`` array per bank."""
        key = (comparison, price, thresholds)
        if self._difference is None or self._difference[0] != key:
            c = self.comparisons[comparison]
            candidate, reference = (self.cost(work.pricing(self.m, name, price, thresholds))
                                    for name in (c.candidate, c.reference))
            self._difference = (key, compute.difference_banks(candidate, reference, self.m.banks, self.m.checkpoints,
                                                              self.m.tasks))
        return self._difference[1]

    def _part(self, diff: list[F64], part: tuple[str, ...] | tuple[str, int] | tuple[str, str]) -> list[F64]:
        if part[0] == "checkpoint":
            r = int(part[1])
            return [b[r:r + 1] for b in diff]
        if part[0] == "bank":
            return [diff[int(part[1])]]
        if part[0] == "profile":
            tasks = np.asarray(self.m.profiles) == part[1]
            return [b[:, :, tasks] for b in diff]
        return diff

    def bootstrap(self, job: Bootstrap) -> Summary:
        c = self.comparisons[job.comparison]

        def run() -> Summary:
            diff = self._part(self.differences(job.comparison, job.price, job.thresholds), job.part)
            return self.engine.bootstrap(job.scheme, diff, reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha,
                                         family_size=job.family_size)

        return self._once(job, run)

    def primary(self, c: Comparison) -> Summary:
        return self.bootstrap(Bootstrap(c.name, c.scheme, ALL, None, FROZEN, c.family_size))

    def row(self, c: Comparison, kind: str, label: int | str) -> dict[str, Any]:
        """One robustness row: its point and its unadjusted interval (the point is read off the
        differences, so that a bank's state-clustered point and the scheme's agree with infer)."""
        diff = self.differences(c.name)
        part = work.row_part(kind, label, self.m)
        one = self.bootstrap(Bootstrap(c.name, work.row_scheme(kind, c.scheme), part, None, FROZEN, 1))
        if kind == "per_checkpoint":
            point = compute.checkpoint_points(diff)[int(label)]
        elif kind == "per_bank":
            point = compute.bank_points(diff)[int(part[1])]
        else:
            point = float(np.mean([b.mean() for b in self._part(diff, part)]))
        return {work.ROW_KINDS[kind]: label, "point": point, "low": one.low, "high": one.high}

    def robustness_rows(self, c: Comparison) -> dict[str, list[dict[str, Any]]]:
        """The recorded kinds of robustness rows that have the design's labels, recomputed."""
        return {kind: [self.row(c, kind, label) for label in labels] for kind, labels in work.recorded_rows(self.m, c)}

    def break_even(self, c: Comparison) -> dict[str, Any]:
        def run() -> dict[str, Any]:
            candidate, reference = (self.pricing(Pricing(name, None, FROZEN)) for name in (c.candidate, c.reference))
            if not (isinstance(candidate, PricedRows) and isinstance(reference, PricedRows)):
                raise ManifestError(f"comparison {c.name}: a break-even price needs both policies priced from columns")
            shape = (self.m.banks, self.m.checkpoints, self.m.tasks)
            return self.engine.break_even(c.scheme, compute.difference_banks(candidate.regret, reference.regret, *shape),
                                          compute.difference_banks(candidate.latency, reference.latency, *shape),
                                          reps=c.reps, seed=c.seed, interval=c.interval)

        return self._once(BreakEven(c.name), run)

    def gate_statistics(self, c: Comparison, kind: str) -> gate_rules.GateStatistics:
        """What gate ``kind`` reads of ``c``: computed from the same jobs as the recorded rows."""
        primary = self.primary(c)
        needs = gate_rules.NEEDS.get(kind)
        if needs == "checkpoint":
            return gate_rules.GateStatistics(primary.point, primary.upper, compute.checkpoint_points(self.differences(c.name)))
        if needs == "bank":
            rows = [self.row(c, "per_bank", label) for label in work.row_labels(self.m, "per_bank")]
            return gate_rules.GateStatistics(primary.point, primary.upper, bank_points=[r["point"] for r in rows],
                                             bank_lows=[r["low"] for r in rows])
        if needs == "profile":
            if self.m.profiles is None:
                raise ValueError(f"gate kind {kind}: needs the task profiles (design.profiles)")
            rows = [self.row(c, "per_profile", label) for label in work.row_labels(self.m, "per_profile")]
            return gate_rules.GateStatistics(primary.point, primary.upper, profile_points=[r["point"] for r in rows],
                                             profile_lows=[r["low"] for r in rows])
        return gate_rules.GateStatistics(primary.point, primary.upper)

    def sensitivity_point(self, pt: Sensitivity) -> dict[str, Any]:
        """The recorded costs and differences of one sensitivity point that can be recomputed:
        priced policies, and comparisons of :func:`wmaudit.release.work.sensitivity_comparisons`."""
        names, eligible = set(work.priced(self.m)), set(work.sensitivity_comparisons(self.m))
        costs = {name: float(self.cost(work.pricing(self.m, name, pt.price, pt.thresholds)).mean())
                 for name in pt.costs if name in names}
        differences = {}
        for name in pt.differences:
            if name in eligible:
                c = self.comparisons[name]
                at = work.pricing(self.m, c.candidate, pt.price, pt.thresholds)
                s = self.bootstrap(Bootstrap(name, c.scheme, ALL, at.price, at.thresholds,
                                             c.family_size if at.price is None else 1))
                differences[name] = {"point": s.point, "low": s.low, "high": s.high}
        self.forget()
        return {"costs": costs, "differences": differences}

    def matched_count(self) -> dict[str, Any]:
        mc = self.m.matched_count
        assert mc is not None

        def run() -> dict[str, Any]:
            policy = self.by_name[mc.policy]
            if policy.rule is None or self.by_name[mc.candidate].rule is None or self.m.regrets is None or self.m.price is None:
                raise ManifestError("matched_count: needs the candidate and the random policy priced from columns")
            lam = self.m.price
            medium = self.column(self.m.regrets["medium"]) + lam * self.column(policy.default_ms or "")
            full = self.column(self.m.regrets["full"]) + lam * self.column(policy.escalated_ms or "")
            candidate = self.pricing(Pricing(mc.candidate, None, FROZEN))
            assert isinstance(candidate, PricedRows) and candidate.mask is not None
            parts = self.checkpoint_rows
            counts = [int(candidate.mask[rows].sum()) for rows in parts]
            cost = float(np.mean([float(candidate.cost[rows].mean()) for rows in parts]))
            mean, tail = self.engine.matched_count([medium[rows] for rows in parts], [full[rows] for rows in parts], counts,
                                                   cost, mc.draws, mc.seed)
            return {"counts": counts, "candidate_cost": cost, "random_mean": mean, "p_bench": tail}

        return self._once(MatchedCount(mc.candidate), run)

    # --- the writer's side -------------------------------------------------------------------------

    def priced_columns(self) -> dict[str, F64]:
        """The columns a writer adds: every priced policy's regret, latency and cost at the
        primary price, and a ``/1``-style router's routed cost."""
        out: dict[str, F64] = {}
        for p in self.m.policies:
            if p.rule is not None:
                value = self.pricing(Pricing(p.name, None, FROZEN))
                assert isinstance(value, PricedRows) and p.regret and p.latency
                out |= {p.regret: value.regret, p.latency: value.latency, p.cost: value.cost}
            elif p.thresholded:
                out[p.cost] = self.cost(Pricing(p.name, None, FROZEN))
        return out

    def record(self) -> dict[str, Any]:
        """Every number the manifest records, recomputed (the writer fills its draft with these)."""
        comparisons = {}
        for c in self.m.comparisons:
            s = self.primary(c)
            entry: dict[str, Any] = {"scheme": s.scheme,
                                     "recorded": {"point": s.point, "low": s.low, "high": s.high, "upper": s.upper}}
            if c.rows:
                entry["rows"] = self.robustness_rows(c)
            if c.break_even is not None:
                entry["break_even"] = self.break_even(c)
            comparisons[c.name] = entry
        verdicts = {g.name: "pass" if gate_rules.passes(g.kind, g.bound, self.gate_statistics(self.comparisons[g.comparison],
                                                                                               g.kind)) else "fail"
                    for g in self.m.gates}
        return {
            "policies": self.policy_digests(),
            "comparisons": comparisons,
            "gates": verdicts,
            "sensitivity": [self.sensitivity_point(pt) for pt in self.m.sensitivity],
            "matched_count": self.matched_count() if self.m.matched_count is not None else None,
        }


__all__ = ["CLUSTERED", "RESELECTED", "Released"]
