"""Matched-count random routing: the benchmark a router must beat at its own escalation count."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.stats._inputs import as_count, as_float64, as_seed


@dataclass(frozen=True)
class MatchedCountResult:
    draw_costs: NDArray[np.float64]
    expected_cost: float
    tail_fraction: float
    candidate_cost: float
    draws: int
    seed: int
    rng: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "expected_cost": self.expected_cost,
            "tail_fraction": self.tail_fraction,
            "candidate_cost": self.candidate_cost,
            "draws": self.draws,
            "seed": self.seed,
            "rng": self.rng,
        }


def _per_seed(name: str, arrays: Any) -> list[NDArray[np.float64]]:
    if isinstance(arrays, np.ndarray):
        if arrays.ndim != 2:
            raise ValueError(f"{name}: a single array must be 2-D (n_seeds, n_rows), got shape {arrays.shape}")
        arrays = list(arrays)
    if not isinstance(arrays, Sequence):
        raise TypeError(f"{name}: must be a sequence with one cost array per checkpoint seed")
    out = []
    for r, a in enumerate(arrays):
        a = as_float64(f"{name}[{r}]", a)
        if a.ndim != 1:
            raise ValueError(f"{name}[{r}]: must be 1-D (one cost per query-task row), got shape {a.shape}")
        out.append(a)
    return out


def matched_count_benchmark(
    cost_medium: Sequence[ArrayLike] | ArrayLike,
    cost_full: Sequence[ArrayLike] | ArrayLike,
    counts: Sequence[int],
    candidate_cost: float,
    *,
    draws: int = 5000,
    seed: int,
) -> MatchedCountResult:
    """Random routing that escalates exactly ``counts[r]`` rows of seed ``r`` per draw.

    Per draw and seed (in order, from one ``default_rng(seed)``) the rows
    ``rng.choice(N_r, size=counts[r], replace=False)`` are routed to Full and the rest to
    Medium; the draw's cost is the mean over rows, then over seeds. ``tail_fraction`` is the
    plus-one fraction ``(1 + #{draw <= candidate_cost}) / (draws + 1)``.
    """
    medium = _per_seed("cost_medium", cost_medium)
    full = _per_seed("cost_full", cost_full)
    if isinstance(counts, (str, bytes)) or not isinstance(counts, (Sequence, np.ndarray)):
        raise TypeError("counts: must be a sequence with one escalation count per seed")
    count_list = [as_count(f"counts[{r}]", c, minimum=0) for r, c in enumerate(counts)]
    try:
        candidate = float(candidate_cost)
    except (TypeError, ValueError):
        raise TypeError(f"candidate_cost: must be a number, got {type(candidate_cost).__name__}") from None
    raw = _core.matched_count_benchmark(
        medium, full, count_list, candidate, as_count("draws", draws), as_seed("seed", seed)
    )
    return MatchedCountResult(**raw)
