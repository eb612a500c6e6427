"""What routers read, built from latents and Medium's view: the interface inputs each router
may see, its feature rows, and the Medium-margin score. Shared by development (fitting,
thresholds), the latency ledger and the sealed audit, so the three build identical rows."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.adapters import Adapter
from wmaudit.evaluation.model_views import Latents, ModelView
from wmaudit.routing import interfaces
from wmaudit.routing.policies import SCORE_ROUTERS


def interface_inputs(interface: interfaces.Interface, adapter: Adapter, lat: Latents, medium: ModelView | None,
                     tasks: slice = slice(None)) -> dict[str, NDArray[np.float64]]:
    """Exactly the groups ``interface`` declares — nothing else is handed over — for ``tasks``."""
    available: dict[str, Any] = {"task": adapter.family.descriptors[tasks]}
    if "medium_consequence" in interface.groups:
        assert medium is not None
        available["medium_consequence"] = medium.consequence
        available["medium_losses"] = medium.losses[:, :, tasks]
    if "current_latent" in interface.groups:
        available["current_latent"] = lat.z
        available["candidate_actions"] = lat.actions
    if adapter.context_dim:
        available["context"] = lat.context
    return available


def router_rows(policy: str, adapter: Adapter, lat: Latents, medium: ModelView,
                projection: interfaces.StateProjection | None, states: slice) -> NDArray[np.float64]:
    """The feature rows of score router ``policy`` for ``states`` (state-major, every task)."""
    interface = interfaces.INTERFACES[SCORE_ROUTERS[policy]]
    sub, view = lat.take(states), medium.take(states)
    inputs = interface_inputs(interface, adapter, sub, view)
    return interfaces.build_rows(interface, inputs, states=sub.z.shape[0], projection=projection)


def margin_scores(medium: ModelView) -> NDArray[np.float32]:
    """Medium-margin router score: the negated margin (escalate the least decisive rows)."""
    return (-interfaces.medium_margin(medium.losses)).astype(np.float32)
