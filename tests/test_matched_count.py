"""The matched-count random benchmark equals its NumPy reference bit for bit."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import wmaudit
from wmaudit.stats import reference as ref


def costs(rng, rows):
    return [rng.standard_normal(n) for n in rows], [rng.standard_normal(n) + 0.1 for n in rows]


def check(medium, full, counts, draws, seed, candidate):
    result = wmaudit.matched_count_benchmark(medium, full, counts, candidate, draws=draws, seed=seed)
    want = ref.matched_count_draws(medium, full, counts, draws, seed)
    assert np.array_equal(result.draw_costs.view(np.uint64), want.view(np.uint64))
    summary = ref.matched_count_summary(want, candidate)
    assert result.expected_cost == summary["expected_cost"]
    assert result.tail_fraction == summary["tail_fraction"]
    assert (result.draws, result.seed, result.rng_algorithm) == (draws, seed, "numpy-pcg64")
    return result


@given(
    seed=st.integers(0, 2**70),
    rows=st.lists(st.integers(1, 300), min_size=1, max_size=4),
    fracs=st.lists(st.floats(0, 1), min_size=4, max_size=4),
    draws=st.integers(1, 40),
)
def test_small_populations_property(seed, rows, fracs, draws):
    medium, full = costs(np.random.default_rng(seed % 1000), rows)
    counts = [int(n * f) for n, f in zip(rows, fracs)]
    check(medium, full, counts, draws, seed, candidate=0.0)


@pytest.mark.parametrize(
    "rows,counts",
    [
        ([62_400], [1_248]),  # Floyd (size <= n / 50)
        ([62_400], [1_249]),  # tail shuffle, few chosen
        ([20_000, 15_000], [9_000, 14_000]),  # tail shuffle, more than half chosen
        ([12_000, 12_000, 12_000], [0, 12_000, 6_000]),
        ([10_001], [10_001]),
    ],
)
def test_both_sampling_algorithms(rows, counts):
    medium, full = costs(np.random.default_rng(1), rows)
    check(medium, full, counts, draws=150, seed=2026, candidate=0.05)


def test_identical_routing_ties_and_plus_one_tail():
    rng = np.random.default_rng(0)
    medium, full = costs(rng, [500, 400])
    # Routing nothing is deterministic: every draw equals the all-Medium cost and ties count.
    cost = float(np.mean([m.mean() for m in medium]))
    result = check(medium, full, [0, 0], draws=9, seed=1, candidate=cost)
    assert result.tail_fraction == 1.0
    result = check(medium, full, [0, 0], draws=9, seed=1, candidate=np.nextafter(cost, -np.inf))
    assert result.tail_fraction == 1 / 10
