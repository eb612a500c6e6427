"""Bring your own frozen models: two already-fitted predictors of the puck on ice (``byo.py``'s
world), audited as they are — wmaudit trains nothing for them.

A frozen model is a loader, named as ``module:object`` in the protocol (``byo-frozen.toml``
beside this file), that receives the arrays of a weights file (read by wmaudit as data) and a
:class:`wmaudit.models.frozen.FrozenSpec`, and returns an object with a batched
``predict(observations, actions) -> consequences`` on NumPy arrays::

    [models]
    medium = { frozen = "wmaudit.examples.byo_frozen:load_medium", observation = "state",
               weights = ["byo-frozen-weights/medium-0.npz", "byo-frozen-weights/medium-1.npz"] }
    full = { frozen = "wmaudit.examples.byo_frozen:load_full", observation = "state", calibrate = true,
             weights = ["byo-frozen-weights/full-0.safetensors", "byo-frozen-weights/full-1.safetensors"] }

Both models here are linear in features of the state and the candidate's forces, fitted by
least squares (the Rust core's ridge, ``wmaudit.linalg.Ridge``) on the puck's simulated
transitions — states drawn from their own seeds, never a protocol's bank states:

- **Medium** (:class:`LinearPuck` with the ``medium`` features): the current velocity and the
  candidate's *mean* force (5 features with the intercept);
- **Full** (the ``full`` features): a quadratic in position, velocity and mean force, plus every
  step's force (so the timing of a push, which moves the puck differently, is seen), 56 features.

The weights files beside this file were written by this module's own fit::

    python -m wmaudit.examples.byo_frozen python/wmaudit/examples/byo-frozen-weights

(``tests/test_frozen_models.py`` refits them and checks the shipped files are that fit.) Then::

    wmaudit run "$(python -c 'import wmaudit.examples as e; print(e.__path__[0])')/byo-frozen.toml" --out runs/frozen
    wmaudit verify runs/frozen/release/manifest.json
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.errors import WmauditError
from wmaudit.models.frozen import FrozenSpec


class PuckModelError(WmauditError, ValueError):
    """These models asked to do what they were not fitted for (wmaudit reports it as one line
    naming the capacity, checkpoint and loader)."""

#: The weights files' folder, relative to ``byo-frozen.toml``.
WEIGHTS_DIR = "byo-frozen-weights"
#: The checkpoint labels of the shipped fits (``[models] checkpoint_seeds``); each is fitted on
#: its own draw of states.
CHECKPOINTS = (0, 1)
#: Transitions per fit: states × candidates; the candidates' horizon is the protocol's.
FIT_STATES, FIT_CANDIDATES, HORIZON = 400, 5, 20
#: Seeds of the fitting states: far from any protocol's bank seeds (``state_seed`` of a bank).
FIT_SEED = 7_000_000
#: The fit's ridge penalty: all but least squares (the features are O(1..100)).
FIT_ALPHA = 1e-6


def _medium_features(states: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, C, 4)``: the current velocity and each candidate's mean force (the intercept is the
    weights' ``intercept``)."""
    n, c = actions.shape[:2]
    velocity = np.broadcast_to(states[:, None, 2:4], (n, c, 2))
    return np.concatenate([velocity, actions.mean(axis=2)], axis=-1)


def _full_features(states: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, C, 15 + 2H)``: the quadratic monomials of ``(x, y, vx, vy, mean force)`` and every
    step's force."""
    n, c, h, _ = actions.shape
    base = np.concatenate([np.broadcast_to(states[:, None, :4], (n, c, 4)), actions.mean(axis=2)], axis=-1)  # (N, C, 6)
    i, j = np.triu_indices(6)
    quadratic = base[..., i] * base[..., j]  # (N, C, 21)
    return np.concatenate([base, quadratic, actions.reshape(n, c, h * 2)], axis=-1)


FEATURES = {"medium": _medium_features, "full": _full_features}


