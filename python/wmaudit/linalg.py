"""Deterministic PCA and ridge regression, computed by the Rust core (faer, single-threaded).

``PCA(k).fit(x)`` centres ``x`` by its column means and takes the thin SVD of the centred data;
``components`` are the first ``k`` right singular vectors as rows and ``explained_variance`` is
``s**2 / (n - 1)`` (ddof = 1), as in ``sklearn.decomposition.PCA(svd_solver="full")``.
**Sign convention:** each component is flipped so that its entry of largest absolute value is
positive (the first such entry on ties) — scikit-learn's ``svd_flip(u_based_decision=False)``.

``Ridge(alpha).fit(x, y)`` has ``sklearn.linear_model.Ridge(alpha, fit_intercept=True)``
semantics: ``x`` and ``y`` are centred, the intercept is not penalized, and
``(XcᵀXc + αI) W = XcᵀYc`` is solved by Cholesky (the kernel form when ``d > n``). If the
factorization fails or is badly conditioned (for example collinear columns at ``alpha = 0``)
the SVD of ``Xc`` is used instead, which at ``alpha = 0`` gives the minimum-norm least-squares
solution (``np.linalg.lstsq(Xc, Yc, rcond=None)``). Note that ``coef`` is ``(n_features,
n_targets)`` — the transpose of scikit-learn's ``coef_`` — so that predictions are
``x @ coef + intercept``.

Fits are bit-identical on repeated calls on the same machine, whatever the thread count.
``transform`` and ``predict`` compute every output entry as one sequential sum, so a saved
model gives the same bits for the same rows on any machine and in any batch.

``to_dict`` writes every float as ``float.hex()``, so ``from_dict`` restores a model bit for
bit and ``sha256()`` (of the canonical JSON of ``to_dict()``) identifies it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit import _core
from wmaudit._schema import Node
from wmaudit.errors import ArgumentError, ArgumentTypeError, NotReady
from wmaudit.stats._inputs import as_count, as_float64

PCA_FORMAT = "wmaudit-pca/1"
RIDGE_FORMAT = "wmaudit-ridge/1"

__all__ = ["PCA", "PCA_FORMAT", "RIDGE_FORMAT", "Ridge"]


def _matrix(name: str, values: Any) -> NDArray[np.float64]:
    array = as_float64(name, values)
    if array.ndim != 2:
        raise ArgumentError(f"{name}: must be 2-D (n_samples, n_features), got shape {array.shape}")
    return array


def _hex_vector(values: NDArray[np.float64]) -> list[str]:
    return [float(v).hex() for v in values.tolist()]


def _hex_matrix(values: NDArray[np.float64]) -> list[list[str]]:
    return [[float(v).hex() for v in row] for row in values.tolist()]


def _parse_floats(name: str, values: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Hex strings (nested lists for a matrix) back to a float64 array of exactly ``shape``."""

    def parse(item: Any, where: str) -> float:
        if not isinstance(item, str):
            raise ArgumentError(f"{where}: expected a float.hex() string, got {type(item).__name__}")
        try:
            value = float.fromhex(item)
        except (ValueError, OverflowError):
            raise ArgumentError(f"{where}: not a float.hex() string: {item!r}") from None
        if not np.isfinite(value):
            raise ArgumentError(f"{where}: is not finite ({item!r})")
        return value

    def rows(item: Any, where: str) -> Sequence[Any]:
        if isinstance(item, (str, bytes)) or not isinstance(item, Sequence):
            raise ArgumentError(f"{where}: expected a list, got {type(item).__name__}")
        return item

    if len(shape) == 1:
        items = rows(values, name)
        if len(items) != shape[0]:
            raise ArgumentError(f"{name}: has {len(items)} entries, expected {shape[0]}")
        return np.array([parse(v, f"{name}[{i}]") for i, v in enumerate(items)], dtype=np.float64)
    outer = rows(values, name)
    if len(outer) != shape[0]:
        raise ArgumentError(f"{name}: has {len(outer)} rows, expected {shape[0]}")
    out = np.empty(shape, dtype=np.float64)
    for i, row in enumerate(outer):
        inner = rows(row, f"{name}[{i}]")
        if len(inner) != shape[1]:
            raise ArgumentError(f"{name}[{i}]: has {len(inner)} entries, expected {shape[1]}")
        out[i] = [parse(v, f"{name}[{i}][{j}]") for j, v in enumerate(inner)]
    return out


