"""Every policy of the comparison family, and the decision ledger that prices it.

A decision unit is one state, one task and all candidates. Each policy has a default path
(Medium's action) and an escalated path (Full's action) with their measured latencies:

| policy | default latency | escalated latency | escalates where |
|---|---|---|---|
| fixed-medium | c_M | — | never |
| fixed-full | — | c_F | always |
| prediction-router (sequential) | s_G = c_M + r | s_G + d_F, d_F = c_F | score > threshold |
| medium-margin-router (sequential) | c_M + m | c_M + m + c_F | −margin > threshold |
| task-only-router (input) | r + c_M | r + c_F | score > threshold |
| current-state-actions-router (input) | r + c_M | r + c_F | score > threshold |
| matched-random (input) | c_M | c_F | expected cost at the candidate's rate |
| clairvoyant (bound) | c_M | c_F | the cheaper path, known from realized outcomes |

with ``c_M`` = Medium forward + calibration + task evaluation, ``c_F`` the same for Full, ``r``
the interface and router, ``m`` the margin computation. For one row with Medium and Full regrets
``L_M`` and ``L_F`` at price ``λ`` per millisecond:

- a path costs regret + λ × its latency: ``C = L + λ c``;
- a sequential router always pays ``s_G`` and, when it escalates, ``d_F`` more:
  ``L_M + λ s_G`` or ``L_F + λ (s_G + d_F)``;
- ``κ_G = s_G + d_F − c_F`` is what escalating sequentially costs beyond running Full alone; a
  router beats Fixed Full only when its optionality exceeds ``λ κ_G``;
- the clairvoyant bound knows the realized regrets and pays no router overhead:
  ``min(C_M, C_F)`` per row;
- ``B = L_M − L_F − λ d_F`` is the realized net benefit of escalating.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit.errors import ArgumentError
from wmaudit.stats._inputs import as_float64, as_mask

PRICE_GRID = (0.0, 0.002, 0.005, 0.01, 0.025, 0.05)
PRIMARY_PRICE = 0.002


@dataclass(frozen=True)
class Policy:
    name: str
    label: str
    #: fixed, sequential-router, input-router, random or bound.
    kind: str
    #: The router interface a score router reads (None for every other policy).
    interface: str | None = None
    #: Escalates where its float32 score exceeds a sealed threshold string.
    thresholded: bool = False

    @property
    def rule(self) -> str:
        """How the policy picks a path per row (:func:`price_rows`): ``medium``, ``full``,
        ``threshold`` (its mask), ``matched`` (the expectation at a rate) or ``cheaper`` (the
        cheaper path, known from realized outcomes)."""
        if self.thresholded:
            return "threshold"
        return {"fixed-medium": "medium", "fixed-full": "full", "matched-random": "matched",
                "clairvoyant": "cheaper"}[self.name]


MARGIN_ROUTER = "medium-margin-router"
_POLICIES = (
    Policy("fixed-medium", "Fixed Medium", "fixed"),
    Policy("fixed-full", "Fixed Full", "fixed"),
    Policy("prediction-router", "Prediction-interface router", "sequential-router", "prediction", True),
    Policy(MARGIN_ROUTER, "Medium-margin sequential router", "sequential-router", None, True),
    Policy("task-only-router", "Task-only input router", "input-router", "task-only", True),
    Policy("current-state-actions-router", "Current-state + actions input router", "input-router", "current-state-actions", True),
    Policy("matched-random", "Matched random input routing", "random"),
    Policy("clairvoyant", "Clairvoyant lower bound", "bound"),
)
#: Every policy, in the order tables list them.
POLICIES: dict[str, Policy] = {p.name: p for p in _POLICIES}
#: Learned score routers and the interface each reads.
SCORE_ROUTERS: dict[str, str] = {p.name: p.interface for p in _POLICIES if p.interface is not None}
#: Policies whose escalations replay from sealed threshold strings (score routers and the margin router).
THRESHOLD_POLICIES: tuple[str, ...] = tuple(p.name for p in _POLICIES if p.thresholded)
KINDS: dict[str, str] = {p.name: p.kind for p in _POLICIES}
LABELS: dict[str, str] = {p.name: p.label for p in _POLICIES}


# --- the ledger ------------------------------------------------------------------------------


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
                raise ArgumentError(f"latencies.{name}: must be a finite number of milliseconds >= 0, got {value!r}")

    @property
    def kappa(self) -> float:
        """``κ_G = s_G + d_F − c_F``: the sequential-to-standalone Full latency gap."""
        return self.sequential + self.escalation - self.full

    @classmethod
    def from_components(cls, components: Mapping[str, float]) -> Latencies:
        """``c_M``, ``c_F``, ``s_G`` and ``d_F`` of the prediction router from measured component medians."""
        c_m = components["medium"] + components["task"]
        c_f = components["full"] + components["task"]
        # an escalation runs a complete Full prediction and decision pass: d_F = c_F
        return cls(c_m, c_f, c_m + components["router:prediction"], c_f)

    def to_dict(self) -> dict[str, float]:
        return {"medium": self.medium, "full": self.full, "sequential": self.sequential, "escalation": self.escalation,
                "kappa": self.kappa}


def component_totals(components: Mapping[str, float]) -> dict[str, float]:
    """``c_M``, ``c_F``, ``s_G``, ``d_F`` and ``κ`` from measured component medians."""
    return Latencies.from_components(components).to_dict()


@dataclass(frozen=True)
class Paths:
    """Latency (ms) of a policy's default and escalated paths for one checkpoint pair."""

    default_ms: float
    escalated_ms: float


