"""Float32 threshold replay and escalation-mask digests.

A threshold is stored as a string; replay parses it exactly as ``np.float32(s)`` does and
escalates a row when ``score > threshold`` in float32 (strict).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.stats._inputs import as_float32_scores, as_mask, as_thresholds


@dataclass(frozen=True)
class Divergence:
    """How float32 replay and the float64 path (``float(s)``, scores widened) disagree."""

    rows: int
    equalities: int
    flips: int
    escalations_float32: int
    escalations_float64: int


def serialize_threshold(value: float | np.floating) -> str:
    """The string to store for a float32 threshold; it replays to exactly the same float32.

    ``repr`` of the widened value is exact in float64, so the float64-then-float32 parse that
    NumPy performs returns the original float32 bits.
    """
    narrow = np.float32(value)
    if np.isnan(narrow):
        raise ValueError("value: a threshold cannot be NaN")
    return repr(float(narrow))


def replay_thresholds(scores: ArrayLike, thresholds: str | Sequence[str]) -> NDArray[np.bool_]:
    """Escalation mask ``scores > np.float32(threshold)`` (float32, strict)."""
    s = as_float32_scores("scores", scores)
    return _core.replay_thresholds(s, as_thresholds("thresholds", thresholds, s.size))


def replay_divergence(scores: ArrayLike, thresholds: str | Sequence[str]) -> Divergence:
    """Score–threshold equalities and decisions the float64 path would flip."""
    s = as_float32_scores("scores", scores)
    return Divergence(**_core.replay_divergence(s, as_thresholds("thresholds", thresholds, s.size)))


def mask_digest(mask: ArrayLike) -> str:
    """SHA-256 hex of ``mask.astype(np.uint8).tobytes()`` (C order)."""
    return _core.mask_digest(as_mask("mask", mask))
