"""Break-even compute price of a comparison whose thresholds are frozen at the primary price.

With the escalation masks fixed, a candidate-minus-reference difference is linear in the price,
``D(λ) = ΔR + λ·ΔL`` (regret difference, latency difference in ms). Where the candidate is
slower (``ΔL > 0``) and better at ``λ = 0`` (``ΔR < 0``), its advantage is used up at
``λ* = −ΔR / ΔL``. Computed by the Rust core: both differences are bootstrapped under the same
scheme and seed, so each replicate's numerator and denominator come from the same resampled
states, and the percentile interval is over the replicates' roots ``−ΔR_b / ΔL_b`` (reported
only when every replicate has ``ΔL_b > 0``). Equal bit for bit to
:func:`wmaudit.stats.reference.break_even`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.errors import ArgumentError
from wmaudit.stats._inputs import as_bank_list, as_count, as_interval, as_seed
from wmaudit.stats.bootstrap import DEFAULT_INTERVAL, SCHEMES

CROSSING = "crossing"
NOT_SLOWER = "no crossing: the candidate is not slower"
NOT_BETTER = "no crossing: the candidate is not better at a zero price"


@dataclass(frozen=True)
class BreakEven:
    """``price`` is ``λ*`` when the line crosses zero at a positive price (``status`` says why
    not otherwise); ``root`` is ``−ΔR/ΔL`` whenever ``ΔL > 0``; ``low``/``high`` the percentile
    interval of the replicate roots (``None`` unless every replicate is slower)."""

    regret_difference: float
    latency_difference_ms: float
    status: str
    price: float | None
    root: float | None
    low: float | None
    high: float | None
    defined: int
    crossing: int
    reps: int
    seed: int
    scheme: str
    roots: NDArray[np.float64] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (replicate roots left out)."""
        return {"regret_difference": self.regret_difference, "latency_difference_ms": self.latency_difference_ms,
                "status": self.status, "price": self.price, "root": self.root, "low": self.low, "high": self.high,
                "replicates_slower": self.defined, "replicates_crossing": self.crossing, "reps": self.reps,
                "seed": self.seed, "scheme": self.scheme}


def status(regret_difference: float, latency_difference_ms: float) -> str:
    if latency_difference_ms <= 0:
        return NOT_SLOWER
    return CROSSING if regret_difference < 0 else NOT_BETTER


def break_even(
    scheme: str,
    regret: Sequence[ArrayLike],
    latency: Sequence[ArrayLike],
    *,
    reps: int = 20_000,
    seed: int,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    keep_replicates: bool = False,
) -> BreakEven:
    """``regret`` and ``latency`` are per-bank candidate-minus-reference differences shaped as the
    scheme takes them (``(n_seeds, n_states, n_tasks)`` per bank; one bank for the
    state-clustered scheme)."""
    if scheme not in SCHEMES:
        raise ArgumentError(f"scheme: {scheme!r} is not one of {', '.join(SCHEMES)}")
    raw = _core.break_even(scheme, as_bank_list("regret", regret), as_bank_list("latency", latency),
                           as_count("reps", reps), as_seed("seed", seed), as_interval(interval))
    dr, dl = float(raw["regret"]["point"]), float(raw["latency"]["point"])
    verdict = status(dr, dl)
    low, high = raw["interval"] if raw["interval"] is not None else (None, None)
    return BreakEven(
        regret_difference=dr, latency_difference_ms=dl, status=verdict, price=-dr / dl if verdict == CROSSING else None,
        root=-dr / dl if dl > 0 else None, low=low, high=high, defined=int(raw["defined"]), crossing=int(raw["crossing"]),
        reps=int(raw["regret"]["reps"]), seed=int(raw["regret"]["seed"]), scheme=scheme,
        roots=raw["roots"] if keep_replicates else None,
    )
