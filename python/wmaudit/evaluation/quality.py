"""How well the frozen models inform decisions on the sealed audit states.

Per checkpoint pair and capacity: R² of the calibrated physical consequence per field (the
prediction the decision uses — decoded to outcome fields and encoded again, so orientation is
the unit-norm sin/cos of the predicted turn) over every (state, candidate) row, the share of
(state, task) rows on which the model picks the oracle candidate, and the mean regret. Beside
them: the regret of a uniformly random candidate (the exact expectation over the candidates)
and of the realized-loss clairvoyant choice between Medium and Full.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.adapters import Adapter
from wmaudit.evaluation.bank_data import BankArrays
from wmaudit.evaluation.model_views import ModelView
from wmaudit.tasks.family import decisions


def r_squared(truth: NDArray[np.float64], prediction: NDArray[np.float64]) -> float | None:
    """``1 − SS_res / SS_tot`` over all entries (columns pooled: a vector field's R²); ``None``
    when the field does not vary."""
    residual = float(np.sum((truth - prediction) ** 2))
    total = float(np.sum((truth - truth.mean(axis=0)) ** 2))
    return 1.0 - residual / total if total > 0 else None


def _fields(adapter: Adapter) -> dict[str, list[int]]:
    """Each consequence field, plus the orientation pair (sin and cos together)."""
    names = list(adapter.consequence_fields)
    out = {name: [k] for k, name in enumerate(names)}
    sin = [k for k, n in enumerate(names) if n.startswith("sin_")]
    cos = [k for k, n in enumerate(names) if n.startswith("cos_")]
    if sin and cos:
        out["orientation"] = [sin[0], cos[0]]
    return out


def model_record(adapter: Adapter, views: Sequence[ModelView], banks: Sequence[BankArrays],
                 realized: Sequence[NDArray[np.float64]]) -> dict[str, Any]:
    truth = np.concatenate([adapter.encode(b.outcomes, b.base).reshape(-1, len(adapter.consequence_fields)) for b in banks])
    used = np.concatenate([adapter.encode(adapter.decode(v.consequence, b.base), b.base).reshape(-1, truth.shape[1])
                           for v, b in zip(views, banks)])
    oracle = np.concatenate([decisions(r).ravel() for r in realized])
    chosen = np.concatenate([v.decisions.ravel() for v in views])
    return {"regret": float(np.concatenate([v.regret.ravel() for v in views]).mean()),
            "oracle_agreement": float(np.mean(chosen == oracle)),
            "r2": {name: r_squared(truth[:, cols], used[:, cols]) for name, cols in _fields(adapter).items()}}


def random_candidate_regret(realized: Sequence[NDArray[np.float64]]) -> float:
    """Mean regret of picking one of the candidates uniformly at random: the exact expectation."""
    return float(np.concatenate([(r.mean(axis=-2) - r.min(axis=-2)).ravel() for r in realized]).mean())


def checkpoint_record(adapter: Adapter, seed: int, views: Mapping[str, Sequence[ModelView]], banks: Sequence[BankArrays],
                      realized: Sequence[NDArray[np.float64]]) -> dict[str, Any]:
    medium = np.concatenate([v.regret.ravel() for v in views["medium"]])
    full = np.concatenate([v.regret.ravel() for v in views["full"]])
    return {"checkpoint": seed, "clairvoyant_regret": float(np.minimum(medium, full).mean()),
            **{capacity: model_record(adapter, views[capacity], banks, realized) for capacity in ("medium", "full")}}
