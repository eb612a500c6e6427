"""Break-even price of a frozen-threshold comparison: the core against its NumPy reference, and
the statuses of the line ``D(λ) = ΔR + λ ΔL``."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from wmaudit.stats import break_even, bootstrap
from wmaudit.stats import reference as ref
from wmaudit.stats.break_even import CROSSING, NOT_BETTER, NOT_SLOWER

SCHEMES = ("state-clustered", "bank-stratified", "crossed-seed-state")
values = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)


@st.composite
def paired_banks(draw):
    scheme = draw(st.sampled_from(SCHEMES))
    seeds_count = draw(st.integers(1, 4))
    count = 1 if scheme == "state-clustered" else draw(st.integers(1, 4))
    shapes = [(seeds_count, draw(st.integers(1, 20)), draw(st.integers(1, 6))) for _ in range(count)]
    regret = [draw(arrays(np.float64, s, elements=values)) for s in shapes]
    # Latency differences: mostly positive, sometimes not, so both branches are exercised.
    latency = [draw(arrays(np.float64, s, elements=st.floats(-0.2, 1.0, allow_nan=False))) for s in shapes]
    return scheme, regret, latency


@given(data=paired_banks(), reps=st.integers(1, 80), seed=st.integers(0, 2**64))
def test_break_even_matches_the_reference_bit_for_bit(data, reps, seed):
    scheme, regret, latency = data
    got = break_even(scheme, regret, latency, reps=reps, seed=seed, keep_replicates=True)
    want = ref.break_even(scheme, regret, latency, reps, seed)
    assert np.array_equal(got.roots, want["roots"], equal_nan=True)
    assert (got.defined, got.crossing) == (want["defined"], want["crossing"])
    assert ((got.low, got.high) if got.low is not None else None) == want["interval"]
    # Numerator and denominator are the scheme's own points, from the same resampled states.
    assert got.regret_difference == bootstrap(scheme, regret, reps=reps, seed=seed).point
    assert got.latency_difference_ms == bootstrap(scheme, latency, reps=reps, seed=seed).point


def test_statuses_of_the_line():
    rng = np.random.default_rng(3)
    slower = [rng.uniform(0.3, 0.5, (3, 200, 5))]
    better = [rng.normal(-0.004, 0.01, (3, 200, 5))]
    result = break_even("state-clustered", better, slower, reps=500, seed=1)
    assert result.status == CROSSING and result.price == pytest.approx(-result.regret_difference / result.latency_difference_ms)
    assert result.low < result.price < result.high and result.defined == 500
    worse = [rng.normal(0.004, 0.001, (3, 200, 5))]
    assert break_even("state-clustered", worse, slower, reps=50, seed=1).status == NOT_BETTER
    faster = [-s for s in slower]
    none = break_even("state-clustered", better, faster, reps=50, seed=1)
    assert none.status == NOT_SLOWER and none.price is None and none.root is None and none.low is None


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match="latency"):
        break_even("state-clustered", [np.zeros((1, 4, 2))], [np.zeros((1, 3, 2))], reps=10, seed=0)
    with pytest.raises(ValueError, match="scheme"):
        break_even("clustered", [np.zeros(4)], [np.zeros(4)], reps=10, seed=0)
