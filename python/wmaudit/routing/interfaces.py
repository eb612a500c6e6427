"""Router interfaces and the information restrictions they obey.

An interface is a declared list of input groups. Rows are (state, task) pairs, state-major.
The groups a caller may hand over are named; the ones no interface may ever see (the true
future, realized losses or regrets, the oracle action, Full's prediction, the simulator state,
correctness labels, goal pose) are refused by name wherever they appear, so a forbidden column
cannot reach a router by accident.

- ``prediction``: task descriptor + Medium's calibrated predicted consequence for every
  candidate (and the task losses and margin that consequence implies) [+ regime context].
  Routes after Medium.
- ``task-only``: task descriptor [+ regime context]. Routes before Medium.
- ``current-state-actions``: task descriptor + a projection (scaler + PCA fit on training
  states only) of the current latent concatenated with every candidate's action features, to
  the dimension of the prediction interface's non-task block [+ regime context]. Routes before
  Medium.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sklearn.preprocessing import StandardScaler

from wmaudit.errors import ArgumentError, NotReady, WmauditError
from wmaudit.linalg import PCA

FORBIDDEN_GROUPS = frozenset(
    {"simulator_state", "true_future", "future_latent", "realized_losses", "regret", "oracle_action", "full_prediction",
     "full_losses", "correctness", "coverage", "goal_pose", "oracle_benefit"}
)
ALLOWED_GROUPS = frozenset({"task", "context", "medium_consequence", "medium_losses", "current_latent", "candidate_actions"})


class InformationRestrictionError(WmauditError, ValueError):
    """An interface was offered, or asked for, an input it may not see."""


@dataclass(frozen=True)
class Interface:
    name: str
    groups: tuple[str, ...]
    routes_before_medium: bool

    def __post_init__(self) -> None:
        for group in self.groups:
            if group in FORBIDDEN_GROUPS or group not in ALLOWED_GROUPS:
                raise InformationRestrictionError(f"interface {self.name}: input group {group!r} is not allowed")


PREDICTION = Interface("prediction", ("task", "medium_consequence", "medium_losses", "context"), routes_before_medium=False)
TASK_ONLY = Interface("task-only", ("task", "context"), routes_before_medium=True)
CURRENT_STATE_ACTIONS = Interface("current-state-actions", ("task", "current_latent", "candidate_actions", "context"),
                                  routes_before_medium=True)
INTERFACES = {i.name: i for i in (PREDICTION, TASK_ONLY, CURRENT_STATE_ACTIONS)}


def prediction_block_dim(candidates: int, consequence_dim: int) -> int:
    """Width of the prediction interface's non-task, non-context block."""
    return candidates * consequence_dim + candidates + 3


def _checked(interface: Interface, inputs: Mapping[str, Any]) -> dict[str, NDArray[np.float64]]:
    for group in inputs:
        if group in FORBIDDEN_GROUPS:
            raise InformationRestrictionError(f"interface {interface.name}: input group {group!r} is forbidden to every router")
        if group not in ALLOWED_GROUPS:
            raise InformationRestrictionError(f"interface {interface.name}: unknown input group {group!r}")
    missing = [g for g in interface.groups if g not in inputs and g != "context"]
    if missing:
        raise ArgumentError(f"interface {interface.name}: input group {missing[0]!r} missing")
    return {g: np.asarray(inputs[g], dtype=np.float64) for g in interface.groups if g in inputs}


class StateProjection:
    """StandardScaler + PCA of ``[current latent, all candidates' action features]``, fit on
    training states only."""

    def __init__(self, dim: int):
        self.dim = dim
        self.scaler: StandardScaler | None = None
        self.pca: PCA | None = None

    @staticmethod
    def _stack(latent: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([latent, actions.reshape(actions.shape[0], -1)], axis=1)

    def fit(self, latent: NDArray[np.float64], actions: NDArray[np.float64]) -> StateProjection:
        x = self._stack(np.asarray(latent, np.float64), np.asarray(actions, np.float64))
        self.scaler = StandardScaler().fit(x)
        self.pca = PCA(self.dim).fit(self.scaler.transform(x))
        return self

    def transform(self, latent: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.scaler is None or self.pca is None:
            raise NotReady("StateProjection: fit or load it first")
        x = self._stack(np.asarray(latent, np.float64), np.asarray(actions, np.float64))
        return self.pca.transform(self.scaler.transform(x))

    def to_dict(self) -> dict[str, Any]:
        if self.scaler is None or self.pca is None:
            raise NotReady("StateProjection: fit it first")
        return {"dim": self.dim, "scaler_mean": [float(v).hex() for v in self.scaler.mean_],
                "scaler_scale": [float(v).hex() for v in self.scaler.scale_], "pca": self.pca.to_dict()}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> StateProjection:
        projection = cls(int(record["dim"]))
        scaler = StandardScaler()
        scaler.mean_ = np.array([float.fromhex(v) for v in record["scaler_mean"]])
        scaler.scale_ = np.array([float.fromhex(v) for v in record["scaler_scale"]])
        scaler.var_ = scaler.scale_**2
        scaler.n_features_in_ = scaler.mean_.size
        projection.scaler = scaler
        projection.pca = PCA.from_dict(record["pca"])
        return projection


def build_rows(
    interface: Interface, inputs: Mapping[str, Any], states: int, projection: StateProjection | None = None
) -> NDArray[np.float64]:
    """The interface's feature rows for ``states`` states, ``(states * tasks, dim)``, state-major."""
    groups = _checked(interface, inputs)
    task = groups["task"]
    n_tasks = task.shape[0]
    per_state: list[NDArray[np.float64]] = []
    per_row: list[NDArray[np.float64]] = []
    if interface.name == PREDICTION.name:
        consequence, losses = groups["medium_consequence"], groups["medium_losses"]  # (N, C, K), (N, C, T)
        per_state.append(consequence.reshape(consequence.shape[0], -1))
        by_row = np.swapaxes(losses, 1, 2).reshape(-1, losses.shape[1])  # (N*T, C)
        ordered = np.sort(by_row, axis=1)
        per_row.extend([by_row, (ordered[:, 1] - ordered[:, 0])[:, None], ordered[:, :1], by_row.mean(axis=1, keepdims=True)])
    if interface.name == CURRENT_STATE_ACTIONS.name:
        if projection is None:
            raise ArgumentError("interface current-state-actions: needs its fitted StateProjection")
        per_state.append(projection.transform(groups["current_latent"], groups["candidate_actions"]))
    if "context" in groups:
        per_state.append(groups["context"])
    for block in per_state:
        if block.shape[0] != states:
            raise ArgumentError(f"interface {interface.name}: an input group has {block.shape[0]} states, expected {states}")
    blocks = [np.tile(task, (states, 1))]
    blocks += [np.repeat(a, n_tasks, axis=0) for a in per_state]
    blocks += per_row
    return np.concatenate(blocks, axis=1)


def medium_margin(losses: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per row, the gap between Medium's best and second-best predicted task loss; small
    margins are where the margin router escalates (its score is the negated margin)."""
    by_row = np.swapaxes(np.asarray(losses, np.float64), 1, 2).reshape(-1, losses.shape[1])
    ordered = np.sort(by_row, axis=1)
    return ordered[:, 1] - ordered[:, 0]
