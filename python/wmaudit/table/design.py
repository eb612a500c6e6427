"""A table audit's rows as an analysis :class:`~wmaudit.analysis.design.Design`, and the columns
its release carries.

Each policy's two paths come from the rows' own latencies: Fixed Medium, Fixed Full, matched
random routing and the clairvoyant bound take Medium's (``c_M``) or Full's (``c_F``); an input
router pays its own latency ``r`` before either (``r + c_M``, ``r + c_F``); a sequential router
runs on Medium's answer (``c_M + r``, and ``c_F`` more when it escalates). Latencies may differ
row by row (a long query costs more), which is why they are columns.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit.analysis.design import Design, PolicyColumns
from wmaudit.table_protocol import TableProtocol, TableRouter

F64 = NDArray[np.float64]


def router_latency(router: TableRouter, rows: pl.DataFrame) -> F64:
    """A router's latency per row (ms): its declared number, or its column."""
    column = f"router_ms.{router.name}"
    if column in rows.columns:
        return rows[column].to_numpy()
    return np.full(rows.height, float(router.latency_ms))


def policy_paths(protocol: TableProtocol, policy: str, rows: pl.DataFrame) -> tuple[F64, F64]:
    """(default, escalated) latency per row of ``policy``."""
    c_m, c_f = rows["medium_ms"].to_numpy(), rows["full_ms"].to_numpy()
    if policy not in protocol.router:
        return c_m, c_f
    r = router_latency(protocol.router[policy], rows)
    if protocol.router[policy].kind == "input":
        return r + c_m, r + c_f
    sequential = c_m + r
    return sequential, sequential + c_f


def table_design(protocol: TableProtocol, rows: pl.DataFrame, audit_record: Mapping[str, Any],
                 thresholds: Mapping[tuple[str, int, float], str]) -> Design:
    """Every policy of ``protocol`` on the audit rows (``audit/rows.parquet``: canonical order,
    regrets, latencies and float32 scores), with the sealed ``thresholds``."""
    banks = tuple((b["name"], int(b["states"])) for b in audit_record["banks"])
    seeds = tuple(protocol.checkpoint_seeds)
    columns = {}
    for name in protocol.policy_names:
        default, escalated = policy_paths(protocol, name, rows)
        rule = protocol.rule(name)
        score, texts = None, {}
        if rule == "threshold":
            score = rows[f"score.{name}"].to_numpy()
            texts = {price: tuple(thresholds[(name, seed, price)] for seed in seeds) for price in protocol.price_grid}
        columns[name] = PolicyColumns(name, rule, default, escalated, score, texts,
                                      protocol.router_candidate if rule == "matched" else None)
    profiles = tuple(rows["profile"].head(protocol.task_count).to_list())
    return Design(banks, seeds, protocol.task_count, rows["regret_medium"].to_numpy(), rows["regret_full"].to_numpy(),
                  columns, protocol.primary_price, profiles)


def latency_totals(protocol: TableProtocol, design: Design) -> dict[str, dict[str, float]]:
    """Per checkpoint seed, the mean latencies the results' ledger shows: ``c_M``, ``c_F``, the
    candidate router's default path (``sequential``) and what escalating adds (``escalation``),
    and ``κ`` = their sum less ``c_F`` (what the candidate pays beyond running Full alone)."""
    out = {}
    candidate = design.policies[protocol.router_candidate]
    fixed = design.policies["fixed-medium"]
    for seed, rows in zip(design.checkpoints, design.checkpoint_rows):
        c_m, c_f = float(fixed.default_ms[rows].mean()), float(fixed.escalated_ms[rows].mean())
        default = float(candidate.default_ms[rows].mean())
        escalation = float((candidate.escalated_ms[rows] - candidate.default_ms[rows]).mean())
        out[str(seed)] = {"medium": c_m, "full": c_f, "sequential": default, "escalation": escalation,
                          "kappa": default + escalation - c_f}
    return out


__all__ = ["latency_totals", "policy_paths", "router_latency", "table_design"]
