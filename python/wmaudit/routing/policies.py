"""Every policy of the comparison family as two priced paths per row.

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
the interface and router, ``m`` the margin computation. Cost = regret + λ × latency (ms).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

SCORE_ROUTERS = {
    "prediction-router": "prediction",
    "task-only-router": "task-only",
    "current-state-actions-router": "current-state-actions",
}
KINDS = {
    "fixed-medium": "fixed", "fixed-full": "fixed", "prediction-router": "sequential-router",
    "medium-margin-router": "sequential-router", "task-only-router": "input-router",
    "current-state-actions-router": "input-router", "matched-random": "random", "clairvoyant": "bound",
}
LABELS = {
    "fixed-medium": "Fixed Medium", "fixed-full": "Fixed Full", "prediction-router": "Prediction-interface router",
    "medium-margin-router": "Medium-margin sequential router", "task-only-router": "Task-only input router",
    "current-state-actions-router": "Current-state + actions input router", "matched-random": "Matched random input routing",
    "clairvoyant": "Clairvoyant lower bound",
}


@dataclass(frozen=True)
class Paths:
    """Latency (ms) of a policy's default and escalated paths for one checkpoint pair."""

    default_ms: float
    escalated_ms: float


def component_totals(components: Mapping[str, float]) -> dict[str, float]:
    """``c_M``, ``c_F``, ``s_G``, ``d_F`` and ``κ`` from measured component medians."""
    c_m = components["medium"] + components["task"]
    c_f = components["full"] + components["task"]
    s_g = c_m + components["router:prediction"]
    d_f = c_f  # an escalation runs a complete Full prediction and decision pass
    return {"medium": c_m, "full": c_f, "sequential": s_g, "escalation": d_f, "kappa": s_g + d_f - c_f}


def paths(policy: str, components: Mapping[str, float]) -> Paths:
    c_m = components["medium"] + components["task"]
    c_f = components["full"] + components["task"]
    if policy in ("fixed-medium", "fixed-full", "matched-random", "clairvoyant"):
        return Paths(c_m, c_f)
    if policy == "prediction-router":
        s_g = c_m + components["router:prediction"]
        return Paths(s_g, s_g + c_f)
    if policy == "medium-margin-router":
        s = c_m + components["margin"]
        return Paths(s, s + c_f)
    if policy in ("task-only-router", "current-state-actions-router"):
        r = components[f"router:{SCORE_ROUTERS[policy]}"]
        return Paths(r + c_m, r + c_f)
    raise ValueError(f"policy: unknown policy {policy!r}")


def path_costs(
    regret_medium: NDArray[np.float64], regret_full: NDArray[np.float64], p: Paths, price: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(default, escalated) priced cost per row."""
    return regret_medium + price * p.default_ms, regret_full + price * p.escalated_ms


def policy_cost(
    policy: str, default: NDArray[np.float64], escalated: NDArray[np.float64], *, mask: NDArray[np.bool_] | None = None,
    rate: float | None = None,
) -> NDArray[np.float64]:
    """Per-row cost: fixed policies take one path, routers follow ``mask``, matched random is
    the expectation at escalation ``rate``, the clairvoyant bound takes the cheaper path."""
    if policy == "fixed-medium":
        return default.copy()
    if policy == "fixed-full":
        return escalated.copy()
    if policy == "clairvoyant":
        return np.minimum(default, escalated)
    if policy == "matched-random":
        if rate is None:
            raise ValueError("matched-random: needs the candidate's escalation rate")
        return rate * escalated + (1.0 - rate) * default
    if mask is None:
        raise ValueError(f"{policy}: needs an escalation mask")
    return np.where(mask, escalated, default)
