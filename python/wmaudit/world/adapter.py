"""How one environment's bank arrays become model inputs and back.

An adapter knows, for its environment: which task family scores it; how to build an environment
(per bank: one, or one per regime); how an outcome re-renders as a state (the predictors learn
future latents from images of the outcome state); the fixed-size action features a predictor
sees per candidate; the physical consequence the calibrators regress (``encode``) and how a
calibrated prediction decodes back into outcome fields the task losses read (``decode``); and
an optional per-bank context vector (a regime's descriptor).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wmaudit.envs.base import ExactResetEnv
from wmaudit.tasks.family import TaskFamily

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Adapter:
    environment: str
    family: TaskFamily
    #: Names of the consequence features, per candidate.
    consequence_fields: tuple[str, ...]
    env_action_dim: int
    action_feature_dim: int
    context_dim: int
    render_size: int
    make_env: Callable[[str, str | None], ExactResetEnv]  # (backend, regime) -> environment
    outcome_state: Callable[[F64, F64], F64]  # (outcomes (..., C, F), base (..., S)) -> states (..., C, S)
    action_features: Callable[[F64, F64], F64]  # (actions (..., C, H, A), base) -> (..., C, p)
    encode: Callable[[F64, F64], F64]  # (outcomes (..., C, F), base) -> (..., C, K)
    decode: Callable[[F64, F64], F64]  # (consequence (..., C, K), base) -> outcomes (..., C, F)
    context: Callable[[str | None], F64]  # regime -> (context_dim,)
