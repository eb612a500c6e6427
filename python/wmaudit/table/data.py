"""A table of logged outcomes, read, checked and put in the canonical row order.

The user's Parquet table holds one row per (bank, checkpoint pair, state, task): each model's
realized loss for the action it chose (and, optionally, the oracle's loss: then regret is the
loss above it; without it the loss itself stands for the regret — every comparison is a
difference of two policies on the same rows, so it does not move), each model's latency, and
each router's inputs or scores. :func:`read_table` refuses a missing or mistyped column, a null
or non-finite value, an unknown bank, checkpoint pair or task, and an incomplete or duplicated
design, naming the file, column and row; it returns the rows banks first (in declared order),
then checkpoint pair (declared order), state (in the order each first appears) and task.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit._files import open_regular_file
from wmaudit.errors import WmauditError
from wmaudit.table_protocol import TableProtocol

F64 = NDArray[np.float64]


class TableError(WmauditError, ValueError):
    """A table of logged outcomes that cannot be used; the message names the file and column."""


@dataclass(frozen=True, eq=False)
class Table:
    """Rows in canonical order. ``states`` holds each bank's state ids in order; ``values`` the
    per-row arrays: ``regret_medium``, ``regret_full``, ``medium_ms``, ``full_ms`` and every
    router input, score and latency column by its name; ``profiles`` each task's profile."""

    path: Path
    sha256: str
    banks: tuple[tuple[str, int], ...]
    states: dict[str, list[Any]]
    tasks: int
    checkpoints: tuple[int, ...]
    profiles: tuple[str, ...]
    values: dict[str, F64]

    @property
    def rows(self) -> int:
        return len(self.checkpoints) * sum(n for _, n in self.banks) * self.tasks

    def state_index(self) -> NDArray[np.int64]:
        """Each row's state position within its bank."""
        parts = []
        for _, states in self.banks:
            parts.append(np.tile(np.repeat(np.arange(states), self.tasks), len(self.checkpoints)))
        return np.concatenate(parts)

    def state_groups(self) -> NDArray[np.int64]:
        """Each row's state, distinct across banks: bank index × the largest bank's states + the
        state's position in its bank (what ``early_stopping = "states"`` groups by)."""
        width = max(n for _, n in self.banks)
        bank = np.concatenate([np.full(n * len(self.checkpoints) * self.tasks, k, dtype=np.int64)
                               for k, (_, n) in enumerate(self.banks)])
        return bank * width + self.state_index()

    def rows_of(self, bank_states: Sequence[slice]) -> NDArray[np.int64]:
        """Row positions of the states ``bank_states[b]`` of each bank (every checkpoint pair, every task)."""
        out, at = [], 0
        pairs = len(self.checkpoints)
        for (_, states), part in zip(self.banks, bank_states):
            block = states * self.tasks
            for r in range(pairs):
                start = at + r * block
                out.append(np.arange(start + part.start * self.tasks, start + part.stop * self.tasks, dtype=np.int64))
            at += pairs * block
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)

    def state_ids_sha256(self) -> str:
        """A digest of every bank's state ids, in order (what the seal records of the development)."""
        return hashlib.sha256(repr([(name, self.states[name]) for name, _ in self.banks]).encode()).hexdigest()


def _fail(path: Path, problem: str) -> TableError:
    return TableError(f"{path}: {problem}")


def needed_columns(protocol: TableProtocol) -> dict[str, str]:
    """Column name → role of every column the protocol reads (roles: the :data:`COLUMNS` keys,
    ``router`` for a router's inputs, scores and latency columns)."""
    c = protocol.columns
    out = {c[role]: role for role in ("state", "task", "checkpoint", "loss_medium", "loss_full", "medium_ms", "full_ms")}
    for r in protocol.routers:
        for name in (*r.features, *([r.score] if r.score else []), *([r.latency_ms] if isinstance(r.latency_ms, str) else [])):
            out[name] = "router"
    return out


