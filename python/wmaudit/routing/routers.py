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
"""

from __future__ import annotations

import hashlib
import json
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


def fit_router(
    features: NDArray[np.float64], target: NDArray[np.float64], *, hidden: Sequence[int], seed: int, max_iter: int,
    early_stopping: bool = True,
) -> Router:
    """Fit on training rows only: ``features`` (rows, dim), ``target`` = L_M − L_F (rows,)."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ArgumentError(f"fit_router: features {x.shape} and target {y.shape} do not match")
    model = make_pipeline(
        StandardScaler(),
        MLPRegressor(hidden_layer_sizes=tuple(hidden), activation="relu", random_state=seed, max_iter=max_iter,
                     early_stopping=early_stopping),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # max_iter is a declared budget, not a failure
        model.fit(x, y)
    return Router.from_pipeline(model)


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
