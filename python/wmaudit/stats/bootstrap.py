"""Bootstrap schemes of the protocol: state-clustered, bank-stratified and crossed.

Each call is computed by the Rust core and equals, bit for bit, the NumPy script of the same
name in :mod:`wmaudit.stats.reference`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.stats._inputs import as_bank_list, as_count, as_float64, as_interval, as_level, as_seed

DEFAULT_INTERVAL = (0.025, 0.975)
CLUSTERED, STRATIFIED, CROSSED = "state-clustered", "bank-stratified", "crossed-seed-state"
#: Every scheme's name, as results, releases and protocols spell it (the core reports the same).
SCHEMES = (CLUSTERED, STRATIFIED, CROSSED)
#: Schemes a protocol may declare as primary; the crossed one is a sensitivity only.
PRIMARY_SCHEMES = (CLUSTERED, STRATIFIED)
#: The command line's short names.
SHORT_NAMES = {"clustered": CLUSTERED, "stratified": STRATIFIED, "crossed": CROSSED}


@dataclass(frozen=True)
class BootstrapResult:
    """Point estimate, percentile interval and one-sided upper bound of a bootstrap.

    ``low``/``high`` are ``np.quantile(replicates, interval)``; ``upper`` is
    ``np.quantile(replicates, 1 - alpha / family_size)``.
    """

    point: float
    low: float
    high: float
    upper: float
    replicates: NDArray[np.float64] | None
    reps: int
    seed: int
    scheme: str
    rng: str
    interval: tuple[float, float] = DEFAULT_INTERVAL
    alpha: float = 0.05
    family_size: int = 1
    upper_level: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "upper_level", 1 - self.alpha / self.family_size)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (replicates left out)."""
        return {
            "scheme": self.scheme,
            "point": self.point,
            "low": self.low,
            "high": self.high,
            "upper": self.upper,
            "reps": self.reps,
            "seed": self.seed,
            "rng": self.rng,
            "interval": list(self.interval),
            "alpha": self.alpha,
            "family_size": self.family_size,
            "upper_level": self.upper_level,
        }


def _levels(interval: Any, alpha: Any, family_size: Any) -> tuple[tuple[float, float], float, int]:
    return as_interval(interval), as_level("alpha", alpha), as_count("family_size", family_size)


def _result(raw: dict[str, Any], interval: tuple[float, float], alpha: float, family_size: int) -> BootstrapResult:
    return BootstrapResult(**raw, interval=interval, alpha=alpha, family_size=family_size)


def _bank_scheme(
    scheme: str, banks: Any, reps: Any, seed: Any, interval: Any, alpha: Any, family_size: Any, keep_replicates: Any
) -> BootstrapResult:
    levels = _levels(interval, alpha, family_size)
    raw = _core.bootstrap_banks(
        scheme, as_bank_list("banks", banks), as_count("reps", reps), as_seed("seed", seed), *levels, bool(keep_replicates)
    )
    return _result(raw, *levels)


def bootstrap_clustered(
    effects: ArrayLike,
    *,
    reps: int = 20_000,
    seed: int,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = False,
) -> BootstrapResult:
    """State-clustered bootstrap of the mean state effect.

    ``effects`` is ``(n_states,)`` state effects or ``(n_seeds, n_states, n_tasks)`` paired
    differences ``D[r, i, t]``, reduced to states by ``mean(axis=2).mean(axis=0)``.
    """
    levels = _levels(interval, alpha, family_size)
    raw = _core.bootstrap_clustered(
        as_float64("effects", effects), as_count("reps", reps), as_seed("seed", seed), *levels, bool(keep_replicates)
    )
    return _result(raw, *levels)


def bootstrap_stratified(
    banks: Sequence[ArrayLike],
    *,
    reps: int = 20_000,
    seed: int,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = False,
) -> BootstrapResult:
    """Bank-stratified bootstrap: states resampled within each bank, equal bank weights.

    Each bank is 1-D state effects or a 3-D ``(n_seeds, n_states, n_tasks)`` array.
    """
    return _bank_scheme("stratified", banks, reps, seed, interval, alpha, family_size, keep_replicates)


def bootstrap_crossed(
    banks: Sequence[ArrayLike],
    *,
    reps: int = 20_000,
    seed: int,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = False,
) -> BootstrapResult:
    """Crossed seed × state bootstrap (Owen's pigeonhole scheme).

    Each bank is ``(n_seeds, n_states)`` or ``(n_seeds, n_states, n_tasks)`` (tasks averaged
    first); all banks share the seed count. Per replicate one resampled seed vector is shared by
    all banks, and within a bank one state-index vector is shared by the sampled seeds.
    """
    return _bank_scheme("crossed", banks, reps, seed, interval, alpha, family_size, keep_replicates)


def bootstrap(
    scheme: str,
    banks: Sequence[ArrayLike],
    *,
    reps: int = 20_000,
    seed: int,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = False,
) -> BootstrapResult:
    """The bootstrap named ``scheme`` (one of :data:`SCHEMES`) over ``banks``: the one dispatch
    that inference, releases, ``verify`` and the command line share. The state-clustered scheme
    takes exactly one bank."""
    if scheme == CLUSTERED:
        if len(banks) != 1:
            raise ValueError(f"scheme: {CLUSTERED} takes one bank, got {len(banks)}")
        return bootstrap_clustered(banks[0], reps=reps, seed=seed, interval=interval, alpha=alpha,
                                   family_size=family_size, keep_replicates=keep_replicates)
    if scheme not in (STRATIFIED, CROSSED):
        raise ValueError(f"scheme: {scheme!r} is not one of {', '.join(SCHEMES)}")
    kind = "stratified" if scheme == STRATIFIED else "crossed"
    return _bank_scheme(kind, banks, reps, seed, interval, alpha, family_size, keep_replicates)
