"""Learned score routers: ``StandardScaler + MLPRegressor`` regressing the paired gross regret
difference ``L_M − L_F`` on training rows; scores are float32.

scikit-learn fits the router; what is frozen is data, never code: a :class:`Router` holds the
scaler's mean and scale and the MLP's weight matrices and biases, saved as float-hex JSON
(``wmaudit-router/1``) whose SHA-256 the seal records. Its :meth:`Router.predict` is the same
arithmetic as scikit-learn's ``Pipeline.predict`` (``(x − mean) / scale``, then ``h @ W + b``
with ReLU between layers and an identity output), so it gives the fitted pipeline's scores bit
for bit (tested) without scikit-learn, and a run directory from elsewhere can be opened,
verified and reused without running any of its code. Pickled routers of older runs are
refused with a message that says so.

Early stopping (``[router] early_stopping``) is one of three declared settings: ``false``
(scikit-learn stops on the training loss), ``true`` (scikit-learn's: 10% of *rows* held out,
so the tasks of one state land on both sides) and ``"states"`` (ours: a seeded 10% of
*states* held out, :func:`held_out_states`). ``"states"`` trains the same pipeline epoch by
epoch (``partial_fit``: the same Adam state and shuffling stream), scores R² on the held-out
states after each epoch, stops after scikit-learn's patience (``n_iter_no_change = 10``,
``tol = 1e-4``) and keeps the best epoch's weights — scikit-learn's semantics except the split.
:func:`fit_router_record` returns what early stopping did (:class:`RouterFit`), recorded in
``develop.json``; the frozen :class:`Router` stays plain data.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import write_bytes_atomically
from wmaudit._schema import Node
from wmaudit.errors import ArgumentError

FORMAT = "wmaudit-router/1"
#: ``[router] early_stopping = "states"`` (ours): hold out states, not rows.
STATES = "states"
#: The declared values: ``true`` (rows, scikit-learn's), ``false`` (training loss) and ``"states"``.
EARLY_STOPPING: tuple[bool | str, ...] = (True, False, STATES)
#: scikit-learn's defaults, the same for the state-grouped split.
VALIDATION_FRACTION, N_ITER_NO_CHANGE, TOL = 0.1, 10, 1e-4


@dataclass(frozen=True)
class Router:
    """A fitted ``StandardScaler + MLPRegressor((h1, h2, ...), relu)`` as plain arrays."""

    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    weights: tuple[NDArray[np.float64], ...]
    biases: tuple[NDArray[np.float64], ...]

    @classmethod
    def from_pipeline(cls, model: Any) -> Router:
        scaler, mlp = model[0], model[-1]
        if mlp.activation != "relu" or mlp.out_activation_ != "identity":
            raise ArgumentError("router: only relu hidden layers with an identity output are frozen")
        return cls(np.array(scaler.mean_, dtype=np.float64), np.array(scaler.scale_, dtype=np.float64),
                   tuple(np.array(w, dtype=np.float64) for w in mlp.coefs_),
                   tuple(np.array(b, dtype=np.float64) for b in mlp.intercepts_))

    def predict(self, features: NDArray[np.float64]) -> NDArray[np.float64]:
        """The regression output per row (what ``Pipeline.predict`` returns)."""
        h = np.array(features, dtype=np.float64, order="C")
        if h.ndim != 2 or h.shape[1] != self.mean.size:
            raise ArgumentError(f"features: expected (rows, {self.mean.size}), got {h.shape}")
        h -= self.mean
        h /= self.scale
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w
            h += b
            if k < len(self.weights) - 1:
                np.maximum(h, 0, out=h)
        return h[:, 0] if h.shape[1] == 1 else h

    def to_dict(self) -> dict[str, Any]:
        hexes = lambda a: [float(v).hex() for v in np.ravel(a)]  # noqa: E731
        return {"format": FORMAT, "mean": hexes(self.mean), "scale": hexes(self.scale),
                "layers": [{"shape": list(w.shape), "weights": hexes(w), "bias": hexes(b)}
                           for w, b in zip(self.weights, self.biases)]}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any], where: str = "router") -> Router:
        node = Node(record, label=where)
        if not isinstance(record, Mapping) or record.get("format") != FORMAT:
            raise node.fail(f"not a {FORMAT} record")
        mean, scale = _floats(node["mean"]), _floats(node["scale"])
        weights, biases, width = [], [], mean.size
        for layer in node["layers"].items(nonempty=True):
            rows, cols = layer.object()["shape"].integers(1, unique=False)
            if rows != width:
                raise layer.fail(f"has {rows} inputs, the previous layer gives {width}")
            w, b = _floats(layer["weights"]), _floats(layer["bias"])
            if w.size != rows * cols or b.size != cols:
                raise layer.fail(f"weights/bias sizes {w.size}/{b.size} do not match shape {rows} x {cols}")
            weights.append(w.reshape(rows, cols))
            biases.append(b)
            width = cols
        if scale.size != mean.size or np.any(scale == 0):
            raise node.fail("scale must match mean and be non-zero")
        return cls(mean, scale, tuple(weights), tuple(biases))


def _floats(node: Node) -> NDArray[np.float64]:
    out = []
    for item in node.items():
        try:
            value = float.fromhex(item.string())
        except (ValueError, OverflowError):
            raise item.fail(f"not a float.hex() string: {item.value!r}") from None
        if not np.isfinite(value):
            raise item.fail("is not finite")
        out.append(value)
    return np.array(out, dtype=np.float64)


@dataclass(frozen=True)
class RouterFit:
    """A fitted router and what its early stopping did: ``mode`` is ``"rows"`` (scikit-learn's
    held-out rows), ``"states"`` (held-out states) or ``"off"`` (training loss); ``curve`` the
    held-out R² after each epoch (empty when off), ``chosen_epoch`` the epoch whose weights were
    kept (1-based; the last one when off)."""

    router: Router
    mode: str
    epochs_run: int
    chosen_epoch: int
    curve: tuple[float, ...]
    training_rows: int
    held_out_rows: int
    held_out_states: int | None

    @property
    def held_out_r2(self) -> float | None:
        """The chosen epoch's held-out R² (None when early stopping is off)."""
        return self.curve[self.chosen_epoch - 1] if self.curve else None

    def to_dict(self) -> dict[str, Any]:
        r2 = self.held_out_r2
        return {"early_stopping": self.mode, "epochs_run": self.epochs_run, "chosen_epoch": self.chosen_epoch,
                "held_out_r2": None if r2 is None or not math.isfinite(r2) else r2,
                "held_out_r2_curve": [v if math.isfinite(v) else None for v in self.curve],
                "training_rows": self.training_rows, "held_out_rows": self.held_out_rows,
                "held_out_states": self.held_out_states}


