"""PushT on wmaudit's rapier2d replica (crate ``wmaudit-pusht``): the same world, states,
candidates, coverage and rendering as the pymunk backend, a different engine.

Rollouts run in Rust, parallel over states, with the GIL released; each state's world is built
once and every candidate starts from its exact snapshot (restoring is tested to give the same
bits as a fresh build). The engines differ
(solver, contact model), so outcomes agree with pymunk statistically, not bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wmaudit import _core
from wmaudit.world.pusht import geometry
from wmaudit.world.pusht.tasks import OUTCOME_FIELDS


class PushTRapier:
    name: str = "pusht-rapier"
    version: str = "wmaudit-pusht (rapier2d-f64 0.36.1, enhanced-determinism)"
    state_dim: int = 5
    action_dim: int = 2
    outcome_fields: tuple[str, ...] = OUTCOME_FIELDS
    reset_method: str = "snapshot-restore"

    def sample_state(self, seed: int) -> NDArray[np.float64]:
        return geometry.sample_state(seed)

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        return geometry.candidates(state, seed, count, horizon)

    def rollouts(self, states: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Outcomes ``(n_states, candidates, 6)`` for actions ``(n_states, candidates, horizon, 2)``."""
        states = np.ascontiguousarray(states, dtype=np.float64)
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        poses = _core.pusht_rapier_rollouts(states, actions).reshape(actions.shape[0], actions.shape[1], 5)
        cover = np.array([[geometry.coverage(p[:3]) for p in row] for row in poses]).reshape(*poses.shape[:2], 1)
        return np.concatenate([poses, cover], axis=2)

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.rollouts(np.asarray(state)[None, :], np.asarray(actions)[None, None])[0, 0]

    def render(self, state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
        return geometry.render(np.asarray(state, dtype=np.float64), size)
