"""PushT's adapter. State: agent x, y, block x, y, angle. Outcomes: block x, y, angle, agent x,
y, coverage. Imports no simulator: a backend is imported when :func:`make_env` builds it."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wmaudit.envs.base import ExactResetEnv
from wmaudit.world.adapter import Adapter
from wmaudit.world.pusht.tasks import FAMILY

F64 = NDArray[np.float64]


def make_env(backend: str, regime: str | None) -> ExactResetEnv:
    if backend == "rapier":
        from wmaudit.world.pusht.rapier_backend import PushTRapier

        return PushTRapier()
    from wmaudit.world.pusht.pymunk_backend import PushTPymunk

    return PushTPymunk()


def outcome_state(outcomes: F64, base: F64) -> F64:
    return np.stack([outcomes[..., 3], outcomes[..., 4], outcomes[..., 0], outcomes[..., 1], outcomes[..., 2]], axis=-1)


def action_features(actions: F64, base: F64) -> F64:
    """The push: the last waypoint minus the waypoint that ends the approach phase (the first
    ``horizon // 3`` steps, as :func:`wmaudit.world.pusht.geometry.candidates` builds them), in
    pixels / 2. From the action sequence alone. The scale is ours: its spread (≈ 66) matches the
    unwhitened PCA latent's, so the predictors do not ignore the action, as they did with the
    earlier end point in [-0.5, 0.5] (README, "PushT model quality")."""
    approach = max(1, actions.shape[-2] // 3)
    return (actions[..., -1, :] - actions[..., approach - 1, :]) / 2.0


def encode(outcomes: F64, base: F64) -> F64:
    b = base[..., None, :]
    turn = outcomes[..., 2] - b[..., 4]
    return np.stack(
        [(outcomes[..., 0] - b[..., 2]) / 100.0, (outcomes[..., 1] - b[..., 3]) / 100.0, np.sin(turn), np.cos(turn),
         (outcomes[..., 3] - b[..., 0]) / 100.0, (outcomes[..., 4] - b[..., 1]) / 100.0, outcomes[..., 5]],
        axis=-1,
    )


def decode(consequence: F64, base: F64) -> F64:
    b = base[..., None, :]
    c = consequence
    return np.stack(
        [b[..., 2] + 100.0 * c[..., 0], b[..., 3] + 100.0 * c[..., 1], b[..., 4] + np.arctan2(c[..., 2], c[..., 3]),
         b[..., 0] + 100.0 * c[..., 4], b[..., 1] + 100.0 * c[..., 5], c[..., 6]],
        axis=-1,
    )


def context(regime: str | None) -> F64:
    return np.zeros(0)


ADAPTER = Adapter(
    environment="pusht", family=FAMILY,
    consequence_fields=("block_dx", "block_dy", "sin_turn", "cos_turn", "agent_dx", "agent_dy", "coverage"),
    env_action_dim=2, action_feature_dim=2, context_dim=0, render_size=96, make_env=make_env,
    outcome_state=outcome_state, action_features=action_features, encode=encode, decode=decode, context=context,
)
