"""The common shape of a task family, and decisions and regret over it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from wmaudit.errors import ArgumentError


@dataclass(frozen=True)
class TaskFamily:
    """The downstream tasks a decision is scored on: the plugin contract of ``[tasks] family``.

    Each task is one way of scoring the same outcome (a target and a loss geometry, say). A
    decision picks, per state and task, the first candidate of minimum predicted loss; its regret
    is its realized loss above the best candidate's (:func:`decisions`, :func:`regret`). The
    protocol declares ``[tasks] count`` (``len(tasks)``) and the scales (``position_scale``,
    ``angle_scale``) so that ``wmaudit verify`` can check them without importing the family;
    ``protocol check`` compares both with the family's own and runs ``loss`` on generated
    outcomes (finite, one value per task and candidate).
    """

    name: str
    #: One name per task, e.g. ``"target-3/isotropic"``.
    tasks: tuple[str, ...]
    #: ``(n_tasks, n_features)``: what a router sees of each task.
    descriptors: NDArray[np.float64]
    #: Outcome field names the losses read, in the environment's order.
    outcome_fields: tuple[str, ...]
    #: ``(outcomes[..., n_fields], states[..., state_dim]) -> losses[..., n_tasks]``; the base
    #: state broadcasts against the outcomes (targets may be relative to it).
    loss: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
    #: The physical scales a unit of loss is measured in: ``position_scale`` (in
    #: ``position_unit``) and ``angle_scale`` (radians); a protocol states them and must agree.
    position_unit: str = ""
    position_scale: float = 1.0
    angle_scale: float = 1.0

    @property
    def units(self) -> str:
        """How the losses are scaled, in words (for reports)."""
        return (f"positions in units of {self.position_scale:g} {self.position_unit}, "
                f"angles in units of {self.angle_scale:.6g} rad")

    def losses(self, outcomes: NDArray[np.float64], states: NDArray[np.float64]) -> NDArray[np.float64]:
        """Losses of ``outcomes`` shaped ``(..., candidates, fields)`` for base ``states``
        shaped ``(..., state_dim)``: returns ``(..., candidates, tasks)``."""
        outcomes = np.asarray(outcomes, dtype=np.float64)
        if outcomes.shape[-1] != len(self.outcome_fields):
            raise ArgumentError(f"outcomes: last axis must hold {len(self.outcome_fields)} fields {self.outcome_fields}, got {outcomes.shape}")
        states = np.asarray(states, dtype=np.float64)[..., None, :]
        return self.loss(outcomes, states)


def decisions(losses: NDArray[np.float64], axis: int = -2) -> NDArray[np.intp]:
    """First candidate with the minimum loss (``argmin``) along the candidate axis."""
    return np.argmin(losses, axis=axis)


def regret(true_losses: NDArray[np.float64], chosen: NDArray[np.intp], axis: int = -2) -> NDArray[np.float64]:
    """``true_loss(chosen) − min over candidates``; zero for the oracle choice, never negative."""
    picked = np.take_along_axis(true_losses, np.expand_dims(chosen, axis), axis=axis).squeeze(axis)
    return picked - true_losses.min(axis=axis)
