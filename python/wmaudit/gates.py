"""Gates: the declared pass/fail rules over a comparison's statistics, evaluated in one place.

Inference records verdicts with :func:`verdict`, the release writer and ``wmaudit verify`` with
:func:`passes`, and the report re-derives them from the recorded statistics with the same
functions, so the three can only agree. Point and upper-bound bounds are strict (a statistic
equal to the bound fails); an "interval above" gate fails only when a whole interval lies
strictly above the bound (its low end above it).

A protocol marks each gate required (part of its decision rule) or not (a separately reported
criterion); the decision passes when every required gate passes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from wmaudit.errors import ArgumentError

#: Gate kind → the criterion it states, as the report words it.
KINDS: dict[str, str] = {
    "upper_below": "one-sided upper bound below",
    "point_below": "point estimate below",
    "every_checkpoint_point_below": "every checkpoint-pair point below",
    "every_bank_point_below": "every bank point below",
    "no_bank_interval_above": "no bank's unadjusted 95% interval entirely above",
    "every_profile_point_below": "every task-profile point below",
    "no_profile_interval_above": "no task-profile unadjusted 95% interval entirely above",
}
GATE_KINDS: tuple[str, ...] = tuple(KINDS)
#: What each kind reads beyond the aggregate point and upper bound.
NEEDS = {"every_checkpoint_point_below": "checkpoint", "every_bank_point_below": "bank", "no_bank_interval_above": "bank",
         "every_profile_point_below": "profile", "no_profile_interval_above": "profile"}
#: The robustness rows each gate reads: bootstrapped per bank or profile, points per checkpoint pair.
ROW_KINDS = {"checkpoint": "per_checkpoint", "bank": "per_bank", "profile": "per_profile"}


def rows_read(kind: str) -> str | None:
    """The kind of robustness rows gate ``kind`` reads (``per_checkpoint``, ``per_bank`` or
    ``per_profile``), or None when it reads only the comparison's point and upper bound."""
    return ROW_KINDS.get(NEEDS.get(kind, ""))


def rows_resampled(kind: str) -> str | None:
    """:func:`rows_read` when those rows are bootstraps of their own (banks and profiles; a
    checkpoint pair's point is read without one)."""
    rows = rows_read(kind)
    return rows if rows in ("per_bank", "per_profile") else None


@dataclass(frozen=True)
class GateStatistics:
    """What a gate reads of one comparison: its point and one-sided upper bound, the point of
    every fixed checkpoint pair, and the point and interval low end of every bank and task
    profile."""

    point: float
    upper: float
    checkpoint_points: Sequence[float] = ()
    bank_points: Sequence[float] = ()
    bank_lows: Sequence[float] = ()
    profile_points: Sequence[float] = ()
    profile_lows: Sequence[float] = ()


def recorded_statistics(comparison: Mapping[str, Any]) -> GateStatistics:
    """What a gate reads of a comparison as ``wmaudit-results/1`` records it."""
    c = comparison

    def column(key: str, field: str) -> list[float]:
        return [float(row[field]) for row in c.get(key, ()) if row.get(field) is not None]

    return GateStatistics(float(c["point"]), float(c["upper"]), column("per_checkpoint", "point"),
                          column("per_bank", "point"), column("per_bank", "low"),
                          column("per_profile", "point"), column("per_profile", "low"))


def passes(kind: str, bound: float, s: GateStatistics) -> bool:
    """Whether one comparison meets the gate ``kind`` at ``bound``."""
    rule = {
        "point_below": lambda: s.point < bound,
        "upper_below": lambda: s.upper < bound,
        "every_checkpoint_point_below": lambda: all(p < bound for p in s.checkpoint_points),
        "every_bank_point_below": lambda: all(p < bound for p in s.bank_points),
        "no_bank_interval_above": lambda: all(low <= bound for low in s.bank_lows),
        "every_profile_point_below": lambda: all(p < bound for p in s.profile_points),
        "no_profile_interval_above": lambda: all(low <= bound for low in s.profile_lows),
    }.get(kind)
    if rule is None:
        raise ArgumentError(f"kind: {kind!r} is not one of {', '.join(GATE_KINDS)}")
    return rule()


def verdict(kind: str, bound: float, statistics: Iterable[GateStatistics]) -> str:
    """``"pass"`` when every listed comparison meets the gate, else ``"fail"``."""
    return "pass" if all(passes(kind, bound, s) for s in statistics) else "fail"


__all__ = ["GATE_KINDS", "KINDS", "NEEDS", "ROW_KINDS", "GateStatistics", "passes", "recorded_statistics", "rows_read",
           "rows_resampled", "verdict"]
