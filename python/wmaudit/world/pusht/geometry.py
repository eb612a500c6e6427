"""PushT geometry shared by every backend: the T's polygons, goal coverage, the base-state
distribution, candidate generation and rendering — pure NumPy, so both backends look the same
and sample the same states.

Poses are ``(x, y, angle)`` of the block's body origin (on the bar's edge), as in gym-pusht; a
local vertex ``v`` is at ``R(angle) v + (x, y)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

BAR = ((-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0))
STEM = ((-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0))
CENTRE_OF_GRAVITY = (0.0, 45.0)
AGENT_RADIUS = 15.0
GOAL_POSE = (256.0, 256.0, np.pi / 4)


def t_polygons(pose: tuple[float, float, float] | NDArray[np.float64]) -> list[list[tuple[float, float]]]:
    x, y, angle = (float(v) for v in pose)
    c, s = np.cos(angle), np.sin(angle)
    return [[(c * vx - s * vy + x, s * vx + c * vy + y) for vx, vy in part] for part in (BAR, STEM)]


def polygon_area(points: list[tuple[float, float]]) -> float:
    """Shoelace area of a simple polygon (either orientation)."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(points, points[1:] + points[:1]):
        total += x0 * y1 - x1 * y0
    return abs(total) / 2.0


def clip(subject: list[tuple[float, float]], window: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Sutherland–Hodgman: the part of ``subject`` inside the convex polygon ``window``."""
    orientation = 1.0 if sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(window, window[1:] + window[:1])) > 0 else -1.0
    output = subject
    for (ax, ay), (bx, by) in zip(window, window[1:] + window[:1]):
        if not output:
            break
        points, output = output, []
        sides = [orientation * ((bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax)) for p in points]
        for k, p in enumerate(points):
            q, sp, sq = points[(k + 1) % len(points)], sides[k], sides[(k + 1) % len(points)]
            if sp >= 0:
                output.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                output.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return output


def coverage(pose: tuple[float, float, float] | NDArray[np.float64]) -> float:
    """``area(goal ∩ block) / area(goal)`` (gym-pusht's definition), by exact rectangle clipping;
    the T's two rectangles do not overlap, so pairwise clipped areas add up."""
    goal, block = t_polygons(GOAL_POSE), t_polygons(pose)
    overlap = sum(polygon_area(clip(g, b)) for g in goal for b in block)
    return overlap / sum(polygon_area(g) for g in goal)


def _cross2(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _distance_to_polygon(point: NDArray[np.float64], polygon: list[tuple[float, float]]) -> float:
    p = np.asarray(polygon)
    sides = [_cross2(p[(k + 1) % 4] - p[k], point - p[k]) for k in range(4)]
    inside = all(v <= 0 for v in sides) or all(v >= 0 for v in sides)
    if inside:
        return 0.0
    best = np.inf
    for k in range(4):
        a, b = p[k], p[(k + 1) % 4]
        t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        best = min(best, float(np.hypot(*(point - (a + t * (b - a))))))
    return best


def sample_state(seed: int) -> NDArray[np.float64]:
    """gym-pusht's reset distribution (agent in [50, 450)², block in [100, 400)², angle
    uniform), redrawn until the agent's edge is at least 5 px clear of the T."""
    rng = np.random.default_rng(seed)
    while True:
        state = np.array([rng.integers(50, 450), rng.integers(50, 450), rng.integers(100, 400),
                          rng.integers(100, 400), rng.uniform(-np.pi, np.pi)], dtype=np.float64)
        if min(_distance_to_polygon(state[:2], part) for part in t_polygons(state[2:5])) > AGENT_RADIUS + 5:
            return state


def candidates(state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
    """Push through the block's centre of gravity from ``count`` evenly spread directions (with
    a seeded jitter): approach a point behind the block for the first third of the horizon,
    then push through it; each candidate displaces and turns the T differently."""
    rng = np.random.default_rng([seed, 3])
    centre = state[2:4] + np.array([-np.sin(state[4]), np.cos(state[4])]) * CENTRE_OF_GRAVITY[1]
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


def _inside_convex(polygon: list[tuple[float, float]], xs: NDArray[np.float64], ys: NDArray[np.float64]) -> NDArray[np.bool_]:
    p = np.asarray(polygon)
    signs = []
    for k in range(len(p)):
        a, b = p[k], p[(k + 1) % len(p)]
        signs.append((b[0] - a[0]) * (ys - a[1]) - (b[1] - a[1]) * (xs - a[0]))
    stacked = np.stack(signs)
    return np.all(stacked >= 0, axis=0) | np.all(stacked <= 0, axis=0)


def render(state: NDArray[np.float64], size: int = 96) -> NDArray[np.uint8]:
    """Goal T (light green), block T (slate grey) and agent (blue) on white, sampled at pixel
    centres of the 512 × 512 world scaled to ``size``."""
    centres = (np.arange(size) + 0.5) * (512.0 / size)
    xs, ys = np.meshgrid(centres, centres)
    image = np.full((size, size, 3), 255, dtype=np.uint8)
    for part in t_polygons(GOAL_POSE):
        image[_inside_convex(part, xs, ys)] = (144, 238, 144)
    for part in t_polygons(state[2:5]):
        image[_inside_convex(part, xs, ys)] = (119, 136, 153)
    image[(xs - state[0]) ** 2 + (ys - state[1]) ** 2 <= AGENT_RADIUS**2] = (65, 105, 225)
    return image
