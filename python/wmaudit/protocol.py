"""Declared audit protocols (``audit/*.toml``, format ``wmaudit-protocol/1``).

A protocol fixes in advance everything the seal will hash: environment and backend, shards and
seeds, the task family, encoder, models, router, prices, latency measurement, inference and
gates. :func:`load_protocol` validates a file against this schema; an unknown key or a bad value
is a :class:`ProtocolError` naming the file and the key.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from wmaudit import plugins
from wmaudit._files import open_regular_file
from wmaudit._schema import Node
from wmaudit.analysis.design import BONFERRONI, ROMANO_WOLF
from wmaudit.errors import WmauditError
from wmaudit.gates import GATE_KINDS
from wmaudit.models.frozen import OBSERVATIONS, WEIGHTS_SUFFIXES
from wmaudit.routing import policies
from wmaudit.routing.routers import STATES
from wmaudit.stats.bootstrap import PRIMARY_SCHEMES
from wmaudit.world.registry import World, WorldError, builtin_names, builtin_world

FORMAT = "wmaudit-protocol/1"
POLICIES = tuple(policies.POLICIES)
ROUTERS = tuple(policies.SCORE_ROUTERS)
_ID = re.compile(r"[a-z0-9][a-z0-9.+-]{0,63}")
#: The largest protocol file read: a declared protocol is a few kilobytes of TOML.
MAX_PROTOCOL_BYTES = 1 << 20


class ProtocolError(WmauditError, ValueError):
    """A protocol file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Model:
    """A capacity wmaudit trains: an architecture and its size."""

    architecture: str
    width: int
    layers: int
    heads: int | None
    #: A user's architecture's own hyperparameters (``options = { dropout = 0.1 }``): names and
    #: JSON scalars, in declared order, handed over in :class:`~wmaudit.models.predictors.PredictorSpec`.
    options: tuple[tuple[str, str | int | float | bool], ...] = ()


@dataclass(frozen=True)
class Frozen:
    """A capacity the protocol takes as it is (``frozen = "module:loader"``): the loader, its
    weights files as declared (relative to the protocol file's directory; one for every
    checkpoint pair, or one per pair), what the model observes (``state`` or ``frames``) and
    whether a ridge calibrator is fit on its output (:mod:`wmaudit.models.frozen`)."""

    loader: str
    weights: tuple[str, ...]
    observation: str
    calibrate: bool

    def weights_for(self, checkpoint_index: int) -> str:
        """The weights file of the ``checkpoint_index``-th checkpoint pair."""
        return self.weights[checkpoint_index if len(self.weights) > 1 else 0]


@dataclass(frozen=True)
class Comparison:
    name: str
    candidate: str
    reference: str
    primary: bool


@dataclass(frozen=True)
class Gate:
    name: str
    kind: str
    comparisons: tuple[str, ...]
    bound: float
    #: Part of the protocol's decision rule (every required gate, jointly); otherwise a
    #: separately reported criterion.
    required: bool = True


@dataclass(frozen=True)
class Splits:
    """Per bank, in shard order: predictor training ``[0, P)``, calibration ``[P, P + K)`` (both
    inside router training ``[0, T)``), router validation ``[T, T + V)`` (thresholds only) and
    predictor validation ``[T, T + Pv)`` (epoch selection)."""

    predictor_training: slice
    calibration: slice
    training: slice
    validation: slice
    predictor_validation: slice


