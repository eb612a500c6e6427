"""PushT on the public simulator: gym-pusht's pymunk world, reset exactly.

The world (walls, kinematic circle agent, T block and its mass properties, zero damping) is built
with gym-pusht's own constructors, so the physics is the public code's. What differs is the
reset: gym-pusht sets the block's position before its angle, and since setting the angle rotates
about the centre of gravity, the pose it reports is not the one requested (gym-pusht issue #16).
Here every candidate starts from a freshly built space with the angle set first, then the
position, followed by the one physics step gym-pusht takes after setting a state.

State: ``(agent_x, agent_y, block_x, block_y, block_angle)`` in gym-pusht's pixel frame. An
action is an absolute agent target; each control step runs 10 substeps of PD control
(``k_p = 100``, ``k_v = 20``, ``dt = 0.01``).
"""

from __future__ import annotations

from importlib import metadata

import numpy as np
from numpy.typing import NDArray

from wmaudit.world.pusht import geometry
from wmaudit.world.pusht.tasks import OUTCOME_FIELDS

DT = 0.01
SUBSTEPS = 10
K_P, K_V = 100.0, 20.0


class PushTPymunk:
    state_dim: int = 5
    action_dim: int = 2
    outcome_fields: tuple[str, ...] = OUTCOME_FIELDS
    reset_method: str = "rebuild"

    def __init__(self) -> None:
        import pymunk
        from gym_pusht.envs.pusht import PushTEnv

        self._pymunk, self._env_cls = pymunk, PushTEnv
        self.name = "pusht-pymunk"
        self.version = f"gym-pusht {metadata.version('gym-pusht')}, pymunk {pymunk.version}"

    def _world(self, state: NDArray[np.float64]) -> tuple[object, object, object]:
        """A fresh space with the state set exactly. Callers must hold the space while they
        use its bodies: pymunk frees them with it."""
        env, pymunk = self._env_cls, self._pymunk
        space = pymunk.Space()
        space.gravity = 0, 0
        space.damping = 0.0
        space.add(*[env.add_segment(space, a, b, 2) for a, b in (((5, 506), (5, 5)), ((5, 5), (506, 5)),
                                                               ((506, 5), (506, 506)), ((5, 506), (506, 506)))])
        agent = env.add_circle(space, (256, 400), 15)
        block, _ = env.add_tee(space, (256, 300), 0)
        agent.position = (float(state[0]), float(state[1]))
        block.angle = float(state[4])
        block.position = (float(state[2]), float(state[3]))
        space.step(DT)
        return space, agent, block

    def sample_state(self, seed: int) -> NDArray[np.float64]:
        return geometry.sample_state(seed)

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        return geometry.candidates(state, seed, count, horizon)

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        from pymunk import Vec2d

        space, agent, block = self._world(np.asarray(state, dtype=np.float64))
        for target in actions:
            goal = Vec2d(float(target[0]), float(target[1]))
            for _ in range(SUBSTEPS):
                acceleration = K_P * (goal - agent.position) + K_V * (Vec2d(0, 0) - agent.velocity)  # type: ignore[attr-defined]
                agent.velocity += acceleration * DT  # type: ignore[attr-defined]
                space.step(DT)  # type: ignore[attr-defined]
        pose = (block.position[0], block.position[1], block.angle)  # type: ignore[attr-defined]
        return np.array([*pose, agent.position[0], agent.position[1], geometry.coverage(pose)])  # type: ignore[attr-defined]


    def render(self, state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
        return geometry.render(np.asarray(state, dtype=np.float64), size)
