"""Before a protocol runs: import every plugin it names and try each on a few generated states.

``wmaudit protocol check`` and the start of ``wmaudit run`` (before any bank is generated) call
:func:`check_plugins`. For each component a protocol names as ``module:object`` it imports it and
tries it where a run would otherwise trip over it much later:

* the environment (``environment.name``, a :class:`~wmaudit.world.World` or an
  :class:`~wmaudit.world.adapter.Adapter`): for every bank ``make_env(backend, regime)``, then on
  :data:`STATES` states ``sample_state``, ``candidates`` and ``execute`` — shapes, dtypes,
  finiteness, determinism in the seed, and the exact-reset replay (every candidate executed again
  from the same state gives the same bits) — ``render``, and the adapter's ``outcome_state``,
  ``action_features``, ``encode``/``decode`` and ``context`` on what those gave;
* the task family (``tasks.family``, or the family a user's adapter carries): its declared task
  count and loss scales, its task names and descriptors, and its losses of the environment's
  outcomes (one per task and candidate, finite), directly and through ``decode(encode(...))``;
* each predictor architecture (``models.<capacity>.architecture``): built from the
  :class:`~wmaudit.models.predictors.PredictorSpec` the run would build, one forward and backward
  pass on a dummy batch (output type, shape, dtype, finiteness, gradient) and its MAC count.

The first failure is a :class:`PluginCheckError`: one line naming the protocol file, the field,
the plugin, what is wrong and what to fix. Nothing is written. Built-in components are not run
(their own tests cover them), and a capacity the protocol takes frozen (``frozen =
"module:loader"``, no ``architecture``) is checked where its loader is loaded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit import plugins
from wmaudit.adapters import adapter as load_adapter
from wmaudit.errors import WmauditError
from wmaudit.protocol import Protocol, ProtocolError, check_environment
from wmaudit.seeding import state_seed
from wmaudit.world.adapter import Adapter
from wmaudit.world.registry import World, load_world

#: States each bank's environment is tried on.
STATES = 3
#: Rows of the dummy batch a predictor architecture is run on.
DUMMY_BATCH = 8
CAPACITIES = ("medium", "full")


class PluginCheckError(ProtocolError):
    """A plugin that does not do what its field needs; one line: file, field, plugin, what to fix."""


@dataclass(frozen=True)
class Checked:
    """One plugin that passed: its field, its name and what was tried."""

    field: str
    plugin: str
    what: str

    def line(self) -> str:
        return f"{self.field} {self.plugin}: {self.what}"


def named_plugins(protocol: Protocol) -> list[tuple[str, str]]:
    """``(field, module:object)`` of every plugin the protocol names that this module checks."""
    named = [(field, name) for field, name in (("environment.name", protocol.environment),
                                               ("tasks.family", protocol.task_family)) if plugins.is_plugin(name)]
    for capacity in CAPACITIES:
        architecture = _architecture(protocol, capacity)
        if architecture is not None and plugins.is_plugin(architecture):
            named.append((f"models.{capacity}.architecture", architecture))
    return named


def _architecture(protocol: Protocol, capacity: str) -> str | None:
    """The capacity's architecture; None for a frozen capacity, which has none."""
    architecture = getattr(getattr(protocol, capacity), "architecture", None)
    return architecture if isinstance(architecture, str) else None


def check_plugins(protocol: Protocol) -> list[Checked]:
    """Import and try every plugin ``protocol`` names (see the module doc); what passed, or a
    :class:`PluginCheckError` at the first failure. A protocol naming none imports nothing."""
    named = dict(named_plugins(protocol))
    if not named:
        return []
    world, adapter = _load(protocol)
    check_environment(protocol, world, adapter.family)
    checker = _Checker(protocol)
    checked = []
    if "environment.name" in named or "tasks.family" in named:
        checked += checker.world(world, adapter)
    for capacity in CAPACITIES:
        field = f"models.{capacity}.architecture"
        if field in named:
            checked.append(checker.architecture(adapter, capacity, named[field]))
    return checked


def _load(protocol: Protocol) -> tuple[World, Adapter]:
    try:
        world = load_world(protocol.environment)
        return world, load_adapter(protocol.environment, protocol.task_family)
    except WmauditError as err:
        raise PluginCheckError(f"{protocol.path}: {err}") from None
    except Exception as err:  # a user's factory (a callable returning the entry) failed
        raise PluginCheckError(f"{protocol.path}: environment.name: {protocol.environment!r}: loading it raised "
                               f"{type(err).__name__}: {_one_line(err)}") from err


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _shape(value: Any) -> str:
    return str(tuple(int(n) for n in np.shape(value)))


