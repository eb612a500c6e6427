"""Declared audit protocols (``audit/*.toml``, format ``wmaudit-protocol/1``).

A protocol fixes in advance everything the seal will hash: environment and backend, shards and
seeds, the task family, encoder, models, router, prices, latency measurement, inference and
gates. :func:`load_protocol` validates a file against this schema; an unknown key or a bad value
is a :class:`ProtocolError` naming the file and the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

FORMAT = "wmaudit-protocol/1"
POLICIES = (
    "fixed-medium",
    "fixed-full",
    "prediction-router",
    "task-only-router",
    "medium-margin-router",
    "matched-random",
    "current-state-actions-router",
    "clairvoyant",
)
ROUTERS = ("prediction-router", "task-only-router", "current-state-actions-router")
PYBULLET_REGIMES = ("in-distribution", "longer-horizon", "faster-pusher", "more-obstacles", "horizon+velocity", "all-three")
ENVIRONMENTS: dict[str, dict[str, Any]] = {
    "pusht": {"backends": ("rapier", "pymunk"), "tasks": "pusht-39", "scheme": "state-clustered"},
    "pybullet": {"backends": ("pybullet",), "tasks": "pybullet-81", "scheme": "bank-stratified"},
}
GATE_KINDS = ("point_below", "upper_below", "every_checkpoint_point_below")
_ID = re.compile(r"^[a-z0-9][a-z0-9.+-]{0,63}$")


class ProtocolError(ValueError):
    """A protocol file that cannot be used; the message names the file and the key."""


class _Reader:
    """Typed access to one TOML table that remembers which keys were read."""

    def __init__(self, where: str, table: Any):
        if not isinstance(table, dict):
            raise ProtocolError(f"{where}: must be a table")
        self.where, self.table = where, table
        self.used: set[str] = set()

    def _get(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.table:
            if default is ...:
                raise ProtocolError(f"{self.where}.{key}: missing")
            return default
        return self.table[key]

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def string(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise ProtocolError(f"{self.key(key)}: must be a string")
        if choices is not None and value not in choices:
            raise ProtocolError(f"{self.key(key)}: {value!r} is not one of {', '.join(choices)}")
        return value

    def integer(self, key: str, low: int = 0, high: int = 2**63, default: Any = ...) -> int:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ProtocolError(f"{self.key(key)}: must be an integer in [{low}, {high}], got {value!r}")
        return value

    def number(self, key: str, low: float = -math.inf, high: float = math.inf, default: Any = ...) -> float:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not low <= value <= high:
            raise ProtocolError(f"{self.key(key)}: must be a number in [{low}, {high}], got {value!r}")
        return float(value)

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise ProtocolError(f"{self.key(key)}: must be true or false, got {value!r}")
        return value

    def integers(self, key: str, low: int = 0, high: int = 2**63, default: Any = ...) -> tuple[int, ...]:
        value = self._get(key, default)
        if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high for v in value):
            raise ProtocolError(f"{self.key(key)}: must be a list of integers in [{low}, {high}]")
        if len(set(value)) != len(value):
            raise ProtocolError(f"{self.key(key)}: lists a value twice")
        return tuple(value)

    def numbers(self, key: str, low: float = -math.inf) -> tuple[float, ...]:
        value = self._get(key)
        if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < low for v in value):
            raise ProtocolError(f"{self.key(key)}: must be a list of finite numbers >= {low}")
        return tuple(float(v) for v in value)

    def strings(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> tuple[str, ...]:
        value = self._get(key, default)
        if not isinstance(value, list) or any(not isinstance(v, str) for v in value):
            raise ProtocolError(f"{self.key(key)}: must be a list of strings")
        for v in value:
            if choices is not None and v not in choices:
                raise ProtocolError(f"{self.key(key)}: {v!r} is not one of {', '.join(choices)}")
        if len(set(value)) != len(value):
            raise ProtocolError(f"{self.key(key)}: lists a value twice")
        return tuple(value)

    def table_at(self, key: str) -> _Reader:
        return _Reader(self.key(key), self._get(key))

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise ProtocolError(f"{self.key(unknown[0])}: unknown key")


@dataclass(frozen=True)
class Model:
    architecture: str
    width: int
    layers: int
    heads: int | None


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


@dataclass(frozen=True)
class Protocol:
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
    encoder: str
    pca_dim: int
    encoder_input_size: int
    medium: Model
    full: Model
    checkpoint_seeds: tuple[int, ...]
    training: dict[str, Any]
    router_candidate: str
    router_hidden: tuple[int, ...]
    router_max_iter: int
    router_early_stopping: bool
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

    @property
    def family_size(self) -> int:
        """Comparisons in the inferential family (the Bonferroni divisor when corrected)."""
        return sum(c.primary for c in self.comparisons) if self.correction == "bonferroni" else 1

    @property
    def upper_level(self) -> float:
        return 1 - self.alpha / self.family_size

    def summary(self) -> str:
        primary = [c.name for c in self.comparisons if c.primary]
        return (f"{self.id}: {self.environment}/{self.backend}, {len(self.audit_shards)} audit shard(s) of "
                f"{self.states_per_shard} states, {len(self.checkpoint_seeds)} checkpoint pairs, {self.scheme} "
                f"bootstrap ({self.reps} reps, seed {self.bootstrap_seed}), {len(primary)} primary comparison(s), "
                f"upper quantile {self.upper_level:.6g}, {len(self.gates)} gate(s)")


def _model(r: _Reader) -> Model:
    architecture = r.string("architecture", ("residual-mlp", "token-transformer"))
    heads = r.integer("heads", 1, 64) if architecture == "token-transformer" else None
    model = Model(architecture, r.integer("width", 1, 65536), r.integer("layers", 1, 64), heads)
    r.done()
    return model


def load_protocol(path: str | Path) -> Protocol:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ProtocolError(f"{path}: cannot read ({err.strerror or err})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ProtocolError(f"{path}: not valid TOML ({err})") from None
    try:
        return _parse(path, raw)
    except ProtocolError as err:
        raise ProtocolError(f"{path}: {err}") from None


def _parse(path: Path, raw: dict[str, Any]) -> Protocol:
    top = _Reader("protocol file", raw)
    top.where = ""
    head = top.table_at("protocol")
    head.where = "protocol"
    if head.string("format") != FORMAT:
        raise ProtocolError(f"protocol.format: expected {FORMAT!r}")
    ident = head.string("id")
    if not _ID.match(ident):
        raise ProtocolError(f"protocol.id: {ident!r} must be lower-case letters, digits, '.', '+' or '-'")
    description = head.string("description")
    development_from = head.string("development_from") if "development_from" in head.table else None
    head.done()

    def section(name: str) -> _Reader:
        return _Reader(name, top._get(name))

    env = section("environment")
    environment = env.string("name", tuple(ENVIRONMENTS))
    rules = ENVIRONMENTS[environment]
    backend = env.string("backend", rules["backends"])
    candidates = env.integer("candidates", 2, 64)
    horizon = env.integer("horizon", 1, 100_000)
    regimes = env.strings("regimes", PYBULLET_REGIMES, default=[])
    env.done()
    if environment == "pybullet" and not regimes:
        raise ProtocolError("environment.regimes: a PyBullet protocol names its regimes (one bank each)")
    if environment == "pusht" and regimes:
        raise ProtocolError("environment.regimes: PushT has no regimes")

    shards = section("shards")
    states_per_shard = shards.integer("states_per_shard", 1, 10_000_000)
    shard_seed = shards.integer("seed")
    development = shards.integers("development")
    audit = shards.integers("audit")
    training = shards.integer("training_states", 0)
    validation = shards.integer("validation_states", 0)
    calibration = shards.integer("calibration_states", 0)
    predictor_validation = shards.integer("predictor_validation_states", 0, default=validation)
    predictor_training = shards.integer("predictor_training_states", 0, default=max(0, training - calibration))
    shards.done()
    if predictor_training + calibration > training:
        raise ProtocolError(
            f"shards.predictor_training_states: predictor training + calibration ({predictor_training + calibration}) "
            f"exceed the {training} training states they are drawn from"
        )
    if predictor_validation > validation:
        raise ProtocolError(f"shards.predictor_validation_states: more than the {validation} validation states")
    if development_from is None and (predictor_training == 0 or predictor_validation == 0 or calibration == 0):
        raise ProtocolError("shards.calibration_states: a protocol that develops its own models needs predictor training, "
                            "predictor validation and calibration states")
    if not audit:
        raise ProtocolError("shards.audit: at least one sealed audit shard")
    if set(development) & set(audit):
        raise ProtocolError(f"shards.audit: shard {sorted(set(development) & set(audit))[0]} is also a development shard")
    if development_from is None and training + validation > len(development) * states_per_shard:
        raise ProtocolError(
            f"shards.training_states: training + validation ({training + validation}) "
            f"exceed the {len(development) * states_per_shard} development states per bank"
        )
    if development_from is None and (training == 0 or validation == 0):
        raise ProtocolError("shards.training_states: a protocol that develops its own routers needs training and validation states")

    tasks = section("tasks")
    family = tasks.string("family", (rules["tasks"],))
    tasks.done()

    enc = section("encoder")
    encoder = enc.string("name", ("efficientnet-lite0", "dinov2-vits14"))
    pca_dim = enc.integer("pca_dim", 1, 4096)
    input_size = enc.integer("input_size", 0, 4096, default=0)  # 0: the encoder's default
    enc.done()

    models = section("models")
    medium = _model(models.table_at("medium"))
    full = _model(models.table_at("full"))
    checkpoint_seeds = models.integers("checkpoint_seeds")
    training_setup = {
        "epochs": models.integer("epochs", 1, 100_000, default=50),
        "batch_size": models.integer("batch_size", 1, 1 << 20, default=256),
        "learning_rate": models.number("learning_rate", 1e-9, 10.0, default=1e-3),
        "weight_decay": models.number("weight_decay", 0.0, 10.0, default=1e-4),
        "calibrator_alpha": models.number("calibrator_alpha", 0.0, 1e9, default=1.0),
    }
    models.done()
    if not checkpoint_seeds:
        raise ProtocolError("models.checkpoint_seeds: at least one checkpoint pair")

    router = section("router")
    router_candidate = router.string("candidate", ROUTERS)
    hidden = router.integers("hidden", 1, 65536)
    quantiles = router.integer("threshold_quantiles", 0, 100_000)
    max_iter = router.integer("max_iter", 1, 100_000, default=200)
    early_stopping = router.boolean("early_stopping", default=True)
    router_fit = router.strings("fit", ROUTERS, default=[])
    router.done()

    prices = section("prices")
    grid = prices.numbers("grid", 0.0)
    primary_price = prices.number("primary", 0.0)
    prices.done()
    if list(grid) != sorted(set(grid)):
        raise ProtocolError("prices.grid: must be increasing without repeats")
    if primary_price not in grid:
        raise ProtocolError(f"prices.primary: {primary_price} is not in prices.grid")

    lat = section("latency")
    latency = {
        "warmups": lat.integer("warmups", 0), "rounds": lat.integer("rounds", 1), "repeats": lat.integer("repeats", 1),
        "queries": lat.integer("queries", 1), "summary": lat.string("summary", ("median-of-round-medians",)),
        "sensitivity": lat.string("sensitivity", ("p90",)),
    }
    lat.done()

    inf = section("inference")
    scheme = inf.string("scheme", (rules["scheme"],))
    reps = inf.integer("reps", 1, 10_000_000)
    bootstrap_seed = inf.integer("seed")
    interval = inf.numbers("interval", 0.0)
    if len(interval) != 2 or not 0 <= interval[0] <= interval[1] <= 1:
        raise ProtocolError("inference.interval: must be [low, high] with 0 <= low <= high <= 1")
    alpha = inf.number("alpha", 1e-12, 0.5)
    correction = inf.string("correction", ("bonferroni", "none"))
    crossed = inf.boolean("crossed_sensitivity")
    draws = inf.integer("matched_count_draws", 0, 10_000_000)
    inf.done()

    comparisons = []
    raw_comparisons = top._get("comparisons")
    if not isinstance(raw_comparisons, list) or not raw_comparisons:
        raise ProtocolError("comparisons: needs at least one [[comparisons]] entry")
    for k, entry in enumerate(raw_comparisons):
        c = _Reader(f"comparisons[{k}]", entry)
        comparison = Comparison(c.string("name"), c.string("candidate", POLICIES), c.string("reference", POLICIES), c.boolean("primary"))
        c.done()
        if comparison.candidate == comparison.reference:
            raise ProtocolError(f"comparisons[{k}].reference: compares {comparison.candidate!r} with itself")
        comparisons.append(comparison)
    names = [c.name for c in comparisons]
    if len(set(names)) != len(names):
        raise ProtocolError("comparisons: names a comparison twice")
    if not any(c.primary for c in comparisons):
        raise ProtocolError("comparisons: at least one comparison must be primary")
    if draws == 0 and any("matched-random" in (c.candidate, c.reference) for c in comparisons):
        raise ProtocolError("inference.matched_count_draws: a matched-random comparison needs draws")

    gates = []
    for k, entry in enumerate(top._get("gates", [])):
        g = _Reader(f"gates[{k}]", entry)
        gate = Gate(g.string("name"), g.string("kind", GATE_KINDS), g.strings("comparisons"), g.number("bound"))
        g.done()
        for name in gate.comparisons:
            if name not in names:
                raise ProtocolError(f"gates[{k}].comparisons: {name!r} is not a declared comparison")
        gates.append(gate)
    top.done()

    return Protocol(
        path=path, id=ident, description=description, development_from=development_from,
        environment=environment, backend=backend, candidates=candidates, horizon=horizon, regimes=regimes,
        states_per_shard=states_per_shard, shard_seed=shard_seed, development_shards=development, audit_shards=audit,
        training_states=training, validation_states=validation, calibration_states=calibration,
        predictor_training_states=predictor_training, predictor_validation_states=predictor_validation,
        task_family=family, encoder=encoder, pca_dim=pca_dim, encoder_input_size=input_size, medium=medium, full=full,
        checkpoint_seeds=checkpoint_seeds, training=training_setup, router_candidate=router_candidate, router_hidden=hidden,
        router_max_iter=max_iter, router_early_stopping=early_stopping, router_fit=router_fit, threshold_quantiles=quantiles, price_grid=grid, primary_price=primary_price, latency=latency,
        scheme=scheme, reps=reps, bootstrap_seed=bootstrap_seed, interval=(interval[0], interval[1]), alpha=alpha,
        correction=correction, crossed_sensitivity=crossed, matched_count_draws=draws,
        comparisons=tuple(comparisons), gates=tuple(gates),
    )