def held_out_states(groups: NDArray[Any], seed: int, fraction: float = VALIDATION_FRACTION) -> NDArray[np.bool_]:
    """Which rows are held out: every row of a seeded ``ceil(fraction · states)`` of the distinct
    ``groups`` (state ids), drawn with ``numpy.random.default_rng(seed)`` from the sorted ids,
    so no state is on both sides and the split depends on the seed and the set of ids only."""
    g = np.asarray(groups)
    if g.ndim != 1:
        raise ArgumentError(f"groups: expected one state id per row, got shape {g.shape}")
    unique = np.unique(g)
    if unique.size < 2:
        raise ArgumentError(f"early_stopping = \"{STATES}\": needs at least two states to hold one out, "
                            f"the training rows have {unique.size}")
    n_held = min(unique.size - 1, math.ceil(fraction * unique.size))
    held = np.random.default_rng(seed).choice(unique, size=n_held, replace=False)
    return np.isin(g, held)


def _r2(y: NDArray[np.float64], predicted: NDArray[np.float64]) -> float:
    from sklearn.metrics import r2_score

    if not np.all(np.isfinite(predicted)):
        return float("nan")
    return float(r2_score(y, predicted))


def fit_router_record(
    features: NDArray[np.float64], target: NDArray[np.float64], *, hidden: Sequence[int], seed: int, max_iter: int,
    early_stopping: bool | str = True, groups: NDArray[Any] | None = None,
) -> RouterFit:
    """Fit on training rows only: ``features`` (rows, dim), ``target`` = L_M − L_F (rows,);
    ``groups`` the rows' state ids, needed by ``early_stopping = "states"``."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ArgumentError(f"fit_router: features {x.shape} and target {y.shape} do not match")
    if not (isinstance(early_stopping, bool) or early_stopping == STATES):
        raise ArgumentError(f"fit_router: early_stopping {early_stopping!r} is not true, false or \"{STATES}\"")
    if early_stopping == STATES:
        if groups is None or np.shape(groups) != (x.shape[0],):
            raise ArgumentError(f"fit_router: early_stopping = \"{STATES}\" needs one state id per row (groups), got "
                                f"{None if groups is None else np.shape(groups)} for {x.shape[0]} rows")
        return _fit_states(x, y, np.asarray(groups), hidden=tuple(hidden), seed=seed, max_iter=max_iter)
    rows = bool(early_stopping)
    model = make_pipeline(
        StandardScaler(),
        MLPRegressor(hidden_layer_sizes=tuple(hidden), activation="relu", random_state=seed, max_iter=max_iter,
                     early_stopping=rows),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # max_iter is a declared budget, not a failure
        model.fit(x, y)
    mlp = model[-1]
    curve = tuple(float(v) for v in mlp.validation_scores_) if rows else ()
    held = math.ceil(VALIDATION_FRACTION * x.shape[0]) if rows else 0
    chosen = int(np.argmax(curve)) + 1 if rows else int(mlp.n_iter_)  # scikit-learn keeps the first best
    return RouterFit(Router.from_pipeline(model), "rows" if rows else "off", int(mlp.n_iter_), chosen, curve,
                     x.shape[0] - held, held, None)


def _fit_states(x: NDArray[np.float64], y: NDArray[np.float64], groups: NDArray[Any], *, hidden: tuple[int, ...],
                seed: int, max_iter: int) -> RouterFit:
    """State-grouped early stopping: scikit-learn's loop, epoch by epoch, on a state split."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor
    from sklearn.preprocessing import StandardScaler

    held = held_out_states(groups, seed)
    scaler = StandardScaler().fit(x)  # as the pipeline does: on every training row, before the split
    h = scaler.transform(x)
    h_train, y_train, h_val, y_val = h[~held], y[~held], h[held], y[held]
    # One RandomState instance: partial_fit re-reads random_state each call, so an integer would
    # replay the first epoch's shuffle every epoch; the instance continues one stream, as fit does.
    mlp = MLPRegressor(hidden_layer_sizes=hidden, activation="relu", random_state=np.random.RandomState(seed),
                       max_iter=max_iter, early_stopping=False)
    curve: list[float] = []
    best, best_params, no_improvement = -np.inf, None, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for _ in range(max_iter):
            mlp.partial_fit(h_train, y_train)  # one epoch: shuffled minibatches of 200, Adam state kept
            score = _r2(y_val, mlp.predict(h_val))
            curve.append(score)
            if not score >= best + TOL:  # scikit-learn's rule (a non-finite score never improves)
                no_improvement += 1
            else:
                no_improvement = 0
            if score > best:
                best = score
                best_params = ([c.copy() for c in mlp.coefs_], [b.copy() for b in mlp.intercepts_])
            if no_improvement > N_ITER_NO_CHANGE:
                break
    if best_params is None:
        raise ArgumentError(f"fit_router: no epoch gave a finite R² on the {int(held.sum())} held-out-state rows")
    mlp.coefs_, mlp.intercepts_ = best_params
    finite = [v if math.isfinite(v) else -np.inf for v in curve]
    return RouterFit(Router.from_pipeline((scaler, mlp)), STATES, len(curve), int(np.argmax(finite)) + 1, tuple(curve),
                     int((~held).sum()), int(held.sum()), int(np.unique(groups[held]).size))


