"""What a release's statistics are computed from: the rows table, escalation masks, routed
costs, per-bank difference arrays, bootstraps and gates. The writer records these numbers
and ``verify`` recomputes them, both through this module and the Rust core."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit.release.manifest import KEY_COLUMNS, Comparison, Gate, ManifestError
from wmaudit.stats import bootstrap_clustered, bootstrap_crossed, bootstrap_stratified, replay_thresholds
from wmaudit.stats.bootstrap import BootstrapResult


def expected_keys(banks: Sequence[tuple[str, int]], checkpoints: int, tasks: int) -> pl.DataFrame:
    """The canonical row order: bank (manifest order), checkpoint, state, task."""
    frames = []
    for name, states in banks:
        r, i, t = np.meshgrid(np.arange(checkpoints), np.arange(states), np.arange(tasks), indexing="ij")
        frames.append(
            pl.DataFrame({"bank": [name] * r.size, "checkpoint": r.ravel(), "state": i.ravel(), "task": t.ravel()})
        )
    return pl.concat(frames).with_columns(pl.col("checkpoint", "state", "task").cast(pl.Int64))


def check_keys(rows: pl.DataFrame, banks: Sequence[tuple[str, int]], checkpoints: int, tasks: int) -> None:
    missing = [k for k in KEY_COLUMNS if k not in rows.columns]
    if missing:
        raise ManifestError(f"rows: missing key column {missing[0]!r}")
    want = expected_keys(banks, checkpoints, tasks)
    if rows.height != want.height:
        raise ManifestError(f"rows: has {rows.height} rows, the design needs {want.height}")
    got = rows.select(pl.col("bank").cast(pl.String), *(pl.col(c).cast(pl.Int64, strict=False) for c in KEY_COLUMNS[1:]))
    if not got.equals(want):
        raise ManifestError("rows: key columns are not the complete design in canonical order (bank, checkpoint, state, task)")


def value_column(rows: pl.DataFrame, name: str, dtype: type) -> NDArray:
    if name not in rows.columns:
        raise ManifestError(f"rows: missing column {name!r}")
    values = rows[name].to_numpy()
    if values.dtype != np.dtype(dtype):
        raise ManifestError(f"rows: column {name!r} must be {np.dtype(dtype).name}, got {values.dtype}")
    if not np.all(np.isfinite(values)):
        raise ManifestError(f"rows: column {name!r} contains NaN or infinite values")
    return values


def escalation_mask(
    scores: NDArray[np.float32], threshold: str | Sequence[str], checkpoint: NDArray[np.int64] | None = None
) -> NDArray[np.bool_]:
    """``score > float32(threshold)``; a per-checkpoint list applies entry ``r`` to the rows whose
    ``checkpoint`` is ``r``."""
    if isinstance(threshold, str):
        return replay_thresholds(scores, threshold)
    if checkpoint is None:
        raise ValueError("escalation_mask: per-checkpoint thresholds need the checkpoint column")
    mask = np.zeros(scores.shape, dtype=np.bool_)
    for r, text in enumerate(threshold):
        rows = checkpoint == r
        mask[rows] = replay_thresholds(np.ascontiguousarray(scores[rows]), text)
    return mask


def routed_cost(mask: NDArray[np.bool_], escalated: NDArray[np.float64], default: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-row cost of a threshold router: the escalated path where it escalates."""
    return np.where(mask, escalated, default)


def difference_banks(
    candidate: NDArray[np.float64], reference: NDArray[np.float64], banks: Sequence[tuple[str, int]], checkpoints: int, tasks: int
) -> list[NDArray[np.float64]]:
    """``D[r, i, t]`` = candidate minus reference cost, one ``(checkpoints, states, tasks)`` array per bank."""
    diff = candidate - reference
    out, at = [], 0
    for _, states in banks:
        size = checkpoints * states * tasks
        out.append(diff[at : at + size].reshape(checkpoints, states, tasks))
        at += size
    return out


def run_comparison(c: Comparison, banks: list[NDArray[np.float64]]) -> BootstrapResult:
    if c.scheme == "state-clustered":
        if len(banks) != 1:
            raise ManifestError(f"comparison {c.name}: the state-clustered scheme takes one bank, the design has {len(banks)}")
        return bootstrap_clustered(
            banks[0], reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha, family_size=c.family_size
        )
    scheme = bootstrap_stratified if c.scheme == "bank-stratified" else bootstrap_crossed
    return scheme(banks, reps=c.reps, seed=c.seed, interval=c.interval, alpha=c.alpha, family_size=c.family_size)


def checkpoint_points(banks: list[NDArray[np.float64]]) -> list[float]:
    """Per checkpoint: the mean over banks of the task-then-state mean of ``D``."""
    return [float(np.mean([b[r].mean(axis=1).mean() for b in banks])) for r in range(banks[0].shape[0])]


def gate_passes(gate: Gate, result: BootstrapResult, banks: list[NDArray[np.float64]]) -> bool:
    if gate.kind == "point_below":
        return result.point < gate.bound
    if gate.kind == "upper_below":
        return result.upper < gate.bound
    return all(p < gate.bound for p in checkpoint_points(banks))
