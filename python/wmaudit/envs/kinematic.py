"""A minimal exact-reset environment: a point pusher moving a disc on a plane.

It is not a physics simulator and not PushT; it exists as the smallest complete implementation
of :class:`~wmaudit.envs.base.ExactResetEnv` — an example to copy when wrapping your own
simulator, and a fast, dependency-free world for exercising bank generation end to end.

Dynamics per step: the pusher moves by the action (clipped to ``max_step``); if it then
overlaps the disc, the disc is pushed out along the contact normal so they just touch.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class KinematicPush:
    name: str = "kinematic-push"
    version: str = "1"
    state_dim: int = 4  # pusher x, y, disc x, y
    action_dim: int = 2
    outcome_fields: tuple[str, ...] = ("disc_x", "disc_y", "pusher_x", "pusher_y", "disc_travel")
    #: The state vector is the whole world, so every execution starts from it exactly.
    reset_method: str = "stateless"

    def __init__(self, radius: float = 1.0, max_step: float = 0.5, arena: float = 10.0):
        self.radius, self.max_step, self.arena = radius, max_step, arena

    def sample_state(self, seed: int) -> NDArray[np.float64]:
        rng = np.random.default_rng(seed)
        disc = rng.uniform(-self.arena / 2, self.arena / 2, 2)
        angle = rng.uniform(0, 2 * np.pi)
        pusher = disc + (self.radius + rng.uniform(0.5, 2.0)) * np.array([np.cos(angle), np.sin(angle)])
        return np.concatenate([pusher, disc])

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        """Pushes aimed at the disc at evenly spread offsets, so candidates move it differently."""
        rng = np.random.default_rng([seed, 1])
        to_disc = state[2:] - state[:2]
        base = np.arctan2(to_disc[1], to_disc[0])
        offsets = np.linspace(-0.8, 0.8, count) + rng.normal(0, 0.05, count)
        speeds = rng.uniform(0.5, 1.0, count) * self.max_step
        steps = np.stack([np.cos(base + offsets), np.sin(base + offsets)], axis=1) * speeds[:, None]
        return np.repeat(steps[:, None, :], horizon, axis=1)

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        pusher, disc = state[:2].copy(), state[2:].copy()
        start = disc.copy()
        for step in actions:
            length = float(np.hypot(step[0], step[1]))
            if length > self.max_step:
                step = step * (self.max_step / length)
            pusher = pusher + step
            gap = disc - pusher
            distance = float(np.hypot(gap[0], gap[1]))
            if 0.0 < distance < self.radius:
                disc = pusher + gap * (self.radius / distance)
        travel = float(np.hypot(*(disc - start)))
        return np.array([disc[0], disc[1], pusher[0], pusher[1], travel])

    def render(self, state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        ys, xs = np.mgrid[0:size, 0:size]
        scale = size / (2 * self.arena)

        def pixel(p: NDArray[np.float64]) -> tuple[float, float]:
            return (p[0] + self.arena) * scale, (self.arena - p[1]) * scale

        dx, dy = pixel(state[2:])
        image[(xs - dx) ** 2 + (ys - dy) ** 2 <= (self.radius * scale) ** 2] = (200, 60, 60)
        px, py = pixel(state[:2])
        image[(xs - px) ** 2 + (ys - py) ** 2 <= max(1.0, 0.2 * scale) ** 2] = (40, 40, 200)
        return image
