"""PCA and ridge regression in the Rust core (faer), against NumPy and scikit-learn oracles."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wmaudit import _core
from wmaudit.linalg import PCA, PCA_FORMAT, RIDGE_FORMAT, Ridge

try:  # scikit-learn is an optional oracle (extra "models"); the NumPy oracles always run.
    from sklearn.decomposition import PCA as SkPCA
    from sklearn.linear_model import Ridge as SkRidge
except ImportError:  # pragma: no cover - depends on the environment
    SkPCA = SkRidge = None

needs_sklearn = pytest.mark.skipif(SkPCA is None, reason="scikit-learn is not installed")

RTOL = 1e-9


def bits(a):
    a = np.asarray(a)
    return a.dtype, a.shape, a.tobytes()


def close(actual, expected, rtol=RTOL):
    """Entrywise ``rtol`` relative to the largest magnitude of ``expected`` (entries near 0 too)."""
    expected = np.asarray(expected)
    scale = float(np.max(np.abs(expected))) if expected.size else 0.0
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


def designed_data(n, d, seed, scale=1.0):
    """``n × d`` data whose centred SVD is known exactly: ``Xc = U diag(s) Vᵀ`` with a well
    separated spectrum ``s_j = scale * 10 / 1.5**j`` (rank ``min(n - 1, d)``), plus an offset."""
    rng = np.random.default_rng(seed)
    r = min(n - 1, d)
    z = rng.normal(size=(n, r))
    z -= z.mean(axis=0)
    u, _, _ = np.linalg.svd(z, full_matrices=False)  # orthonormal columns, orthogonal to ones
    v, _ = np.linalg.qr(rng.normal(size=(d, d)))
    s = scale * 10.0 / 1.5 ** np.arange(r)
    offset = rng.uniform(-50, 50, size=d) * scale
    x = (u * s) @ v[:, :r].T + offset
    return x, s, v[:, :r].T


def flip_to(reference, rows):
    """``rows`` with each row's sign matched to the corresponding row of ``reference``."""
    signs = np.sign(np.sum(reference * rows, axis=1))
    signs[signs == 0] = 1.0
    return rows * signs[:, None]


def assert_sign_convention(components):
    for row in components:
        pivot = int(np.argmax(np.abs(row)))  # np.argmax: first index on ties
        assert row[pivot] > 0, row


shapes = st.tuples(st.integers(2, 60), st.integers(1, 12))


# ---------------------------------------------------------------- PCA


@given(shape=shapes, seed=st.integers(0, 2**32 - 1), data=st.data(), scale=st.sampled_from([1e-3, 1.0, 1e3]))
def test_pca_matches_the_numpy_svd_of_the_centred_data(shape, seed, data, scale):
    n, d = shape
    k = data.draw(st.integers(1, min(n - 1, d)), label="k")
    x, s_true, v_true = designed_data(n, d, seed, scale)
    pca = PCA(k).fit(x)

    xc = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    close(pca.mean, x.mean(axis=0))
    close(pca.explained_variance, s[:k] ** 2 / (n - 1))
    close(pca.explained_variance, s_true[:k] ** 2 / (n - 1))
    np.testing.assert_allclose(pca.components, flip_to(pca.components, vt[:k]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(pca.components, flip_to(pca.components, v_true[:k]), rtol=0, atol=1e-9)
    # Orthonormal rows, and the covariance's eigenvectors (np.linalg.eigh of the covariance).
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(k), rtol=0, atol=1e-12)
    w, q = np.linalg.eigh(xc.T @ xc / (n - 1))
    order = np.argsort(w)[::-1][:k]
    close(pca.explained_variance, w[order], rtol=1e-8)
    np.testing.assert_allclose(pca.components, flip_to(pca.components, q[:, order].T), rtol=0, atol=1e-8)
    assert_sign_convention(pca.components)
    close(pca.transform(x), (x - pca.mean) @ pca.components.T)


@needs_sklearn
@given(shape=shapes, seed=st.integers(0, 2**32 - 1), data=st.data())
def test_pca_matches_sklearn_up_to_sign(shape, seed, data):
    n, d = shape
    k = data.draw(st.integers(1, min(n - 1, d)), label="k")
    x, _, _ = designed_data(n, d, seed)
    ours = PCA(k).fit(x)
    sk = SkPCA(n_components=k, svd_solver="full").fit(x)
    close(ours.mean, sk.mean_)
    close(ours.explained_variance, sk.explained_variance_)
    np.testing.assert_allclose(ours.components, flip_to(ours.components, sk.components_), rtol=0, atol=1e-9)
    signs = np.sign(np.sum(ours.components * sk.components_, axis=1))
    close(ours.transform(x), sk.transform(x) * signs)


def test_pca_at_full_rank_and_k_equal_min_n_d():
    x, _, _ = designed_data(40, 6, 1)
    pca = PCA(6).fit(x)
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(6), atol=1e-12)
    total = np.var(x, axis=0, ddof=1).sum()
    close(pca.explained_variance.sum(), total)
    # Wide data, k = n: the last component spans the null direction of the centred data.
    wide = np.random.default_rng(2).normal(size=(4, 9))
    pca = PCA(4).fit(wide)
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(4), atol=1e-12)
    assert pca.explained_variance[-1] < 1e-25
    assert np.all(np.diff(pca.explained_variance) <= 0)
    assert_sign_convention(pca.components)