def paths(policy: str, components: Mapping[str, float]) -> Paths:
    c_m = components["medium"] + components["task"]
    c_f = components["full"] + components["task"]
    if policy in ("fixed-medium", "fixed-full", "matched-random", "clairvoyant"):
        return Paths(c_m, c_f)
    if policy == "prediction-router":
        s_g = c_m + components["router:prediction"]
        return Paths(s_g, s_g + c_f)
    if policy == MARGIN_ROUTER:
        s = c_m + components["margin"]
        return Paths(s, s + c_f)
    if policy in ("task-only-router", "current-state-actions-router"):
        r = components[f"router:{SCORE_ROUTERS[policy]}"]
        return Paths(r + c_m, r + c_f)
    raise ArgumentError(f"policy: unknown policy {policy!r}")


def path_costs(
    regret_medium: NDArray[np.float64], regret_full: NDArray[np.float64], p: Paths, price: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(default, escalated) priced cost per row."""
    return regret_medium + price * p.default_ms, regret_full + price * p.escalated_ms


def policy_cost(
    policy: str, default: NDArray[np.float64], escalated: NDArray[np.float64], *, mask: NDArray[np.bool_] | None = None,
    rate: Any = None,
) -> NDArray[np.float64]:
    """Per-row cost: fixed policies take one path, routers follow ``mask``, matched random is
    the expectation at escalation ``rate`` (a number or one per row), the clairvoyant bound
    takes the cheaper path."""
    if policy == "fixed-medium":
        return default.copy()
    if policy == "fixed-full":
        return escalated.copy()
    if policy == "clairvoyant":
        return np.minimum(default, escalated)
    if policy == "matched-random":
        if rate is None:
            raise ArgumentError("matched-random: needs the candidate's escalation rate")
        return rate * escalated + (1 - rate) * default  # type: ignore[no-any-return]
    if mask is None:
        raise ArgumentError(f"{policy}: needs an escalation mask")
    return routed_cost(mask, escalated, default)


def routed_cost(mask: NDArray[np.bool_], escalated: NDArray[np.float64], default: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-row cost of a threshold router: the escalated path where it escalates."""
    return np.where(mask, escalated, default)


@dataclass(frozen=True)
class PricedRows:
    """One policy's per-row outcome at one price: the path it takes (``mask``: Full's; None for
    the matched-rate expectation), its regret, its latency (ms) and cost = regret + λ × latency."""

    mask: NDArray[np.bool_] | None
    regret: NDArray[np.float64]
    latency: NDArray[np.float64]
    cost: NDArray[np.float64]


RULES = ("medium", "full", "threshold", "matched", "cheaper")


def price_rows(rule: str, regret_medium: NDArray[np.float64], regret_full: NDArray[np.float64],
               default_ms: NDArray[np.float64], escalated_ms: NDArray[np.float64], price: float, *,
               mask: NDArray[np.bool_] | None = None, rate: Any = None) -> PricedRows:
    """The decision ledger per row, the one implementation inference, the release writer and
    ``verify`` price with: every policy's cost is its regret plus ``price`` times its latency."""
    lm, lf, d, e = regret_medium, regret_full, default_ms, escalated_ms
    if rule == "matched":
        if rate is None:
            raise ArgumentError("matched: needs the candidate's escalation rate")
        regret, latency = rate * lf + (1 - rate) * lm, rate * e + (1 - rate) * d
        return PricedRows(None, regret, latency, regret + price * latency)
    if rule == "medium":
        mask = np.zeros(lm.shape, dtype=np.bool_)
    elif rule == "full":
        mask = np.ones(lm.shape, dtype=np.bool_)
    elif rule == "cheaper":
        mask = (lf + price * e) < (lm + price * d)
    elif rule != "threshold":
        raise ArgumentError(f"rule: {rule!r} is not one of {', '.join(RULES)}")
    elif mask is None:
        raise ArgumentError("threshold: needs an escalation mask")
    regret, latency = np.where(mask, lf, lm), np.where(mask, e, d)
    return PricedRows(mask, regret, latency, regret + price * latency)


# --- the ledger on plain arrays (checked input) ------------------------------------------------


def _price(price: float) -> float:
    if not (isinstance(price, (int, float)) and np.isfinite(price) and price >= 0):
        raise ArgumentError(f"price: must be a finite number >= 0, got {price!r}")
    return float(price)


def _regrets(regret_medium: ArrayLike, regret_full: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    lm, lf = as_float64("regret_medium", regret_medium), as_float64("regret_full", regret_full)
    if lm.shape != lf.shape:
        raise ArgumentError(f"regret_full: shape {lf.shape} differs from regret_medium {lm.shape}")
    for name, values in (("regret_medium", lm), ("regret_full", lf)):
        if not np.all(np.isfinite(values)):
            raise ArgumentError(f"{name}: contains NaN or infinite values")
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
        raise ArgumentError(f"escalate: shape {mask.shape} differs from the regrets {lm.shape}")
    sequential = Paths(latencies.sequential, latencies.sequential + latencies.escalation)
    return policy_cost("prediction-router", *path_costs(lm, lf, sequential, _price(price)), mask=mask)


def clairvoyant_cost(regret_medium: ArrayLike, regret_full: ArrayLike, latencies: Latencies, price: float) -> NDArray[np.float64]:
    """The clairvoyant lower bound: per row the cheaper standalone policy, no router overhead."""
    lm, lf = _regrets(regret_medium, regret_full)
    return policy_cost("clairvoyant", *path_costs(lm, lf, Paths(latencies.medium, latencies.full), _price(price)))


def net_benefit(regret_medium: ArrayLike, regret_full: ArrayLike, latencies: Latencies, price: float) -> NDArray[np.float64]:
    """``B = L_M − L_F − λ d_F``: positive where escalating lowers the priced objective."""
    lm, lf = _regrets(regret_medium, regret_full)
    return lm - lf - _price(price) * latencies.escalation
