"""SciPy-shaped bootstrap results, SeedSequence seeds, flexible bank arguments and long frames."""


import numpy as np
import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as st

import wmaudit
from wmaudit.stats import bootstrap, reference as ref


def same_bits(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def effects(seed=0, shape=(3, 60, 7)):
    return np.random.default_rng(seed).standard_normal(shape)


def banks(seed=0, seeds=3, states=(40, 25, 31), tasks=5):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((seeds, n, tasks)) for n in states]


# -- SciPy's fields --------------------------------------------------------------------------------


def test_scipy_fields_kept_by_default():
    D = effects()
    res = wmaudit.bootstrap_clustered(D, reps=500, seed=4)
    want = ref.clustered_replicates(D, 500, 4)
    assert same_bits(res.bootstrap_distribution, want)
    assert res.confidence_interval == (res.low, res.high)
    assert res.confidence_interval.low == res.low and res.confidence_interval.high == res.high
    assert type(res.confidence_interval)._fields == ("low", "high")
    assert res.standard_error == float(np.std(want, ddof=1))
    dropped = wmaudit.bootstrap_clustered(D, reps=500, seed=4, keep_replicates=False)
    assert dropped.bootstrap_distribution is None and dropped.standard_error is None
    assert (dropped.point, dropped.low, dropped.high, dropped.upper) == (res.point, res.low, res.high, res.upper)
    assert dropped == res  # arrays are not compared; every summary field is
    one = wmaudit.bootstrap_clustered(D, reps=1, seed=4)
    assert np.isnan(one.standard_error) and one.to_dict()["standard_error"] is None


def test_matches_scipy_bootstrap():
    scipy_stats = pytest.importorskip("scipy.stats")
    state = np.random.default_rng(1).standard_normal(257)
    theirs = scipy_stats.bootstrap((state,), np.mean, n_resamples=3000, method="percentile", vectorized=True,
                                   rng=np.random.default_rng(99))
    ours = wmaudit.bootstrap_clustered(state, reps=3000, seed=99)
    assert same_bits(ours.bootstrap_distribution, theirs.bootstrap_distribution)
    assert ours.standard_error == theirs.standard_error
    np.testing.assert_allclose(ours.confidence_interval, theirs.confidence_interval, rtol=1e-12)


def test_results_name_the_rng_algorithm_once():
    res = wmaudit.bootstrap_stratified(banks(), reps=50, seed=3)
    record = res.to_dict()
    assert res.rng_algorithm == record["rng_algorithm"] == "numpy-pcg64"
    assert record["standard_error"] == res.standard_error and "spawn_key" not in record
    assert "rng" not in record and not hasattr(res, "rng") and not hasattr(res, "replicates")
    medium = [np.random.default_rng(r).gamma(2, 0.05, 300) for r in range(2)]
    bench = wmaudit.matched_count_benchmark(medium, [m * 0.9 for m in medium], [10, 200], 0.08, draws=20, seed=1)
    assert bench.rng_algorithm == bench.to_dict()["rng_algorithm"] == "numpy-pcg64"
    assert "rng" not in bench.to_dict() and not hasattr(bench, "rng")


# -- seeds ----------------------------------------------------------------------------------------


def all_schemes(seed, reps=40):
    D, B = effects(7), banks(7)
    return {
        "clustered": (wmaudit.bootstrap_clustered(D, reps=reps, seed=seed), ref.clustered_replicates(D, reps, seed)),
        "stratified": (wmaudit.bootstrap_stratified(B, reps=reps, seed=seed), ref.stratified_replicates(B, reps, seed)),
        "crossed": (wmaudit.bootstrap_crossed(B, reps=reps, seed=seed), ref.crossed_replicates(B, reps, seed)),
    }