class InferentialFamily:
    """The family of a protocol's comparisons, for a simulator protocol and a table audit's alike."""

    comparisons: tuple[Comparison, ...]
    gates: tuple[Gate, ...]
    correction: str
    alpha: float

    @property
    def family_size(self) -> int:
        """Comparisons in the inferential family (the Bonferroni divisor, or the stepdown's family,
        when corrected)."""
        return sum(c.primary for c in self.comparisons) if self.correction != "none" else 1

    def family_fields(self, comparison: Comparison) -> dict[str, Any]:
        """How ``comparison``'s upper bound is corrected: primary comparisons form the family
        (Bonferroni's, or the Romano–Wolf stepdown's, testing each against the bound of the
        ``upper_below`` gates that name it; None: no such gate, never rejected, only bounded); a
        secondary one is alone."""
        stepdown = self.correction == ROMANO_WOLF and comparison.primary
        return {"family_size": self.family_size if comparison.primary else 1,
                "correction": ROMANO_WOLF if stepdown else BONFERRONI,
                "hypothesis_bound": hypothesis_bounds(self.comparisons, self.gates).get(comparison.name) if stepdown else None}

    @property
    def upper_level(self) -> float:
        return 1 - self.alpha / self.family_size

    @property
    def correction_summary(self) -> str:
        """The family's upper-bound level, in words (for ``protocol check``)."""
        if self.correction == ROMANO_WOLF:
            return (f"Romano–Wolf stepdown (upper quantiles between {self.upper_level:.6g} and "
                    f"{1 - self.alpha:.6g})")
        return f"upper quantile {self.upper_level:.6g}"


@dataclass(frozen=True)
class Protocol(InferentialFamily):
    path: Path
    id: str
    description: str
    development_from: str | None
    environment: str
    backend: str
    candidates: int
    horizon: int
    regimes: tuple[str, ...]
    states_per_shard: int
    shard_seed: int
    development_shards: tuple[int, ...]
    audit_shards: tuple[int, ...]
    training_states: int
    validation_states: int
    calibration_states: int
    predictor_training_states: int
    predictor_validation_states: int
    task_family: str
    #: The family's task count: a built-in family's from the registry, a plugin family's as declared
    #: (``[tasks] count``); a plugin's loss scales as declared. The run checks both against the
    #: family it imports; verification reads them without importing it.
    task_count: int
    task_scales: tuple[float | None, float | None]
    #: None (with ``pca_dim`` 0) when no capacity is trained: then no encoder runs.
    encoder: str | None
    pca_dim: int
    encoder_input_size: int
    medium: Model | Frozen
    full: Model | Frozen
    checkpoint_seeds: tuple[int, ...]
    training: dict[str, Any]
    router_candidate: str
    router_hidden: tuple[int, ...]
    router_max_iter: int
    #: ``True`` (held-out rows, scikit-learn's), ``False`` or ``"states"`` (held-out states, ours).
    router_early_stopping: bool | str
    #: Score routers to fit beyond those the comparisons use (a later confirmation may reuse them).
    router_fit: tuple[str, ...]
    threshold_quantiles: int
    price_grid: tuple[float, ...]
    primary_price: float
    latency: dict[str, Any]
    scheme: str
    reps: int
    bootstrap_seed: int
    interval: tuple[float, float]
    alpha: float
    correction: str
    crossed_sensitivity: bool
    matched_count_draws: int
    comparisons: tuple[Comparison, ...]
    gates: tuple[Gate, ...]
    #: Where bank shards and per-checkpoint development run: a Ray address, "auto" or "local"
    #: (``[execution] ray``); None runs them in this process. Outputs are the same bytes either way.
    ray: str | None = None
    #: Development states per bank held out of every fit and selection for ``wmaudit plan``
    #: (``[shards] planning_states``; 0: none, and the development is what it always was).
    planning_states: int = 0

    @property
    def planning(self) -> slice:
        """Per bank, in shard order, the planning states ``[T + V, T + V + K)``: after router
        validation, which is the last state any fit or selection reads."""
        start = self.training_states + self.validation_states
        return slice(start, start + self.planning_states)

    @property
    def splits(self) -> Splits:
        p, k = self.predictor_training_states, self.calibration_states
        t, v = self.training_states, self.validation_states
        return Splits(slice(0, p), slice(p, p + k), slice(0, t), slice(t, t + v), slice(t, t + self.predictor_validation_states))

    @property
    def policies_used(self) -> set[str]:
        """The candidate and every policy a comparison names."""
        used = {self.router_candidate}
        for c in self.comparisons:
            used |= {c.candidate, c.reference}
        return used

    @property
    def score_routers(self) -> list[str]:
        """Score routers to fit (those the comparisons use and those declared in ``router.fit``), candidate first."""
        used = self.policies_used | set(self.router_fit)
        ordered = dict.fromkeys([self.router_candidate, *policies.SCORE_ROUTERS])
        return [p for p in ordered if p in used and p in policies.SCORE_ROUTERS]

    def model(self, capacity: str) -> Model | Frozen:
        """The declaration of ``capacity`` (``"medium"`` or ``"full"``)."""
        return self.medium if capacity == "medium" else self.full

    def frozen(self, capacity: str) -> Frozen:
        """The frozen declaration of ``capacity``; a :class:`ProtocolError` if it is trained."""
        model = self.model(capacity)
        if not isinstance(model, Frozen):
            raise ProtocolError(f"{self.path}: models.{capacity}: is an architecture wmaudit trains, not a frozen model")
        return model

    def trained(self, capacity: str) -> Model:
        """The architecture of ``capacity``; a :class:`ProtocolError` if it is frozen."""
        model = self.model(capacity)
        if not isinstance(model, Model):
            raise ProtocolError(f"{self.path}: models.{capacity}: is a frozen model, not an architecture wmaudit trains")
        return model

    @property
    def trained_capacities(self) -> tuple[str, ...]:
        """The capacities wmaudit trains (an architecture), Medium first."""
        return tuple(c for c in ("medium", "full") if isinstance(self.model(c), Model))

    @property
    def frozen_capacities(self) -> tuple[str, ...]:
        """The capacities taken as they are (``frozen``), Medium first."""
        return tuple(c for c in ("medium", "full") if isinstance(self.model(c), Frozen))

    @property
    def frozen_frames(self) -> bool:
        """Whether a frozen capacity observes rendered frames (the banks' base frames are then kept)."""
        return any(m.observation == "frames" for m in (self.medium, self.full) if isinstance(m, Frozen))

    @property
    def architectures(self) -> tuple[str, ...]:
        """The architectures of the trained capacities (the only user modules a checkpoint may name)."""
        return tuple(m.architecture for m in (self.medium, self.full) if isinstance(m, Model))

    def summary(self) -> str:
        primary = [c.name for c in self.comparisons if c.primary]
        frozen = "".join(f", {c} frozen ({m.loader}, {m.observation}{', calibrated' if m.calibrate else ''}, "
                         f"{len(m.weights)} weights file(s))"
                         for c in self.frozen_capacities for m in [self.model(c)] if isinstance(m, Frozen))
        return (f"{self.id}: {self.environment}/{self.backend}, {len(self.audit_shards)} audit shard(s) of "
                f"{self.states_per_shard} states, {len(self.checkpoint_seeds)} checkpoint pairs{frozen}, {self.scheme} "
                f"bootstrap ({self.reps} reps, seed {self.bootstrap_seed}), {len(primary)} primary comparison(s), "
                f"{self.correction_summary}, {len(self.gates)} gate(s)")


