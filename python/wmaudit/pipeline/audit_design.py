"""The sealed audit's rows table as an analysis :class:`~wmaudit.analysis.design.Design`.

``audit/rows.parquet`` holds one row per bank, checkpoint pair, state and task in the
canonical order, with both capacities' realized regrets and each threshold router's float32
scores. The latency ledger gives each policy's default and escalated path per checkpoint pair
(:func:`wmaudit.routing.policies.paths`), and the sealed thresholds one string per policy,
checkpoint pair and declared price. Inference, the release writer and the p90 latency
sensitivity build their designs here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl

from wmaudit.analysis.design import Design, PolicyColumns
from wmaudit.protocol import Protocol
from wmaudit.routing.policies import KINDS, POLICIES, paths

#: Keys of the sealed threshold strings: (policy, checkpoint seed, price).
Thresholds = Mapping[tuple[str, int, float], str]


def compared_policies(protocol: Protocol) -> list[str]:
    """Every policy a comparison names, in table order."""
    return sorted({c.candidate for c in protocol.comparisons} | {c.reference for c in protocol.comparisons},
                  key=list(KINDS).index)


def threshold_keys(thresholds: Sequence[Mapping[str, Any]]) -> dict[tuple[str, int, float], str]:
    """``develop/thresholds.json`` entries by (policy, checkpoint seed, price)."""
    return {(t["policy"], int(t["checkpoint"]), float(t["price"])): t["threshold"] for t in thresholds}


def audit_design(protocol: Protocol, rows: pl.DataFrame, audit_record: Mapping[str, Any],
                 components: Mapping[str, Mapping[str, float]], thresholds: Thresholds,
                 policies: Sequence[str]) -> Design:
    """``policies`` (and their rate policy) on the audit rows, priced with latency
    ``components`` (per checkpoint seed: component medians, or their p90) and the sealed
    ``thresholds``."""
    banks = tuple((b["name"], int(b["states"])) for b in audit_record["banks"])
    tasks = int(rows["task"].to_numpy().max()) + 1
    seeds = tuple(protocol.checkpoint_seeds)
    checkpoint = rows["checkpoint"].to_numpy()

    def per_row(values: Mapping[int, float]) -> Any:
        return np.array([values[s] for s in seeds], dtype=np.float64)[checkpoint]

    columns = {}
    for name in dict.fromkeys([*policies, *(protocol.router_candidate for p in policies if POLICIES[p].rule == "matched")]):
        rule = POLICIES[name].rule
        path = {seed: paths(name, components[str(seed)]) for seed in seeds}
        score, texts = None, {}
        if rule == "threshold":
            score = rows[f"score.{name}"].to_numpy()
            texts = {price: tuple(thresholds[(name, seed, price)] for seed in seeds) for price in protocol.price_grid
                     if all((name, seed, price) in thresholds for seed in seeds)}
        columns[name] = PolicyColumns(name, rule, per_row({s: path[s].default_ms for s in seeds}),
                                      per_row({s: path[s].escalated_ms for s in seeds}), score, texts,
                                      protocol.router_candidate if rule == "matched" else None)
    profiles = tuple(rows["profile"].head(tasks).to_list())
    return Design(banks, seeds, tasks, rows["regret_medium"].to_numpy(), rows["regret_full"].to_numpy(), columns,
                  protocol.primary_price, profiles)


__all__ = ["Thresholds", "audit_design", "compared_policies", "threshold_keys"]
