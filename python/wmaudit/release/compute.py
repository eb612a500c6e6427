"""What a release's statistics are computed from: the rows table's canonical key order, value
columns, per-bank difference arrays, and the checkpoint, bank and profile points and intervals.
The writer records these numbers and ``verify`` recomputes them through this module
(:mod:`wmaudit.release.recompute`); inference uses the same functions."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit.release.untrusted import ManifestError
from wmaudit.release.engines import CORE, Engine
from wmaudit.stats.bootstrap import CLUSTERED


def expected_keys(banks: Sequence[tuple[str, int]], checkpoints: int, tasks: int) -> pl.DataFrame:
    """The canonical row order: bank (manifest order), checkpoint, state, task."""
    frames = []
    for name, states in banks:
        r, i, t = np.meshgrid(np.arange(checkpoints), np.arange(states), np.arange(tasks), indexing="ij")
        frames.append(
            pl.DataFrame({"bank": [name] * r.size, "checkpoint": r.ravel(), "state": i.ravel(), "task": t.ravel()})
        )
    return pl.concat(frames).with_columns(pl.col("checkpoint", "state", "task").cast(pl.Int64))


def value_column(rows: pl.DataFrame, name: str, dtype: type) -> NDArray:
    if name not in rows.columns:
        raise ManifestError(f"rows: missing column {name!r}")
    values = rows[name].to_numpy()
    if values.dtype != np.dtype(dtype):
        raise ManifestError(f"rows: column {name!r} must be {np.dtype(dtype).name}, got {values.dtype}")
    if not np.all(np.isfinite(values)):
        raise ManifestError(f"rows: column {name!r} contains NaN or infinite values")
    return values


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


def checkpoint_points(banks: list[NDArray[np.float64]]) -> list[float]:
    """Per checkpoint: the mean over banks of the task-then-state mean of ``D``."""
    return [float(np.mean([b[r].mean(axis=1).mean() for b in banks])) for r in range(banks[0].shape[0])]


def bank_points(banks: list[NDArray[np.float64]]) -> list[float]:
    """Per bank: the task-, state- then checkpoint-averaged mean of ``D``."""
    return [float(b.mean(axis=2).mean(axis=1).mean()) for b in banks]


def bank_intervals(banks: list[NDArray[np.float64]], *, reps: int, seed: int, interval: tuple[float, float],
                   engine: Engine = CORE) -> list[dict[str, float]]:
    """Per bank: its point and unadjusted percentile interval, states resampled within the bank."""
    out = []
    for point, bank in zip(bank_points(banks), banks):
        one = engine.bootstrap(CLUSTERED, [bank], reps=reps, seed=seed, interval=interval)
        out.append({"point": point, "low": one.low, "high": one.high})
    return out


def profile_intervals(scheme: str, banks: list[NDArray[np.float64]], profiles: Sequence[str], *, reps: int, seed: int,
                      interval: tuple[float, float], engine: Engine = CORE) -> list[dict[str, Any]]:
    """Per task profile (in first-seen order): the point over its tasks and its unadjusted
    percentile interval under ``scheme``."""
    names = np.asarray(profiles)
    out = []
    for profile in dict.fromkeys(names.tolist()):
        tasks = names == profile
        one = engine.bootstrap(scheme, [b[:, :, tasks] for b in banks], reps=reps, seed=seed, interval=interval)
        out.append({"profile": profile, "point": float(np.mean([b[:, :, tasks].mean() for b in banks])),
                    "low": one.low, "high": one.high})
    return out
