"""From bank arrays to what each frozen model decides, and what that decision costs.

Latents are the PCA of pooled encoder features (fit on training states); a predictor trains on
their transitions (:func:`predictor_data`). A model's calibrated
consequence for a candidate is the ridge calibrator applied to ``[predicted future latent,
current latent]``; decoded to outcome fields, it gives the task losses the model's decision
minimizes (first minimum over candidates). Regret is measured on the bank's realized outcomes.

A frozen model (:mod:`wmaudit.models.frozen`) predicts the consequence itself, from the state
features or the frames; with ``calibrate`` its calibrator is the ridge from that predicted
consequence to the physical one (:func:`frozen_view`). When no capacity is trained there are no
latents: routers see the state features as the current state (:func:`state_latents`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.adapters import Adapter
from wmaudit.errors import ArgumentError
from wmaudit.evaluation.bank_data import BankArrays
from wmaudit.linalg import PCA, Ridge
from wmaudit.tasks.family import decisions, regret


@dataclass(frozen=True)
class Latents:
    z: NDArray[np.float32]  # (N, L) current latent
    z_next: NDArray[np.float32]  # (N, C, L) realized future latents (training targets only)
    actions: NDArray[np.float32]  # (N, C, p) action features
    context: NDArray[np.float32]  # (N, c)

    def take(self, rows: slice) -> Latents:
        return Latents(self.z[rows], self.z_next[rows], self.actions[rows], self.context[rows])


def latents(adapter: Adapter, pca: PCA, bank: BankArrays) -> Latents:
    if bank.features is None:
        raise ArgumentError(f"bank {bank.name}: has no encoder features (no encoder ran), so it has no latents")
    n, views, dim = bank.features.shape
    projected = pca.transform(bank.features.reshape(n * views, dim).astype(np.float64)).astype(np.float32)
    projected = projected.reshape(n, views, -1)
    context = np.tile(adapter.context(bank.regime).astype(np.float32), (n, 1))
    return Latents(
        z=np.ascontiguousarray(projected[:, 0]), z_next=np.ascontiguousarray(projected[:, 1:]),
        actions=adapter.action_features(bank.actions, bank.base).astype(np.float32), context=context,
    )


def state_latents(adapter: Adapter, bank: BankArrays) -> Latents:
    """The current state as routers see it when no capacity is trained (no encoder, no latent) and
    both frozen models observe the state: the state features the bank records, which are then
    the cascade's own observation; no future latents."""
    n, c = bank.actions.shape[:2]
    return Latents(z=np.ascontiguousarray(bank.base, dtype=np.float32), z_next=np.zeros((n, c, 0), np.float32),
                   actions=adapter.action_features(bank.actions, bank.base).astype(np.float32),
                   context=np.tile(adapter.context(bank.regime).astype(np.float32), (n, 1)))


def predictor_data(lat: Sequence[Latents], rows: slice) -> Any:
    """The transitions predictors train on, one row per (state, candidate) of ``rows`` of every
    bank, banks in order: current latent, action features, realized future latent, context (a
    :class:`wmaudit.models.predictors.PredictorData`)."""
    from wmaudit.models.predictors import PredictorData

    z, a, z_next, context = [], [], [], []
    for one in lat:
        n, c, p = one.actions[rows].shape
        z.append(np.repeat(one.z[rows], c, axis=0))
        a.append(one.actions[rows].reshape(n * c, p))
        z_next.append(one.z_next[rows].reshape(n * c, -1))
        context.append(np.repeat(one.context[rows], c, axis=0))
    ctx = np.concatenate(context, axis=0)
    return PredictorData(z=np.concatenate(z, axis=0), a=np.concatenate(a, axis=0), z_next=np.concatenate(z_next, axis=0),
                         context=ctx if ctx.shape[1] else None)


def true_losses(adapter: Adapter, bank: BankArrays) -> NDArray[np.float64]:
    """(N, C, T) task losses of the realized outcomes."""
    return adapter.family.losses(bank.outcomes, bank.base)


def calibrator_inputs(z_pred: NDArray[np.float32], z: NDArray[np.float32]) -> NDArray[np.float64]:
    """``[predicted future latent, current latent]`` per (state, candidate) row."""
    n, c, dim = z_pred.shape
    current = np.broadcast_to(z[:, None, :], (n, c, z.shape[1]))
    return np.concatenate([z_pred, current], axis=2).reshape(n * c, -1).astype(np.float64)


@dataclass(frozen=True)
class ModelView:
    consequence: NDArray[np.float64]  # (N, C, K) calibrated predicted consequence
    losses: NDArray[np.float64]  # (N, C, T) task losses of the calibrated prediction
    decisions: NDArray[np.intp]  # (N, T)
    regret: NDArray[np.float64]  # (N, T)

    def take(self, rows: slice) -> ModelView:
        return ModelView(self.consequence[rows], self.losses[rows], self.decisions[rows], self.regret[rows])


def predicted_latents(predictor: object, lat: Latents) -> NDArray[np.float32]:
    n, c, p = lat.actions.shape
    z = np.repeat(lat.z, c, axis=0)
    a = lat.actions.reshape(n * c, p)
    context = np.repeat(lat.context, c, axis=0) if lat.context.shape[1] else None
    out = predictor.predict(z, a, context)  # type: ignore[attr-defined]
    return np.asarray(out, dtype=np.float32).reshape(n, c, -1)


def model_view(adapter: Adapter, predictor: object, calibrator: Ridge, lat: Latents, bank: BankArrays,
               realized: NDArray[np.float64]) -> ModelView:
    z_pred = predicted_latents(predictor, lat)
    n, c, _ = z_pred.shape
    consequence = calibrator.predict(calibrator_inputs(z_pred, lat.z)).reshape(n, c, -1)
    return _decided(adapter, consequence, bank, realized)


def frozen_observations(bank: BankArrays, observation: str) -> NDArray[Any]:
    """What a frozen model observes of the bank's base states: ``(N, S)`` state features or
    ``(N, H, W, 3)`` frames."""
    if observation == "state":
        return bank.base
    if bank.frames is None:
        raise ArgumentError(f"bank {bank.name}: its frames were not kept, but a frozen model observes frames")
    return bank.frames


def frozen_consequences(model: Any, bank: BankArrays) -> NDArray[np.float64]:
    """``(N, C, K)``: a frozen model's (a :class:`wmaudit.models.frozen.LoadedFrozenModel`)
    checked prediction for every candidate of the bank, before any calibration."""
    return model.predict(frozen_observations(bank, model.spec.observation), bank.actions)  # type: ignore[no-any-return]


def frozen_view(adapter: Adapter, model: Any, calibrator: Ridge | None, bank: BankArrays,
                realized: NDArray[np.float64]) -> ModelView:
    """A frozen model's decisions: its consequence as predicted, or — with a calibrator — the ridge
    calibrator applied to it, per (state, candidate) row."""
    consequence = frozen_consequences(model, bank)
    if calibrator is not None:
        n, c, k = consequence.shape
        consequence = calibrator.predict(consequence.reshape(n * c, k)).reshape(n, c, -1)
    return _decided(adapter, consequence, bank, realized)


def _decided(adapter: Adapter, consequence: NDArray[np.float64], bank: BankArrays, realized: NDArray[np.float64]) -> ModelView:
    losses = adapter.family.losses(adapter.decode(consequence, bank.base), bank.base)
    chosen = decisions(losses)
    return ModelView(consequence, losses, chosen, regret(realized, chosen))
