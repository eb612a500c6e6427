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

The rest makes it a whole audit: :data:`TASKS` (a 16-task family), :data:`ADAPTER` (how outcomes
become consequences and frames), :func:`predictor` (a user's predictor architecture), all named
as ``module:object`` by the protocol ``byo-puck.toml`` beside this file::

    wmaudit run "$(python -c 'import wmaudit.examples as e; print(e.__path__[0])')/byo-puck.toml" --out runs/byo

:data:`WORLD` is the same world as a registry entry (:class:`wmaudit.world.World`), as PushT's
and PyBullet's are: two regimes of the ice's drag, one bank each, whose descriptor the routers
and predictors see; a protocol naming it may declare the bank-stratified scheme
(``tests/protocols/byo-regimes.toml``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from wmaudit.adapters import Adapter
from wmaudit.envs.gymnasium import GymnasiumExactEnv, from_gymnasium
from wmaudit.errors import ArgumentError
from wmaudit.tasks.family import TaskFamily
from wmaudit.world import Preset, Regime, World

SIZE, DT, DRAG = 10.0, 0.05, 0.2
#: The regimes: the ice's drag on the puck (``DRAG`` when no regime is named).
DRAGS = {"low-drag": DRAG, "high-drag": 4 * DRAG}


class PuckOnIce(gym.Env[NDArray[np.float64], NDArray[np.float64]]):
    """State and observation ``(x, y, vx, vy)``; action: a force in ``[-1, 1]^2``."""

    def __init__(self, drag: float = DRAG) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.state = np.zeros(4)
        self.drag = drag

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        if options and "state" in options:
            self.state = np.array(options["state"], dtype=np.float64)
        else:
            self.state = np.concatenate([self.np_random.uniform(0, SIZE, 2), np.zeros(2)])
        return self.state.copy(), {}

    def step(self, action: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        x, v = self.state[:2], self.state[2:]
        v = v + DT * (np.clip(action, -1.0, 1.0) - self.drag * v)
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


def render(env: Any, state: NDArray[np.float64], size: int) -> NDArray[np.uint8]:
    """A top-down frame: the puck (red) and, half a second behind it, where it came from (blue),
    so one frame shows the velocity too."""
    ys, xs = np.mgrid[0:size, 0:size] * (SIZE / size)
    image = np.full((size, size, 3), 200, dtype=np.uint8)
    for (x, y), colour in (((state[0] - 0.5 * state[2], state[1] - 0.5 * state[3]), (40, 40, 220)), ((state[0], state[1]), (220, 40, 40))):
        image[(xs - x) ** 2 + (ys - y) ** 2 <= 0.4**2] = colour
    return image


def make_env(backend: str = "default", regime: str | None = None) -> GymnasiumExactEnv:
    """The exact-reset env (its exactness is checked on construction); candidates are seeded
    uniform force sequences, the outcome the final ``(x, y, vx, vy)``. (``backend`` is what a
    protocol passes; this world has one. ``regime`` is one of :data:`DRAGS`, or None.)"""
    drag, name = (DRAG, "byo-puck-on-ice") if regime is None else (DRAGS[regime], f"byo-puck-on-ice/{regime}")
    return from_gymnasium(PuckOnIce(drag), reset="state", sample_state=sample_state, after_done="continue",
                          outcome_fields=("x", "y", "vx", "vy"), render=render, name=name, version="1")


# --- the audit's parts: tasks, adapter, predictor -----------------------------------------------

OFFSETS = np.array([(2.0 * np.cos(k * np.pi / 4), 2.0 * np.sin(k * np.pi / 4)) for k in range(8)])
PROFILES = ("reach", "reach-and-stop")


def _loss(outcomes: NDArray[np.float64], states: NDArray[np.float64]) -> NDArray[np.float64]:
    """(…, C, 16): squared distance to ``start + offset`` in units of the table's side; the
    ``reach-and-stop`` profile adds the squared final speed (in table sides per second)."""
    target = states[..., None, :2] + OFFSETS  # (…, 1, 8, 2)
    miss = ((outcomes[..., None, :2] - target) ** 2).sum(-1) / SIZE**2  # (…, C, 8)
    speed = (outcomes[..., None, 2:4] ** 2).sum(-1) / SIZE**2
    return np.stack([miss, miss + speed], axis=-1).reshape(*miss.shape[:-1], 16)


def _descriptors() -> NDArray[np.float64]:
    return np.array([np.concatenate([np.eye(8)[t], np.eye(2)[k], OFFSETS[t] / SIZE]) for t in range(8) for k in range(2)])


TASKS = TaskFamily(name="byo-puck-16", tasks=tuple(f"target-{t}/{k}" for t in range(8) for k in PROFILES),
                   descriptors=_descriptors(), outcome_fields=("x", "y", "vx", "vy"), loss=_loss,
                   position_unit="table side", position_scale=SIZE, angle_scale=1.0)


def _encode(outcomes: NDArray[np.float64], base: NDArray[np.float64]) -> NDArray[np.float64]:
    """Consequence a calibrator regresses: displacement and final velocity."""
    return np.concatenate([outcomes[..., :2] - base[..., None, :2], outcomes[..., 2:4]], axis=-1)


def _decode(consequence: NDArray[np.float64], base: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.concatenate([base[..., None, :2] + consequence[..., :2], consequence[..., 2:4]], axis=-1)


ADAPTER = Adapter(
    environment="byo-puck", family=TASKS, consequence_fields=("dx", "dy", "vx", "vy"),
    env_action_dim=2, action_feature_dim=2, context_dim=0, render_size=64, make_env=make_env,
    outcome_state=lambda outcomes, base: outcomes,  # the outcome is the whole state
    action_features=lambda actions, base: actions.mean(axis=-2) * 10.0,  # mean force, O(1..10)
    encode=_encode, decode=_decode, context=lambda regime: np.zeros(0),
)


# --- the same world as a registry entry, with regimes ------------------------------------------

#: One bank per regime: the descriptor is the drag relative to the default; the high-drag banks
#: run longer candidates (a regime may set its own horizon).
REGIMES = (Regime("low-drag", (DRAGS["low-drag"] / DRAG,)), Regime("high-drag", (DRAGS["high-drag"] / DRAG,), horizon=24))


def _drag_descriptor(regime: str | None) -> NDArray[np.float64]:
    descriptors = {r.name: r.descriptor for r in REGIMES}
    return np.asarray(descriptors[regime or REGIMES[0].name], dtype=np.float64)


WORLD = World(
    name="byo-puck",
    adapter=replace(ADAPTER, context_dim=1, context=_drag_descriptor),
    regimes=REGIMES,
    presets={"medium": Preset("wmaudit.examples.byo:predictor", 64, 1), "full": Preset("wmaudit.examples.byo:predictor", 256, 2)},
    horizon=20,
)


def predictor(spec: Any) -> Any:
    """A user's predictor architecture: ``z' = z + g ⊙ h`` with a gate ``g`` and an update ``h``,
    each an MLP of ``spec.layers`` × ``spec.width`` over ``(z, a)``. Its own hyperparameter, read
    from ``spec.options`` (``models.<capacity>.options`` in the protocol): ``activation``,
    ``"gelu"`` (the default) or ``"relu"``."""
    from torch import nn

    activations = {"gelu": nn.GELU, "relu": nn.ReLU}
    activation = spec.options.get("activation", "gelu")
    if activation not in activations:
        raise ArgumentError(f"options.activation: {activation!r} is not one of {sorted(activations)}")

    class GatedResidual(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            def mlp() -> nn.Sequential:
                layers: list[nn.Module] = []
                features = spec.latent_dim + spec.action_dim
                for _ in range(spec.layers):
                    layers += [nn.Linear(features, spec.width), activations[activation]()]
                    features = spec.width
                return nn.Sequential(*layers, nn.Linear(features, spec.latent_dim))
            self.gate, self.update = mlp(), mlp()

        def forward(self, z: Any, a: Any, context: Any = None) -> Any:
            import torch

            x = torch.cat([z, a], dim=-1)
            return z + torch.sigmoid(self.gate(x)) * self.update(x)

    return GatedResidual()
