"""Every bootstrap scheme equals its NumPy reference bit for bit."""

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import wmaudit
from wmaudit.stats import reference as ref

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, allow_subnormal=True)
seeds = st.integers(0, 2**128 - 1)


def effects_arrays(max_states=40):
    one_d = st.integers(1, max_states).flatmap(lambda n: arrays(np.float64, n, elements=finite))
    three_d = st.tuples(st.integers(1, 9), st.integers(1, max_states), st.integers(1, 140)).flatmap(
        lambda shape: arrays(np.float64, shape, elements=finite)
    )
    return st.one_of(one_d, three_d)


def assert_same_bits(result, point, replicates, **levels):
    want = ref.summarize(point, replicates, **levels)
    assert np.array_equal(result.bootstrap_distribution.view(np.uint64), replicates.view(np.uint64))
    for key, value in want.items():
        assert np.float64(getattr(result, key)).tobytes() == np.float64(value).tobytes(), key


@given(effects=effects_arrays(), reps=st.integers(1, 300), seed=seeds)
def test_clustered_matches_reference(effects, reps, seed):
    result = wmaudit.bootstrap_clustered(effects, reps=reps, seed=seed)
    assert_same_bits(result, ref.state_effects(effects).mean(), ref.clustered_replicates(effects, reps, seed))
    assert (result.scheme, result.rng_algorithm, result.reps, result.seed) == ("state-clustered", "numpy-pcg64", reps, seed)


def test_clustered_levels_and_chunked_reference():
    effects = np.random.default_rng(0).standard_normal((3, 200, 39))
    levels = dict(interval=(0.1, 0.9), alpha=0.05, family_size=7)
    result = wmaudit.bootstrap_clustered(effects, reps=5000, seed=11, **levels)
    reps = ref.clustered_replicates(effects, 5000, 11, chunk=777)
    assert_same_bits(result, ref.state_effects(effects).mean(), reps, **levels)
    assert result.upper_level == 1 - 0.05 / 7
    assert wmaudit.bootstrap_clustered(effects, reps=5000, seed=11, keep_replicates=False).bootstrap_distribution is None


@given(banks=st.lists(effects_arrays(30), min_size=1, max_size=5), reps=st.integers(1, 120), seed=seeds)
def test_stratified_matches_reference(banks, reps, seed):
    result = wmaudit.bootstrap_stratified(banks, reps=reps, seed=seed)
    assert_same_bits(result, ref.stratified_point(banks), ref.stratified_replicates(banks, reps, seed))
    assert result.scheme == "bank-stratified"


@st.composite
def crossed_banks(draw):
    seeds_count = draw(st.integers(1, 9))
    shapes = draw(st.lists(st.tuples(st.integers(1, 25), st.integers(0, 12)), min_size=1, max_size=4))
    banks = []
    for states, tasks in shapes:
        shape = (seeds_count, states) if tasks == 0 else (seeds_count, states, tasks)
        banks.append(draw(arrays(np.float64, shape, elements=finite)))
    return banks


@given(banks=crossed_banks(), reps=st.integers(1, 120), seed=seeds)
def test_crossed_matches_reference(banks, reps, seed):
    result = wmaudit.bootstrap_crossed(banks, reps=reps, seed=seed)
    assert_same_bits(result, ref.crossed_point(banks), ref.crossed_replicates(banks, reps, seed))
    assert result.scheme == "crossed-seed-state"


def test_large_banks_cross_parallel_windows():
    """Sizes large enough that the core splits replicates across threads and windows."""
    rng = np.random.default_rng(3)
    banks = [rng.standard_normal((3, n, 4)) for n in (2000, 1999, 4097)]
    strat = wmaudit.bootstrap_stratified(banks, reps=400, seed=5)
    assert_same_bits(strat, ref.stratified_point(banks), ref.stratified_replicates(banks, 400, 5))
    cross = wmaudit.bootstrap_crossed(banks, reps=200, seed=6)
    assert_same_bits(cross, ref.crossed_point(banks), ref.crossed_replicates(banks, 200, 6))
    effects = rng.standard_normal(50_000)
    clus = wmaudit.bootstrap_clustered(effects, reps=300, seed=7)
    assert_same_bits(clus, effects.mean(), ref.clustered_replicates(effects, 300, 7, chunk=64))


def test_scipy_agrees_with_clustered_replicates():
    scipy_stats = pytest.importorskip("scipy.stats")
    state = np.random.default_rng(1).standard_normal(321)
    res = scipy_stats.bootstrap(
        (state,), np.mean, n_resamples=4000, method="percentile", vectorized=True,
        rng=np.random.default_rng(99), confidence_level=0.95,
    )
    ours = wmaudit.bootstrap_clustered(state, reps=4000, seed=99)
    np.testing.assert_array_equal(np.sort(res.bootstrap_distribution), np.sort(ours.bootstrap_distribution))
    np.testing.assert_array_equal(res.bootstrap_distribution, ours.bootstrap_distribution)
    # scipy's interval level is (1 - 0.95) / 2, a hair above 0.025: equal to the last bits or nearly.
    np.testing.assert_allclose([res.confidence_interval.low, res.confidence_interval.high], [ours.low, ours.high], rtol=1e-12)


THREADS_SCRIPT = """
import numpy as np, wmaudit
rng = np.random.default_rng(0)
banks = [rng.standard_normal((3, 3000, 5)) for _ in range(3)]
out = [
    wmaudit.bootstrap_clustered(banks[0], reps=3000, seed=1).bootstrap_distribution,
    wmaudit.bootstrap_stratified(banks, reps=500, seed=2).bootstrap_distribution,
    wmaudit.bootstrap_crossed(banks, reps=300, seed=3).bootstrap_distribution,
    wmaudit.matched_count_benchmark([b[0, :, 0] for b in banks], [b[1, :, 0] for b in banks], [100, 1500, 2900], 0.0, draws=300, seed=4).draw_costs,
]
import hashlib
print(*(hashlib.sha256(a.tobytes()).hexdigest() for a in out))
"""


def test_identical_bits_for_any_thread_count():
    outputs = set()
    for threads in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        run = subprocess.run([sys.executable, "-c", THREADS_SCRIPT], env=env, capture_output=True, text=True, check=True)
        outputs.add(run.stdout)
    assert len(outputs) == 1
