"""Matched-count random routing: the benchmark a router must beat at its own escalation count."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.errors import ArgumentError, ArgumentTypeError
from wmaudit.stats._inputs import Seed, as_array, as_count, as_float64, as_seed_spec


@dataclass(frozen=True)
class MatchedCountResult:
    """``seed`` and ``spawn_key`` replay the draws (``SeedSequence(seed, spawn_key=spawn_key)``);
    ``rng_algorithm`` names the generator (``"numpy-pcg64"``)."""

    draw_costs: NDArray[np.float64]
    expected_cost: float
    tail_fraction: float
    candidate_cost: float
    draws: int
    seed: int
    rng_algorithm: str
    spawn_key: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (draw costs left out)."""
        out: dict[str, Any] = {
            "expected_cost": self.expected_cost,
            "tail_fraction": self.tail_fraction,
            "candidate_cost": self.candidate_cost,
            "draws": self.draws,
            "seed": self.seed,
            "rng_algorithm": self.rng_algorithm,
        }
        if self.spawn_key:
            out["spawn_key"] = list(self.spawn_key)
        return out


def _per_seed(name: str, arrays: Any) -> list[NDArray[np.float64]]:
    if isinstance(arrays, np.ndarray):
        arrays = as_array(name, arrays)  # its size, before it is split into one view per seed
        if arrays.ndim != 2:
            raise ArgumentError(f"{name}: a single array must be 2-D (n_seeds, n_rows), got shape {arrays.shape}")
        arrays = list(arrays)
    if isinstance(arrays, Mapping):
        arrays = list(arrays.values())
    if isinstance(arrays, (str, bytes)) or not isinstance(arrays, Sequence):
        raise ArgumentTypeError(f"{name}: must be a list, tuple or dict with one cost array per checkpoint seed, or one 2-D array")
    out = []
    for r, a in enumerate(arrays):
        a = as_float64(f"{name}[{r}]", a)
        if a.ndim != 1:
            raise ArgumentError(f"{name}[{r}]: must be 1-D (one cost per query-task row), got shape {a.shape}")
        out.append(a)
    return out


def matched_count_benchmark(
    cost_medium: Sequence[ArrayLike] | Mapping[Any, ArrayLike] | ArrayLike,
    cost_full: Sequence[ArrayLike] | Mapping[Any, ArrayLike] | ArrayLike,
    counts: Sequence[int] | Mapping[Any, int] | NDArray[np.integer[Any]],
    candidate_cost: float,
    *,
    draws: int = 5000,
    seed: Seed,
) -> MatchedCountResult:
    """Random routing that escalates exactly ``counts[r]`` rows of seed ``r`` per draw.

    Per draw and seed (in order, from one ``default_rng(seed)``) the rows
    ``rng.choice(N_r, size=counts[r], replace=False)`` are routed to Full and the rest to
    Medium; the draw's cost is the mean over rows, then over seeds. ``tail_fraction`` is the
    plus-one fraction ``(1 + #{draw <= candidate_cost}) / (draws + 1)``.

    The per-seed arguments are lists, tuples, dicts keyed by checkpoint (taken in insertion
    order; where several are dicts their keys must agree, in order) or, for the costs, one 2-D
    ``(n_seeds, n_rows)`` array. ``seed`` is an integer or a ``numpy.random.SeedSequence``.
    """
    arguments = (("cost_medium", cost_medium), ("cost_full", cost_full), ("counts", counts))
    keyed = [(name, list(a.keys())) for name, a in arguments if isinstance(a, Mapping)]
    for name, k in keyed[1:]:
        if k != keyed[0][1]:
            raise ArgumentError(f"{name}: keys {k} differ from those of {keyed[0][0]} ({keyed[0][1]})")
    medium = _per_seed("cost_medium", cost_medium)
    full = _per_seed("cost_full", cost_full)
    if isinstance(counts, Mapping):
        counts = list(counts.values())
    if isinstance(counts, (str, bytes)) or not isinstance(counts, (Sequence, np.ndarray)):
        raise ArgumentTypeError("counts: must be a sequence or dict with one escalation count per seed")
    count_list = [as_count(f"counts[{r}]", c, minimum=0) for r, c in enumerate(counts)]
    try:
        candidate = float(candidate_cost)
    except (TypeError, ValueError):
        raise ArgumentTypeError(f"candidate_cost: must be a number, got {type(candidate_cost).__name__}") from None
    spec = as_seed_spec("seed", seed)
    raw = _core.matched_count_benchmark(
        medium, full, count_list, candidate, as_count("draws", draws), spec.seed if spec.pool is None else 0, spec.pool
    )
    raw["rng_algorithm"] = raw.pop("rng")  # the core's name for it
    raw["seed"] = spec.seed
    return MatchedCountResult(**raw, spawn_key=spec.spawn_key)
