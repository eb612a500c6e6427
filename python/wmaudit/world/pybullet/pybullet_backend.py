"""The controlled PyBullet pushing world: a box pushed by a velocity-controlled sphere on a
plane among 0..k static obstacles, under six declared regimes.

Exact reset: a scene is built once per base state (its obstacle layout fixes the body count),
saved with ``saveState`` and restored before every candidate; the pusher's velocity command is
re-issued at every substep, so nothing PyBullet leaves out of a saved state (motor targets,
constraints) matters. Measured here, restore is not always bit-exact once earlier candidates
have made contacts (a later replay can differ in the last bits), so bank generation, which
replays one candidate per state, falls back to rebuilding the scene before every candidate
when that happens and records it in the shard manifest (``bank.reset``). Rebuilding is exact.

Physics: DIRECT mode, gravity −9.81, fixed 1/240 s step, 50 solver iterations,
``deterministicOverlappingPairs=1``, sleeping off, primitive shapes only. One control step is
``substeps`` physics steps; an action is the pusher's planar velocity (m/s), clipped to the
regime's speed.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.errors import ArgumentError
from wmaudit.world.pybullet.regimes import MAX_OBSTACLES, REGIMES
from wmaudit.world.pybullet.tasks import OUTCOME_FIELDS

BOX_HALF = 0.05
PUSHER_RADIUS = 0.02
OBSTACLE_HALF = 0.03
NO_OBSTACLE_CLEARANCE = 1.0


@contextlib.contextmanager
def _quiet_stdout() -> Any:
    """PyBullet prints to the C-level stdout when it connects; keep CLI output clean."""
    saved = os.dup(1)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


class PyBulletPush:
    action_dim: int = 2
    # box x, y, yaw; pusher x, y; obstacle count; obstacle centres (x, y) padded to MAX_OBSTACLES.
    state_dim: int = 6 + 2 * MAX_OBSTACLES
    outcome_fields: tuple[str, ...] = OUTCOME_FIELDS

    def __init__(self, regime: str = "in-distribution", substeps: int = 10, reset_method: str = "restore"):
        import pybullet
        from pybullet_utils import bullet_client

        if regime not in REGIMES:
            raise ArgumentError(f"regime: {regime!r} is not one of {', '.join(REGIMES)}")
        if reset_method not in ("restore", "rebuild"):
            raise ArgumentError(f"reset_method: must be 'restore' or 'rebuild', got {reset_method!r}")
        self.regime = REGIMES[regime]
        self.substeps = substeps
        self.reset_method = reset_method
        self.name = f"pybullet-push/{self.regime.name}"
        self.version = f"pybullet {pybullet.getAPIVersion()} regime {self.regime.version}"
        self._p = pybullet
        with _quiet_stdout():
            self._client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._scene: tuple[bytes, int, int, list[int], int] | None = None
        if reset_method == "restore" and not self._restore_is_exact():
            self.reset_method = "rebuild (restoreState was not bit-exact here)"

    def fallback_to_rebuild(self, where: str) -> bool:
        """Bank generation found restore not bit-exact at ``where``: rebuild scenes from now on."""
        if self.reset_method != "restore":
            return False
        self.reset_method = f"rebuild (restoreState was not bit-exact at {where})"
        self._scene = None
        return True

    def _restore_is_exact(self) -> bool:
        """Probe once: a rollout from a fresh scene must equal two rollouts from its restored
        saved state, bit for bit; otherwise this environment rebuilds scenes instead."""
        state = self.sample_state(0)
        actions = self.candidates(state, 0, 1, self.regime.horizon)[0]
        self.reset_method = "rebuild (probe)"
        fresh = self.execute(state, actions)
        self.reset_method = "restore"
        self._scene = None
        first, second = self.execute(state, actions), self.execute(state, actions)
        self._scene = None
        return fresh.tobytes() == first.tobytes() == second.tobytes()

    # --- scene -------------------------------------------------------------------------------

    def _build(self, state: NDArray[np.float64]) -> tuple[int, int, list[int]]:
        c, p = self._client, self._p
        c.resetSimulation()
        c.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSolverIterations=50, deterministicOverlappingPairs=1)
        c.setGravity(0, 0, -9.81)
        c.createMultiBody(0, c.createCollisionShape(p.GEOM_PLANE))
        box = c.createMultiBody(
            0.5, c.createCollisionShape(p.GEOM_BOX, halfExtents=[BOX_HALF] * 3),
            basePosition=[state[0], state[1], BOX_HALF], baseOrientation=c.getQuaternionFromEuler([0, 0, state[2]]),
        )
        pusher = c.createMultiBody(1.0, c.createCollisionShape(p.GEOM_SPHERE, radius=PUSHER_RADIUS),
                                   basePosition=[state[3], state[4], PUSHER_RADIUS])
        obstacles = []
        shape = c.createCollisionShape(p.GEOM_BOX, halfExtents=[OBSTACLE_HALF, OBSTACLE_HALF, BOX_HALF])
        for k in range(int(state[5])):
            obstacles.append(c.createMultiBody(0, shape, basePosition=[state[6 + 2 * k], state[7 + 2 * k], BOX_HALF]))
        for body in (box, pusher):
            c.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING)
        c.changeDynamics(pusher, -1, lateralFriction=0.0)
        return box, pusher, obstacles

    def _reset(self, state: NDArray[np.float64]) -> tuple[int, int, list[int]]:
        if not self.reset_method.startswith("restore"):
            return self._build(state)
        key = state.tobytes()
        if self._scene is None or self._scene[0] != key:
            box, pusher, obstacles = self._build(state)
            self._scene = (key, box, pusher, obstacles, self._client.saveState())
        # Every candidate, the first included, starts from the restored saved state.
        _, box, pusher, obstacles, saved = self._scene
        self._client.restoreState(saved)
        return box, pusher, obstacles

    # --- the ExactResetEnv protocol ------------------------------------------------------------

    def sample_state(self, seed: int) -> NDArray[np.float64]:
        """Box near the centre with a random yaw, pusher behind it, obstacles ahead of it."""
        rng = np.random.default_rng(seed)
        box = rng.uniform(-0.05, 0.05, 2)
        yaw = rng.uniform(-np.pi, np.pi)
        heading = rng.uniform(-np.pi, np.pi)
        pusher = box - (BOX_HALF + PUSHER_RADIUS + rng.uniform(0.03, 0.08)) * np.array([np.cos(heading), np.sin(heading)])
        obstacles = np.zeros(2 * MAX_OBSTACLES)
        for k in range(self.regime.obstacles):
            angle = heading + rng.uniform(-0.9, 0.9)
            obstacles[2 * k:2 * k + 2] = box + rng.uniform(0.18, 0.34) * np.array([np.cos(angle), np.sin(angle)])
        return np.concatenate([box, [yaw], pusher, [self.regime.obstacles], obstacles])

    def candidates(self, state: NDArray[np.float64], seed: int, count: int, horizon: int) -> NDArray[np.float64]:
        """Velocity sequences aimed at the box at spread angular offsets and speeds, each
        turning slowly at its own rate: distinct pushes rather than near-copies."""
        rng = np.random.default_rng([seed, 2])
        to_box = state[:2] - state[3:5]
        aim = np.arctan2(to_box[1], to_box[0])
        offsets = np.linspace(-0.5, 0.5, count) + rng.normal(0, 0.05, count)
        speeds = self.regime.speed * rng.uniform(0.6, 1.0, count)
        turn = rng.uniform(-0.03, 0.03, count)
        t = np.arange(horizon)
        angles = aim + offsets[:, None] + turn[:, None] * t[None, :]
        return np.stack([np.cos(angles), np.sin(angles)], axis=2) * speeds[:, None, None]

    def execute(self, state: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        c = self._client
        box, pusher, obstacles = self._reset(np.asarray(state, dtype=np.float64))
        start = np.array(c.getBasePositionAndOrientation(box)[0][:2])
        clearance = NO_OBSTACLE_CLEARANCE
        for velocity in actions:
            speed = float(np.hypot(velocity[0], velocity[1]))
            if speed > self.regime.speed:
                velocity = velocity * (self.regime.speed / speed)
            for _ in range(self.substeps):
                c.resetBaseVelocity(pusher, [float(velocity[0]), float(velocity[1]), 0.0], [0.0, 0.0, 0.0])
                c.stepSimulation()
                for obstacle in obstacles:
                    for point in c.getClosestPoints(box, obstacle, NO_OBSTACLE_CLEARANCE):
                        clearance = min(clearance, point[8])
        position, orientation = c.getBasePositionAndOrientation(box)
        pusher_position = c.getBasePositionAndOrientation(pusher)[0]
        yaw = c.getEulerFromQuaternion(orientation)[2]
        travel = float(np.hypot(position[0] - start[0], position[1] - start[1]))
        return np.array([position[0], position[1], yaw, pusher_position[0], pusher_position[1], clearance, travel])

    def render(self, state: NDArray[np.float64], size: int = 64) -> NDArray[np.uint8]:
        """A top-down RGB image from the CPU TinyRenderer."""
        c = self._client
        self._reset(np.asarray(state, dtype=np.float64))
        view = c.computeViewMatrix([0, -0.35, 0.6], [0, 0, 0], [0, 0, 1])
        projection = c.computeProjectionMatrixFOV(60, 1, 0.01, 3)
        _, _, rgba, _, _ = c.getCameraImage(size, size, view, projection, renderer=self._p.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()

    def close(self) -> None:
        self._client.disconnect()