def test_pca_sign_convention_on_an_axis_aligned_spectrum():
    # Columns with negative loadings only: the dominant entry must still come out positive.
    rng = np.random.default_rng(5)
    t = rng.normal(size=(100, 1))
    x = np.hstack([-3.0 * t, -1.0 * t, rng.normal(scale=0.1, size=(100, 1))])
    pca = PCA(2).fit(x)
    assert_sign_convention(pca.components)
    assert pca.components[0, 0] > 0 and pca.components[0, 1] > 0
    # Equal magnitudes: the first entry of largest magnitude decides.
    tie = np.hstack([t, -t])
    c = PCA(1).fit(tie).components[0]
    assert_sign_convention(PCA(1).fit(tie).components)
    if abs(c[0]) == abs(c[1]):
        assert c[0] > 0


def test_pca_known_diagonal_spectrum_exactly():
    x = np.zeros((6, 3))
    for j, scale in enumerate([3.0, 2.0, 1.0]):
        x[2 * j, j], x[2 * j + 1, j] = -scale, scale
    pca = PCA(3).fit(x)
    np.testing.assert_allclose(pca.components, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(pca.explained_variance, 2 * np.array([9.0, 4.0, 1.0]) / 5, rtol=1e-15)


def test_pca_fit_and_transform_are_bit_identical_on_repeated_calls():
    x, _, _ = designed_data(500, 16, 3)
    a, b = PCA(5).fit(x), PCA(5).fit(x.copy())
    for field in ("mean", "components", "explained_variance"):
        assert bits(getattr(a, field)) == bits(getattr(b, field))
    assert bits(a.transform(x)) == bits(b.transform(x))
    assert a.sha256() == b.sha256()


def test_transform_and_predict_do_not_depend_on_the_batch():
    x, _, _ = designed_data(64, 7, 4)
    pca = PCA(3).fit(x)
    whole = pca.transform(x)
    assert all(bits(pca.transform(x[i : i + 1])[0]) == bits(whole[i]) for i in range(64))
    ridge = Ridge(0.3).fit(x, x[:, :2] @ np.array([[1.0, 2.0], [3.0, -1.0]]))
    whole = ridge.predict(x)
    assert all(bits(ridge.predict(x[i : i + 1])[0]) == bits(whole[i]) for i in range(64))


def test_strided_fortran_and_integer_inputs_give_the_same_bits():
    x, _, _ = designed_data(80, 10, 6)
    ref = _core.pca_fit(np.ascontiguousarray(x), 3)
    for variant in (np.asfortranarray(x), np.hstack([x, x])[:, :10]):
        got = _core.pca_fit(variant, 3)
        assert [bits(a) for a in got] == [bits(a) for a in ref]
    integers = np.arange(60).reshape(20, 3) ** 2 % 17
    assert bits(PCA(2).fit(integers).components) == bits(PCA(2).fit(integers.astype(np.float64)).components)
    y = np.asfortranarray(np.random.default_rng(0).normal(size=(80, 2)))
    a = _core.ridge_fit(np.asfortranarray(x), y, 0.5)
    b = _core.ridge_fit(np.ascontiguousarray(x), np.ascontiguousarray(y), 0.5)
    assert [bits(v) for v in a] == [bits(v) for v in b]


_THREADS_SCRIPT = """
import hashlib, numpy as np
from wmaudit.linalg import PCA, Ridge
rng = np.random.default_rng(11)
x = rng.normal(size=(3000, 24)) * np.linspace(5, 0.5, 24)
y = rng.normal(size=(3000, 3))
p = PCA(6).fit(x); r = Ridge(0.7).fit(x, y)
h = hashlib.sha256()
for a in (p.mean, p.components, p.explained_variance, p.transform(x), r.coef, r.intercept, r.predict(x)):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_results_do_not_depend_on_the_thread_count():
    digests = set()
    for threads in ("1", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        digests.add(run.stdout.strip())
    assert len(digests) == 1, digests


# ---------------------------------------------------------------- ridge


def ridge_oracle(x, y, alpha):
    """Augmented least squares ``[Xc; sqrt(α) I] W = [Yc; 0]`` (np.linalg.lstsq), intercept after."""
    y2 = y.reshape(len(y), -1)
    xm, ym = x.mean(axis=0), y2.mean(axis=0)
    xc, yc = x - xm, y2 - ym
    d = x.shape[1]
    a = np.vstack([xc, np.sqrt(alpha) * np.eye(d)])
    b = np.vstack([yc, np.zeros((d, y2.shape[1]))])
    w = np.linalg.lstsq(a, b, rcond=None)[0]
    return w, ym - xm @ w


def regression_data(n, d, m, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)) * rng.uniform(0.5, 3.0, size=d) + rng.uniform(-20, 20, size=d)
    w = rng.normal(size=(d, m))
    y = x @ w + rng.normal(scale=0.5, size=(n, m)) + rng.uniform(-5, 5, size=m)
    return x, y


@given(
    n=st.integers(1, 50),
    d=st.integers(1, 10),
    m=st.integers(1, 4),
    alpha=st.sampled_from([1e-3, 0.1, 1.0, 10.0, 1e3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_ridge_matches_the_numpy_least_squares_oracle(n, d, m, alpha, seed):
    x, y = regression_data(n, d, m, seed)
    ridge = Ridge(alpha).fit(x, y)
    w, b = ridge_oracle(x, y, alpha)
    assert ridge.coef.shape == (d, m) and ridge.intercept.shape == (m,)
    close(ridge.coef, w, rtol=1e-8)
    close(ridge.intercept, b, rtol=1e-8)
    close(ridge.predict(x), x @ w + b, rtol=1e-8)


@given(shape=st.tuples(st.integers(2, 50), st.integers(1, 10)).filter(lambda t: t[0] >= t[1] + 5), m=st.integers(1, 3),
       seed=st.integers(0, 2**32 - 1))
def test_ridge_at_alpha_zero_is_ordinary_least_squares(shape, m, seed):
    n, d = shape
    x, y = regression_data(n, d, m, seed)
    ridge = Ridge(0.0).fit(x, y)
    w, b = ridge_oracle(x, y, 0.0)
    close(ridge.coef, w, rtol=1e-8)
    close(ridge.intercept, b, rtol=1e-8)


@needs_sklearn
@given(
    n=st.integers(2, 50),
    d=st.integers(1, 10),
    m=st.integers(1, 4),
    alpha=st.sampled_from([1e-2, 0.1, 1.0, 10.0, 1e3]),
    seed=st.integers(0, 2**32 - 1),
    one_d=st.booleans(),
)
def test_ridge_matches_sklearn(n, d, m, alpha, seed, one_d):
    x, y = regression_data(n, d, m, seed)
    if one_d:
        y = y[:, 0]
    ours = Ridge(alpha).fit(x, y)
    sk = SkRidge(alpha=alpha, fit_intercept=True, solver="auto").fit(x, y)
    sk_coef = sk.coef_.reshape(-1, d).T  # sklearn: (n_targets, d) or (d,)
    close(ours.coef, sk_coef, rtol=RTOL)
    close(ours.intercept, np.atleast_1d(sk.intercept_), rtol=RTOL)
    pred = ours.predict(x)
    assert pred.shape == y.shape
    close(pred, sk.predict(x).reshape(y.shape), rtol=RTOL)  # sklearn ravels an (n, 1) y


def test_ridge_falls_back_for_collinear_columns_and_wide_data_at_alpha_zero():
    rng = np.random.default_rng(8)
    base = rng.normal(size=(30, 2))
    x = np.column_stack([base, base[:, 0] + base[:, 1], 2 * base[:, 1]])
    y = np.column_stack([2 * base[:, 0] - base[:, 1] + 0.5, rng.normal(size=30)])
    ridge = Ridge(0.0).fit(x, y)
    xc, yc = x - x.mean(axis=0), y - y.mean(axis=0)
    w = np.linalg.lstsq(xc, yc, rcond=None)[0]  # the minimum-norm solution
    close(ridge.coef, w, rtol=1e-9)
    close(ridge.predict(x), y.mean(axis=0) + xc @ w, rtol=1e-9)
    # More features than samples, alpha = 0: minimum-norm interpolation.
    wide = rng.normal(size=(5, 12))
    target = rng.normal(size=5)
    ridge = Ridge(0.0).fit(wide, target)
    wc = wide - wide.mean(axis=0)
    close(ridge.coef[:, 0], np.linalg.lstsq(wc, target - target.mean(), rcond=None)[0], rtol=1e-9)
    close(ridge.predict(wide), target, rtol=1e-9)
    # Constant inputs: nothing to learn, the intercept is the mean target.
    const = Ridge(0.0).fit(np.full((7, 2), 3.0), np.arange(7.0))
    assert np.all(const.coef == 0) and const.intercept[0] == 3.0


def test_ridge_fit_is_bit_identical_on_repeated_calls():
    x, y = regression_data(400, 12, 3, 2)
    a, b = Ridge(0.25).fit(x, y), Ridge(0.25).fit(x.copy(), y.copy())
    assert bits(a.coef) == bits(b.coef) and bits(a.intercept) == bits(b.intercept)
    assert bits(a.predict(x)) == bits(b.predict(x))
    assert a.sha256() == b.sha256()


def test_ridge_one_dimensional_targets():
    x, y = regression_data(30, 3, 1, 4)
    a = Ridge(1.0).fit(x, y[:, 0])
    b = Ridge(1.0).fit(x, y)
    assert a.coef.shape == (3, 1) and a.predict(x).shape == (30,)
    assert b.predict(x).shape == (30, 1)
    assert bits(a.coef) == bits(b.coef)


# ---------------------------------------------------------------- serialization


def test_pca_to_dict_round_trips_bit_for_bit_through_json():
    x, _, _ = designed_data(50, 8, 9)
    pca = PCA(4).fit(x)
    record = pca.to_dict()
    assert record["format"] == PCA_FORMAT and record["k"] == 4 and record["n_features"] == 8
    text = json.dumps(record)
    back = PCA.from_dict(json.loads(text))
    for field in ("mean", "components", "explained_variance"):
        assert bits(getattr(back, field)) == bits(getattr(pca, field))
    assert bits(back.transform(x)) == bits(pca.transform(x))
    assert back.to_dict() == record and back.sha256() == pca.sha256()
    assert len(pca.sha256()) == 64


def test_ridge_to_dict_round_trips_bit_for_bit_through_json():
    x, y = regression_data(50, 5, 2, 3)
    for targets in (y, y[:, 0]):
        ridge = Ridge(0.1).fit(x, targets)
        record = ridge.to_dict()
        assert record["format"] == RIDGE_FORMAT
        back = Ridge.from_dict(json.loads(json.dumps(record)))
        assert back.alpha == 0.1
        assert bits(back.coef) == bits(ridge.coef) and bits(back.intercept) == bits(ridge.intercept)
        assert bits(back.predict(x)) == bits(ridge.predict(x))
        assert back.sha256() == ridge.sha256()


def test_hex_serialization_keeps_awkward_floats():
    awkward = [-0.0, 5e-324, 1.0 + 2**-52, -1.7976931348623157e308, 0.1]
    record = {
        "format": PCA_FORMAT, "k": 1, "n_features": 5,
        "mean": [v.hex() for v in awkward],
        "components": [[v.hex() for v in awkward]],
        "explained_variance": [(1.0 / 3.0).hex()],
    }
    pca = PCA.from_dict(record)
    assert bits(pca.mean) == bits(np.array(awkward))
    assert np.signbit(pca.mean[0])
    assert pca.to_dict() == record


# ---------------------------------------------------------------- bad input

X = np.random.default_rng(0).normal(size=(10, 3))
Y = np.random.default_rng(1).normal(size=10)
FITTED_PCA = PCA(2).fit(X)
FITTED_RIDGE = Ridge(1.0).fit(X, Y)


def _with(record, **changes):
    return {**record, **changes}


@pytest.mark.parametrize(
    "call,error,words",
    [
        (lambda: PCA(0), ValueError, "k: must be at least 1"),
        (lambda: PCA(2.5), TypeError, "k: must be an integer"),
        (lambda: PCA(4).fit(X), ValueError, "k: must be at most min(n_samples, n_features)"),
        (lambda: PCA(1).fit(X[:1]), ValueError, "x: PCA needs at least 2 samples"),
        (lambda: PCA(1).fit(X[:, :0]), ValueError, "x: has no features"),
        (lambda: PCA(1).fit(X[0]), ValueError, "x: must be 2-D"),
        (lambda: PCA(1).fit(np.where(X > 1, np.nan, X)), ValueError, "x: contains a non-finite value (NaN)"),
        (lambda: PCA(1).fit(np.where(X > 1, np.inf, X)), ValueError, "x: contains a non-finite value (inf)"),
        (lambda: PCA(1).fit(X.astype(bool)), TypeError, "x: expected a real numeric"),
        (lambda: PCA(1).transform(X), RuntimeError, "PCA: fit or load it first"),
        (lambda: FITTED_PCA.transform(X[:, :2]), ValueError, "x: has 2 features (columns) but the PCA was fitted on 3"),
        (lambda: FITTED_PCA.transform(np.full((2, 3), np.nan)), ValueError, "x: contains a non-finite"),
        (lambda: Ridge(-1.0), ValueError, "alpha: must be a finite number >= 0"),
        (lambda: Ridge(float("nan")), ValueError, "alpha: must be a finite number >= 0"),
        (lambda: Ridge("x"), TypeError, "alpha: must be a number"),
        (lambda: Ridge(1.0).fit(X, Y[:9]), ValueError, "y: has 9 samples (rows) but x has 10"),
        (lambda: Ridge(1.0).fit(X, np.zeros((10, 1, 1))), ValueError, "y: must be 1-D (n_samples,) or 2-D"),
        (lambda: Ridge(1.0).fit(X, np.where(Y > 0, np.nan, Y)), ValueError, "y: contains a non-finite"),
        (lambda: Ridge(1.0).fit(X, np.zeros((10, 0))), ValueError, "y: has no targets"),
        (lambda: Ridge(1.0).fit(X[:0], Y[:0]), ValueError, "x: has no samples"),
        (lambda: Ridge(1.0).predict(X), RuntimeError, "Ridge: fit or load it first"),
        (lambda: FITTED_RIDGE.predict(X[:, :1]), ValueError, "x: has 1 features (columns) but coef has 3 rows"),
        (lambda: _core.pca_fit(np.zeros(4), 1), ValueError, "x: must be 2-D"),
        (lambda: _core.pca_transform(X, np.zeros(2), np.zeros((1, 3))), ValueError, "components: has 3 columns but mean has 2"),
        (lambda: _core.pca_transform(X, np.zeros((1, 3)), np.zeros((1, 3))), ValueError, "mean: must be 1-D"),
        (lambda: _core.pca_transform(X, np.full(3, np.nan), np.zeros((1, 3))), ValueError, "mean: contains a non-finite"),
        (lambda: _core.ridge_fit(X, Y, -0.5), ValueError, "alpha: must be a finite number >= 0, got -0.5"),
        (lambda: _core.ridge_fit(X, np.ones(()), 1.0), ValueError, "y: must be 1-D"),
        (lambda: _core.ridge_predict(X, np.zeros((3, 2)), np.zeros(1)), ValueError, "intercept: has 1 targets but coef has 2"),
        (lambda: _core.ridge_predict(X, np.zeros(3), np.zeros(1)), ValueError, "coef: must be 2-D"),
        (lambda: _core.ridge_predict(X, np.full((3, 1), np.inf), np.zeros(1)), ValueError, "coef: contains a non-finite"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), format="other/1")), ValueError, "record: format is 'other/1'"),
        (lambda: PCA.from_dict({"format": PCA_FORMAT}), ValueError, "k: missing"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), k=0)), ValueError, "k: must be an integer >= 1"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), mean=["zz", "0x1p0", "0x1p0"])), ValueError, "mean[0]: not a float.hex()"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), mean=[1.0, 1.0, 1.0])), ValueError, "mean[0]: expected a float.hex() string"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), mean=["inf", "0x1p0", "0x1p0"])), ValueError, "mean[0]: is not finite"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), components=[["0x1p0"] * 3])), ValueError, "components: has 1 rows, expected 2"),
        (lambda: PCA.from_dict(_with(FITTED_PCA.to_dict(), components=[["0x1p0"] * 3, ["0x1p0"] * 2])), ValueError, "components[1]: has 2 entries"),
        (lambda: Ridge.from_dict(_with(FITTED_RIDGE.to_dict(), y_ndim=3)), ValueError, "y_ndim: must be 1"),
        (lambda: Ridge.from_dict(_with(FITTED_RIDGE.to_dict(), alpha=1.0)), ValueError, "alpha: expected a float.hex() string"),
        (lambda: Ridge.from_dict(_with(FITTED_RIDGE.to_dict(), intercept=[])), ValueError, "intercept: has 0 entries, expected 1"),
        (lambda: Ridge.from_dict([]), ValueError, "record: must be an object"),
    ],
)
def test_bad_input_names_the_argument(call, error, words):
    with pytest.raises(error) as info:
        call()
    assert words in str(info.value), str(info.value)
