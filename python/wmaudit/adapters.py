"""How one environment's bank arrays become model inputs and back.

An adapter knows, for its environment: which task family scores it; how to build an environment
(per bank: PushT has one bank, PyBullet one per regime); how an outcome re-renders as a state
(the predictors learn future latents from images of the outcome state); the fixed-size action
features a predictor sees per candidate; the physical consequence the calibrators regress
(``encode``) and how a calibrated prediction decodes back into outcome fields the task losses
read (``decode``); and an optional per-bank context vector (the PyBullet regime descriptor).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wmaudit.envs.base import ExactResetEnv
from wmaudit.tasks.family import TaskFamily

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Adapter:
    environment: str
    family: TaskFamily
    #: Names of the consequence features, per candidate.
    consequence_fields: tuple[str, ...]
    env_action_dim: int
    action_feature_dim: int
    context_dim: int
    render_size: int
    make_env: Callable[[str, str | None], ExactResetEnv]  # (backend, regime) -> environment
    outcome_state: Callable[[F64, F64], F64]  # (outcomes (..., C, F), base (..., S)) -> states (..., C, S)
    action_features: Callable[[F64, F64], F64]  # (actions (..., C, H, A), base) -> (..., C, p)
    encode: Callable[[F64, F64], F64]  # (outcomes (..., C, F), base) -> (..., C, K)
    decode: Callable[[F64, F64], F64]  # (consequence (..., C, K), base) -> outcomes (..., C, F)
    context: Callable[[str | None], F64]  # regime -> (context_dim,)


# --- PushT -------------------------------------------------------------------------------------
# State: agent x, y, block x, y, angle. Outcomes: block x, y, angle, agent x, y, coverage.

def _pusht_env(backend: str, regime: str | None) -> ExactResetEnv:
    if backend == "rapier":
        from wmaudit.envs.pusht_rapier import PushTRapier

        return PushTRapier()
    from wmaudit.envs.pusht_pymunk import PushTPymunk

    return PushTPymunk()


def _pusht_outcome_state(outcomes: F64, base: F64) -> F64:
    return np.stack([outcomes[..., 3], outcomes[..., 4], outcomes[..., 0], outcomes[..., 1], outcomes[..., 2]], axis=-1)


def _pusht_action_features(actions: F64, base: F64) -> F64:
    """The push: the last waypoint minus the waypoint that ends the approach phase (the first
    ``horizon // 3`` steps, as :func:`wmaudit.envs.pusht_geometry.candidates` builds them), in
    pixels / 2. From the action sequence alone. The scale is ours: its spread (≈ 66) matches the
    unwhitened PCA latent's, so the predictors do not ignore the action, as they did with the
    earlier end point in [-0.5, 0.5] (README, "PushT model quality")."""
    approach = max(1, actions.shape[-2] // 3)
    return (actions[..., -1, :] - actions[..., approach - 1, :]) / 2.0


def _pusht_encode(outcomes: F64, base: F64) -> F64:
    b = base[..., None, :]
    turn = outcomes[..., 2] - b[..., 4]
    return np.stack(
        [(outcomes[..., 0] - b[..., 2]) / 100.0, (outcomes[..., 1] - b[..., 3]) / 100.0, np.sin(turn), np.cos(turn),
         (outcomes[..., 3] - b[..., 0]) / 100.0, (outcomes[..., 4] - b[..., 1]) / 100.0, outcomes[..., 5]],
        axis=-1,
    )


def _pusht_decode(consequence: F64, base: F64) -> F64:
    b = base[..., None, :]
    c = consequence
    return np.stack(
        [b[..., 2] + 100.0 * c[..., 0], b[..., 3] + 100.0 * c[..., 1], b[..., 4] + np.arctan2(c[..., 2], c[..., 3]),
         b[..., 0] + 100.0 * c[..., 4], b[..., 1] + 100.0 * c[..., 5], c[..., 6]],
        axis=-1,
    )


def _pusht() -> Adapter:
    from wmaudit.tasks.pusht39 import FAMILY

    return Adapter(
        environment="pusht", family=FAMILY,
        consequence_fields=("block_dx", "block_dy", "sin_turn", "cos_turn", "agent_dx", "agent_dy", "coverage"),
        env_action_dim=2, action_feature_dim=2, context_dim=0, render_size=96, make_env=_pusht_env,
        outcome_state=_pusht_outcome_state, action_features=_pusht_action_features,
        encode=_pusht_encode, decode=_pusht_decode, context=lambda regime: np.zeros(0),
    )


# --- PyBullet ----------------------------------------------------------------------------------
# State: box x, y, yaw, pusher x, y, obstacle count, obstacle xy... Outcomes: box x, y, yaw,
# pusher x, y, clearance, travel.

def _pybullet_env(backend: str, regime: str | None) -> ExactResetEnv:
    from wmaudit.envs.pybullet_push import PyBulletPush

    return PyBulletPush(regime or "in-distribution")


def _pybullet_outcome_state(outcomes: F64, base: F64) -> F64:
    b = np.broadcast_to(base[..., None, :], (*outcomes.shape[:-1], base.shape[-1]))
    return np.concatenate([outcomes[..., 0:5], b[..., 5:]], axis=-1)


def _pybullet_action_features(actions: F64, base: F64) -> F64:
    """Mean and final commanded velocity (m/s)."""
    return np.concatenate([actions.mean(axis=-2), actions[..., -1, :]], axis=-1)


def _pybullet_encode(outcomes: F64, base: F64) -> F64:
    return np.stack(
        [outcomes[..., 0], outcomes[..., 1], np.sin(outcomes[..., 2]), np.cos(outcomes[..., 2]), outcomes[..., 3],
         outcomes[..., 4], outcomes[..., 5], outcomes[..., 6]],
        axis=-1,
    )


def _pybullet_decode(consequence: F64, base: F64) -> F64:
    c = consequence
    return np.stack([c[..., 0], c[..., 1], np.arctan2(c[..., 2], c[..., 3]), c[..., 4], c[..., 5], c[..., 6], c[..., 7]], axis=-1)


def _pybullet_context(regime: str | None) -> F64:
    from wmaudit.envs.pybullet_push import REGIMES

    if regime not in REGIMES:
        raise ValueError(f"regime: {regime!r} is not one of {', '.join(REGIMES)}")
    return REGIMES[regime].descriptor


def _pybullet() -> Adapter:
    from wmaudit.tasks.pybullet81 import FAMILY

    return Adapter(
        environment="pybullet", family=FAMILY,
        consequence_fields=("box_x", "box_y", "sin_yaw", "cos_yaw", "pusher_x", "pusher_y", "clearance", "travel"),
        env_action_dim=2, action_feature_dim=4, context_dim=3, render_size=64, make_env=_pybullet_env,
        outcome_state=_pybullet_outcome_state, action_features=_pybullet_action_features,
        encode=_pybullet_encode, decode=_pybullet_decode, context=_pybullet_context,
    )


def adapter(environment: str, family: str | None = None) -> Adapter:
    """The adapter of a built-in environment (``"pusht"``, ``"pybullet"``), or of a user's one
    named ``"module:object"`` (an :class:`Adapter`, or a callable returning one); with a
    ``family`` named ``"module:object"``, that :class:`TaskFamily` scores it instead."""
    from dataclasses import replace

    from wmaudit import plugins

    if environment == "pusht":
        found = _pusht()
    elif environment == "pybullet":
        found = _pybullet()
    elif plugins.is_plugin(environment):
        found = plugins.resolve(environment, "environment.name")
        if not isinstance(found, Adapter) and callable(found):
            found = found()
        if not isinstance(found, Adapter):
            raise plugins.PluginError(f"environment.name: {environment!r} is a {type(found).__name__}, not a wmaudit.adapters.Adapter")
    else:
        raise ValueError(f"environment: {environment!r} has no adapter (known: pusht, pybullet, or 'module:object')")
    if family is not None and plugins.is_plugin(family):
        tasks = plugins.resolve(family, "tasks.family")
        if not isinstance(tasks, TaskFamily):
            raise plugins.PluginError(f"tasks.family: {family!r} is a {type(tasks).__name__}, not a wmaudit.tasks.family.TaskFamily")
        if tasks.outcome_fields != found.family.outcome_fields:
            raise plugins.PluginError(f"tasks.family: {family!r} reads outcome fields {tasks.outcome_fields}, "
                                      f"the environment's are {found.family.outcome_fields}")
        found = replace(found, family=tasks)
    return found