def read_table(path: Path, protocol: TableProtocol) -> Table:
    """The table at ``path`` checked against ``protocol`` and in canonical order."""
    try:  # by handle, read once: polars given a path would expand glob characters in it
        with open_regular_file(path) as handle:
            data = handle.read()
    except FileNotFoundError:
        raise _fail(path, "no such table") from None
    except OSError as err:
        raise _fail(path, f"cannot read ({err.strerror or err})") from None
    try:
        frame = pl.read_parquet(io.BytesIO(data))
    except Exception as err:  # polars raises several types for unreadable files
        raise _fail(path, f"not a readable Parquet table ({type(err).__name__})") from None
    c = protocol.columns
    needed = needed_columns(protocol)
    for name, role in needed.items():
        if name not in frame.columns:
            hint = f"data.columns.{role} names it" if role != "router" else "a router names it"
            raise _fail(path, f"column {name!r} is missing ({hint})")
    for name in needed:
        nulls = frame[name].null_count()
        if nulls:
            raise _fail(path, f"column {name!r} has {nulls} null value(s)")
    banks = _banks(path, frame, protocol)
    checkpoint = _integers(path, frame, c["checkpoint"])
    task = _integers(path, frame, c["task"])
    unknown = sorted(set(checkpoint.tolist()) - set(protocol.checkpoint_seeds))
    if unknown:
        raise _fail(path, f"column {c['checkpoint']!r}: checkpoint pair {unknown[0]} is not declared (data.checkpoints)")
    if task.min() < 0 or task.max() >= protocol.task_count:
        bad = int(task[(task < 0) | (task >= protocol.task_count)][0])
        raise _fail(path, f"column {c['task']!r}: task {bad} is outside 0 .. {protocol.task_count - 1} (data.tasks)")
    numeric = {name: _floats(path, frame, name) for name, role in needed.items()
               if role not in ("state", "task", "checkpoint")}
    for name in (c["medium_ms"], c["full_ms"], *(r.latency_ms for r in protocol.routers if isinstance(r.latency_ms, str))):
        if np.any(numeric[name] < 0):
            raise _fail(path, f"column {name!r}: a latency must be >= 0 (row {int(np.flatnonzero(numeric[name] < 0)[0])})")
    order, bank_states = _canonical_order(path, frame, protocol, banks, checkpoint, task)
    values = {name: values[order] for name, values in numeric.items()}
    oracle = _floats(path, frame, c["loss_oracle"])[order] if c["loss_oracle"] in frame.columns else None
    values["regret_medium"] = values[c["loss_medium"]] - (oracle if oracle is not None else 0.0)
    values["regret_full"] = values[c["loss_full"]] - (oracle if oracle is not None else 0.0)
    values["medium_ms"], values["full_ms"] = values[c["medium_ms"]], values[c["full_ms"]]
    return Table(path, hashlib.sha256(data).hexdigest(), tuple((name, len(bank_states[name])) for name in protocol.banks), bank_states,
                 protocol.task_count, protocol.checkpoint_seeds, _profiles(path, frame, protocol, task), values)


def _banks(path: Path, frame: pl.DataFrame, protocol: TableProtocol) -> NDArray[Any]:
    column = protocol.columns["bank"]
    if column not in frame.columns:
        if len(protocol.banks) > 1:
            raise _fail(path, f"column {column!r} is missing: data.banks declares {len(protocol.banks)} banks")
        return np.full(frame.height, protocol.banks[0], dtype=object)
    values = frame[column].cast(pl.String, strict=False)
    if values.null_count():
        raise _fail(path, f"column {column!r} has null or non-text values")
    unknown = sorted(set(values.unique().to_list()) - set(protocol.banks))
    if unknown:
        raise _fail(path, f"column {column!r}: bank {unknown[0]!r} is not declared (data.banks)")
    return values.to_numpy()


def _integers(path: Path, frame: pl.DataFrame, name: str) -> NDArray[np.int64]:
    series = frame[name]
    if not series.dtype.is_integer():
        raise _fail(path, f"column {name!r} must hold integers, got {series.dtype}")
    return series.cast(pl.Int64).to_numpy()


def _floats(path: Path, frame: pl.DataFrame, name: str) -> F64:
    series = frame[name]
    if not (series.dtype.is_integer() or series.dtype.is_float()):
        raise _fail(path, f"column {name!r} must hold numbers, got {series.dtype}")
    values = series.cast(pl.Float64).to_numpy()
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise _fail(path, f"column {name!r}: row {int(bad[0])} is {float(values[bad[0]])} (every value must be finite)")
    return np.ascontiguousarray(values)


