"""Type stubs of the compiled core (crates/wmaudit-py). Call the wrappers in wmaudit.stats.

Every seeded function takes ``seed`` (recorded as given) and an optional ``pool``: the four mixed
words of a NumPy ``SeedSequence`` (``SeedSequence.pool``), from which the generator starts instead
of ``SeedSequence(seed)`` (how spawn keys reach the core).

Errors: ValueError for bad input (the message names the argument), MemoryError when a count
(``reps``, ``draws``, ``quantiles``, a size) asks for more memory than can be reserved (it names
the count and the bytes), RuntimeError for an internal error.
"""

from typing import Any

import numpy as np
from numpy.typing import NDArray

RNG_IDENTITY: str
__version__: str

class Generator:
    """NumPy's ``default_rng(seed)`` for the integer methods the core uses."""

    def __init__(self, seed: int) -> None: ...
    def integers(self, high: int, size: int) -> NDArray[np.int64]: ...
    def choice(self, population: int, size: int) -> NDArray[np.int64]: ...
    def next_u64(self) -> int: ...

def bootstrap_clustered(
    effects: NDArray[np.float64],
    reps: int,
    seed: int,
    interval: tuple[float, float],
    alpha: float,
    family_size: int,
    keep_replicates: bool,
    pool: tuple[int, int, int, int] | None = None,
) -> dict[str, Any]: ...
def bootstrap_clustered_many(
    effects: list[NDArray[np.float64]],
    reps: int,
    seed: int,
    interval: tuple[float, float],
    alpha: float,
    family_sizes: list[int],
    keep_replicates: bool,
    pool: tuple[int, int, int, int] | None = None,
) -> list[dict[str, Any]]: ...
def bootstrap_banks(
    scheme: str,
    banks: list[NDArray[np.float64]],
    reps: int,
    seed: int,
    interval: tuple[float, float],
    alpha: float,
    family_size: int,
    keep_replicates: bool,
    pool: tuple[int, int, int, int] | None = None,
) -> dict[str, Any]: ...
def break_even(
    scheme: str,
    regret: list[NDArray[np.float64]],
    latency: list[NDArray[np.float64]],
    reps: int,
    seed: int,
    interval: tuple[float, float],
    pool: tuple[int, int, int, int] | None = None,
) -> dict[str, Any]: ...
def matched_count_benchmark(
    cost_medium: list[NDArray[np.float64]],
    cost_full: list[NDArray[np.float64]],
    counts: list[int],
    candidate_cost: float,
    draws: int,
    seed: int,
    pool: tuple[int, int, int, int] | None = None,
) -> dict[str, Any]: ...
def replay_thresholds(scores: NDArray[np.float32], thresholds: str | list[str]) -> NDArray[np.bool_]: ...
def replay_divergence(scores: NDArray[np.float32], thresholds: str | list[str]) -> dict[str, int]: ...
def parse_threshold(text: str) -> float:
    """``np.float32(text)`` as a float for a string of the threshold grammar (docs/release-format.md)."""
def select_threshold(
    scores: NDArray[np.float32], cost_escalated: NDArray[np.float64], cost_default: NDArray[np.float64], quantiles: int
) -> dict[str, Any]: ...
def mask_digest(mask: NDArray[np.bool_]) -> str: ...
def sha256_hex(data: bytes) -> str: ...
def pusht_rapier_rollouts(states: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]: ...
def quantiles(values: NDArray[np.float64], levels: list[float]) -> list[float]: ...
def romano_wolf_stepdown(replicates: NDArray[np.float64], bounds: list[float], alpha: float) -> dict[str, Any]: ...
def pca_fit(
    x: NDArray[np.float64], k: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
def pca_transform(
    x: NDArray[np.float64], mean: NDArray[np.float64], components: NDArray[np.float64]
) -> NDArray[np.float64]: ...
def ridge_fit(
    x: NDArray[np.float64], y: NDArray[np.float64], alpha: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
def ridge_predict(
    x: NDArray[np.float64], coef: NDArray[np.float64], intercept: NDArray[np.float64]
) -> NDArray[np.float64]: ...