def read_protocol_file(path: str | Path) -> bytes:
    """A protocol file's bytes: a regular file (a FIFO is refused, never waited on) of at most
    :data:`MAX_PROTOCOL_BYTES`, which also bounds what is read from a file that grows meanwhile."""
    path = Path(path)
    try:
        with open_regular_file(path) as handle:
            size = os.fstat(handle.fileno()).st_size
            data = handle.read(MAX_PROTOCOL_BYTES + 1) if size <= MAX_PROTOCOL_BYTES else b""
    except OSError as err:
        raise ProtocolError(f"{path}: cannot read ({err.strerror or err})") from None
    if size > MAX_PROTOCOL_BYTES or len(data) > MAX_PROTOCOL_BYTES:
        raise ProtocolError(f"{path}: larger than the {MAX_PROTOCOL_BYTES}-byte limit on protocol files "
                            f"({max(size, len(data))} bytes)")
    return data


def load_protocol(path: str | Path) -> Protocol:
    path = Path(path)
    return parse_protocol(read_protocol_file(path), path)


def parse_protocol(data: bytes, path: str | Path) -> Protocol:
    """A protocol from the bytes of its file (``path`` names it in errors and is recorded)."""
    path = Path(path)
    try:
        # newlines translated as a text-mode read does (what the protocol was always parsed from)
        raw = tomllib.loads(data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ProtocolError(f"{path}: not valid TOML ({err})") from None
    except (RecursionError, MemoryError):
        # tomllib parses nested arrays and inline tables recursively
        raise ProtocolError(f"{path}: not valid TOML (nested too deeply or too large for the parser)") from None
    try:
        return _parse(path, raw)
    except ProtocolError as err:
        raise ProtocolError(f"{path}: {err}") from None


def _parse(path: Path, raw: dict[str, Any]) -> Protocol:
    top = Node(raw, label="protocol file", error=ProtocolError).object()
    head = _head(top["protocol"].object())
    env = top["environment"].object()
    world = builtin_world(env["name"].string())  # None for a user's environment: not imported here
    environment = _environment(env, world)
    shards = _shards(top["shards"].object(), developing=head["development_from"] is None)
    tasks = _tasks(top["tasks"].object(), world)
    encoder = _encoder(top["encoder"].object()) if "encoder" in top else {"encoder": None, "pca_dim": 0, "encoder_input_size": 0}
    models = _models(top["models"].object())
    router = _router(top["router"].object())
    prices = _prices(top["prices"].object())
    latency = _latency(top["latency"].object())
    inference = _inference(top["inference"].object(), world.schemes if world is not None else PRIMARY_SCHEMES)
    comparisons = _comparisons(top["comparisons"], inference["matched_count_draws"])
    gates = _gates(top.get("gates", []), [c.name for c in comparisons])
    _check_family(inference, comparisons, gates)
    execution = top.get("execution", {}).object()
    ray = execution.get("ray", None).string() if "ray" in execution else None
    execution.done()
    top.done()
    protocol = Protocol(path=path, **tasks, comparisons=comparisons, gates=gates, latency=latency, ray=ray, **head,
                        **environment, **shards, **encoder, **models, **router, **prices, **inference)
    _check_frozen(protocol)
    return protocol


def _tasks(tasks: Node, world: World | None) -> dict[str, Any]:
    """The task family: the environment's built-in one (its task count from the registry), or a
    user's ``module:object`` (which then declares its task count); stated loss scales must be the
    family's."""
    name = tasks["family"].string()
    if not plugins.is_plugin(name):
        if world is None or world.task_family is None or world.task_count is None:
            raise ProtocolError(f"tasks.family: {name!r} is not one of module:object (the environment has no built-in family)")
        name = tasks["family"].string((world.task_family,))
        _check_units(tasks, world.load_tasks())
        tasks.done()
        return {"task_family": name, "task_count": world.task_count, "task_scales": (None, None)}
    _plugin(name, "tasks.family")
    out = {"task_family": name, "task_count": tasks["count"].integer(1, 1_000_000),
           "task_scales": tuple(tasks[key].finite(0.0) if key in tasks else None for key in ("position_scale", "angle_scale"))}
    tasks.done()
    return out


def _check_units(tasks: Node, family: Any) -> None:
    """A protocol may state the family's loss scales; what it states must be the family's."""
    for key in ("position_scale", "angle_scale"):
        declared = tasks.get(key, getattr(family, key)).finite(0.0)
        if not math.isclose(declared, getattr(family, key), rel_tol=1e-12):
            unit = family.position_unit if key == "position_scale" else "rad"
            raise ProtocolError(f"tasks.{key}: {declared!r}, but the {family.name} family measures losses with "
                                f"{getattr(family, key)!r} {unit}")


def check_environment(protocol: Protocol, world: World, family: Any) -> None:
    """What a run imports must be what its protocol declares: a user's environment (the protocol
    could not look inside it) takes its backend, regimes and scheme; the family has the declared
    task count and loss scales."""
    try:
        if world.backends is not None and protocol.backend not in world.backends:
            raise WorldError(f"environment.backend: {protocol.backend!r} is not a backend of {world.name} "
                             f"(one of {', '.join(world.backends)})")
        world.banks(protocol.regimes)
        if protocol.scheme not in world.schemes:
            raise WorldError(f"inference.scheme: {world.name} allows {', '.join(world.schemes)}, not {protocol.scheme!r}")
    except WorldError as err:
        raise ProtocolError(f"{protocol.path}: {err}") from None
    if len(family.tasks) != protocol.task_count:
        raise ProtocolError(f"{protocol.path}: tasks.count: {protocol.task_count}, but {protocol.task_family!r} "
                            f"has {len(family.tasks)} tasks; declare count = {len(family.tasks)} or fix the family")
    for key, declared in zip(("position_scale", "angle_scale"), protocol.task_scales):
        if declared is not None and not math.isclose(declared, getattr(family, key), rel_tol=1e-12):
            actual = float(getattr(family, key))
            raise ProtocolError(f"{protocol.path}: tasks.{key}: {declared!r}, but {protocol.task_family!r} "
                                f"measures losses with {actual!r}; declare {key} = {actual!r} or fix the family")


def _head(head: Node) -> dict[str, Any]:
    if head["format"].string() != FORMAT:
        raise ProtocolError(f"protocol.format: expected {FORMAT!r}")
    ident = head["id"].string()
    if not _ID.fullmatch(ident):
        raise ProtocolError(f"protocol.id: {ident!r} must be lower-case letters, digits, '.', '+' or '-'")
    out = {"id": ident, "description": head["description"].string(),
           "development_from": head["development_from"].string() if "development_from" in head else None}
    head.done()
    return out


def _plugin(name: str, field: str) -> str:
    """A well-formed ``module:object`` name (nothing is imported here), or a ProtocolError naming ``field``."""
    try:
        return plugins.check_name(name, field)
    except plugins.PluginError as err:
        raise ProtocolError(str(err)) from None


def _environment(env: Node, world: World | None) -> dict[str, Any]:
    """A registered environment's backend and regimes are checked against its entry here; a
    user's (``module:object``, not imported here) against its entry by the run
    (:func:`check_environment`)."""
    environment = env["name"].string()
    if world is None:
        if not plugins.is_plugin(environment):
            env["name"].string(tuple(builtin_names()))
        _plugin(environment, "environment.name")
        backend = env.get("backend", "default").string()
        regimes = env.get("regimes", []).strings()
        for name in regimes:
            if not _ID.fullmatch(name):
                raise ProtocolError(f"environment.regimes: {name!r} must be lower-case letters, digits, '.', '+' or '-'")
    else:
        backend = env["backend"].string(world.backends)
        regimes = env.get("regimes", []).strings(world.regime_names or None)
        try:
            world.banks(regimes)
        except WorldError as err:
            raise ProtocolError(str(err)) from None
    out = {"environment": environment, "backend": backend,
           "candidates": env["candidates"].integer(2, 64), "horizon": env["horizon"].integer(1, 100_000), "regimes": regimes}
    env.done()
    return out


def _shards(shards: Node, developing: bool) -> dict[str, Any]:
    training = shards["training_states"].integer(0, 2**63)
    validation = shards["validation_states"].integer(0, 2**63)
    calibration = shards["calibration_states"].integer(0, 2**63)
    out = {
        "states_per_shard": shards["states_per_shard"].integer(1, 10_000_000), "shard_seed": shards["seed"].integer(0, 2**63),
        "development_shards": shards["development"].integers(0, 2**63), "audit_shards": shards["audit"].integers(0, 2**63),
        "training_states": training, "validation_states": validation, "calibration_states": calibration,
        "predictor_validation_states": shards.get("predictor_validation_states", validation).integer(0, 2**63),
        "predictor_training_states": shards.get("predictor_training_states", max(0, training - calibration)).integer(0, 2**63),
        "planning_states": shards.get("planning_states", 0).integer(0, 2**63),
    }
    shards.done()
    _check_splits(out, developing)
    return out


def _check_splits(s: dict[str, Any], developing: bool) -> None:
    training, validation, calibration = s["training_states"], s["validation_states"], s["calibration_states"]
    predictor_training, predictor_validation = s["predictor_training_states"], s["predictor_validation_states"]
    if predictor_training + calibration > training:
        raise ProtocolError(
            f"shards.predictor_training_states: predictor training + calibration ({predictor_training + calibration}) "
            f"exceed the {training} training states they are drawn from"
        )
    if predictor_validation > validation:
        raise ProtocolError(f"shards.predictor_validation_states: more than the {validation} validation states")
    if developing and (predictor_training == 0 or predictor_validation == 0 or calibration == 0):
        raise ProtocolError("shards.calibration_states: a protocol that develops its own models needs predictor training, "
                            "predictor validation and calibration states")
    development, audit = s["development_shards"], s["audit_shards"]
    if not audit:
        raise ProtocolError("shards.audit: at least one sealed audit shard")
    if set(development) & set(audit):
        raise ProtocolError(f"shards.audit: shard {sorted(set(development) & set(audit))[0]} is also a development shard")
    if developing and training + validation > len(development) * s["states_per_shard"]:
        raise ProtocolError(
            f"shards.training_states: training + validation ({training + validation}) "
            f"exceed the {len(development) * s['states_per_shard']} development states per bank"
        )
    if developing and (training == 0 or validation == 0):
        raise ProtocolError("shards.training_states: a protocol that develops its own routers needs training and validation states")
    planning = s["planning_states"]
    if planning and not developing:
        raise ProtocolError("shards.planning_states: a protocol that takes its development from another run "
                            "(protocol.development_from) holds no states out for planning; plan that run's protocol")
    if planning and training + validation + planning > len(development) * s["states_per_shard"]:
        raise ProtocolError(
            f"shards.planning_states: training + validation + planning ({training + validation + planning}) exceed the "
            f"{len(development) * s['states_per_shard']} development states per bank (shards.development × "
            "shards.states_per_shard); add a development shard or declare fewer")


def _encoder(enc: Node) -> dict[str, Any]:
    out = {"encoder": enc["name"].string(("efficientnet-lite0", "dinov2-vits14")), "pca_dim": enc["pca_dim"].integer(1, 4096),
           "encoder_input_size": enc.get("input_size", 0).integer(0, 4096)}  # 0: the encoder's default
    enc.done()
    return out


def _frozen(r: Node) -> Frozen:
    """``{ frozen = "module:loader", weights = FILE | [FILE, ...], observation = "state" | "frames",
    calibrate = false }``; the files are checked for form only (the run reads them)."""
    if "architecture" in r:
        raise ProtocolError(f"{r.where}: declares both frozen and architecture; a capacity is either a frozen model "
                            "or an architecture wmaudit trains")
    loader = _plugin(r["frozen"].string(), f"{r.where}.frozen")
    declared = r["weights"]
    weights = (declared.string(),) if isinstance(declared.value, str) else declared.strings()
    if not weights:
        raise ProtocolError(f"{declared.where}: names no weights file")
    for name in weights:
        pure = PurePosixPath(name)
        if pure.is_absolute() or ".." in pure.parts or "\\" in name or not pure.parts:
            raise ProtocolError(f"{declared.where}: {name!r} must be a relative path below the protocol file's directory "
                                "(no absolute path, no '..')")
        if pure.suffix.lower() not in WEIGHTS_SUFFIXES:
            raise ProtocolError(f"{declared.where}: {name!r} is not a {', '.join(WEIGHTS_SUFFIXES)} file "
                                "(weights are read as data, never unpickled)")
    model = Frozen(loader, weights, r["observation"].string(OBSERVATIONS), r.get("calibrate", False).boolean())
    r.done()
    return model


def _model(r: Node) -> Model | Frozen:
    r.object()
    if "frozen" in r:
        return _frozen(r)
    architecture = r["architecture"].string()
    if plugins.is_plugin(architecture):
        _plugin(architecture, "models.architecture")
        heads = r["heads"].integer(1, 64) if "heads" in r else None
    else:
        architecture = r["architecture"].string(("residual-mlp", "token-transformer"))
        heads = r["heads"].integer(1, 64) if architecture == "token-transformer" else None
    options: tuple[tuple[str, str | int | float | bool], ...] = ()
    if "options" in r:
        if not plugins.is_plugin(architecture):
            raise r["options"].fail(f"only a user's architecture (module:object) takes options; {architecture} has none")
        options = tuple((key, _option(value)) for key, value in r["options"].members())
    model = Model(architecture, r["width"].integer(1, 65536), r["layers"].integer(1, 64), heads, options)
    r.done()
    return model


def _option(node: Node) -> str | int | float | bool:
    """One architecture option: a string, an integer, a finite number or a boolean."""
    value = node.value
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return node.integer(-(2**63), 2**63 - 1)
    if isinstance(value, float):
        return node.finite()
    if isinstance(value, str):
        return node.string()
    raise node.fail("an option is a string, an integer, a finite number or a boolean")


def _models(models: Node) -> dict[str, Any]:
    out = {
        "medium": _model(models["medium"]), "full": _model(models["full"]),
        "checkpoint_seeds": models["checkpoint_seeds"].integers(0, 2**63),
        "training": {
            "epochs": models.get("epochs", 50).integer(1, 100_000),
            "patience": models.get("patience", 0).integer(0, 100_000),
            "batch_size": models.get("batch_size", 256).integer(1, 1 << 20),
            "learning_rate": models.get("learning_rate", 1e-3).finite(1e-9, 10.0),
            "weight_decay": models.get("weight_decay", 1e-4).finite(0.0, 10.0),
            "calibrator_alpha": models.get("calibrator_alpha", 1.0).finite(0.0, 1e9),
        },
    }
    models.done()
    if not out["checkpoint_seeds"]:
        raise ProtocolError("models.checkpoint_seeds: at least one checkpoint pair")
    pairs = len(out["checkpoint_seeds"])  # type: ignore[arg-type]
    for capacity in ("medium", "full"):
        model = out[capacity]
        if isinstance(model, Frozen) and len(model.weights) not in (1, pairs):
            raise ProtocolError(f"models.{capacity}.weights: {len(model.weights)} files for {pairs} checkpoint pairs; name "
                                "one file, or one per checkpoint pair (models.checkpoint_seeds are their labels)")
    return out


def _check_frozen(protocol: Protocol) -> None:
    """An encoder is declared exactly when a capacity is trained on its features, and the
    current-state + actions router has a current state to project: the latent, or — when both
    capacities are frozen and observe the state — the state features."""
    if protocol.trained_capacities and protocol.frozen_capacities:
        frozen, trained = protocol.frozen_capacities[0], protocol.trained_capacities[0]
        raise ProtocolError(f"models.{trained}: {frozen} is frozen and {trained} is trained; a cascade is either two "
                            "frozen models or two architectures wmaudit trains (declare both frozen, or neither)")
    if protocol.trained_capacities and protocol.encoder is None:
        raise ProtocolError(f"encoder: missing; {' and '.join(protocol.trained_capacities)} is trained on encoder features")
    if not protocol.trained_capacities and protocol.encoder is not None:
        raise ProtocolError("encoder.name: no capacity is trained (medium and full are frozen), so no encoder runs; "
                            "remove [encoder]")
    if (not protocol.trained_capacities and protocol.frozen_frames
            and "current-state-actions-router" in protocol.score_routers):
        raise ProtocolError("router: current-state-actions-router projects the current state, but no capacity is trained "
                            "(no latent) and a frozen capacity observes frames (the state would be privileged); "
                            "drop the router or observe the state")


def early_stopping(node: Node) -> bool | str:
    """``[router] early_stopping``: ``true`` (scikit-learn's: 10% of rows held out), ``false``
    (stop on the training loss) or ``"states"`` (ours: 10% of states held out)."""
    if isinstance(node.value, bool):
        return node.value
    if node.value == STATES:
        return STATES
    raise node.fail(f'must be true (held-out rows, scikit-learn\'s), false or "{STATES}" (held-out states), '
                    f"got {node.value!r}")


def _router(router: Node) -> dict[str, Any]:
    out = {"router_candidate": router["candidate"].string(ROUTERS), "router_hidden": router["hidden"].integers(1, 65536),
           "threshold_quantiles": router["threshold_quantiles"].integer(0, 100_000),
           "router_max_iter": router.get("max_iter", 200).integer(1, 100_000),
           "router_early_stopping": early_stopping(router.get("early_stopping", True)),
           "router_fit": router.get("fit", []).strings(ROUTERS)}
    router.done()
    return out


def _prices(prices: Node) -> dict[str, Any]:
    grid = prices["grid"].numbers(0.0)
    primary = prices["primary"].finite(0.0)
    prices.done()
    if list(grid) != sorted(set(grid)):
        raise ProtocolError("prices.grid: must be increasing without repeats")
    if primary not in grid:
        raise ProtocolError(f"prices.primary: {primary} is not in prices.grid")
    return {"price_grid": grid, "primary_price": primary}


def _latency(lat: Node) -> dict[str, Any]:
    out = {"warmups": lat["warmups"].integer(0, 2**63), "rounds": lat["rounds"].integer(1, 2**63),
           "repeats": lat["repeats"].integer(1, 2**63), "queries": lat["queries"].integer(1, 2**63),
           "summary": lat["summary"].string(("median-of-round-medians",)), "sensitivity": lat["sensitivity"].string(("p90",))}
    lat.done()
    return out


def _inference(inf: Node, schemes: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {"scheme": inf["scheme"].string(schemes), "reps": inf["reps"].integer(1, 10_000_000),
                           "bootstrap_seed": inf["seed"].integer(0, 2**63)}
    interval = inf["interval"].numbers(0.0)
    if len(interval) != 2 or not 0 <= interval[0] <= interval[1] <= 1:
        raise ProtocolError("inference.interval: must be [low, high] with 0 <= low <= high <= 1")
    out |= {"interval": (interval[0], interval[1]), "alpha": inf["alpha"].finite(1e-12, 0.5),
            "correction": inf["correction"].string((BONFERRONI, ROMANO_WOLF, "none")),
            "crossed_sensitivity": inf["crossed_sensitivity"].boolean(),
            "matched_count_draws": inf["matched_count_draws"].integer(0, 10_000_000)}
    inf.done()
    return out


def _comparisons(entries: Node, draws: int, policy_names: tuple[str, ...] = POLICIES) -> tuple[Comparison, ...]:
    """The declared comparisons, between policies of ``policy_names``."""
    if not isinstance(entries.value, list) or not entries.value:
        raise ProtocolError("comparisons: needs at least one [[comparisons]] entry")
    comparisons = []
    for c in entries.items():
        c.object()
        comparison = Comparison(c["name"].string(), c["candidate"].string(policy_names),
                                c["reference"].string(policy_names), c["primary"].boolean())
        c.done()
        if comparison.candidate == comparison.reference:
            raise ProtocolError(f"{c.where}.reference: compares {comparison.candidate!r} with itself")
        comparisons.append(comparison)
    names = [c.name for c in comparisons]
    if len(set(names)) != len(names):
        raise ProtocolError("comparisons: names a comparison twice")
    if not any(c.primary for c in comparisons):
        raise ProtocolError("comparisons: at least one comparison must be primary")
    if draws == 0 and any("matched-random" in (c.candidate, c.reference) for c in comparisons):
        raise ProtocolError("inference.matched_count_draws: a matched-random comparison needs draws")
    return tuple(comparisons)


def hypothesis_bounds(comparisons: tuple[Comparison, ...], gates: tuple[Gate, ...]) -> dict[str, float]:
    """Each primary comparison's ``upper_below`` bound; one comparison held below two bounds is
    refused, since a stepdown tests one hypothesis per comparison."""
    out: dict[str, float] = {}
    primary = {c.name for c in comparisons if c.primary}
    for g in gates:
        if g.kind != "upper_below":
            continue
        for name in g.comparisons:
            if name in primary and out.setdefault(name, g.bound) != g.bound:
                raise ProtocolError(f"gates: {name!r} is held below {out[name]:g} and {g.bound:g} by upper_below gates; "
                                    "inference.correction = \"romano-wolf\" tests one bound per primary comparison")
    return out


def _check_family(inference: dict[str, Any], comparisons: tuple[Comparison, ...], gates: tuple[Gate, ...]) -> None:
    if inference["correction"] == ROMANO_WOLF:
        hypothesis_bounds(comparisons, gates)


def _gates(entries: Node, names: list[str]) -> tuple[Gate, ...]:
    gates = []
    for g in entries.items():
        g.object()
        gate = Gate(g["name"].string(), g["kind"].string(GATE_KINDS), g["comparisons"].strings(), g["bound"].finite(),
                    g.get("required", True).boolean())
        g.done()
        for name in gate.comparisons:
            if name not in names:
                raise ProtocolError(f"{g.where}.comparisons: {name!r} is not a declared comparison")
        gates.append(gate)
    return tuple(gates)
