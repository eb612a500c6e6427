"""The exact-reset environment protocol.

An environment samples a base state from a seed, proposes candidate action sequences for it,
and executes any candidate from exactly that state. "Exactly" is the contract: executing the
same candidate from the same state twice gives bit-identical outcomes, which bank generation
checks on every state. PushT (pymunk and rapier) and the PyBullet world implement this; so can a
user's own simulator.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@runtime_checkable
class ExactResetEnv(Protocol):
    #: Backend identity recorded in every shard manifest, e.g. ``"pusht-rapier"``.
    name: str
    #: Version of the backend and its physics, recorded with it.
    version: str
    state_dim: int
    action_dim: int
    #: Names of the outcome vector's entries (final object pose, agent pose, coverage, ...).
    outcome_fields: tuple[str, ...]

    def sample_state(self, seed: int) -> NDArray[np.float64]:
        """The base state for ``seed`` (shape ``(state_dim,)``); deterministic in the seed."""
        ...

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        """``count`` candidate action sequences, shape ``(count, horizon, action_dim)``,
        deterministic in the state and seed."""
        ...

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Reset to exactly ``state``, run ``actions`` (``(horizon, action_dim)``) and return the
        physical outcome (shape ``(len(outcome_fields),)``)."""
        ...

    def render(self, state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
        """An RGB observation of ``state``, shape ``(size, size, 3)``, deterministic."""
        ...
