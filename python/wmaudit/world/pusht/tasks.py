"""The 39-task PushT family: 13 block-displacement targets × 3 losses.

Targets are displacements of the T's pose from its base pose: ``(dx, dy)`` in pixels applied to
the block's body origin and ``dθ`` in radians:

| target | (dx, dy, dθ) |
|---|---|
| 0 | stay: (0, 0, 0) |
| 1–8 | 60 px in the eight compass directions (E, NE, N, ..., SE), no turn |
| 9, 10 | turn in place by +π/4, −π/4 |
| 11, 12 | (+45, +45, +π/4) and (−45, +45, −π/4) |

Units: ``p = |final − target position| / 512 px`` (the side of the 512 × 512 world) and
``a = wrap(final − target angle) / 2π`` (a full turn), so both are fractions of their full range;
the losses are balanced ``p² + a²``, position-weighted ``4p² + a²`` and orientation-weighted
``p² + 4a²``. The scales are ours (the protocol leaves them open): at the protocol's sizes they
put the fixed policies' regret at ≈ 0.03 and priced latency at λ = 0.002/ms at a few percent of
decision cost, the protocol's operating point (README, "Loss units"). Descriptors (the 22 task features routers see): one-hot target (13), one-hot loss
(3), the displacement ``(dx/100, dy/100, sin dθ, cos dθ)`` and the two weights.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wmaudit.tasks.family import TaskFamily

POSITION_SCALE = 512.0  # px: the world's side
ANGLE_SCALE = 2 * np.pi  # rad: a full turn
LOSSES = ("balanced", "position-weighted", "orientation-weighted")
WEIGHTS = np.array([(1.0, 1.0), (4.0, 1.0), (1.0, 4.0)])
_compass = [(60 * np.cos(k * np.pi / 4), 60 * np.sin(k * np.pi / 4), 0.0) for k in range(8)]
TARGETS = np.array(
    [(0.0, 0.0, 0.0), *_compass, (0.0, 0.0, np.pi / 4), (0.0, 0.0, -np.pi / 4), (45.0, 45.0, np.pi / 4), (-45.0, 45.0, -np.pi / 4)]
)
OUTCOME_FIELDS = ("block_x", "block_y", "block_angle", "agent_x", "agent_y", "coverage")


def _loss(outcomes: NDArray[np.float64], states: NDArray[np.float64]) -> NDArray[np.float64]:
    base = states[..., 2:5]  # block x, y, angle of the base state
    final = outcomes[..., None, 0:3]  # (..., 1, 3)
    target = base[..., None, :] + TARGETS  # (..., 13, 3)
    p = np.hypot(final[..., 0] - target[..., 0], final[..., 1] - target[..., 1]) / POSITION_SCALE
    turn = final[..., 2] - target[..., 2]
    a = np.arctan2(np.sin(turn), np.cos(turn)) / ANGLE_SCALE
    per_loss = [w_p * p**2 + w_a * a**2 for w_p, w_a in WEIGHTS]  # each (..., 13)
    return np.stack(per_loss, axis=-1).reshape(*final.shape[:-2], 39)


def _descriptors() -> NDArray[np.float64]:
    rows = []
    for t, (dx, dy, dtheta) in enumerate(TARGETS):
        for k in range(len(LOSSES)):
            rows.append(np.concatenate([np.eye(13)[t], np.eye(3)[k], [dx / 100, dy / 100, np.sin(dtheta), np.cos(dtheta)], WEIGHTS[k]]))
    return np.array(rows)


FAMILY = TaskFamily(
    name="pusht-39",
    tasks=tuple(f"target-{t}/{loss}" for t in range(len(TARGETS)) for loss in LOSSES),
    descriptors=_descriptors(),
    outcome_fields=OUTCOME_FIELDS,
    loss=_loss,
    position_unit="px",
    position_scale=POSITION_SCALE,
    angle_scale=ANGLE_SCALE,
)
