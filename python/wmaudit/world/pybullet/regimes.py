"""The six declared regimes of the PyBullet pushing world: horizon, pusher speed and obstacle
count, each with the descriptor routers see (relative to the in-distribution regime). Plain
data: the registry, protocols and verification read it without PyBullet."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

MAX_OBSTACLES = 3


@dataclass(frozen=True)
class PushRegime:
    """A named, versioned configuration; ``descriptor`` is the router's regime input."""

    name: str
    horizon: int
    speed: float
    obstacles: int
    version: str = "1"

    @property
    def descriptor(self) -> NDArray[np.float64]:
        base = REGIMES["in-distribution"]
        return np.array([self.horizon / base.horizon, self.speed / base.speed, self.obstacles / MAX_OBSTACLES])


REGIMES: dict[str, PushRegime] = {
    r.name: r
    for r in (
        PushRegime("in-distribution", horizon=20, speed=0.25, obstacles=1),
        PushRegime("longer-horizon", horizon=32, speed=0.25, obstacles=1),
        PushRegime("faster-pusher", horizon=20, speed=0.45, obstacles=1),
        PushRegime("more-obstacles", horizon=20, speed=0.25, obstacles=3),
        PushRegime("horizon+velocity", horizon=32, speed=0.45, obstacles=1),
        PushRegime("all-three", horizon=32, speed=0.45, obstacles=3),
    )
}
