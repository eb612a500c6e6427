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
    """How wmaudit uses one environment: the plugin contract of ``[environment] name``.

    An adapter is plain fields and functions; wmaudit never subclasses it. Shapes use ``N``
    states, ``C`` candidates per state, ``H`` action steps, ``A`` action dimensions, ``S`` state
    features, ``F`` outcome fields (``family.outcome_fields``) and ``K`` consequence fields.

    - ``environment``: the name banks and reports use; ``family``: its :class:`TaskFamily`.
    - ``consequence_fields``: the ``K`` names of what a predictor's calibrated output (or a
      frozen model's ``predict``) holds per candidate, in order.
    - ``env_action_dim`` (``A``), ``action_feature_dim`` (the width of ``action_features``),
      ``context_dim`` (the width of ``context``), ``render_size`` (frames are square, this many
      pixels a side, RGB ``uint8``).
    - ``make_env(backend, regime)``: a fresh :class:`~wmaudit.envs.base.ExactResetEnv` (a
      module-level function, so worker processes can receive it).
    - ``outcome_state(outcomes (..., C, F), base (..., S)) -> (..., C, S)``: the state each
      candidate's outcome leaves, which is rendered as the outcome's frame.
    - ``action_features(actions (..., C, H, A), base (..., S)) -> (..., C, action_feature_dim)``:
      what predictors and routers see of a candidate action.
    - ``encode(outcomes (..., C, F), base) -> (..., C, K)`` and ``decode(consequence (..., C, K),
      base) -> (..., C, F)``: between outcome fields and the consequence space calibrators
      regress in; ``decode(encode(x))`` must give ``x`` back on the fields the losses read.
    - ``context(regime) -> (context_dim,)``: the regime's descriptor that predictors and
      routers see (zeros, or an empty vector, for an environment of one regime).

    ``wmaudit protocol check`` imports the adapter and tries every one of these on a few
    generated states before a run does anything (:mod:`wmaudit.plugin_check`).
    """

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