class _Checker:
    def __init__(self, protocol: Protocol):
        self.protocol = protocol

    def fail(self, field: str, plugin: str, problem: str) -> PluginCheckError:
        return PluginCheckError(f"{self.protocol.path}: {field}: {plugin!r}: {problem}")

    def call(self, field: str, plugin: str, what: str, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, the user's code: whatever it raises is one line naming ``what`` was called."""
        try:
            return fn(*args)
        except WmauditError as err:
            raise self.fail(field, plugin, f"{what}: {_one_line(err)}") from err
        except Exception as err:
            raise self.fail(field, plugin, f"{what} raised {type(err).__name__}: {_one_line(err)}") from err

    def array(self, field: str, plugin: str, what: str, value: Any, shape: tuple[int, ...], meaning: str) -> NDArray[np.float64]:
        """``value`` as finite float64 of exactly ``shape``, else one line saying what it should be."""
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(field, plugin, f"{what} returned a {type(value).__name__}, not an array of numbers; "
                                           f"return {meaning}") from None
        if array.shape != shape:
            raise self.fail(field, plugin, f"{what} returned shape {_shape(array)}, expected {shape}; return {meaning}")
        if not np.isfinite(array).all():
            bad = int(np.flatnonzero(~np.isfinite(array.ravel()))[0])
            raise self.fail(field, plugin, f"{what} returned a non-finite value ({float(array.ravel()[bad])}) at flat "
                                           f"index {bad}; return finite numbers")
        return array

    # --- the environment and its task family ----------------------------------------------------

    def world(self, world: World, adapter: Adapter) -> list[Checked]:
        p = self.protocol
        shard = p.development_shards[0] if p.development_shards else p.audit_shards[0]  # nothing tried is kept
        seeds = [state_seed(p.shard_seed, shard, i) for i in range(STATES)]
        checked = []
        for bank, regime in world.banks(p.regimes):
            horizon = world.bank_horizon(regime, p.horizon)
            env, base, actions, outcomes, reset = self.environment(adapter, regime, seeds, horizon)
            self.adapter_functions(adapter, env, regime, base, actions, outcomes)
            self.family(adapter, base, outcomes)
            checked.append(Checked("environment.name", p.environment,
                                   f"bank {bank}: {STATES} states × {p.candidates} candidates × {horizon} steps, "
                                   f"every candidate replayed bit for bit ({reset}); adapter and task family agree"))
        if plugins.is_plugin(p.task_family):
            checked.append(Checked("tasks.family", p.task_family,
                                   f"{len(adapter.family.tasks)} tasks, losses of every candidate finite"))
        return checked

    def environment(self, adapter: Adapter, regime: str | None, seeds: list[int],
                    horizon: int) -> tuple[Any, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], str]:
        p, field, name = self.protocol, "environment.name", self.protocol.environment
        env = self.call(field, name, f"make_env({p.backend!r}, {regime!r})", adapter.make_env, p.backend, regime)
        fields = self.env_attributes(env, adapter)
        state_dim, action_dim = int(env.state_dim), int(env.action_dim)
        base, actions, outcomes = [], [], []
        reset = "exact restore"
        for seed in seeds:
            state = self.array(field, name, f"sample_state({seed})", self.call(field, name, f"sample_state({seed})",
                               env.sample_state, seed), (state_dim,), f"one state of state_dim = {state_dim} values")
            again = np.asarray(self.call(field, name, f"sample_state({seed})", env.sample_state, seed), dtype=np.float64)
            if again.tobytes() != state.tobytes():
                raise self.fail(field, name, f"sample_state({seed}) gave a different state when called again; derive "
                                             "everything it draws from the seed")
            what = f"candidates(state, {seed}, {p.candidates}, {horizon})"
            expected = (p.candidates, horizon, action_dim)
            candidates = self.array(field, name, what, self.call(field, name, what, env.candidates, state.copy(), seed,
                                    p.candidates, horizon), expected,
                                    f"one action sequence per candidate, (candidates, horizon, action_dim) = {expected}")
            again = self.call(field, name, what, env.candidates, state.copy(), seed, p.candidates, horizon)
            if np.asarray(again, dtype=np.float64).tobytes() != candidates.tobytes():
                raise self.fail(field, name, f"{what} gave different candidates when called again; derive them from "
                                             "the state and the seed only")
            executed = self.replay(env, state, candidates, fields, seed)
            if executed is None:
                fallback = getattr(env, "fallback_to_rebuild", None)
                if fallback is None or not self.call(field, name, "fallback_to_rebuild", fallback,
                                                     f"the plugin check, state seed {seed}"):
                    raise self.replay_failure(env, state, candidates, fields, seed)
                reset = f"after falling back to {getattr(env, 'reset_method', 'a slower reset')}"
                executed = self.replay(env, state, candidates, fields, seed)
                if executed is None:
                    raise self.replay_failure(env, state, candidates, fields, seed)
            frame = self.call(field, name, "render(state, render_size)", env.render, state, adapter.render_size)
            self.frame(frame, adapter.render_size, "render(state, render_size)")
            base.append(state)
            actions.append(candidates)
            outcomes.append(executed)
        return env, np.stack(base), np.stack(actions), np.stack(outcomes), reset

    def env_attributes(self, env: Any, adapter: Adapter) -> tuple[str, ...]:
        field, name = "environment.name", self.protocol.environment
        for attribute in ("name", "version"):
            if not isinstance(getattr(env, attribute, None), str):
                raise self.fail(field, name, f"make_env returned an environment without a string {attribute!r} "
                                             "(recorded in every shard manifest)")
        for attribute in ("state_dim", "action_dim"):
            value = getattr(env, attribute, None)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise self.fail(field, name, f"make_env returned an environment whose {attribute} is "
                                             f"{value if value is None else type(value).__name__ + ' ' + str(value)}, "
                                             "not a positive integer")
        for method in ("sample_state", "candidates", "execute", "render"):
            if not callable(getattr(env, method, None)):
                raise self.fail(field, name, f"make_env returned an environment without {method}() "
                                             "(see wmaudit.envs.ExactResetEnv)")
        fields = tuple(getattr(env, "outcome_fields", None) or ())
        if not fields or not all(isinstance(f, str) for f in fields):
            raise self.fail(field, name, "make_env returned an environment without outcome_fields (one name per "
                                         "entry of the outcome execute returns)")
        family = adapter.family
        if fields != tuple(family.outcome_fields):
            plugin_field, plugin = (("tasks.family", self.protocol.task_family) if plugins.is_plugin(self.protocol.task_family)
                                    else (field, name))
            raise self.fail(plugin_field, plugin, f"the task family reads outcome fields {tuple(family.outcome_fields)}, "
                                                  f"but the environment's outcomes are {fields}; list the "
                                                  "environment's outcome fields, in its order")
        if int(env.action_dim) != adapter.env_action_dim:
            raise self.fail(field, name, f"the adapter's env_action_dim is {adapter.env_action_dim}, but the "
                                         f"environment's action_dim is {int(env.action_dim)}; make them equal")
        return fields

    def replay(self, env: Any, state: NDArray[np.float64], candidates: NDArray[np.float64], fields: tuple[str, ...],
               seed: int) -> NDArray[np.float64] | None:
        """Every candidate's outcome, executed from copies of ``state``; None when executing them
        again, in reverse order, does not give the same bits."""
        field, name = "environment.name", self.protocol.environment
        what = f"execute(state, candidates[c]) for state seed {seed}"
        expected = (len(fields),)
        first = [self.array(field, name, what, self.call(field, name, what, env.execute, state.copy(), a), expected,
                            f"one value per outcome field {fields}") for a in candidates]
        for c in reversed(range(len(candidates))):
            again = np.asarray(self.call(field, name, what, env.execute, state.copy(), candidates[c]), dtype=np.float64)
            if again.shape != first[c].shape or again.tobytes() != first[c].tobytes():
                return None
        return np.stack(first)

    def replay_failure(self, env: Any, state: NDArray[np.float64], candidates: NDArray[np.float64],
                       fields: tuple[str, ...], seed: int) -> PluginCheckError:
        field, name = "environment.name", self.protocol.environment
        what = f"execute(state, candidates[c]) for state seed {seed}"
        for c, actions in enumerate(candidates):
            a = np.asarray(self.call(field, name, what, env.execute, state.copy(), actions), dtype=np.float64)
            b = np.asarray(self.call(field, name, what, env.execute, state.copy(), actions), dtype=np.float64)
            if a.shape == b.shape and a.tobytes() != b.tobytes():
                j = int(np.flatnonzero(a.view(np.uint64) != b.view(np.uint64))[0])
                return self.fail("environment.name", self.protocol.environment,
                                 f"execute is not an exact reset: candidate {c} of state seed {seed} executed twice "
                                 f"from the same state gave {fields[j]} = {float(a[j])!r}, then {float(b[j])!r}; set "
                                 "the whole simulator state in execute before running the actions")
        return self.fail("environment.name", self.protocol.environment,
                         f"execute is not an exact reset: state seed {seed}'s candidates executed again, in reverse "
                         "order, gave different outcomes (an earlier candidate changed what a later one starts from); "
                         "set the whole simulator state in execute before running the actions")

    def frame(self, frame: Any, size: int, what: str) -> None:
        array = np.asarray(frame)
        if array.shape != (size, size, 3) or array.dtype != np.uint8:
            raise self.fail("environment.name", self.protocol.environment,
                            f"{what} returned {array.dtype} of shape {_shape(array)}, expected uint8 of shape "
                            f"({size}, {size}, 3) (an RGB image of the adapter's render_size)")

    def adapter_functions(self, adapter: Adapter, env: Any, regime: str | None, base: NDArray[np.float64],
                          actions: NDArray[np.float64], outcomes: NDArray[np.float64]) -> None:
        field, name = "environment.name", self.protocol.environment
        n, c = outcomes.shape[:2]
        s, f, k = base.shape[1], outcomes.shape[2], len(adapter.consequence_fields)
        after = self.array(field, name, "adapter.outcome_state(outcomes, base)",
                           self.call(field, name, "adapter.outcome_state", adapter.outcome_state, outcomes, base),
                           (n, c, s), "the state each outcome re-renders as, (states, candidates, state_dim)")
        self.frame(self.call(field, name, "render(outcome_state, render_size)", env.render, after[0, 0], adapter.render_size),
                   adapter.render_size, "render(outcome_state, render_size)")
        self.array(field, name, "adapter.action_features(actions, base)",
                   self.call(field, name, "adapter.action_features", adapter.action_features, actions, base),
                   (n, c, adapter.action_feature_dim),
                   f"(states, candidates, action_feature_dim = {adapter.action_feature_dim})")
        consequence = self.array(field, name, "adapter.encode(outcomes, base)",
                                 self.call(field, name, "adapter.encode", adapter.encode, outcomes, base), (n, c, k),
                                 f"one value per consequence field {adapter.consequence_fields}, (states, candidates, {k})")
        self.array(field, name, "adapter.decode(consequence, base)",
                   self.call(field, name, "adapter.decode", adapter.decode, consequence, base), (n, c, f),
                   f"outcomes again, (states, candidates, outcome fields = {f})")
        self.array(field, name, f"adapter.context({regime!r})",
                   self.call(field, name, "adapter.context", adapter.context, regime), (adapter.context_dim,),
                   f"a vector of the adapter's context_dim = {adapter.context_dim}")

    def family(self, adapter: Adapter, base: NDArray[np.float64], outcomes: NDArray[np.float64]) -> None:
        family = adapter.family
        field, name = (("tasks.family", self.protocol.task_family) if plugins.is_plugin(self.protocol.task_family)
                       else ("environment.name", self.protocol.environment))
        tasks = tuple(family.tasks)
        if len(set(tasks)) != len(tasks):
            raise self.fail(field, name, "names a task twice; give every task its own name")
        unprofiled = [t for t in tasks if "/" not in str(t)]
        if unprofiled:
            raise self.fail(field, name, f"task {unprofiled[0]!r} has no profile: name each task 'target/profile' "
                                         "(the part after the first '/' groups the per-profile rows)")
        descriptors = np.asarray(family.descriptors, dtype=np.float64)
        if descriptors.ndim != 2 or descriptors.shape[0] != len(tasks) or not np.isfinite(descriptors).all():
            raise self.fail(field, name, f"descriptors have shape {_shape(descriptors)}; give one finite row per "
                                         f"task, ({len(tasks)}, features)")
        n, c = outcomes.shape[:2]
        expected = (n, c, len(tasks))
        meaning = f"one loss per candidate and task, (states, candidates, tasks = {len(tasks)})"
        self.array(field, name, f"loss(outcomes {_shape(outcomes)}, states)",
                   self.call(field, name, "loss(outcomes, states)", family.losses, outcomes, base), expected, meaning)
        decoded = self.call(field, name, "adapter.decode(adapter.encode(outcomes, base), base)",
                            lambda: adapter.decode(adapter.encode(outcomes, base), base))
        self.array(field, name, "loss(decode(encode(outcomes)), states)",
                   self.call(field, name, "loss(decode(encode(outcomes)), states)", family.losses, decoded, base),
                   expected, meaning)

    # --- a predictor architecture ---------------------------------------------------------------

    def architecture(self, adapter: Adapter, capacity: str, name: str) -> Checked:
        field, p = f"models.{capacity}.architecture", self.protocol
        try:
            import torch

            from wmaudit.models.predictors import PredictorSpec, build_predictor, macs_per_candidate, parameter_count
        except ModuleNotFoundError:
            raise self.fail(field, name, "checking a predictor architecture needs torch: pip install 'wmaudit[models]'") from None
        model = getattr(p, capacity)
        # The spec a run builds for it (wmaudit.pipeline.develop.predictor_spec): a plugin's name unchanged.
        spec = self.call(field, name, "PredictorSpec", lambda: PredictorSpec(
            architecture=name, width=model.width, layers=model.layers, heads=model.heads,  # type: ignore[arg-type]
            action_dim=adapter.action_feature_dim, latent_dim=p.pca_dim, context_dim=adapter.context_dim,
            options=dict(model.options)))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            module = self.call(field, name, f"{name}(spec)", build_predictor, spec)
        parameters = parameter_count(module)
        if parameters == 0:
            raise self.fail(field, name, "the module has no parameters; training needs at least one")
        generator = torch.Generator().manual_seed(0)
        z = torch.randn(DUMMY_BATCH, spec.latent_dim, generator=generator)
        a = torch.randn(DUMMY_BATCH, spec.action_dim, generator=generator)
        context = torch.randn(DUMMY_BATCH, spec.context_dim, generator=generator) if spec.context_dim else None
        module.train()
        out = self.call(field, name, "forward(z, a, context)", module, z, a, context)
        expected = (DUMMY_BATCH, spec.latent_dim)
        if not isinstance(out, torch.Tensor):
            raise self.fail(field, name, f"forward(z, a, context) returned a {type(out).__name__}, not a torch.Tensor; "
                                         f"return the predicted future latent, shape (rows, latent_dim)")
        if tuple(out.shape) != expected:
            raise self.fail(field, name, f"forward(z, a, context) on a dummy batch of {DUMMY_BATCH} returned shape "
                                         f"{tuple(out.shape)}, expected {expected}: one predicted future latent of "
                                         f"latent_dim = {spec.latent_dim} (the encoder's pca_dim) per row")
        if out.dtype != torch.float32:
            raise self.fail(field, name, f"forward(z, a, context) returned {out.dtype}, expected torch.float32 "
                                         "(the dtype of z)")
        if not bool(torch.isfinite(out).all()):
            raise self.fail(field, name, f"forward(z, a, context) returned a non-finite value for a finite dummy batch "
                                         f"(N(0, 1) latents, actions and context, weights of seed 0); check divisions, "
                                         "logarithms and square roots")
        if not out.requires_grad:
            raise self.fail(field, name, "forward(z, a, context) returned a tensor that does not depend on the "
                                         "module's parameters; training could not change it")
        self.call(field, name, "backward through forward(z, a, context)", lambda: out.square().mean().backward())
        module.eval()
        with torch.no_grad():
            one = self.call(field, name, "forward on one row in eval mode", module, z[:1], a[:1],
                            None if context is None else context[:1])
        if not isinstance(one, torch.Tensor) or tuple(one.shape) != (1, spec.latent_dim):
            raise self.fail(field, name, f"forward(z, a, context) on one row in eval mode returned shape "
                                         f"{tuple(getattr(one, 'shape', ()))}, expected (1, {spec.latent_dim})")
        if not bool(torch.isfinite(one).all()):
            raise self.fail(field, name, "forward(z, a, context) on one row in eval mode returned a non-finite value; "
                                         "check divisions, logarithms and square roots")
        macs = self.call(field, name, "counting its MACs (one forward under torch's FlopCounterMode)",
                         macs_per_candidate, spec)
        return Checked(field, name, f"{parameters:,} parameters, {macs:,} MACs per candidate; forward and backward of "
                                    f"a dummy batch of {DUMMY_BATCH} give {expected} float32")


__all__ = ["CAPACITIES", "DUMMY_BATCH", "STATES", "Checked", "PluginCheckError", "check_plugins", "named_plugins"]