def fit_router(
    features: NDArray[np.float64], target: NDArray[np.float64], *, hidden: Sequence[int], seed: int, max_iter: int,
    early_stopping: bool | str = True, groups: NDArray[Any] | None = None,
) -> Router:
    """Fit on training rows only: ``features`` (rows, dim), ``target`` = L_M − L_F (rows,);
    ``groups`` the rows' state ids (``early_stopping = "states"``). The frozen router only; see
    :func:`fit_router_record` for what early stopping did."""
    return fit_router_record(features, target, hidden=hidden, seed=seed, max_iter=max_iter,
                             early_stopping=early_stopping, groups=groups).router


def scores(model: Router, features: NDArray[np.float64]) -> NDArray[np.float32]:
    """The router's float32 scores (the threshold compares these, strictly)."""
    return np.asarray(model.predict(np.asarray(features, dtype=np.float64)), dtype=np.float32)


def save_router(model: Router, path: str | os.PathLike[str]) -> str:
    """Write atomically; returns the file's SHA-256."""
    data = (json.dumps(model.to_dict(), sort_keys=True) + "\n").encode()
    write_bytes_atomically(path, data)
    return hashlib.sha256(data).hexdigest()


def load_router(path: str | os.PathLike[str], expected_sha256: str) -> Router:
    """Read a frozen router only after its bytes match ``expected_sha256``; it is data, so
    reading it runs nothing."""
    path = Path(path)
    if path.suffix == ".pkl":
        raise ArgumentError(f"{path}: a pickled router from an older wmaudit; routers are data-only "
                         f"{FORMAT} JSON now and pickles are never opened — develop the run again")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ArgumentError(f"{path}: cannot read router ({err.strerror or err})") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != expected_sha256:
        raise ArgumentError(f"{path}: router hash {digest[:12]}… differs from the recorded {expected_sha256[:12]}…")
    try:
        record = json.loads(data)
    except ValueError as err:
        raise ArgumentError(f"{path}: not a router record ({err})") from None
    return Router.from_dict(record, where=str(path))
