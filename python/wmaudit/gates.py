"""Gates: the declared pass/fail rules over a comparison's statistics, evaluated in one place.

Inference records verdicts with :func:`verdict`, the release writer and ``wmaudit verify`` with
:func:`passes`, and the report re-derives them from the recorded statistics with the same
functions, so the three can only agree. Every bound is strict: a statistic equal to the bound
fails.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

#: Gate kind → the criterion it states, as the report words it.
KINDS: dict[str, str] = {
    "upper_below": "one-sided upper bound below",
    "point_below": "point estimate below",
    "every_checkpoint_point_below": "every checkpoint-pair point below",
}
GATE_KINDS: tuple[str, ...] = tuple(KINDS)


@dataclass(frozen=True)
class GateStatistics:
    """What a gate reads of one comparison: its point, its one-sided upper bound and the point
    of every fixed checkpoint pair."""

    point: float
    upper: float
    checkpoint_points: Sequence[float] = ()


def passes(kind: str, bound: float, statistics: GateStatistics) -> bool:
    """Whether one comparison meets the gate ``kind`` at ``bound``."""
    if kind == "point_below":
        return statistics.point < bound
    if kind == "upper_below":
        return statistics.upper < bound
    if kind == "every_checkpoint_point_below":
        return all(p < bound for p in statistics.checkpoint_points)
    raise ValueError(f"kind: {kind!r} is not one of {', '.join(GATE_KINDS)}")


def verdict(kind: str, bound: float, statistics: Iterable[GateStatistics]) -> str:
    """``"pass"`` when every listed comparison meets the gate, else ``"fail"``."""
    return "pass" if all(passes(kind, bound, s) for s in statistics) else "fail"


__all__ = ["GATE_KINDS", "KINDS", "GateStatistics", "passes", "verdict"]