@given(entropy=st.integers(0, 2**130), spawn_key=st.lists(st.integers(0, 2**70), max_size=3))
def test_seed_sequence_stream_is_numpys(entropy, spawn_key):
    seq = np.random.SeedSequence(entropy, spawn_key=spawn_key)
    for name, (res, want) in all_schemes(seq).items():
        assert same_bits(res.bootstrap_distribution, want), name
        assert (res.seed, res.spawn_key) == (entropy, tuple(spawn_key))
        assert np.array_equal(res.seed_sequence.pool, seq.pool)
    medium = [np.random.default_rng(r).gamma(2, 0.05, 200) for r in range(2)]
    full = [m * 0.9 for m in medium]
    bench = wmaudit.matched_count_benchmark(medium, full, [30, 150], 0.08, draws=15, seed=seq)
    assert same_bits(bench.draw_costs, ref.matched_count_draws(medium, full, [30, 150], 15, seq))
    assert (bench.seed, bench.spawn_key) == (entropy, tuple(spawn_key))


def test_spawned_children_and_plain_sequences():
    parent = np.random.SeedSequence(2026)
    for child in parent.spawn(3):
        res = wmaudit.bootstrap_clustered(effects(), reps=64, seed=child)
        assert same_bits(res.bootstrap_distribution, ref.clustered_replicates(effects(), 64, child))
        assert res.to_dict()["spawn_key"] == list(child.spawn_key) and res.to_dict()["seed"] == 2026
    plain = wmaudit.bootstrap_clustered(effects(), reps=64, seed=np.random.SeedSequence(11))
    by_int = wmaudit.bootstrap_clustered(effects(), reps=64, seed=11)
    assert same_bits(plain.bootstrap_distribution, by_int.bootstrap_distribution) and plain.spawn_key == ()
    assert wmaudit.bootstrap_clustered(effects(), reps=8, seed=np.int64(11)).seed == 11


def test_stateful_generators_are_refused():
    g = np.random.default_rng(3)
    for bad in (g, g.bit_generator, np.random.RandomState(3)):
        with pytest.raises(TypeError, match="cannot be recorded and replayed.*SeedSequence"):
            wmaudit.bootstrap_clustered(effects(), reps=8, seed=bad)
        with pytest.raises(TypeError, match="cannot be recorded"):
            wmaudit.matched_count_benchmark([np.ones(4)], [np.ones(4)], [1], 0.0, draws=2, seed=bad)
    with pytest.raises(TypeError, match="seed: a SeedSequence is recorded by its integer entropy"):
        wmaudit.bootstrap_clustered(effects(), reps=8, seed=np.random.SeedSequence([1, 2]))
    # The documented way out: the generator's own SeedSequence restarts its stream.
    res = wmaudit.bootstrap_clustered(effects(), reps=8, seed=g.bit_generator.seed_seq)
    assert same_bits(res.bootstrap_distribution, ref.clustered_replicates(effects(), 8, 3))


# -- bank arguments -------------------------------------------------------------------------------


@pytest.mark.parametrize("function", [wmaudit.bootstrap_stratified, wmaudit.bootstrap_crossed])
def test_bank_arguments_list_tuple_dict_array(function):
    B = banks(2, states=(30, 30, 30))
    want = function(B, reps=60, seed=5)
    for form in (tuple(B), {"z": B[0], "a": B[1], "m": B[2]}, np.stack(B)):
        got = function(form, reps=60, seed=5)
        assert same_bits(got.bootstrap_distribution, want.bootstrap_distribution), type(form)
        assert got.to_dict() == want.to_dict()
    with pytest.raises(TypeError, match=r"banks: must be a sequence .* leading bank axis .* got one array of shape \(5,\)"):
        function(np.ones(5), reps=5, seed=1)
    with pytest.raises(TypeError, match="banks: must be a sequence .*; got str"):
        function("bank", reps=5, seed=1)


