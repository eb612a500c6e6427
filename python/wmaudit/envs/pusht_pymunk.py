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
from typing import Any

import numpy as np
from numpy.typing import NDArray

DT = 0.01
SUBSTEPS = 10
K_P, K_V = 100.0, 20.0
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])


def _polygon_area(points: list[tuple[float, float]]) -> float:
    """Shoelace area of a simple polygon (either orientation)."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(points, points[1:] + points[:1]):
        total += x0 * y1 - x1 * y0
    return abs(total) / 2.0


def _clip(subject: list[tuple[float, float]], clip: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Sutherland–Hodgman: the part of ``subject`` inside the convex polygon ``clip``."""
    orientation = 1.0 if sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(clip, clip[1:] + clip[:1])) > 0 else -1.0
    output = subject
    for (ax, ay), (bx, by) in zip(clip, clip[1:] + clip[:1]):
        if not output:
            break

        def side(p: tuple[float, float]) -> float:
            return orientation * ((bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax))

        points, output = output, []
        for p, q in zip(points, points[1:] + points[:1]):
            sp, sq = side(p), side(q)
            if sp >= 0:
                output.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                output.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return output


class PushTPymunk:
    state_dim: int = 5
    action_dim: int = 2
    outcome_fields: tuple[str, ...] = ("block_x", "block_y", "block_angle", "agent_x", "agent_y", "coverage")
    reset_method: str = "rebuild"

    def __init__(self) -> None:
        import pymunk
        from gym_pusht.envs.pusht import PushTEnv, pymunk_to_shapely

        self._pymunk, self._env_cls, self._to_shapely = pymunk, PushTEnv, pymunk_to_shapely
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
        """gym-pusht's reset distribution, redrawn until the agent is clear of the T."""
        rng = np.random.default_rng(seed)
        while True:
            state = np.array([rng.integers(50, 450), rng.integers(50, 450), rng.integers(100, 400),
                              rng.integers(100, 400), rng.uniform(-np.pi, np.pi)], dtype=np.float64)
            space, _, block = self._world(state)  # keep the space alive while its bodies are read
            clear = self._block_geometry(block).distance(self._point(state[:2])) > 20
            del space
            if clear:
                return state

    def _point(self, xy: NDArray[np.float64]) -> Any:
        import shapely

        return shapely.Point(float(xy[0]), float(xy[1]))

    def _block_geometry(self, block: Any) -> Any:
        return self._to_shapely(block, block.shapes)  # type: ignore[attr-defined]

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        """Push through the block's centre from ``count`` evenly spread directions (with a
        seeded jitter): approach a point behind the block for the first third of the horizon,
        then push through it; each candidate displaces and turns the T differently."""
        rng = np.random.default_rng([seed, 3])
        centre = state[2:4] + np.array([-np.sin(state[4]), np.cos(state[4])]) * 45.0  # centre of gravity
        angles = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(count) / count + rng.normal(0, 0.1, count)
        approach = max(1, horizon // 3)
        out = np.empty((count, horizon, 2))
        for k, theta in enumerate(angles):
            d = np.array([np.cos(theta), np.sin(theta)])
            start, end = centre - rng.uniform(90, 130) * d, centre + rng.uniform(40, 110) * d
            t1 = np.linspace(0, 1, approach + 1)[1:, None]
            t2 = np.linspace(0, 1, horizon - approach + 1)[1:, None]
            out[k, :approach] = state[:2] + t1 * (start - state[:2])
            out[k, approach:] = start + t2 * (end - start)
        return np.clip(out, 0, 512)

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        from pymunk import Vec2d

        space, agent, block = self._world(np.asarray(state, dtype=np.float64))
        for target in actions:
            goal = Vec2d(float(target[0]), float(target[1]))
            for _ in range(SUBSTEPS):
                acceleration = K_P * (goal - agent.position) + K_V * (Vec2d(0, 0) - agent.velocity)  # type: ignore[attr-defined]
                agent.velocity += acceleration * DT  # type: ignore[attr-defined]
                space.step(DT)  # type: ignore[attr-defined]
        return np.array([block.position[0], block.position[1], block.angle,  # type: ignore[attr-defined]
                         agent.position[0], agent.position[1], self._coverage(block)])  # type: ignore[attr-defined]

    def _coverage(self, block: object) -> float:
        """Goal coverage, ``area(goal ∩ block) / area(goal)`` as gym-pusht defines it, computed
        by clipping the T's two rectangles pairwise (shapely's overlay is not bit-reproducible
        across processes: its last bit varied here)."""
        goal = self._env_cls.get_goal_pose_body(GOAL_POSE)
        shapes = block.shapes  # type: ignore[attr-defined]
        block_parts = [[tuple(block.local_to_world(v)) for v in shape.get_vertices()] for shape in shapes]  # type: ignore[attr-defined]
        goal_parts = [[tuple(goal.local_to_world(v)) for v in shape.get_vertices()] for shape in shapes]
        overlap = sum(_polygon_area(_clip(g, b)) for g in goal_parts for b in block_parts)
        return overlap / sum(_polygon_area(g) for g in goal_parts)

    def render(self, state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
        """Goal T (light green), block T (slate grey) and agent (blue) on white, rasterized at
        pixel centres of the 512 × 512 world scaled to ``size``."""
        import shapely

        space, _, block = self._world(np.asarray(state, dtype=np.float64))  # noqa: F841 (keeps bodies alive)
        scale = 512.0 / size
        centres = (np.arange(size) + 0.5) * scale
        xs, ys = np.meshgrid(centres, centres)
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        goal = self._to_shapely(self._env_cls.get_goal_pose_body(GOAL_POSE), block.shapes)  # type: ignore[attr-defined]
        image[shapely.contains_xy(goal, xs, ys)] = (144, 238, 144)
        image[shapely.contains_xy(self._block_geometry(block), xs, ys)] = (119, 136, 153)
        image[(xs - state[0]) ** 2 + (ys - state[1]) ** 2 <= 15.0**2] = (65, 105, 225)
        return image
