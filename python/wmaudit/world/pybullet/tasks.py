"""The 81-task PyBullet family: nine spatial targets for the box × nine loss geometries.

Units: positions in metres (a loss unit is 1 m²), angles in radians (the orientation-weighted
geometry adds ``0.002 yaw²``); clearance and travel in metres. With ``(dx, dy)`` the box's final
offset from the target:

| geometry | loss |
|---|---|
| isotropic | dx² + dy² |
| anisotropic-x | 4 dx² + dy² |
| anisotropic-y | dx² + 4 dy² |
| diagonal-plus | 4 u² + v², u = (dx + dy)/√2, v = (dx − dy)/√2 |
| diagonal-minus | u² + 4 v² |
| movement-regularized | dx² + dy² + 0.5 travel² (travel: how far the box moved) |
| safety-penalized | dx² + dy² + 10 max(0, 0.05 − clearance)² (clearance to the nearest obstacle) |
| orientation-weighted | dx² + dy² + 0.002 yaw² (ours: upright-facing delivery) |
| manhattan | (|dx| + |dy|)² / 2 (ours: axis-aligned corridors) |

Targets: the 3 × 3 grid x, y ∈ {−0.2, 0, 0.2}. Descriptors (11 features): target x, y and a
one-hot of the geometry.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wmaudit.tasks.family import TaskFamily

#: What the PyBullet world reports after a candidate, in this order (the losses read them).
OUTCOME_FIELDS = ("box_x", "box_y", "box_yaw", "pusher_x", "pusher_y", "min_clearance", "box_travel")

GEOMETRIES = (
    "isotropic", "anisotropic-x", "anisotropic-y", "diagonal-plus", "diagonal-minus",
    "movement-regularized", "safety-penalized", "orientation-weighted", "manhattan",
)
TARGETS = np.array([(x, y) for y in (-0.2, 0.0, 0.2) for x in (-0.2, 0.0, 0.2)])
SAFETY_MARGIN = 0.05


def _loss(outcomes: NDArray[np.float64], states: NDArray[np.float64]) -> NDArray[np.float64]:
    del states  # targets are absolute
    box = outcomes[..., None, 0:2]  # (..., 1, 2)
    d = box - TARGETS  # (..., 9, 2)
    dx, dy = d[..., 0], d[..., 1]
    iso = dx**2 + dy**2
    u, v = (dx + dy) / np.sqrt(2), (dx - dy) / np.sqrt(2)
    yaw, clearance, travel = outcomes[..., None, 2], outcomes[..., None, 5], outcomes[..., None, 6]
    per_geometry = [
        iso,
        4 * dx**2 + dy**2,
        dx**2 + 4 * dy**2,
        4 * u**2 + v**2,
        u**2 + 4 * v**2,
        iso + 0.5 * travel**2,
        iso + 10 * np.maximum(0.0, SAFETY_MARGIN - clearance) ** 2,
        iso + 0.002 * yaw**2,
        (np.abs(dx) + np.abs(dy)) ** 2 / 2,
    ]
    # Task index = target * 9 + geometry.
    return np.stack(per_geometry, axis=-1).reshape(*outcomes.shape[:-1], 81)


def _descriptors() -> NDArray[np.float64]:
    rows = []
    for target in TARGETS:
        for g in range(len(GEOMETRIES)):
            rows.append(np.concatenate([target, np.eye(len(GEOMETRIES))[g]]))
    return np.array(rows)


FAMILY = TaskFamily(
    name="pybullet-81",
    tasks=tuple(f"target-{t}/{g}" for t in range(len(TARGETS)) for g in GEOMETRIES),
    descriptors=_descriptors(),
    outcome_fields=OUTCOME_FIELDS,
    loss=_loss,
    position_unit="m",
    position_scale=1.0,
    angle_scale=1.0,
)
