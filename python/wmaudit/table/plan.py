"""``wmaudit plan`` for a table audit: the pool of planning states and the pseudo-audits' design.

The planning pool is each bank's ``planning_states`` (``[data]``): the development states just
before the validation states, which neither fit the routers nor choose thresholds. The frozen
development (routers, thresholds) scores them exactly as the audit stage scores audit rows, and
each pseudo-audit's design is the audit's (:func:`wmaudit.table.design.table_design`). Drawing,
analysing and summarizing the pseudo-audits is :mod:`wmaudit.pipeline.plan`'s, shared with the
simulator path.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit._files import sha256_file
from wmaudit.analysis.design import Design
from wmaudit.pipeline.audit_design import threshold_keys
from wmaudit.pipeline.plan import (
    FORMAT,
    PlanError,
    Pool,
    check_grid,
    development_record,
    plan_record,
    plan_text,
    pseudo_audit_rows,
    size_summary,
    wilson,
    with_reps,
)
from wmaudit.pipeline.plan import default_sizes as _default_sizes
from wmaudit.table.data import Table, read_table
from wmaudit.table.design import table_design
from wmaudit.table.run import DEVELOPMENT_COPY, development_splits, scored_columns, scored_frame
from wmaudit.table_protocol import TableProtocol


def planning_pool(protocol: TableProtocol, run_dir: Path) -> Pool:
    """The planning states of the development under ``run_dir``, scored by its frozen routers."""
    record = development_record(protocol, run_dir, "data.planning_states")
    develop = run_dir / "develop"
    if record.get("splits", {}).get("planning_states") != protocol.planning_states:
        raise PlanError(f"{run_dir}: its development held out {record.get('splits', {}).get('planning_states', 0)} "
                        f"planning states per bank, the protocol declares {protocol.planning_states}; develop again")
    table: Table = read_table(develop / DEVELOPMENT_COPY, protocol)
    _, plan, _ = development_splits(protocol, table)
    rows = table.rows_of(plan)
    return Pool(scored_columns(protocol, table, develop, rows), tuple((name, protocol.planning_states) for name, _ in
                                                                     table.banks), len(protocol.checkpoint_seeds),
                protocol.task_count)


def plan_inputs(protocol: TableProtocol, run_dir: Path) -> dict[str, str]:
    """The digests of what a table plan is drawn from: the protocol text and the development record."""
    return {"protocol_sha256": hashlib.sha256(protocol.path.read_bytes()).hexdigest(),
            "develop_sha256": sha256_file(run_dir / "develop" / "develop.json")}


def default_sizes(protocol: TableProtocol) -> list[int]:
    return _default_sizes(protocol.audit_states)


def pool_design(protocol: TableProtocol, pool: Pool,
                thresholds: dict[tuple[str, int, float], str]) -> Callable[[np.ndarray, int], Design]:
    """The design of a pseudo-audit: rows of ``pool`` (``n`` states per bank) with the sealed
    ``thresholds``, as the audit stage's rows would give it."""
    whole = table_design(protocol, scored_frame(dict(pool.columns)),
                         {"banks": [{"name": name, "states": n} for name, n in pool.banks]}, thresholds)

    def design_of(rows: np.ndarray, n: int) -> Design:
        return whole.take(rows, tuple((name, n) for name, _ in pool.banks))  # every per-row input is the row's own

    return design_of


def plan_table(protocol: TableProtocol, run_dir: Path, *, sizes: Sequence[int] | None = None, pseudo_audits: int = 200,
               seed: int | None = None, reps: int | None = None, draws: str = "conditional",
               progress: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """The plan (``wmaudit-plan/1``) of ``protocol`` from the development under ``run_dir``;
    ``reps`` replaces the declared bootstrap replicates."""
    protocol = with_reps(protocol, reps)
    grid = check_grid(protocol.audit_states, sizes, pseudo_audits)
    seed = protocol.bootstrap_seed if seed is None else seed
    pool = planning_pool(protocol, run_dir)
    design_of = pool_design(protocol, pool, threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text())))
    split = (f"per bank: the {protocol.planning_states} development states before the last {protocol.validation_states} "
             "(which choose thresholds); the states before those fit the routers")
    return plan_record(protocol, protocol.audit_states, pool, grid, pseudo_audits, seed, split,
                       plan_inputs(protocol, run_dir), design_of, progress, draws)


__all__ = ["FORMAT", "PlanError", "Pool", "default_sizes", "plan_inputs", "plan_table", "plan_text", "planning_pool",
           "pool_design", "pseudo_audit_rows", "size_summary", "wilson"]