def _record(record: Any, expected_format: str) -> Node:
    """The record as a schema node, after checking its format."""
    node = Node(record)
    if not isinstance(record, Mapping):
        raise node.fail(f"must be an object (a {expected_format} dict), got {type(record).__name__}")
    found = node["format"].value
    if found != expected_format:
        raise node.fail(f"format is {found!r}, expected {expected_format!r}")
    return node


def _digest(record: Mapping[str, Any]) -> str:
    canonical = json.dumps(record, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


class PCA:
    """Principal components: ``PCA(k).fit(x).transform(x)`` is ``(x - mean) @ components.T``."""

    def __init__(self, k: int) -> None:
        self.k = as_count("k", k)
        self._mean: NDArray[np.float64] | None = None
        self._components: NDArray[np.float64] | None = None
        self._explained_variance: NDArray[np.float64] | None = None

    def fit(self, x: Any) -> PCA:
        """Fit to ``x`` (n_samples, n_features); needs ``2 <= n_samples`` and ``k <= min(n, d)``."""
        mean, components, variance = _core.pca_fit(_matrix("x", x), self.k)
        self._mean, self._components, self._explained_variance = mean, components, variance
        return self

    def transform(self, x: Any) -> NDArray[np.float64]:
        """``(x - mean) @ components.T``, shape (n_samples, k)."""
        return _core.pca_transform(_matrix("x", x), self.mean, self.components)

    def fit_transform(self, x: Any) -> NDArray[np.float64]:
        return self.fit(x).transform(x)

    @property
    def fitted(self) -> bool:
        return self._components is not None

    @property
    def mean(self) -> NDArray[np.float64]:
        """Column means of the training data, shape (n_features,)."""
        if self._mean is None:
            raise NotReady("PCA: fit or load it first")
        return self._mean

    @property
    def components(self) -> NDArray[np.float64]:
        """Orthonormal rows, shape (k, n_features), signs by the module's convention."""
        if self._components is None:
            raise NotReady("PCA: fit or load it first")
        return self._components

    @property
    def explained_variance(self) -> NDArray[np.float64]:
        """Variance along each component (ddof = 1), shape (k,), non-increasing."""
        if self._explained_variance is None:
            raise NotReady("PCA: fit or load it first")
        return self._explained_variance

    @property
    def n_features(self) -> int:
        return int(self.mean.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record; every float is ``float.hex()``, so it reloads bit for bit."""
        return {
            "format": PCA_FORMAT,
            "k": self.k,
            "n_features": self.n_features,
            "mean": _hex_vector(self.mean),
            "components": _hex_matrix(self.components),
            "explained_variance": _hex_vector(self.explained_variance),
        }

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> PCA:
        node = _record(record, PCA_FORMAT)
        k, d = node["k"].integer(1), node["n_features"].integer(1)
        pca = cls(k)
        pca._mean = _parse_floats("mean", node["mean"].value, (d,))
        pca._components = _parse_floats("components", node["components"].value, (k, d))
        pca._explained_variance = _parse_floats("explained_variance", node["explained_variance"].value, (k,))
        return pca

    def sha256(self) -> str:
        """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``to_dict()``."""
        return _digest(self.to_dict())

    def __repr__(self) -> str:
        state = f"n_features={self.n_features}" if self.fitted else "unfitted"
        return f"PCA(k={self.k}, {state})"


class Ridge:
    """Ridge regression with an unpenalized intercept: ``predict(x) = x @ coef + intercept``."""

    def __init__(self, alpha: float = 1.0) -> None:
        if isinstance(alpha, bool):
            raise ArgumentTypeError("alpha: must be a number, got bool")
        try:
            value = float(alpha)
        except (TypeError, ValueError):
            raise ArgumentTypeError(f"alpha: must be a number, got {type(alpha).__name__}") from None
        if not (np.isfinite(value) and value >= 0.0):
            raise ArgumentError(f"alpha: must be a finite number >= 0, got {value}")
        self.alpha = value
        self._coef: NDArray[np.float64] | None = None
        self._intercept: NDArray[np.float64] | None = None
        self._y_ndim = 2

    def fit(self, x: Any, y: Any) -> Ridge:
        """Fit to ``x`` (n_samples, n_features) and ``y`` (n_samples,) or (n_samples, n_targets)."""
        xs = _matrix("x", x)
        ys = as_float64("y", y)
        if ys.ndim not in (1, 2):
            raise ArgumentError(f"y: must be 1-D (n_samples,) or 2-D (n_samples, n_targets), got shape {ys.shape}")
        coef, intercept = _core.ridge_fit(xs, ys, self.alpha)
        self._coef, self._intercept, self._y_ndim = coef, intercept, ys.ndim
        return self

    def predict(self, x: Any) -> NDArray[np.float64]:
        """``x @ coef + intercept``: shape (n_samples,) if fitted on a 1-D ``y``, else (n_samples, n_targets)."""
        out = _core.ridge_predict(_matrix("x", x), self.coef, self.intercept)
        return out[:, 0] if self._y_ndim == 1 else out

    @property
    def fitted(self) -> bool:
        return self._coef is not None

    @property
    def coef(self) -> NDArray[np.float64]:
        """Shape (n_features, n_targets) — the transpose of scikit-learn's ``coef_``."""
        if self._coef is None:
            raise NotReady("Ridge: fit or load it first")
        return self._coef

    @property
    def intercept(self) -> NDArray[np.float64]:
        """Shape (n_targets,)."""
        if self._intercept is None:
            raise NotReady("Ridge: fit or load it first")
        return self._intercept

    @property
    def n_features(self) -> int:
        return int(self.coef.shape[0])

    @property
    def n_targets(self) -> int:
        return int(self.coef.shape[1])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record; every float is ``float.hex()``, so it reloads bit for bit."""
        return {
            "format": RIDGE_FORMAT,
            "alpha": self.alpha.hex(),
            "n_features": self.n_features,
            "n_targets": self.n_targets,
            "y_ndim": self._y_ndim,
            "coef": _hex_matrix(self.coef),
            "intercept": _hex_vector(self.intercept),
        }

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> Ridge:
        node = _record(record, RIDGE_FORMAT)
        alpha = node["alpha"].value
        if not isinstance(alpha, str):
            raise ArgumentError(f"alpha: expected a float.hex() string, got {type(alpha).__name__}")
        try:
            alpha_value = float.fromhex(alpha)
        except (ValueError, OverflowError):
            raise ArgumentError(f"alpha: not a float.hex() string: {alpha!r}") from None
        d, m = node["n_features"].integer(1), node["n_targets"].integer(1)
        y_ndim = node["y_ndim"].value
        if isinstance(y_ndim, bool) or y_ndim not in (1, 2) or (y_ndim == 1 and m != 1):
            raise ArgumentError(f"y_ndim: must be 1 (with one target) or 2, got {y_ndim!r}")
        ridge = cls(alpha_value)
        ridge._coef = _parse_floats("coef", node["coef"].value, (d, m))
        ridge._intercept = _parse_floats("intercept", node["intercept"].value, (m,))
        ridge._y_ndim = int(y_ndim)
        return ridge

    def sha256(self) -> str:
        """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``to_dict()``."""
        return _digest(self.to_dict())

    def __repr__(self) -> str:
        state = f"n_features={self.n_features}, n_targets={self.n_targets}" if self.fitted else "unfitted"
        return f"Ridge(alpha={self.alpha!r}, {state})"