def _canonical_order(path: Path, frame: pl.DataFrame, protocol: TableProtocol, banks: NDArray[Any],
                     checkpoint: NDArray[np.int64], task: NDArray[np.int64]) -> tuple[NDArray[np.int64], dict[str, list[Any]]]:
    """The row permutation into canonical order, and each bank's state ids in first-seen order;
    refuses a design that is not complete or has a row twice."""
    state_column = protocol.columns["state"]
    states = frame[state_column]
    if not (states.dtype.is_integer() or states.dtype == pl.String):
        raise _fail(path, f"column {state_column!r} must hold integer or text state ids, got {states.dtype}")
    keys = pl.DataFrame({"bank": banks.astype(str), "checkpoint": checkpoint, "state": states, "task": task,
                         "row": np.arange(frame.height)})
    twice = keys.group_by(["bank", "checkpoint", "state", "task"]).len().filter(pl.col("len") > 1)
    if twice.height:
        row = twice.row(0, named=True)
        raise _fail(path, f"row for bank {row['bank']!r}, checkpoint {row['checkpoint']}, state {row['state']!r}, task "
                          f"{row['task']} appears {row['len']} times")
    bank_states: dict[str, list[Any]] = {}
    for name in protocol.banks:
        part = keys.filter(pl.col("bank") == name)
        bank_states[name] = part.sort("row")["state"].unique(maintain_order=True).to_list()
        need = len(bank_states[name]) * len(protocol.checkpoint_seeds) * protocol.task_count
        if part.height != need:
            raise _fail(path, f"bank {name!r} is incomplete: {part.height} rows where {len(bank_states[name])} states × "
                              f"{len(protocol.checkpoint_seeds)} checkpoint pairs × {protocol.task_count} tasks = {need} are "
                              "needed (every state needs every checkpoint pair and task)")
        if not bank_states[name]:
            raise _fail(path, f"bank {name!r} has no rows")
    rank = {name: {state: i for i, state in enumerate(ids)} for name, ids in bank_states.items()}
    bank_order = {name: k for k, name in enumerate(protocol.banks)}
    pair_order = {seed: k for k, seed in enumerate(protocol.checkpoint_seeds)}
    sort_keys = np.array([(bank_order[b], pair_order[int(r)], rank[b][s], int(t)) for b, r, s, t in
                          zip(banks.astype(str), checkpoint, states.to_list(), task)], dtype=np.int64).reshape(-1, 4)
    order = np.lexsort((sort_keys[:, 3], sort_keys[:, 2], sort_keys[:, 1], sort_keys[:, 0]))
    return order.astype(np.int64), bank_states


def _profiles(path: Path, frame: pl.DataFrame, protocol: TableProtocol, task: NDArray[np.int64]) -> tuple[str, ...]:
    """Each task's profile (one per task, from the optional profile column; ``all`` without it)."""
    column = protocol.columns["profile"]
    if column not in frame.columns:
        return ("all",) * protocol.task_count
    pairs = pl.DataFrame({"task": task, "profile": frame[column].cast(pl.String, strict=False)}).unique()
    if pairs["profile"].null_count():
        raise _fail(path, f"column {column!r} has null or non-text values")
    counts = pairs.group_by("task").len().filter(pl.col("len") > 1)
    if counts.height:
        raise _fail(path, f"column {column!r}: task {counts['task'][0]} has more than one profile")
    by_task = dict(zip(pairs["task"].to_list(), pairs["profile"].to_list()))
    return tuple(str(by_task.get(t, "all")) for t in range(protocol.task_count))


def check_tables(protocol: TableProtocol) -> list[str]:
    """``protocol check`` of a table audit: each of its tables that exists read and checked as
    the run will read it (a :class:`TableError` at the first problem); one line per table."""
    lines = []
    for field, path in (("data.development", protocol.development), ("data.audit", protocol.audit)):
        if not path.exists():
            lines.append(f"{field} {path.name}: not there yet (read by the run)")
            continue
        table = read_table(path, protocol)
        lines.append(f"{field} {path.name}: {table.rows:,} rows, "
                     + ", ".join(f"{name} {states} states" for name, states in table.banks))
    return lines


__all__ = ["Table", "TableError", "check_tables", "needed_columns", "read_table"]
