"""Routers are frozen as data: the float-hex record scores exactly as the fitted scikit-learn
pipeline did, loads without running anything, and old pickles are refused."""

import json
import pickle

import numpy as np
import pytest

pytest.importorskip("sklearn")

from wmaudit.routing.routers import FORMAT, Router, fit_router, load_router, save_router, scores  # noqa: E402


def test_the_frozen_router_scores_bit_for_bit_like_the_fitted_pipeline(tmp_path):
    import warnings

    from sklearn.neural_network import MLPRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 30)) * rng.uniform(0.1, 10, 30) + rng.normal(size=30)
    y = np.sin(x[:, 0]) + 0.1 * rng.normal(size=2000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline = make_pipeline(StandardScaler(), MLPRegressor(hidden_layer_sizes=(16, 8), random_state=3, max_iter=15))
        pipeline.fit(x, y)
    router = Router.from_pipeline(pipeline)
    test = rng.normal(size=(3000, 30))
    assert np.array_equal(router.predict(test).view(np.uint64), pipeline.predict(test).view(np.uint64))
    sha = save_router(router, tmp_path / "r.json")
    again = load_router(tmp_path / "r.json", sha)
    assert np.array_equal(scores(again, test), pipeline.predict(test).astype(np.float32))
    assert json.loads((tmp_path / "r.json").read_text())["format"] == FORMAT


def test_fit_router_returns_data_and_a_changed_byte_is_refused(tmp_path):
    rng = np.random.default_rng(1)
    router = fit_router(rng.normal(size=(300, 5)), rng.normal(size=300), hidden=(8,), seed=0, max_iter=5)
    assert isinstance(router, Router) and [w.shape for w in router.weights] == [(5, 8), (8, 1)]
    sha = save_router(router, tmp_path / "r.json")
    data = bytearray((tmp_path / "r.json").read_bytes())
    data[20] ^= 1
    (tmp_path / "r.json").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="differs from the recorded"):
        load_router(tmp_path / "r.json", sha)


def test_pickled_routers_are_never_opened(tmp_path):
    path = tmp_path / "prediction-router-0.pkl"
    path.write_bytes(pickle.dumps({"anything": 1}))
    with pytest.raises(ValueError, match="pickled router .* never opened"):
        load_router(path, "0" * 64)


@pytest.mark.parametrize("mutate,words", [
    (lambda r: r.update(format="x"), "not a wmaudit-router/1 record"),
    (lambda r: r["layers"][0].update(shape=[3, 8]), "inputs"),
    (lambda r: r["mean"].__setitem__(0, "zz"), "float.hex"),
    (lambda r: r["layers"][1]["bias"].append("0x1p0"), "do not match"),
])
def test_malformed_records_name_the_field(mutate, words):
    rng = np.random.default_rng(2)
    record = fit_router(rng.normal(size=(100, 5)), rng.normal(size=100), hidden=(8,), seed=0, max_iter=3).to_dict()
    mutate(record)
    with pytest.raises(ValueError, match=words):
        Router.from_dict(record)
