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


# --- early stopping on held-out states (issue 21, item 6) -------------------------------------

from wmaudit.routing.routers import STATES, fit_router_record, held_out_states  # noqa: E402


def _state_offset_rows(states: int, tasks: int, seed: int):
    """Rows of ``tasks`` per state: the target is a per-state offset the features cannot predict
    (pure noise to a router), so what a router learns of it is memorized states."""
    rng = np.random.default_rng(seed)
    per_state = rng.normal(size=(states, 6))
    x = np.column_stack([np.repeat(per_state, tasks, axis=0), np.tile(np.eye(tasks), (states, 1))])
    y = np.repeat(rng.normal(size=states), tasks) + 0.3 * rng.normal(size=states * tasks)
    return x, y, np.repeat(np.arange(states), tasks)


def _r2(y, p):
    return 1 - float(np.sum((y - p) ** 2)) / float(np.sum((y - y.mean()) ** 2))


def test_the_state_split_never_puts_a_state_on_both_sides_and_is_the_seeds():
    groups = np.repeat(np.random.default_rng(0).permutation(np.arange(1000, 1250)), 7)
    for seed in range(5):
        held = held_out_states(groups, seed)
        assert not set(groups[held]) & set(groups[~held])
        assert np.unique(groups[held]).size == 25  # ceil(10% of 250 states), every row of each
        assert held.sum() == 25 * 7
        assert np.array_equal(held, held_out_states(groups, seed))
    assert not np.array_equal(held_out_states(groups, 0), held_out_states(groups, 1))
    # the split depends on the ids, not their row order
    order = np.random.default_rng(1).permutation(groups.size)
    assert np.array_equal(held_out_states(groups[order], 3), held_out_states(groups, 3)[order])
    with pytest.raises(ValueError, match="at least two states"):
        held_out_states(np.zeros(10, dtype=int), 0)


def test_states_early_stopping_is_deterministic_and_its_frozen_router_scores_bit_for_bit():
    x, y, groups = _state_offset_rows(120, 8, 0)
    a = fit_router_record(x, y, hidden=(16,), seed=4, max_iter=25, early_stopping=STATES, groups=groups)
    b = fit_router_record(x, y, hidden=(16,), seed=4, max_iter=25, early_stopping=STATES, groups=groups)
    assert a.mode == "states" and a.held_out_states == 12 and a.held_out_rows == 96 and a.training_rows == 864
    assert a.curve == b.curve and a.router.to_dict() == b.router.to_dict()
    assert len(a.curve) == a.epochs_run and a.held_out_r2 == max(a.curve)
    assert a.epochs_run == 25 or a.epochs_run - a.chosen_epoch > 10  # budget spent, or scikit-learn's patience
    c = fit_router_record(x, y, hidden=(16,), seed=5, max_iter=25, early_stopping=STATES, groups=groups)
    assert c.curve != a.curve
    # the kept weights are the chosen epoch's: its held-out R² is recomputed from the frozen router
    held = held_out_states(groups, 4)
    assert _r2(y[held], a.router.predict(x[held])) == pytest.approx(a.held_out_r2, abs=1e-12)
    # rows and off are scikit-learn's own fit, recorded
    rows = fit_router_record(x, y, hidden=(16,), seed=4, max_iter=25, early_stopping=True)
    assert rows.mode == "rows" and rows.held_out_states is None and rows.held_out_rows == 96
    assert rows.router.to_dict() == fit_router(x, y, hidden=(16,), seed=4, max_iter=25).to_dict()
    off = fit_router_record(x, y, hidden=(16,), seed=4, max_iter=7, early_stopping=False)
    assert off.mode == "off" and off.curve == () and off.chosen_epoch == off.epochs_run == 7 and off.held_out_r2 is None
    json.dumps(a.to_dict()), json.dumps(rows.to_dict())


def test_states_early_stopping_refuses_missing_or_mismatched_groups():
    x, y, groups = _state_offset_rows(20, 4, 1)
    with pytest.raises(ValueError, match="needs one state id per row"):
        fit_router(x, y, hidden=(4,), seed=0, max_iter=2, early_stopping=STATES)
    with pytest.raises(ValueError, match="needs one state id per row"):
        fit_router(x, y, hidden=(4,), seed=0, max_iter=2, early_stopping=STATES, groups=groups[1:])
    with pytest.raises(ValueError, match="is not true, false"):
        fit_router(x, y, hidden=(4,), seed=0, max_iter=2, early_stopping="rows")  # type: ignore[arg-type]


def test_held_out_rows_flatter_a_router_that_memorizes_states_and_held_out_states_do_not():
    """Rows of one state share an offset no feature predicts: on held-out *rows* a router that
    memorizes states looks useful (its states are on both sides) and training runs on; on held-out
    *states* it scores what it scores on fresh states, and stops sooner."""
    x, y, groups = _state_offset_rows(300, 20, 2)
    fresh_x, fresh_y, _ = _state_offset_rows(300, 20, 3)
    rows = fit_router_record(x, y, hidden=(64, 32), seed=3, max_iter=120, early_stopping=True)
    states = fit_router_record(x, y, hidden=(64, 32), seed=3, max_iter=120, early_stopping=STATES, groups=groups)
    rows_fresh = _r2(fresh_y, rows.router.predict(fresh_x))
    states_fresh = _r2(fresh_y, states.router.predict(fresh_x))
    assert rows.held_out_r2 > 0.1 and rows_fresh < 0  # the row split flatters (0.25 against -0.68 here)
    assert states.held_out_r2 < 0.02  # the state split sees no signal (-0.06; -0.14 on fresh states)
    assert states.held_out_r2 - states_fresh < (rows.held_out_r2 - rows_fresh) / 4
    assert states.epochs_run < rows.epochs_run
    assert states_fresh > rows_fresh  # and the router it keeps has memorized less


def test_develop_groups_router_rows_by_state_across_banks():
    """develop's rows are bank after bank, each state-major over its tasks: the ids follow."""
    from types import SimpleNamespace

    from wmaudit.pipeline.develop import router_groups

    banks = [SimpleNamespace(states=5), SimpleNamespace(states=4)]
    groups = router_groups(banks, slice(1, 4), tasks=2)  # type: ignore[arg-type]
    assert groups.tolist() == [1, 1, 2, 2, 3, 3, 6, 6, 7, 7, 8, 8]
    held = held_out_states(groups, 0)
    assert not set(groups[held]) & set(groups[~held])
