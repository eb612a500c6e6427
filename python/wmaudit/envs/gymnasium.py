"""Bridges between gymnasium environments and wmaudit's exact-reset protocol.

:func:`from_gymnasium` turns a gymnasium env whose state can be set — through a reset option
(gym-pusht's ``options={"reset_to_state": state}``) or a callback ``reset(env, state)`` — into an
:class:`~wmaudit.envs.base.ExactResetEnv` that :func:`wmaudit.banks.generate_bank` can use.
Exactness is proven, not assumed: construction runs :func:`check_exact`, which executes
candidates twice from the same states (the second pass in reverse order, so that anything one
episode leaves behind shows up in the next) and refuses the env with :class:`ExactnessError`
naming the state and the first outcome field that differed. Bank generation then re-executes one
candidate of every state as well.

:func:`to_gymnasium` goes the other way: a wmaudit env as a ``gymnasium.Env``. The protocol only
lets an env execute whole action sequences from a base state, so an episode holds its base state
and the actions taken so far, and ``step(action)`` executes the whole prefix from the base state
again (exact reset makes that the same as continuing); the observation is the outcome vector.
An episode of ``T`` steps costs ``T (T + 1) / 2`` simulated steps — meant for interoperability
and checks, not for training at speed.

gym-pusht sets the block's position before its angle (its reported pose is not the requested one),
so its ``reset_to_state`` option gives other rollouts than ``pusht-pymunk``;
:func:`wmaudit.world.pusht.gym_pusht.pusht_reset_angle_first` is a reset callback that sets the
angle first, after which the bridge reproduces ``pusht-pymunk`` bit for bit (tested).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from importlib import metadata
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from wmaudit.envs.base import ExactResetEnv
from wmaudit.errors import ArgumentError, ArgumentTypeError, NotReady, WmauditError
from wmaudit.seeding import state_seed

F64 = NDArray[np.float64]
#: ``reset(env, state) -> (observation, info)``: put ``env`` in exactly ``state``.
ResetFn = Callable[[gym.Env, F64], tuple[Any, dict[str, Any]]]
#: ``outcome(env, observation, info) -> vector`` after the last step of a candidate.
OutcomeFn = Callable[[gym.Env, Any, dict[str, Any]], ArrayLike]
#: ``candidates(state, seed, count, horizon) -> (count, horizon, action_dim)``.
CandidatesFn = Callable[[F64, int, int, int], ArrayLike]
AFTER_DONE = ("stop", "continue")
#: Seeds of the states :func:`check_exact` replays: bank shard 0's state seeds under this bank seed.
CHECK_BANK_SEED = 0


class ExactnessError(WmauditError, ValueError):
    """An environment that does not reset exactly: names the state and the outcome field."""


def check_exact(env: ExactResetEnv, states: int = 3, *, seed: int = CHECK_BANK_SEED, candidates: int = 3,
                horizon: int = 8) -> int:
    """Execute ``candidates`` candidates of ``states`` states twice from the same state (the second
    pass in reverse order) and require bit-identical outcomes; returns the number of replays
    compared. State ``i`` is ``env.sample_state(state_seed(seed, 0, i))``, as in shard 0 of a bank
    with that seed. Raises :class:`ExactnessError` naming the first state, candidate and outcome
    field that differed."""
    checked = 0
    for index in range(states):
        state_seed_i = state_seed(seed, 0, index)
        state = np.asarray(env.sample_state(state_seed_i), dtype=np.float64)
        actions = np.asarray(env.candidates(state, state_seed_i, candidates, horizon), dtype=np.float64)
        first = [np.asarray(env.execute(state.copy(), a), dtype=np.float64) for a in actions]
        for c in reversed(range(len(actions))):
            again = np.asarray(env.execute(state.copy(), actions[c]), dtype=np.float64)
            checked += 1
            if again.shape != first[c].shape or again.tobytes() != first[c].tobytes():
                raise ExactnessError(_divergence(env, index, state_seed_i, state, c, first[c], again))
    return checked


def _divergence(env: ExactResetEnv, index: int, seed: int, state: F64, candidate: int, a: F64, b: F64) -> str:
    where = f"{env.name}: state {index} (seed {seed}, state {state.tolist()}): candidate {candidate} replayed"
    if a.shape != b.shape:
        return f"{where} gave an outcome of shape {b.shape}, first {a.shape}; the environment does not reset exactly"
    j = int(np.flatnonzero(a.view(np.uint64) != b.view(np.uint64))[0])
    fields = tuple(getattr(env, "outcome_fields", ()))
    field = fields[j] if j < len(fields) else f"outcome[{j}]"
    return (f"{where} from the same state gave a different outcome: {field} was {a[j]!r}, then {b[j]!r}; "
            "the environment does not reset exactly (state it fully in the reset, or reseed what it draws)")


def _flat_size(space: spaces.Space[Any]) -> int:
    return int(spaces.flatdim(space))


def _field_names(space: spaces.Space[Any], size: int) -> tuple[str, ...]:
    if isinstance(space, spaces.Dict):
        names: list[str] = []
        for key, sub in space.spaces.items():
            n = _flat_size(sub)
            names += [str(key)] if n == 1 else [f"{key}[{i}]" for i in range(n)]
        if len(names) == size:
            return tuple(names)
    return tuple(f"obs[{i}]" for i in range(size))


def _default_outcome(env: gym.Env, observation: Any, info: dict[str, Any]) -> F64:
    return np.asarray(spaces.flatten(env.observation_space, observation), dtype=np.float64).ravel()


def uniform_candidates(action_space: spaces.Space[Any]) -> CandidatesFn:
    """Seeded uniform action sequences from a bounded ``Box`` or a ``Discrete`` space:
    ``default_rng([seed, 0x67796d])`` draws ``(count, horizon, action_dim)`` values (the state does
    not enter). Good for checking exactness; for a bank, pass candidates that mean something."""
    if isinstance(action_space, spaces.Box):
        low = np.broadcast_to(action_space.low, action_space.shape).astype(np.float64).ravel()
        high = np.broadcast_to(action_space.high, action_space.shape).astype(np.float64).ravel()
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ArgumentTypeError("candidates: the action space is an unbounded Box; pass candidates=(state, seed, count, horizon) -> actions")

        def box(state: F64, seed: int, count: int, horizon: int) -> F64:
            return np.random.default_rng([seed, 0x67796D]).uniform(low, high, size=(count, horizon, low.size))

        return box
    if isinstance(action_space, spaces.Discrete):
        start, n = int(action_space.start), int(action_space.n)

        def discrete(state: F64, seed: int, count: int, horizon: int) -> F64:
            draws = np.random.default_rng([seed, 0x67796D]).integers(start, start + n, size=(count, horizon, 1))
            return draws.astype(np.float64)

        return discrete
    raise ArgumentTypeError(f"candidates: no default for a {type(action_space).__name__} action space; pass candidates=...")


class GymnasiumExactEnv:
    """A gymnasium env behind the :class:`~wmaudit.envs.base.ExactResetEnv` protocol (build it
    with :func:`from_gymnasium`)."""

    def __init__(
        self,
        env: gym.Env,
        *,
        reset: str | ResetFn,
        sample_state: Callable[[int], ArrayLike] | None = None,
        state_of: Callable[[gym.Env, Any, dict[str, Any]], ArrayLike] | None = None,
        candidates: CandidatesFn | None = None,
        outcome: OutcomeFn | None = None,
        outcome_fields: Sequence[str] | None = None,
        render: Callable[[gym.Env, F64, int], ArrayLike] | None = None,
        reset_seed: int = 0,
        after_done: str = "stop",
        name: str | None = None,
        version: str | None = None,
    ) -> None:
        if not isinstance(env, gym.Env):
            raise ArgumentTypeError(f"env: must be a gymnasium.Env (or an id for gymnasium.make), got {type(env).__name__}")
        if not (isinstance(reset, str) or callable(reset)):
            raise ArgumentTypeError("reset: must be the name of a reset option (e.g. 'reset_to_state') or a callback reset(env, state)")
        if after_done not in AFTER_DONE:
            raise ArgumentError(f"after_done: must be one of {AFTER_DONE}, got {after_done!r}")
        self.env, self._reset_how, self.reset_seed, self.after_done = env, reset, int(reset_seed), after_done
        self._sample_state, self._state_of, self._outcome, self._render = sample_state, state_of, outcome, render
        space = env.action_space
        if isinstance(space, spaces.Box):
            self.action_dim = int(np.prod(space.shape))
        elif isinstance(space, spaces.Discrete):
            self.action_dim = 1
        else:
            raise ArgumentTypeError(f"env: action space {type(space).__name__} is not supported (Box or Discrete)")
        self._candidates = candidates if candidates is not None else uniform_candidates(space)
        spec_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        self.name = name or f"gymnasium:{spec_id}"
        how = f"option {reset!r}" if isinstance(reset, str) else f"callback {getattr(reset, '__qualname__', repr(reset))}"
        self.reset_method = f"gymnasium reset ({how}, seed {self.reset_seed})"
        self.version = version or f"gymnasium {gym.__version__}; {_package_version(env)}; after_done={after_done}"
        probe = self.sample_state(0)
        self.state_dim = int(probe.size)
        size = self.execute(probe, np.zeros((0, self.action_dim))).size
        if outcome_fields is not None:
            self.outcome_fields: tuple[str, ...] = tuple(str(f) for f in outcome_fields)
            if len(self.outcome_fields) != size:
                raise ArgumentError(f"outcome_fields: {len(self.outcome_fields)} names for outcomes of {size} values")
        elif outcome is None:
            self.outcome_fields = _field_names(env.observation_space, size)
        else:
            self.outcome_fields = tuple(f"outcome[{i}]" for i in range(size))

    def reset_to(self, state: ArrayLike) -> tuple[Any, dict[str, Any]]:
        """Put the env in exactly ``state``; returns what its reset returned."""
        target = np.array(state, dtype=np.float64)
        if isinstance(self._reset_how, str):
            return self.env.reset(seed=self.reset_seed, options={self._reset_how: target})
        out = self._reset_how(self.env, target)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise ArgumentTypeError("reset: the callback must return (observation, info), as env.reset does")
        return out

    def sample_state(self, seed: int) -> F64:
        if self._sample_state is not None:
            return np.asarray(self._sample_state(seed), dtype=np.float64).ravel()
        observation, info = self.env.reset(seed=int(seed))
        if self._state_of is not None:
            return np.asarray(self._state_of(self.env, observation, info), dtype=np.float64).ravel()
        return _default_outcome(self.env, observation, info)

    def candidates(self, state: F64, seed: int, count: int, horizon: int) -> F64:
        return np.asarray(self._candidates(state, seed, count, horizon), dtype=np.float64).reshape(count, horizon, self.action_dim)

    def _action(self, row: F64) -> Any:
        space = self.env.action_space
        if isinstance(space, spaces.Discrete):
            value = float(row[0])
            if value != int(value):
                raise ArgumentError(f"actions: a Discrete action must be an integer, got {value}")
            return int(value)
        return np.asarray(row, dtype=np.float64).reshape(space.shape)

    def execute(self, state: F64, actions: F64) -> F64:
        """Reset to ``state``, step every action (with ``after_done="stop"`` the rest of the
        sequence is skipped once a step reports terminated or truncated) and return the outcome of
        the last observation."""
        observation, info = self.reset_to(state)
        for row in np.asarray(actions, dtype=np.float64).reshape(-1, self.action_dim):
            observation, _, terminated, truncated, info = self.env.step(self._action(row))
            if self.after_done == "stop" and (terminated or truncated):
                break
        outcome = self._outcome(self.env, observation, info) if self._outcome is not None else \
            _default_outcome(self.env, observation, info)
        return np.asarray(outcome, dtype=np.float64).ravel()

    def render(self, state: F64, size: int = 96) -> NDArray[np.uint8]:
        if self._render is not None:
            image = np.asarray(self._render(self.env, np.asarray(state, dtype=np.float64), size))
        else:
            self.reset_to(state)
            frame = self.env.render()
            if frame is None:
                raise ArgumentError(f"{self.name}: env.render() returned nothing; make the env with render_mode='rgb_array' "
                                 "or pass render=(env, state, size) -> image")
            image = _resize(np.asarray(frame), size)
        if image.shape != (size, size, 3):
            raise ArgumentError(f"render: expected an image of shape {(size, size, 3)}, got {image.shape}")
        return image.astype(np.uint8)

    def close(self) -> None:
        self.env.close()


def _package_version(env: gym.Env) -> str:
    module = type(env.unwrapped).__module__.split(".")[0]
    for name in (module, module.replace("_", "-")):
        try:
            return f"{name.replace('_', '-')} {metadata.version(name)}"
        except metadata.PackageNotFoundError:
            continue
    return module


def _resize(frame: NDArray[Any], size: int) -> NDArray[Any]:
    """Nearest-pixel resampling at pixel centres (deterministic, NumPy only)."""
    if frame.ndim != 3 or frame.shape[2] < 3:
        raise ArgumentError(f"render: env.render() gave shape {frame.shape}, not an RGB image")
    rows = ((np.arange(size) + 0.5) * frame.shape[0] / size).astype(int)
    cols = ((np.arange(size) + 0.5) * frame.shape[1] / size).astype(int)
    return frame[rows][:, cols, :3]


def from_gymnasium(
    env: gym.Env | str,
    *,
    reset: str | ResetFn,
    sample_state: Callable[[int], ArrayLike] | None = None,
    state_of: Callable[[gym.Env, Any, dict[str, Any]], ArrayLike] | None = None,
    candidates: CandidatesFn | None = None,
    outcome: OutcomeFn | None = None,
    outcome_fields: Sequence[str] | None = None,
    render: Callable[[gym.Env, F64, int], ArrayLike] | None = None,
    reset_seed: int = 0,
    after_done: str = "stop",
    name: str | None = None,
    version: str | None = None,
    check_states: int = 3,
    check_horizon: int = 8,
    make_kwargs: dict[str, Any] | None = None,
) -> GymnasiumExactEnv:
    """A gymnasium env (or an id for ``gymnasium.make(id, **make_kwargs)``) as an exact-reset env.

    - ``reset``: the name of a reset option that takes the state (``env.reset(seed=reset_seed,
      options={reset: state})``; gym-pusht's is ``"reset_to_state"``) or a callback
      ``reset(env, state) -> (observation, info)``. The reset is reseeded with ``reset_seed``
      every time, so an env that draws from its ``np_random`` during an episode draws the same.
    - ``sample_state(seed)``: the base state of a seed. Default: ``env.reset(seed=seed)`` and the
      state read back by ``state_of(env, observation, info)`` (default: the flattened observation).
    - ``candidates(state, seed, count, horizon)``: default :func:`uniform_candidates`.
    - ``outcome(env, observation, info)``: the outcome vector after a candidate's last step.
      Default: the final observation, flattened (``outcome_fields`` are then named after the
      observation space: ``obs[i]``, or ``key[i]`` for a ``Dict`` space).
    - ``after_done``: ``"stop"`` (default) ends a candidate at the first terminated or truncated
      step and takes the outcome there; ``"continue"`` steps every action regardless (a physical
      world such as PushT keeps evolving).
    - ``render(env, state, size)``: default resets to the state and resamples ``env.render()``
      (``render_mode="rgb_array"``) to ``size × size``.

    Construction runs :func:`check_exact` on ``check_states`` states (3 candidates of
    ``check_horizon`` steps, each executed twice) and raises :class:`ExactnessError` if a replay
    differs; ``check_states=0`` skips the proof (bank generation still replays one candidate of
    every state).
    """
    if isinstance(env, str):
        env = gym.make(env, **(make_kwargs or {}))
    elif make_kwargs:
        raise ArgumentError("make_kwargs: only used when env is an id")
    bridge = GymnasiumExactEnv(
        env, reset=reset, sample_state=sample_state, state_of=state_of, candidates=candidates, outcome=outcome,
        outcome_fields=outcome_fields, render=render, reset_seed=reset_seed, after_done=after_done, name=name,
        version=version,
    )
    if check_states:
        check_exact(bridge, states=check_states, horizon=check_horizon)
    return bridge


class ExactResetGymEnv(gym.Env[F64, Any]):
    """A wmaudit exact-reset env as a ``gymnasium.Env`` (build it with :func:`to_gymnasium`).

    - ``reset(seed=None, options=None)``: an episode starts from ``options["state"]`` if given,
      else ``sample_state(options["state_seed"])``, else ``sample_state`` of a seed drawn from the
      env's ``np_random`` (seeded by ``seed``, as gymnasium does). The observation is the outcome
      of executing no action (``execute(state, actions[:0])``); ``info`` has ``state`` and
      ``state_seed``.
    - ``step(action)``: appends ``action`` and executes the whole prefix from the base state; the
      observation is that outcome, the reward ``reward(outcome)`` (default 0.0), ``terminated``
      is False, ``truncated`` is True once ``horizon`` actions were taken (never when ``horizon``
      is None).
    - ``render()`` (``render_mode="rgb_array"``): the base state's observation image (the protocol
      renders base states only).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, env: ExactResetEnv, *, horizon: int | None = None, reward: Callable[[F64], float] | None = None,
                 action_space: spaces.Space[Any] | None = None, render_mode: str | None = None,
                 render_size: int = 96) -> None:
        if not isinstance(env, ExactResetEnv):
            raise ArgumentTypeError(f"env: must implement wmaudit.envs.ExactResetEnv, got {type(env).__name__}")
        if render_mode not in (None, "rgb_array"):
            raise ArgumentError(f"render_mode: only 'rgb_array' is supported, got {render_mode!r}")
        self.exact_env, self.horizon, self.reward_fn = env, horizon, reward
        self.render_mode, self.render_size = render_mode, render_size
        self.action_space = action_space or spaces.Box(-np.inf, np.inf, (env.action_dim,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(env.outcome_fields),), np.float64)
        self._state: F64 | None = None
        self._actions: list[F64] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[F64, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        state_seed: int | None = None
        if "state" in options:
            self._state = np.array(options["state"], dtype=np.float64)
        else:
            state_seed = int(options["state_seed"]) if "state_seed" in options else int(self.np_random.integers(0, 2**63))
            self._state = np.asarray(self.exact_env.sample_state(state_seed), dtype=np.float64)
        self._actions = []
        observation = self._observe()
        return observation, {"state": self._state.copy(), "state_seed": state_seed}

    def _observe(self) -> F64:
        assert self._state is not None
        actions = np.array(self._actions, dtype=np.float64).reshape(len(self._actions), self.exact_env.action_dim)
        return np.asarray(self.exact_env.execute(self._state.copy(), actions), dtype=np.float64)

    def step(self, action: Any) -> tuple[F64, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise NotReady("step: call reset() first")
        self._actions.append(np.asarray(action, dtype=np.float64).reshape(self.exact_env.action_dim))
        observation = self._observe()
        reward = 0.0 if self.reward_fn is None else float(self.reward_fn(observation))
        truncated = self.horizon is not None and len(self._actions) >= self.horizon
        return observation, reward, False, truncated, {"state": self._state.copy(), "step": len(self._actions)}

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        if self.render_mode is None or self._state is None:
            return None
        return self.exact_env.render(self._state, self.render_size)

    def close(self) -> None:
        close = getattr(self.exact_env, "close", None)
        if callable(close):
            close()


def to_gymnasium(env: ExactResetEnv, *, horizon: int | None = None, reward: Callable[[F64], float] | None = None,
                 action_space: spaces.Space[Any] | None = None, render_mode: str | None = None,
                 render_size: int = 96) -> ExactResetGymEnv:
    """``env`` as a ``gymnasium.Env`` (see :class:`ExactResetGymEnv` for what reset and step do).
    ``action_space`` defaults to an unbounded float64 ``Box`` of ``env.action_dim``."""
    return ExactResetGymEnv(env, horizon=horizon, reward=reward, action_space=action_space, render_mode=render_mode,
                            render_size=render_size)


__all__ = [
    "ExactResetGymEnv",
    "ExactnessError",
    "GymnasiumExactEnv",
    "check_exact",
    "from_gymnasium",
    "to_gymnasium",
    "uniform_candidates",
]
