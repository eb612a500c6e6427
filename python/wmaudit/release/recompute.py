"""Every number a release records, computed from its rows table: the one implementation the
writer records with and ``verify`` checks against.

:class:`Released` reads a validated manifest and its rows. Policies priced from their columns
go through the decision ledger (:func:`wmaudit.routing.policies.price_rows`); ``/1``-style
policies keep their given cost column. Comparisons, their robustness rows and break-even prices,
the price-sensitivity points, the matched-count benchmark and the gates are recomputed with an
:class:`~wmaudit.release.engines.Engine` (the Rust core, or the plain NumPy reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit import gates as gate_rules
from wmaudit.release import compute
from wmaudit.release.engines import Engine, Summary
from wmaudit.release.manifest import Comparison, Manifest, ManifestError, Policy
from wmaudit.routing.policies import PricedRows, price_rows

F64 = NDArray[np.float64]


class Released:
    def __init__(self, manifest: Manifest, rows: pl.DataFrame, engine: Engine):
        self.m, self.rows, self.engine = manifest, rows, engine
        self.by_name = {p.name: p for p in manifest.policies}

    # --- columns -------------------------------------------------------------------------------

    def column(self, name: str, dtype: type = np.float64) -> NDArray[Any]:
        return compute.value_column(self.rows, name, dtype)

    @cached_property
    def checkpoint(self) -> NDArray[np.int64]:
        return self.rows["checkpoint"].to_numpy()

    def _replay(self, scores: NDArray[np.float32], thresholds: str | Sequence[str]) -> NDArray[np.bool_]:
        if isinstance(thresholds, str):
            return self.engine.replay(scores, thresholds)
        mask = np.zeros(scores.shape, dtype=np.bool_)
        for r, text in enumerate(thresholds):
            rows = self.checkpoint == r
            mask[rows] = self.engine.replay(np.ascontiguousarray(scores[rows]), text)
        return mask

    def thresholds(self, p: Policy, price: float, reselected: bool) -> str | Sequence[str]:
        assert p.threshold is not None
        if not reselected or self.m.price is None or price == self.m.price:
            return p.threshold
        if price not in p.thresholds_by_price:
            raise ManifestError(f"policy {p.name}: no re-selected thresholds for price {price!r}")
        return p.thresholds_by_price[price]

    def mask(self, p: Policy, price: float, reselected: bool = False) -> NDArray[np.bool_]:
        assert p.score is not None
        return self._replay(self.column(p.score, np.float32), self.thresholds(p, price, reselected))

    def priced(self, p: Policy, price: float, reselected: bool = False) -> PricedRows:
        """A policy priced from its columns at ``price`` (masks at the primary thresholds unless
        ``reselected``)."""
        assert p.rule is not None and p.default_ms is not None and p.escalated_ms is not None and self.m.regrets is not None
        lm, lf = self.column(self.m.regrets["medium"]), self.column(self.m.regrets["full"])
        mask, rate = None, None
        if p.rule == "threshold":
            mask = self.mask(p, price, reselected)
        elif p.rule == "matched":
            candidate = self.priced(self.by_name[p.rate_of or ""], price, reselected).mask
            assert candidate is not None
            means = np.array([candidate[self.checkpoint == r].mean() for r in range(self.m.checkpoints)])
            rate = means[self.checkpoint]
        return price_rows(p.rule, lm, lf, self.column(p.default_ms), self.column(p.escalated_ms), price, mask=mask, rate=rate)

    def cost(self, p: Policy, price: float | None = None, reselected: bool = False) -> F64:
        """Per-row cost of ``p`` (at the primary price when ``price`` is None)."""
        at = self.m.price if price is None else price
        if p.rule is not None:
            assert at is not None
            return self.priced(p, at, reselected).cost
        if price is not None and price != self.m.price:
            raise ManifestError(f"policy {p.name}: a given cost column cannot be re-priced at {price!r}")
        if p.thresholded:
            assert p.score is not None and p.threshold is not None and p.escalated is not None and p.default is not None
            mask = self._replay(self.column(p.score, np.float32), p.threshold)
            return np.where(mask, self.column(p.escalated), self.column(p.default))
        return self.column(p.cost)

    def priced_columns(self) -> dict[str, F64]:
        """The columns a writer adds: every priced policy's regret, latency and cost at the
        primary price, and a ``/1``-style router's routed cost."""
        out: dict[str, F64] = {}
        for p in self.m.policies:
            if p.rule is not None:
                assert self.m.price is not None and p.regret and p.latency
                priced = self.priced(p, self.m.price)
                out |= {p.regret: priced.regret, p.latency: priced.latency, p.cost: priced.cost}
            elif p.thresholded:
                out[p.cost] = self.cost(p)
        return out

    # --- statistics ----------------------------------------------------------------------------

    def banks(self, candidate: F64, reference: F64) -> list[F64]:
        return compute.difference_banks(candidate, reference, self.m.banks, self.m.checkpoints, self.m.tasks)

    def bootstrap(self, c: Comparison, banks: list[F64], family_size: int | None = None) -> Summary:
        return self.engine.bootstrap(c.scheme, banks, reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha,
                                     family_size=c.family_size if family_size is None else family_size)

    @cached_property
    def primary_costs(self) -> dict[str, F64]:
        return {p.name: self.cost(p) for p in self.m.policies}

    def robustness_rows(self, c: Comparison, diff: list[F64]) -> dict[str, list[dict[str, Any]]]:
        """Per checkpoint, bank and task profile: point and unadjusted interval (the rows
        inference reports, computed by the same functions)."""
        settings = {"reps": c.reps, "seed": c.seed, "interval": c.interval}
        points = compute.checkpoint_points(diff)
        out: dict[str, list[dict[str, Any]]] = {"per_checkpoint": []}
        for r, point in enumerate(points):
            one = self.bootstrap(c, [b[r:r + 1] for b in diff], 1)
            out["per_checkpoint"].append({"checkpoint": r, "point": point, "low": one.low, "high": one.high})
        out["per_bank"] = [{"bank": name, **row} for (name, _), row in
                           zip(self.m.banks, compute.bank_intervals(diff, engine=self.engine, **settings))]  # type: ignore[arg-type]
        if self.m.profiles is not None:
            out["per_profile"] = compute.profile_intervals(c.scheme, diff, self.m.profiles, engine=self.engine, **settings)  # type: ignore[arg-type]
        return out

    def break_even(self, c: Comparison) -> dict[str, Any]:
        candidate, reference = self.by_name[c.candidate], self.by_name[c.reference]
        if candidate.rule is None or reference.rule is None or self.m.price is None:
            raise ManifestError(f"comparison {c.name}: a break-even price needs both policies priced from columns")
        a, b = self.priced(candidate, self.m.price), self.priced(reference, self.m.price)
        return self.engine.break_even(c.scheme, self.banks(a.regret, b.regret), self.banks(a.latency, b.latency),
                                      reps=c.reps, seed=c.seed, interval=c.interval)

    def comparison(self, c: Comparison, rows: bool, break_even: bool) -> dict[str, Any]:
        costs = self.primary_costs
        diff = self.banks(costs[c.candidate], costs[c.reference])
        result = self.bootstrap(c, diff)
        out: dict[str, Any] = {"scheme": result.scheme,
                               "recorded": {"point": result.point, "low": result.low, "high": result.high, "upper": result.upper}}
        if rows:
            out["rows"] = self.robustness_rows(c, diff)
        if break_even:
            out["break_even"] = self.break_even(c)
        return out

    def gate_statistics(self, c: Comparison, kind: str) -> gate_rules.GateStatistics:
        costs = self.primary_costs
        diff = self.banks(costs[c.candidate], costs[c.reference])
        return compute.gate_statistics(kind, self.bootstrap(c, diff), diff, scheme=c.scheme, profiles=self.m.profiles,  # type: ignore[arg-type]
                                       engine=self.engine, reps=c.reps, seed=c.seed, interval=c.interval)

    def sensitivity(self) -> list[dict[str, Any]]:
        out = []
        for pt in self.m.sensitivity:
            reselected = pt.thresholds == "reselected"
            costs = {p.name: self.cost(p, pt.price, reselected) for p in self.m.policies if p.rule is not None}
            differences = {}
            for c in self.m.comparisons:
                if c.name in pt.differences or not pt.differences:
                    if c.candidate in costs and c.reference in costs and c.scheme != "crossed-seed-state":
                        s = self.bootstrap(c, self.banks(costs[c.candidate], costs[c.reference]), 1)
                        differences[c.name] = {"point": s.point, "low": s.low, "high": s.high}
            out.append({"costs": {n: float(v.mean()) for n, v in costs.items()}, "differences": differences})
        return out

    def matched_count(self) -> dict[str, Any]:
        mc = self.m.matched_count
        assert mc is not None and self.m.price is not None
        policy, candidate = self.by_name[mc.policy], self.by_name[mc.candidate]
        if policy.rule is None or candidate.rule is None or self.m.regrets is None:
            raise ManifestError("matched_count: needs the candidate and the random policy priced from columns")
        lam = self.m.price
        medium = self.column(self.m.regrets["medium"]) + lam * self.column(policy.default_ms or "")
        full = self.column(self.m.regrets["full"]) + lam * self.column(policy.escalated_ms or "")
        cand = self.priced(candidate, lam)
        assert cand.mask is not None
        rows = [self.checkpoint == r for r in range(self.m.checkpoints)]
        counts = [int(cand.mask[r].sum()) for r in rows]
        cand_cost = float(np.mean([float(cand.cost[r].mean()) for r in rows]))
        mean, tail = self.engine.matched_count([medium[r] for r in rows], [full[r] for r in rows], counts, cand_cost,
                                               mc.draws, mc.seed)
        return {"counts": counts, "candidate_cost": cand_cost, "random_mean": mean, "p_bench": tail}

    def policies(self) -> dict[str, dict[str, Any]]:
        """Each router's mask digest and escalation count at the primary price."""
        out = {}
        for p in self.m.policies:
            if p.thresholded:
                mask = self.mask(p, self.m.price or 0.0) if p.rule is not None else self._replay(
                    self.column(p.score or "", np.float32), p.threshold or "")
                out[p.name] = {"mask_sha256": self.engine.digest(mask), "escalations": int(mask.sum())}
        return out

    def record(self, extras: dict[str, tuple[bool, bool]] | None = None) -> dict[str, Any]:
        """Every number the manifest records, recomputed. ``extras`` says, per comparison, whether
        to compute its robustness rows and its break-even price (default: what it records)."""
        by_name = {c.name: c for c in self.m.comparisons}
        if extras is None:
            extras = {c.name: (bool(c.rows), c.break_even is not None) for c in self.m.comparisons}
        verdicts = {}
        for g in self.m.gates:
            ok = gate_rules.passes(g.kind, g.bound, self.gate_statistics(by_name[g.comparison], g.kind))
            verdicts[g.name] = "pass" if ok else "fail"
        return {
            "policies": self.policies(),
            "comparisons": {c.name: self.comparison(c, *extras[c.name]) for c in self.m.comparisons},
            "gates": verdicts,
            "sensitivity": self.sensitivity(),
            "matched_count": self.matched_count() if self.m.matched_count is not None else None,
        }
