"""Float32 threshold replay and escalation-mask digests.

A threshold is stored as a string of the threshold grammar (docs/release-format.md: an optionally
signed ASCII decimal number or ``inf``); replay parses it exactly as ``np.float32(s)`` does and
escalates a row when ``score > threshold`` in float32 (strict). Any other string is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.errors import ArgumentError
from wmaudit.stats._inputs import as_count, as_float32_scores, as_float64, as_mask, as_thresholds


@dataclass(frozen=True)
class Divergence:
    """How float32 replay and the float64 path (``float(s)``, scores widened) disagree."""

    rows: int
    equalities: int
    flips: int
    escalations_float32: int
    escalations_float64: int


@dataclass(frozen=True)
class ThresholdSelection:
    """The validation-chosen threshold of a score router, with every candidate it beat.

    ``candidates[0]`` is ``inf`` (never escalate), ``candidates[1]`` is ``-inf`` (always
    escalate), then the float32 quantiles; ``costs[k]`` is candidate ``k``'s mean priced cost.
    """

    threshold: str
    value: np.float32
    index: int
    cost: float
    escalations: int
    rows: int
    candidates: tuple[str, ...]
    costs: NDArray[np.float64]
    candidate_escalations: NDArray[np.int64]

    @property
    def escalation_rate(self) -> float:
        return self.escalations / self.rows


def select_threshold(
    scores: ArrayLike, cost_escalated: ArrayLike, cost_default: ArrayLike, *, quantiles: int = 101
) -> ThresholdSelection:
    """Pick a router threshold on validation rows only.

    Candidates: the two constant endpoints, then ``np.quantile(scores, np.linspace(0, 1,
    quantiles))`` rounded to float32. A candidate's cost is the mean over rows of
    ``cost_escalated`` where ``score > threshold`` (float32, strict) and ``cost_default``
    elsewhere; the first lowest-cost candidate wins. The threshold comes back serialized, ready
    for :func:`replay_thresholds`.
    """
    s = as_float32_scores("scores", scores)
    escalated = as_float64("cost_escalated", cost_escalated)
    default = as_float64("cost_default", cost_default)
    for name, costs in (("cost_escalated", escalated), ("cost_default", default)):
        if costs.ndim != 1:
            raise ArgumentError(f"{name}: must be 1-D (one cost per row), got shape {costs.shape}")
    raw = _core.select_threshold(s, escalated, default, as_count("quantiles", quantiles, minimum=0))
    texts = tuple(serialize_threshold(v) for v in raw["candidates"])
    k = raw["chosen"]
    return ThresholdSelection(
        threshold=texts[k], value=raw["candidates"][k], index=k, cost=float(raw["costs"][k]),
        escalations=int(raw["escalations"][k]), rows=int(s.size), candidates=texts, costs=raw["costs"],
        candidate_escalations=raw["escalations"],
    )


def serialize_threshold(value: float | np.floating) -> str:
    """The string to store for a float32 threshold; it replays to exactly the same float32.

    ``repr`` of the widened value is a string of the threshold grammar (digits, ``.``, ``e±``,
    or ``inf``/``-inf`` for the endpoints) and exact in float64, so the float64-then-float32
    parse returns the original float32 bits (tested over every float32 class).
    """
    narrow = np.float32(value)
    if np.isnan(narrow):
        raise ArgumentError("value: a threshold cannot be NaN")
    return repr(float(narrow))


def replay_thresholds(scores: ArrayLike, thresholds: str | Sequence[str]) -> NDArray[np.bool_]:
    """Escalation mask ``scores > np.float32(threshold)`` (float32, strict)."""
    s = as_float32_scores("scores", scores)
    return _core.replay_thresholds(s, as_thresholds("thresholds", thresholds, s.size))


def replay_per_checkpoint(
    scores: ArrayLike, thresholds: str | Sequence[str], checkpoint: ArrayLike | None = None
) -> NDArray[np.bool_]:
    """The escalation mask of a router with one threshold string per checkpoint pair:
    ``thresholds[r]`` replays on the rows whose ``checkpoint`` is ``r``. A single string applies
    to every row (and needs no checkpoint column)."""
    if isinstance(thresholds, str):
        return replay_thresholds(scores, thresholds)
    if checkpoint is None:
        raise ArgumentError("checkpoint: per-checkpoint thresholds need the checkpoint column")
    s = as_float32_scores("scores", scores)
    index = np.asarray(checkpoint)
    if index.shape != s.shape:
        raise ArgumentError(f"checkpoint: shape {index.shape} differs from the scores {s.shape}")
    mask = np.zeros(s.shape, dtype=np.bool_)
    for r, text in enumerate(thresholds):
        rows = index == r
        mask[rows] = replay_thresholds(np.ascontiguousarray(s[rows]), text)
    return mask


def rate_matched_threshold(scores: ArrayLike, escalations: int) -> str:
    """A threshold under which at most ``escalations`` rows (exactly, barring ties) score above
    it: how the Medium-margin router is matched to the candidate's validation escalation count."""
    s = as_float32_scores("scores", scores)
    if escalations <= 0:
        return serialize_threshold(np.float32(np.inf))
    if escalations >= s.size:
        return serialize_threshold(np.float32(-np.inf))
    return serialize_threshold(np.sort(s)[::-1][escalations])


def replay_divergence(scores: ArrayLike, thresholds: str | Sequence[str]) -> Divergence:
    """Score–threshold equalities and decisions the float64 path would flip."""
    s = as_float32_scores("scores", scores)
    return Divergence(**_core.replay_divergence(s, as_thresholds("thresholds", thresholds, s.size)))


def mask_digest(mask: ArrayLike) -> str:
    """SHA-256 hex of ``mask.astype(np.uint8).tobytes()`` (C order)."""
    return _core.mask_digest(as_mask("mask", mask))
