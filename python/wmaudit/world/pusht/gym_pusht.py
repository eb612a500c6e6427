"""gym-pusht through the gymnasium bridge: the reset and outcome callbacks with which
:func:`wmaudit.envs.gymnasium.from_gymnasium` turns gym-pusht's own env into one whose banks are
byte-identical to ``pusht-pymunk``'s (tested).

gym-pusht's ``reset_to_state`` sets the block's position before its angle; since setting the angle
rotates about the centre of gravity, the block then starts up to 90 px from the requested pose.
:func:`pusht_reset_angle_first` sets the angle first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.world.pusht import geometry
from wmaudit.world.pusht.tasks import OUTCOME_FIELDS

#: Outcome fields of :func:`pusht_outcome`, as ``pusht-pymunk`` names them.
PUSHT_OUTCOME_FIELDS = OUTCOME_FIELDS


def pusht_reset_angle_first(env: Any, state: NDArray[np.float64]) -> tuple[Any, dict[str, Any]]:
    """Reset gym-pusht to exactly ``state``: its own reset (wrappers see a reset), then a fresh
    space from its own ``_setup``, the block's angle set before its position and gym-pusht's one
    settling step. (Its ``reset_to_state`` sets the position first; since setting the angle
    rotates about the centre of gravity, the block then starts up to 90 px from the requested
    position.)"""
    env.reset(seed=0, options={"reset_to_state": state})
    u: Any = env.unwrapped
    u._setup()
    u.agent.position = (float(state[0]), float(state[1]))
    u.block.angle = float(state[4])
    u.block.position = (float(state[2]), float(state[3]))
    u.space.step(u.dt)
    return u.get_obs(), u._get_info()


def pusht_outcome(env: Any, observation: Any, info: dict[str, Any]) -> NDArray[np.float64]:
    """gym-pusht's final block pose (angle not wrapped), agent position and goal coverage (exact
    rectangle clipping, as ``pusht-pymunk``): the fields of :data:`PUSHT_OUTCOME_FIELDS`."""
    u: Any = env.unwrapped
    pose = (float(u.block.position[0]), float(u.block.position[1]), float(u.block.angle))
    return np.array([*pose, float(u.agent.position[0]), float(u.agent.position[1]), geometry.coverage(pose)])
