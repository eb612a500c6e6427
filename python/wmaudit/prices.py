"""The decision ledger: priced costs of fixed and sequential policies.

For one row (query × task) with Medium and Full regrets ``L_M`` and ``L_F`` and a price
``λ`` per millisecond:

- Fixed Medium and Fixed Full pay their standalone latencies: ``C_m = L_m + λ c_m``.
- A sequential router always pays ``s_G`` (Medium plus its interface and router) and, when it
  escalates, ``d_F`` more for Full: ``L_M + λ s_G`` or ``L_F + λ (s_G + d_F)``.
- ``κ_G = s_G + d_F − c_F`` is what escalating sequentially costs beyond running Full alone;
  a router beats Fixed Full only when its optionality exceeds ``λ κ_G``.
- The clairvoyant bound knows the realized regrets and pays no router overhead:
  ``min(C_M, C_F)`` per row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit.stats._inputs import as_float64, as_mask

PRICE_GRID = (0.0, 0.002, 0.005, 0.01, 0.025, 0.05)
PRIMARY_PRICE = 0.002


@dataclass(frozen=True)
class Latencies:
    """Per-decision-unit latencies in milliseconds (one state, one task, all candidates)."""

    medium: float  # c_M, Fixed Medium standalone
    full: float  # c_F, Fixed Full standalone
    sequential: float  # s_G, always paid by a sequential router (Medium, interface, router)
    escalation: float  # d_F, added by evaluating and scoring Full after Medium

    def __post_init__(self) -> None:
        for name in ("medium", "full", "sequential", "escalation"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"latencies.{name}: must be a finite number of milliseconds >= 0, got {value!r}")

    @property
    def kappa(self) -> float:
        """``κ_G = s_G + d_F − c_F``: the sequential-to-standalone Full latency gap."""
        return self.sequential + self.escalation - self.full


def _price(price: float) -> float:
    if not (isinstance(price, (int, float)) and np.isfinite(price) and price >= 0):
        raise ValueError(f"price: must be a finite number >= 0, got {price!r}")
    return float(price)


def _regrets(regret_medium: ArrayLike, regret_full: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    lm, lf = as_float64("regret_medium", regret_medium), as_float64("regret_full", regret_full)
    if lm.shape != lf.shape:
        raise ValueError(f"regret_full: shape {lf.shape} differs from regret_medium {lm.shape}")
    for name, values in (("regret_medium", lm), ("regret_full", lf)):
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{name}: contains NaN or infinite values")
    return lm, lf


def fixed_cost(regret: ArrayLike, latency_ms: float, price: float) -> NDArray[np.float64]:
    """``L + λ c`` per row."""
    values = as_float64("regret", regret)
    return values + _price(price) * float(latency_ms)


def sequential_cost(
    regret_medium: ArrayLike, regret_full: ArrayLike, escalate: ArrayLike, latencies: Latencies, price: float
) -> NDArray[np.float64]:
    """Per-row cost of a sequential router with escalation mask ``escalate``."""
    lm, lf = _regrets(regret_medium, regret_full)
    mask = as_mask("escalate", escalate)
    if mask.shape != lm.shape:
        raise ValueError(f"escalate: shape {mask.shape} differs from the regrets {lm.shape}")
    lam = _price(price)
    kept = lm + lam * latencies.sequential
    escalated = lf + lam * (latencies.sequential + latencies.escalation)
    return np.where(mask, escalated, kept)


def clairvoyant_cost(regret_medium: ArrayLike, regret_full: ArrayLike, latencies: Latencies, price: float) -> NDArray[np.float64]:
    """The clairvoyant lower bound: per row the cheaper standalone policy, no router overhead."""
    lm, lf = _regrets(regret_medium, regret_full)
    lam = _price(price)
    return np.minimum(lm + lam * latencies.medium, lf + lam * latencies.full)


def net_benefit(regret_medium: ArrayLike, regret_full: ArrayLike, latencies: Latencies, price: float) -> NDArray[np.float64]:
    """``B = L_M − L_F − λ d_F``: positive where escalating lowers the priced objective."""
    lm, lf = _regrets(regret_medium, regret_full)
    return lm - lf - _price(price) * latencies.escalation
