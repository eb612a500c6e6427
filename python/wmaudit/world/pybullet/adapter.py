"""PyBullet's adapter. State: box x, y, yaw, pusher x, y, obstacle count, obstacle xy...
Outcomes: box x, y, yaw, pusher x, y, clearance, travel. The context is the bank's regime
descriptor. Imports no simulator: PyBullet is imported when :func:`make_env` builds a world."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wmaudit.envs.base import ExactResetEnv
from wmaudit.errors import ArgumentError
from wmaudit.world.adapter import Adapter
from wmaudit.world.pybullet.regimes import REGIMES
from wmaudit.world.pybullet.tasks import FAMILY

F64 = NDArray[np.float64]


def make_env(backend: str, regime: str | None) -> ExactResetEnv:
    from wmaudit.world.pybullet.pybullet_backend import PyBulletPush

    return PyBulletPush(regime or "in-distribution")


def outcome_state(outcomes: F64, base: F64) -> F64:
    b = np.broadcast_to(base[..., None, :], (*outcomes.shape[:-1], base.shape[-1]))
    return np.concatenate([outcomes[..., 0:5], b[..., 5:]], axis=-1)


def action_features(actions: F64, base: F64) -> F64:
    """Mean and final commanded velocity (m/s)."""
    return np.concatenate([actions.mean(axis=-2), actions[..., -1, :]], axis=-1)


def encode(outcomes: F64, base: F64) -> F64:
    return np.stack(
        [outcomes[..., 0], outcomes[..., 1], np.sin(outcomes[..., 2]), np.cos(outcomes[..., 2]), outcomes[..., 3],
         outcomes[..., 4], outcomes[..., 5], outcomes[..., 6]],
        axis=-1,
    )


def decode(consequence: F64, base: F64) -> F64:
    c = consequence
    return np.stack([c[..., 0], c[..., 1], np.arctan2(c[..., 2], c[..., 3]), c[..., 4], c[..., 5], c[..., 6], c[..., 7]], axis=-1)


def context(regime: str | None) -> F64:
    if regime not in REGIMES:
        raise ArgumentError(f"regime: {regime!r} is not one of {', '.join(REGIMES)}")
    return REGIMES[regime].descriptor


ADAPTER = Adapter(
    environment="pybullet", family=FAMILY,
    consequence_fields=("box_x", "box_y", "sin_yaw", "cos_yaw", "pusher_x", "pusher_y", "clearance", "travel"),
    env_action_dim=2, action_feature_dim=4, context_dim=3, render_size=64, make_env=make_env,
    outcome_state=outcome_state, action_features=action_features, encode=encode, decode=decode, context=context,
)
