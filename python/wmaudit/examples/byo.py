"""Bring your own simulator: a gymnasium env made into an exact-reset env for bank generation.

``PuckOnIce`` is a puck on a frictionless-ish table pushed by a force each step, bouncing off the
walls. Its whole state is ``(x, y, vx, vy)`` and ``reset(options={"state": s})`` sets it exactly,
which is all :func:`wmaudit.envs.gymnasium.from_gymnasium` needs. :func:`make_env` is a
module-level factory, so ``generate_bank(make_env, ..., workers=2)`` can send it to worker
processes::

    from wmaudit.banks import BankConfig, generate_bank
    from wmaudit.examples.byo import make_env

    generate_bank(make_env, BankConfig("byo-puck", seed=1, states_per_shard=50, candidates=5, horizon=20),
                  "banks/byo-puck", shards=range(2), workers=2)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from wmaudit.envs.gymnasium import GymnasiumExactEnv, from_gymnasium

SIZE, DT, DRAG = 10.0, 0.05, 0.2


class PuckOnIce(gym.Env[NDArray[np.float64], NDArray[np.float64]]):
    """State and observation ``(x, y, vx, vy)``; action: a force in ``[-1, 1]^2``."""

    def __init__(self) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.state = np.zeros(4)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        if options and "state" in options:
            self.state = np.array(options["state"], dtype=np.float64)
        else:
            self.state = np.concatenate([self.np_random.uniform(0, SIZE, 2), np.zeros(2)])
        return self.state.copy(), {}

    def step(self, action: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        x, v = self.state[:2], self.state[2:]
        v = v + DT * (np.clip(action, -1.0, 1.0) - DRAG * v)
        x = x + DT * v
        for k in range(2):  # bounce off the walls
            if x[k] < 0 or x[k] > SIZE:
                x[k] = -x[k] if x[k] < 0 else 2 * SIZE - x[k]
                v[k] = -v[k]
        self.state = np.concatenate([x, v])
        return self.state.copy(), 0.0, False, False, {}


def sample_state(seed: int) -> NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(1, SIZE - 1, 2), rng.normal(0, 0.5, 2)])


def make_env() -> GymnasiumExactEnv:
    """The exact-reset env (its exactness is checked on construction); candidates are seeded
    uniform force sequences, the outcome the final ``(x, y, vx, vy)``."""
    return from_gymnasium(PuckOnIce(), reset="state", sample_state=sample_state, after_done="continue",
                          outcome_fields=("x", "y", "vx", "vy"), name="byo-puck-on-ice", version="1")
