"""The sealed audit's rows table, read as arrays, and every policy priced on it.

:class:`AuditRows` is ``audit/rows.parquet`` (one row per bank, checkpoint, state and task, in
the release's canonical order) with per-row views by checkpoint. :class:`PricedPolicies` is
every policy's per-row escalation, regret, latency and cost at one price: masks replay from
the sealed threshold strings, costs come from the decision ledger
(:mod:`wmaudit.routing.policies`). Inference and the release both price through it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit.protocol import Protocol
from wmaudit.release import compute
from wmaudit.routing.policies import POLICIES, paths, price_rows
from wmaudit.stats import replay_per_checkpoint

F64 = NDArray[np.float64]


class AuditRows:
    """The audit rows with per-row views by checkpoint."""

    def __init__(self, protocol: Protocol, rows: pl.DataFrame, banks: list[tuple[str, int]], tasks: int):
        self.protocol, self.rows, self.banks, self.tasks = protocol, rows, banks, tasks
        self.checkpoint = rows["checkpoint"].to_numpy()
        self.lm = rows["regret_medium"].to_numpy()
        self.lf = rows["regret_full"].to_numpy()
        self.seeds = protocol.checkpoint_seeds

    @classmethod
    def read(cls, protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, object]) -> AuditRows:
        banks = [(b["name"], int(b["states"])) for b in audit_record["banks"]]  # type: ignore[attr-defined]
        return cls(protocol, rows, banks, int(rows["task"].to_numpy().max()) + 1)

    def score(self, policy: str) -> NDArray[np.float32]:
        return self.rows[f"score.{policy}"].to_numpy()

    def per_checkpoint(self, values: Mapping[int, float]) -> F64:
        """Broadcast a per-checkpoint value (by seed) to rows."""
        table = np.array([values[s] for s in self.seeds], dtype=np.float64)
        return table[self.checkpoint]

    def path_columns(self, policy: str, price: float, components: Mapping[str, Mapping[str, float]]) -> tuple[F64, F64, F64, F64]:
        """Per row: the default and escalated priced costs and their latencies (ms) of ``policy``."""
        p = {seed: paths(policy, components[str(seed)]) for seed in self.seeds}
        default_ms = self.per_checkpoint({s: p[s].default_ms for s in self.seeds})
        escalated_ms = self.per_checkpoint({s: p[s].escalated_ms for s in self.seeds})
        return self.lm + price * default_ms, self.lf + price * escalated_ms, default_ms, escalated_ms

    def diff_banks(self, candidate: F64, reference: F64) -> list[F64]:
        return compute.difference_banks(candidate, reference, self.banks, len(self.seeds), self.tasks)

    def checkpoint_means(self, values: NDArray[np.float64] | NDArray[np.bool_]) -> list[float]:
        """The mean of ``values`` over each checkpoint pair's rows, in seed order."""
        return [float(values[self.checkpoint == r].mean()) for r in range(len(self.seeds))]


class PricedPolicies:
    """Every policy's per-row escalation, regret, latency and cost at one price
    (:func:`wmaudit.routing.policies.price_rows`)."""

    def __init__(self, audit: AuditRows, price: float, thresholds: Mapping[tuple[str, int, float], str],
                 components: Mapping[str, Mapping[str, float]], policies: Sequence[str], candidate: str):
        self.price = price
        self.cost: dict[str, F64] = {}
        self.latency: dict[str, F64] = {}
        self.mask: dict[str, NDArray[np.bool_]] = {}
        self.regret: dict[str, F64] = {}
        self.rate: dict[str, float | None] = {}
        self.default_ms: dict[str, F64] = {}
        self.escalated_ms: dict[str, F64] = {}
        for policy in [candidate] + [p for p in policies if p != candidate]:  # matched random needs the candidate's mask
            _, _, default_ms, escalated_ms = audit.path_columns(policy, price, components)
            self.default_ms[policy], self.escalated_ms[policy] = default_ms, escalated_ms
            rule = POLICIES[policy].rule
            mask, rate = None, None
            if rule == "threshold":
                per_checkpoint = [thresholds[(policy, seed, price)] for seed in audit.seeds]
                mask = replay_per_checkpoint(audit.score(policy), per_checkpoint, audit.checkpoint)
            elif rule == "matched":
                # random input routing at the candidate's realized escalation rate within each checkpoint pair
                rate = audit.per_checkpoint(dict(zip(audit.seeds, audit.checkpoint_means(self.mask[candidate]))))
            priced = price_rows(rule, audit.lm, audit.lf, default_ms, escalated_ms, price, mask=mask, rate=rate)
            if priced.mask is not None:
                self.mask[policy] = priced.mask
            self.regret[policy], self.latency[policy], self.cost[policy] = priced.regret, priced.latency, priced.cost
            self.rate[policy] = float(priced.mask.mean()) if rule == "threshold" and priced.mask is not None else None
            if rule == "matched":
                self.rate[policy] = float(self.mask[candidate].mean())