def test_scheme_dispatch_accepts_short_names_and_dicts():
    B = banks(3)
    for short, full in (("stratified", "bank-stratified"), ("crossed", "crossed-seed-state")):
        a = bootstrap(short, dict(enumerate(B)), reps=30, seed=2)
        b = bootstrap(full, B, reps=30, seed=2)
        assert a.scheme == full and same_bits(a.bootstrap_distribution, b.bootstrap_distribution)
    one = bootstrap("clustered", {"only": B[0]}, reps=30, seed=2)
    assert same_bits(one.bootstrap_distribution, wmaudit.bootstrap_clustered(B[0], reps=30, seed=2).bootstrap_distribution)
    with pytest.raises(ValueError, match="scheme: 'bogus'"):
        bootstrap("bogus", B, reps=3, seed=1)


def test_matched_count_per_seed_forms():
    rng = np.random.default_rng(0)
    medium = [rng.gamma(2, 0.05, 400) for _ in range(3)]
    full = [m * 0.9 for m in medium]
    counts = [40, 200, 390]
    want = wmaudit.matched_count_benchmark(medium, full, counts, 0.08, draws=25, seed=3)
    keys = [92002, 2026, 314159]
    forms = [
        (tuple(medium), tuple(full), tuple(counts)),
        (dict(zip(keys, medium)), dict(zip(keys, full)), dict(zip(keys, counts))),
        (np.stack(medium), np.stack(full), np.array(counts)),
    ]
    for m, f, c in forms:
        got = wmaudit.matched_count_benchmark(m, f, c, 0.08, draws=25, seed=3)
        assert same_bits(got.draw_costs, want.draw_costs)
    with pytest.raises(ValueError, match="cost_full: keys"):
        wmaudit.matched_count_benchmark(dict(zip(keys, medium)), dict(zip(keys[::-1], full)), counts, 0.08, draws=2, seed=1)


# -- long frames ----------------------------------------------------------------------------------

CHECKPOINTS = [92002, 2026, 314159]


def long_frame(arrays, shuffle_seed=0):
    """Long rows of per-bank (checkpoint, state, task) arrays whose axes follow the sorted labels."""
    rows = {"bank": [], "checkpoint": [], "state": [], "task": [], "diff": []}
    for name, array in arrays.items():
        c, s, t = np.meshgrid(np.arange(array.shape[0]), np.arange(array.shape[1]), np.arange(array.shape[2]), indexing="ij")
        rows["bank"] += [name] * array.size
        rows["checkpoint"] += [sorted(CHECKPOINTS)[i] for i in c.ravel()]
        rows["state"] += (s.ravel() * 10 + 3).tolist()
        rows["task"] += [f"task-{k:02d}" for k in t.ravel()]
        rows["diff"] += array.ravel().tolist()
    frame = pl.DataFrame(rows)
    return frame[np.random.default_rng(shuffle_seed).permutation(frame.height)]


def frame_arrays():
    rng = np.random.default_rng(12)
    # Banks appear as "pybullet-faster", then "in-distribution": not sorted order.
    return {"pybullet-faster": rng.standard_normal((3, 17, 4)), "in-distribution": rng.standard_normal((3, 23, 4))}


def first_appearance(frame, arrays):
    order = frame["bank"].unique(maintain_order=True).to_list()
    return [arrays[name] for name in order]


@pytest.mark.parametrize("scheme", ["stratified", "bank-stratified", "crossed", "crossed-seed-state"])
def test_frame_equals_the_array_call(scheme):
    arrays = frame_arrays()
    frame = long_frame(arrays)
    got = wmaudit.bootstrap_frame(frame, scheme=scheme, reps=80, seed=np.random.SeedSequence(6, spawn_key=(1,)))
    want = bootstrap(scheme, first_appearance(frame, arrays), reps=80, seed=np.random.SeedSequence(6, spawn_key=(1,)))
    assert same_bits(got.bootstrap_distribution, want.bootstrap_distribution)
    assert got.to_dict() == want.to_dict()


