"""How closely the rapier2d PushT replica follows the public pymunk simulator.

Both engines run the same queries (base states and five candidates from the shared generator,
horizon 30). Reported: quantiles of the final block position error (px) and angle error (deg)
over all candidate rollouts, and, for each of the 39 tasks, how often the two engines' true
consequences pick the same best candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wmaudit.seeding import state_seed
from wmaudit.tasks import decisions
from wmaudit.world.pusht.pymunk_backend import PushTPymunk
from wmaudit.world.pusht.rapier_backend import PushTRapier
from wmaudit.world.pusht.tasks import FAMILY


@dataclass(frozen=True)
class Fidelity:
    queries: int
    position_error: NDArray[np.float64]  # per rollout, px
    angle_error: NDArray[np.float64]  # per rollout, degrees
    agreement: NDArray[np.float64]  # per task: fraction of queries with the same best candidate

    def to_dict(self) -> dict[str, object]:
        q = [0.5, 0.9, 0.99]
        pos, ang = np.quantile(self.position_error, q), np.quantile(self.angle_error, q)
        return {"queries": self.queries, "rollouts": int(self.position_error.size),
                "position_error_px": {"median": float(pos[0]), "p90": float(pos[1]), "p99": float(pos[2])},
                "angle_error_deg": {"median": float(ang[0]), "p90": float(ang[1]), "p99": float(ang[2])},
                "agreement": {task: float(a) for task, a in zip(FAMILY.tasks, self.agreement)},
                "agreement_mean": float(self.agreement.mean())}

    def table(self) -> str:
        q = [0.5, 0.9, 0.99]
        pos, ang = np.quantile(self.position_error, q), np.quantile(self.angle_error, q)
        lines = [
            f"rapier replica vs pymunk on {self.queries} PushT queries ({self.position_error.size} rollouts, horizon 30)",
            "| measure | median | p90 | p99 |",
            "|---|---|---|---|",
            f"| final block position error (px) | {pos[0]:.2f} | {pos[1]:.2f} | {pos[2]:.2f} |",
            f"| final block angle error (deg) | {ang[0]:.2f} | {ang[1]:.2f} | {ang[2]:.2f} |",
            f"best-candidate agreement over the 39 tasks: mean {self.agreement.mean():.1%}, "
            f"min {self.agreement.min():.1%} ({FAMILY.tasks[int(self.agreement.argmin())]}), max {self.agreement.max():.1%}",
        ]
        return "\n".join(lines)


def compare_pusht_backends(queries: int = 500, seed: int = 0, candidates: int = 5, horizon: int = 30) -> Fidelity:
    rapier, pymunk = PushTRapier(), PushTPymunk()
    states = np.stack([rapier.sample_state(state_seed(seed, 0, i)) for i in range(queries)])
    actions = np.stack([rapier.candidates(s, state_seed(seed, 0, i), candidates, horizon) for i, s in enumerate(states)])
    fast = rapier.rollouts(states, actions)
    slow = np.stack([[pymunk.execute(s, a) for a in acts] for s, acts in zip(states, actions)])
    position = np.hypot(fast[..., 0] - slow[..., 0], fast[..., 1] - slow[..., 1]).ravel()
    turn = fast[..., 2] - slow[..., 2]
    angle = np.degrees(np.abs(np.arctan2(np.sin(turn), np.cos(turn)))).ravel()
    pick_fast = decisions(FAMILY.losses(fast, states), axis=1)
    pick_slow = decisions(FAMILY.losses(slow, states), axis=1)
    return Fidelity(queries, position, angle, (pick_fast == pick_slow).mean(axis=0))
