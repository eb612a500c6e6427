"""Learned score routers: ``StandardScaler + MLPRegressor`` regressing the paired gross regret
difference ``L_M − L_F`` on training rows; scores are float32.

A fitted router is frozen to a pickle whose SHA-256 the seal records; :func:`load_router`
refuses a file whose hash differs before unpickling it.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from wmaudit._files import write_bytes_atomically


def fit_router(
    features: NDArray[np.float64], target: NDArray[np.float64], *, hidden: Sequence[int], seed: int, max_iter: int,
    early_stopping: bool = True,
) -> Pipeline:
    """Fit on training rows only: ``features`` (rows, dim), ``target`` = L_M − L_F (rows,)."""
    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"fit_router: features {x.shape} and target {y.shape} do not match")
    model = make_pipeline(
        StandardScaler(),
        MLPRegressor(hidden_layer_sizes=tuple(hidden), activation="relu", random_state=seed, max_iter=max_iter,
                     early_stopping=early_stopping),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # max_iter is a declared budget, not a failure
        model.fit(x, y)
    return model


def scores(model: Pipeline, features: NDArray[np.float64]) -> NDArray[np.float32]:
    """The router's float32 scores (the threshold compares these, strictly)."""
    return np.asarray(model.predict(np.asarray(features, dtype=np.float64)), dtype=np.float32)


def save_router(model: Pipeline, path: str | os.PathLike[str]) -> str:
    """Write atomically; returns the file's SHA-256."""
    data = pickle.dumps(model, protocol=5)
    write_bytes_atomically(path, data)
    return hashlib.sha256(data).hexdigest()


def load_router(path: str | os.PathLike[str], expected_sha256: str) -> Pipeline:
    """Unpickle a frozen router only after its bytes match ``expected_sha256``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"{path}: cannot read router ({err.strerror or err})") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != expected_sha256:
        raise ValueError(f"{path}: router hash {digest[:12]}… differs from the recorded {expected_sha256[:12]}…")
    model = pickle.loads(data)  # noqa: S301 - bytes verified against the sealed hash above
    if not isinstance(model, Pipeline):
        raise ValueError(f"{path}: not a router pipeline")
    return model
