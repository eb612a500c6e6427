"""Protocols of audits that start from a table of logged outcomes (``[data]`` instead of
``[environment]``), in the same format ``wmaudit-protocol/1``.

A researcher with per-query outcomes from their own pipeline — a weak and a strong model and a
router, in robotics or not — declares where the rows are and what they hold, the routers (fitted
here on router inputs, or scored by the user), the prices, the inference and the gates:

```toml
[protocol]
format = "wmaudit-protocol/1"
id = "llm-cascade"
description = "..."

[data]
development = "development.parquet"  # rows known before the seal (relative to this file)
audit = "audit.parquet"              # rows delivered after it; their states must be new
validation_states = 300              # per bank: the development table's last states choose thresholds
planning_states = 0                  # per bank: the states before those, held out for `wmaudit plan`
audit_states = 1000                  # per bank: the sealed audit size
checkpoints = [0]                    # the checkpoint pairs' labels (the `checkpoint` column)
tasks = 1                            # tasks per state (the `task` column, 0 .. tasks - 1)
units = "1 - answer score"           # what a loss measures

[routers.difficulty]                 # one table per router
kind = "input"                       # "input": before either model; "sequential": after Medium's answer
features = ["length", "entropy"]     # wmaudit fits the router on these; or score = "column"
latency_ms = 0.4                     # the router's latency: a number or a column
```

and ``[router]`` (the candidate and the fitting budget), ``[prices]``, ``[inference]``,
``[[comparisons]]`` and ``[[gates]]`` exactly as every protocol has them. The policies it may
compare are Fixed Medium, Fixed Full, each declared router, matched random routing and the
clairvoyant bound.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmaudit._schema import Node
from wmaudit.protocol import (
    Comparison,
    Gate,
    InferentialFamily,
    Protocol,
    ProtocolError,
    _check_family,
    _comparisons,
    _gates,
    _head,
    _inference,
    _prices,
    early_stopping,
    parse_protocol,
    read_protocol_file,
)
from wmaudit.stats.bootstrap import PRIMARY_SCHEMES

#: Policies every table audit has, beside its routers: (label, kind, rule).
FIXED = {"fixed-medium": ("Fixed Medium", "fixed", "medium"), "fixed-full": ("Fixed Full", "fixed", "full"),
         "matched-random": ("Matched random input routing", "random", "matched"),
         "clairvoyant": ("Clairvoyant lower bound", "bound", "cheaper")}
ROUTER_KINDS = {"input": "input-router", "sequential": "sequential-router"}
_NAME = re.compile(r"[a-z0-9][a-z0-9-]{0,63}")
_COLUMN = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,127}")
#: The columns a table may hold and their default names.
COLUMNS = {"bank": "bank", "state": "state", "task": "task", "checkpoint": "checkpoint", "profile": "profile",
           "loss_medium": "loss_medium", "loss_full": "loss_full", "loss_oracle": "loss_oracle",
           "medium_ms": "medium_ms", "full_ms": "full_ms"}


@dataclass(frozen=True)
class TableRouter:
    """A declared router: ``input`` (runs before either model: ``r + c_M`` or ``r + c_F``) or
    ``sequential`` (runs on Medium's answer: ``c_M + r``, and ``c_F`` more when it escalates);
    fitted on ``features`` or taken from the user's ``score`` column; its latency a number or a
    column."""

    name: str
    label: str
    kind: str
    features: tuple[str, ...]
    score: str | None
    latency_ms: float | str

    @property
    def fitted(self) -> bool:
        return self.score is None


@dataclass(frozen=True)
class TableProtocol(InferentialFamily):
    """A declared audit of logged outcomes. The fields inference and ``verify`` read have the
    names a simulator protocol gives them (:class:`wmaudit.protocol.Protocol`)."""

    path: Path
    id: str
    description: str
    development: Path
    audit: Path
    validation_states: int
    #: Per bank: development states held out from fitting and selection for ``wmaudit plan``
    #: (the ones just before the validation states).
    planning_states: int
    audit_states: int
    banks: tuple[str, ...]
    checkpoint_seeds: tuple[int, ...]
    task_count: int
    units: str
    columns: dict[str, str]
    routers: tuple[TableRouter, ...]
    router_candidate: str
    router_hidden: tuple[int, ...]
    router_max_iter: int
    #: ``True`` (held-out rows, scikit-learn's), ``False`` or ``"states"`` (held-out states, ours).
    router_early_stopping: bool | str
    threshold_quantiles: int
    price_grid: tuple[float, ...]
    primary_price: float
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
    environment: str = "table"
    backend: str = "logged outcomes"
    task_family: str = "table"
    development_from: str | None = None

    @property
    def router(self) -> dict[str, TableRouter]:
        return {r.name: r for r in self.routers}

    def label(self, policy: str) -> str:
        return FIXED[policy][0] if policy in FIXED else self.router[policy].label

    def kind(self, policy: str) -> str:
        return FIXED[policy][1] if policy in FIXED else ROUTER_KINDS[self.router[policy].kind]

    def rule(self, policy: str) -> str:
        return FIXED[policy][2] if policy in FIXED else "threshold"

    @property
    def policy_names(self) -> tuple[str, ...]:
        """Every policy the protocol may compare, in table order."""
        return ("fixed-medium", "fixed-full", *(r.name for r in self.routers), "matched-random", "clairvoyant")

    def summary(self) -> str:
        primary = [c.name for c in self.comparisons if c.primary]
        return (f"{self.id}: logged outcomes ({self.development.name} before the seal, {self.audit.name} after), "
                f"{len(self.banks)} bank(s) of {self.audit_states} audit states, {len(self.checkpoint_seeds)} checkpoint "
                f"pair(s), {len(self.routers)} router(s), {self.scheme} bootstrap ({self.reps} reps, seed "
                f"{self.bootstrap_seed}), {len(primary)} primary comparison(s), {self.correction_summary}, "
                f"{len(self.gates)} gate(s)")


def is_table(raw: dict[str, Any]) -> bool:
    return isinstance(raw, dict) and "data" in raw


def is_table_text(data: bytes) -> bool:
    """Whether a protocol file's bytes declare ``[data]`` (False for a file that is not TOML)."""
    try:
        return is_table(tomllib.loads(data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError, MemoryError):
        return False


def parse_any(data: bytes, path: str | Path) -> Protocol | TableProtocol:
    """A protocol of either kind from its file's bytes: a table audit when it declares ``[data]``."""
    try:
        raw = tomllib.loads(data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError, MemoryError):
        return parse_protocol(data, path)  # its own one-line error
    if not is_table(raw):
        return parse_protocol(data, path)
    try:
        return _parse(Path(path), raw)
    except ProtocolError as err:
        raise ProtocolError(f"{path}: {err}") from None


def load_any(path: str | Path) -> Protocol | TableProtocol:
    """The protocol file at ``path``, of either kind."""
    return parse_any(read_protocol_file(path), path)


def _parse(path: Path, raw: dict[str, Any]) -> TableProtocol:
    top = Node(raw, label="protocol file", error=ProtocolError).object()
    head = _head(top["protocol"].object())
    if head["development_from"] is not None:
        raise ProtocolError("protocol.development_from: a table audit develops from its own development table")
    data = _data(top["data"].object(), path)
    routers = _routers(top["routers"].object(), data["columns"])
    router = top["router"].object()
    names = tuple(r.name for r in routers)
    settings: dict[str, Any] = {"router_candidate": router["candidate"].string(names),
                "router_hidden": router.get("hidden", [64, 32]).integers(1, 65536),
                "router_max_iter": router.get("max_iter", 200).integer(1, 100_000),
                "router_early_stopping": early_stopping(router.get("early_stopping", True)),
                "threshold_quantiles": router.get("threshold_quantiles", 101).integer(0, 100_000)}
    router.done()
    prices = _prices(top["prices"].object())
    inference = _inference(top["inference"].object(), PRIMARY_SCHEMES)
    policy_names = ("fixed-medium", "fixed-full", *names, "matched-random", "clairvoyant")
    comparisons = _comparisons(top["comparisons"], inference["matched_count_draws"], policy_names)
    gates = _gates(top.get("gates", []), [c.name for c in comparisons])
    _check_family(inference, comparisons, gates)
    top.done()
    if inference["scheme"] != "state-clustered" and len(data["banks"]) < 2:
        raise ProtocolError(f"inference.scheme: {inference['scheme']} needs several banks (data.banks)")
    if inference["scheme"] == "state-clustered" and len(data["banks"]) > 1:
        raise ProtocolError(f"inference.scheme: state-clustered resamples the states of one bank, but data.banks declares "
                            f"{len(data['banks'])}; declare bank-stratified (each bank weighted equally) or one bank")
    return TableProtocol(path=path, id=head["id"], description=head["description"], **data, routers=routers,
                         **settings, **prices, **inference, comparisons=comparisons, gates=gates)


def _data(data: Node, path: Path) -> dict[str, Any]:
    base = path.parent
    out: dict[str, Any] = {
        "development": base / data["development"].string(), "audit": base / data["audit"].string(),
        "validation_states": data["validation_states"].integer(1, 2**31),
        "planning_states": data.get("planning_states", 0).integer(0, 2**31),
        "audit_states": data["audit_states"].integer(1, 2**31),
        "banks": data.get("banks", ["default"]).strings(),
        "checkpoint_seeds": data.get("checkpoints", [0]).integers(0, 2**63),
        "task_count": data.get("tasks", 1).integer(1, 100_000),
        "units": data.get("units", "the loss's own units").string(),
    }
    columns = dict(COLUMNS)
    if "columns" in data:
        for key, node in data["columns"].members():
            if key not in COLUMNS:
                raise ProtocolError(f"data.columns: unknown column role {key!r} (one of {', '.join(COLUMNS)})")
            columns[key] = _column(node)
    data.done()
    for name in out["banks"]:
        if not _NAME.fullmatch(name):
            raise ProtocolError(f"data.banks: {name!r} must be lower-case letters, digits and '-'")
    if out["development"] == out["audit"]:
        raise ProtocolError("data.audit: is the development table; the audit rows must be a table of their own")
    if not out["checkpoint_seeds"]:
        raise ProtocolError("data.checkpoints: needs at least one checkpoint pair")
    out["columns"] = columns
    return out


def _column(node: Node) -> str:
    name = node.string()
    if not _COLUMN.fullmatch(name):
        raise node.fail(f"{name!r} is not a column name")
    return name


def _routers(routers: Node, columns: dict[str, str]) -> tuple[TableRouter, ...]:
    out = []
    for name, r in routers.members():
        if not _NAME.fullmatch(name) or name in FIXED:
            raise ProtocolError(f"routers.{name}: a router's name is lower-case letters, digits and '-', not a fixed policy's")
        r.object()
        kind = r["kind"].string(tuple(ROUTER_KINDS))
        features = tuple(_column(f) for f in r.get("features", []).items())
        score = _column(r["score"]) if "score" in r else None
        if (score is None) == (not features):
            raise ProtocolError(f"routers.{name}: give either features (wmaudit fits the router) or score (yours), not "
                                f"{'both' if score else 'neither'}")
        latency = r["latency_ms"]
        value: float | str = latency.value if isinstance(latency.value, str) else latency.finite(0.0)
        if isinstance(value, str):
            value = _column(latency)
        out.append(TableRouter(name, r.get("label", name).string(), kind, features, score, value))
        r.done()
        taken = set(columns.values())
        for column in (*features, *([score] if score else [])):
            if column in taken:
                raise ProtocolError(f"routers.{name}: {column!r} is a data column, not a router input")
    if not out:
        raise ProtocolError("routers: declare at least one router ([routers.NAME])")
    return tuple(out)


__all__ = ["COLUMNS", "FIXED", "ROUTER_KINDS", "TableProtocol", "TableRouter", "is_table", "is_table_text", "load_any",
           "parse_any"]