@pytest.mark.parametrize("scheme", ["clustered", "state-clustered"])
def test_frame_equals_the_array_call_clustered(scheme):
    arrays = {"pusht": frame_arrays()["in-distribution"]}
    frame = long_frame(arrays, shuffle_seed=3).rename({"diff": "cost_difference"})
    got = wmaudit.bootstrap_frame(frame.lazy(), "cost_difference", scheme=scheme, reps=80, seed=9, family_size=5)
    want = wmaudit.bootstrap_clustered(arrays["pusht"], reps=80, seed=9, family_size=5)
    assert same_bits(got.bootstrap_distribution, want.bootstrap_distribution)
    assert (got.point, got.upper) == (want.point, want.upper)


def test_frame_banks_order_and_columns():
    arrays = frame_arrays()
    frame = long_frame(arrays).rename({"bank": "regime", "task": "t"})
    built = wmaudit.stats.frame_banks(frame, bank="regime", task="t")
    assert list(built) == frame["regime"].unique(maintain_order=True).to_list()
    for name, array in built.items():
        assert same_bits(array, arrays[name])


def test_frame_pandas_input():
    pd = pytest.importorskip("pandas")
    arrays = frame_arrays()
    frame = long_frame(arrays)
    pandas_frame = pd.DataFrame({c: frame[c].to_list() for c in frame.columns})  # without pyarrow
    got = wmaudit.bootstrap_frame(pandas_frame, scheme="stratified", reps=30, seed=1)
    want = bootstrap("stratified", first_appearance(frame, arrays), reps=30, seed=1)
    assert same_bits(got.bootstrap_distribution, want.bootstrap_distribution)


def test_frame_refuses_bad_designs():
    arrays = frame_arrays()
    frame = long_frame(arrays)
    go = lambda df, **kw: wmaudit.bootstrap_frame(df, **{"scheme": "stratified", "reps": 5, "seed": 1, **kw})  # noqa: E731
    with pytest.raises(ValueError, match="^checkpoint: no such column"):
        go(frame.drop("checkpoint"))
    with pytest.raises(ValueError, match="^bank, checkpoint, state, task: duplicated design: 2 rows for bank='in-distribution'"):
        go(pl.concat([frame, frame.filter(pl.col("bank") == "in-distribution").head(1)]))
    with pytest.raises(ValueError, match="^task: incomplete design in bank 'pybullet-faster': no row for checkpoint=2026, state=3, task='task-00'"):
        go(frame.filter(~((pl.col("bank") == "pybullet-faster") & (pl.col("checkpoint") == 2026) & (pl.col("state") == 3)
                          & (pl.col("task") == "task-00"))))
    with pytest.raises(ValueError, match="^state: incomplete design in bank 'in-distribution'"):
        go(frame.filter(~((pl.col("bank") == "in-distribution") & (pl.col("checkpoint") == 314159) & (pl.col("state") == 13))))
    shifted = frame.with_columns(pl.when(pl.col("bank") == "in-distribution").then(pl.col("checkpoint") + 1)
                                 .otherwise(pl.col("checkpoint")).alias("checkpoint"))
    go(shifted)  # the stratified scheme does not pair checkpoints across banks
    with pytest.raises(ValueError, match="^checkpoint: bank '[a-z-]+' has checkpoints .* but bank '[a-z-]+' has"):
        go(shifted, scheme="crossed")
    with pytest.raises(ValueError, match="^diff: 1 null"):
        go(frame.with_columns(pl.when(pl.int_range(pl.len()) == 4).then(None).otherwise(pl.col("diff")).alias("diff")))
    with pytest.raises(ValueError, match="^diff: contains a non-finite value"):
        go(frame.with_columns(pl.when(pl.int_range(pl.len()) == 4).then(float("inf")).otherwise(pl.col("diff")).alias("diff")))
    with pytest.raises(TypeError, match="^diff: expected a real numeric column"):
        go(frame.with_columns(pl.col("diff").cast(pl.String)))
    with pytest.raises(ValueError, match="^scheme: state-clustered takes one bank, got 2"):
        go(frame, scheme="clustered")
    with pytest.raises(TypeError, match="^df: must be a polars or pandas DataFrame"):
        go({"diff": [1.0]})
    with pytest.raises(ValueError, match="^bank: the frame has no rows"):
        go(frame.head(0))
