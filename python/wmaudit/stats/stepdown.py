"""Romano–Wolf stepdown for a family of one-sided upper bounds on the same bootstrap replicates.

Bonferroni bounds every comparison at ``1 − α/m`` whatever the dependence between them; the
stepdown reads the dependence off the joint replicates (the same resamples of states for every
comparison) and steps down as hypotheses are rejected (Romano & Wolf 2005, with the replicates
of each comparison balanced through their own ranks, Beran 1988). Every bound is a percentile of
the comparison's own replicates, at a level no higher than Bonferroni's, so it rejects every
hypothesis Bonferroni rejects at the same family-wise level. Computed by the Rust core; equal,
bit for bit, to :func:`wmaudit.stats.reference.romano_wolf_stepdown`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from numpy.typing import ArrayLike

from wmaudit import _core
from wmaudit.errors import ArgumentError
from wmaudit.stats._inputs import as_float64


@dataclass(frozen=True)
class Stepdown:
    """Per comparison, in the rows' order: the quantile ``level`` of its upper bound, the bound
    (``upper``), the ``step`` that decided it (1-based: where it was rejected, or the last step)
    and whether its hypothesis ``theta >= bound`` was ``rejected``."""

    level: tuple[float, ...]
    upper: tuple[float, ...]
    step: tuple[int, ...]
    rejected: tuple[bool, ...]


def romano_wolf_stepdown(replicates: ArrayLike, bounds: Sequence[float | None], alpha: float = 0.05) -> Stepdown:
    """The stepdown of the family whose joint bootstrap replicates are the rows of ``replicates``
    (``(comparisons, reps)``; replicate ``k`` of every row from the same resample), each row
    tested against ``bounds[j]`` (``None``: never rejected, bounded only) at family-wise level
    ``alpha``."""
    y = as_float64("replicates", replicates)
    if y.ndim != 2:
        raise ArgumentError(f"replicates: must be (comparisons, reps), got shape {y.shape}")
    if len(bounds) != y.shape[0]:
        raise ArgumentError(f"bounds: needs one bound per comparison ({y.shape[0]}), got {len(bounds)}")
    checked = [-math.inf if b is None else float(b) for b in bounds]
    alpha = float(alpha)
    if not 0 < alpha < 1:
        raise ArgumentError(f"alpha: must be in (0, 1), got {alpha}")
    raw = _core.romano_wolf_stepdown(y, checked, alpha)
    return Stepdown(tuple(raw["level"]), tuple(raw["upper"]), tuple(int(s) for s in raw["step"]),
                    tuple(bool(r) for r in raw["rejected"]))


__all__ = ["Stepdown", "romano_wolf_stepdown"]