class LinearPuck:
    """A frozen linear predictor of the puck's consequence ``(dx, dy, vx, vy)``:
    ``features(state, actions) @ coef + intercept``, batched over states and candidates."""

    def __init__(self, kind: str, coef: NDArray[np.float64], intercept: NDArray[np.float64], horizon: int) -> None:
        self.kind, self.coef, self.intercept, self.horizon = kind, coef, intercept, horizon
        #: Reported to wmaudit (recorded in develop.json and the report's model table).
        self.parameters = int(coef.size + intercept.size)
        self.macs_per_candidate = int(coef.size)

    def predict(self, observations: NDArray[np.float64], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """``observations`` ``(N, 4)`` states ``(x, y, vx, vy)``, ``actions`` ``(N, C, H, 2)``
        forces; returns ``(N, C, 4)`` float64."""
        if actions.shape[2] != self.horizon:
            raise PuckModelError(f"fitted for candidates of {self.horizon} steps, given {actions.shape[2]}")
        return FEATURES[self.kind](observations, actions) @ self.coef + self.intercept  # type: ignore[no-any-return]


def _load(kind: str, weights: dict[str, NDArray[Any]], spec: FrozenSpec) -> LinearPuck:
    if spec.observation != "state":
        raise PuckModelError(f"the puck models observe the state, not {spec.observation}")
    if tuple(spec.consequence_fields) != ("dx", "dy", "vx", "vy"):
        raise PuckModelError(f"predicts (dx, dy, vx, vy), the adapter asks for {spec.consequence_fields}")
    coef, intercept = np.asarray(weights["coef"], np.float64), np.asarray(weights["intercept"], np.float64)
    return LinearPuck(kind, coef, intercept, int(weights["horizon"]))


def load_medium(weights: dict[str, NDArray[Any]], spec: FrozenSpec) -> LinearPuck:
    """The protocol's ``medium = { frozen = "wmaudit.examples.byo_frozen:load_medium", ... }``."""
    return _load("medium", weights, spec)


def load_full(weights: dict[str, NDArray[Any]], spec: FrozenSpec) -> LinearPuck:
    """The protocol's ``full = { frozen = "wmaudit.examples.byo_frozen:load_full", ... }``."""
    return _load("full", weights, spec)


# --- the fit that wrote the shipped weights ----------------------------------------------------

def transitions(checkpoint: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The simulated transitions a checkpoint is fitted on: states ``(N, 4)``, candidates
    ``(N, C, H, 2)`` and their consequences ``(N, C, 4)`` (``byo.ADAPTER.encode``)."""
    from wmaudit.examples.byo import ADAPTER, make_env

    env = make_env()
    seeds = [FIT_SEED + 100_000 * checkpoint + i for i in range(FIT_STATES)]
    states = np.stack([env.sample_state(s) for s in seeds])
    actions = np.stack([env.candidates(state, s, FIT_CANDIDATES, HORIZON) for state, s in zip(states, seeds)])
    outcomes = np.stack([[env.execute(state, a) for a in cands] for state, cands in zip(states, actions)])
    return states, actions, ADAPTER.encode(outcomes, states)


def fit(kind: str, checkpoint: int) -> dict[str, NDArray[Any]]:
    """One model's weights, fitted by least squares on :func:`transitions`."""
    from wmaudit.linalg import Ridge

    states, actions, consequences = transitions(checkpoint)
    x = FEATURES[kind](states, actions)
    ridge = Ridge(FIT_ALPHA).fit(x.reshape(-1, x.shape[-1]), consequences.reshape(-1, consequences.shape[-1]))
    return {"coef": np.ascontiguousarray(ridge.coef), "intercept": np.ascontiguousarray(ridge.intercept),
            "horizon": np.array(HORIZON, dtype=np.int64)}


def write_weights(folder: str | Path) -> list[Path]:
    """Fit every shipped model and write its weights into ``folder``: Medium as ``.npz``, Full as
    ``.safetensors`` (both data, no pickle)."""
    from safetensors.numpy import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for checkpoint in CHECKPOINTS:
        medium = folder / f"medium-{checkpoint}.npz"
        np.savez(medium, **fit("medium", checkpoint))  # type: ignore[arg-type]
        full = folder / f"full-{checkpoint}.safetensors"
        save_file(fit("full", checkpoint), str(full))
        written += [medium, full]
    return written


if __name__ == "__main__":
    for path in write_weights(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / WEIGHTS_DIR):
        print(path)
