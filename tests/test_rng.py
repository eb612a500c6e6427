"""The core's generator draws exactly what NumPy's ``default_rng(seed)`` draws."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wmaudit import _core

SEEDS = [0, 1, 2, 7, 12345, 2**32 - 1, 2**32, 2**63 + 5, 2**64 + 17, 2**127 + 3]
SIZES = [1, 2, 3, 7, 1000, 1601, 2**16 + 1, 2**31 - 1, 2**31, 2**31 + 1, 2**32 - 1, 2**32, 2**32 + 1, 2**40 + 3, 2**63]


@pytest.mark.parametrize("seed", SEEDS)
def test_raw_stream_matches_pcg64(seed):
    ours = _core.Generator(seed)
    bits = np.random.default_rng(seed).bit_generator
    assert [ours.next_u64() for _ in range(8)] == [int(v) for v in bits.random_raw(8)]


@pytest.mark.parametrize("seed", SEEDS)
def test_integers_over_sizes_and_buffered_halves(seed):
    """Consecutive calls of odd lengths exercise the 32-bit half NumPy keeps between calls."""
    ours, theirs = _core.Generator(seed), np.random.default_rng(seed)
    for high in SIZES:
        for size in (1, 3, 64):
            np.testing.assert_array_equal(ours.integers(high, size), theirs.integers(0, high, size=size))
    assert ours.next_u64() == int(theirs.bit_generator.random_raw())


@given(seed=st.integers(0, 2**128 - 1), high=st.integers(1, 2**63), size=st.integers(0, 50))
def test_integers_property(seed, high, size):
    np.testing.assert_array_equal(
        _core.Generator(seed).integers(high, size), np.random.default_rng(seed).integers(0, high, size=size)
    )


@pytest.mark.parametrize(
    "population,size",
    [(1, 0), (1, 1), (2, 1), (2, 2), (10, 3), (10, 10), (10_000, 9_999), (10_001, 200), (10_001, 201),
     (62_400, 1_248), (62_400, 1_249), (62_400, 31_200), (62_400, 62_400), (100_000, 3)],
)
def test_choice_without_replacement_both_algorithms(population, size):
    for seed in (0, 5, 2**40):
        ours, theirs = _core.Generator(seed), np.random.default_rng(seed)
        for _ in range(3):
            np.testing.assert_array_equal(
                ours.choice(population, size), theirs.choice(population, size=size, replace=False)
            )
        assert ours.next_u64() == int(theirs.bit_generator.random_raw())


@given(seed=st.integers(0, 2**64), population=st.integers(1, 30_000), frac=st.floats(0, 1))
def test_choice_property(seed, population, frac):
    size = int(population * frac)
    np.testing.assert_array_equal(
        _core.Generator(seed).choice(population, size),
        np.random.default_rng(seed).choice(population, size=size, replace=False),
    )
