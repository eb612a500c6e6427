"""What a release's statistics are computed from: the rows table, routed costs, per-bank
difference arrays and the statistics a gate reads. The writer records these numbers and
``verify`` recomputes them, both through this module, the shared rules (scheme dispatch in
:func:`wmaudit.stats.bootstrap`, mask replay in :func:`wmaudit.stats.replay_per_checkpoint`,
gates in :mod:`wmaudit.gates`) and the Rust core; inference uses the same functions."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit.gates import NEEDS, GateStatistics
from wmaudit.release.manifest import KEY_COLUMNS, ManifestError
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


def gate_statistics(kind: str, result: Any, banks: list[NDArray[np.float64]], *, scheme: str, reps: int, seed: int,
                    interval: tuple[float, float], profiles: Sequence[str] | None = None,
                    engine: Engine = CORE) -> GateStatistics:
    """What gate ``kind`` reads of a comparison (its ``point`` and ``upper``, and computing only
    the rows the kind needs, with the comparison's own replicates, seed and interval)."""
    needs, settings = NEEDS.get(kind), {"reps": reps, "seed": seed, "interval": interval, "engine": engine}
    if needs == "checkpoint":
        return GateStatistics(result.point, result.upper, checkpoint_points(banks))
    if needs == "bank":
        rows = bank_intervals(banks, **settings)  # type: ignore[arg-type]
        return GateStatistics(result.point, result.upper, bank_points=[r["point"] for r in rows],
                              bank_lows=[r["low"] for r in rows])
    if needs == "profile":
        if profiles is None:
            raise ValueError(f"gate kind {kind}: needs the task profiles (design.profiles)")
        rows = profile_intervals(scheme, banks, profiles, **settings)  # type: ignore[arg-type]
        return GateStatistics(result.point, result.upper, profile_points=[r["point"] for r in rows],
                              profile_lows=[r["low"] for r in rows])
    return GateStatistics(result.point, result.upper)
