"""Bounds on what a public statistic may be asked for: replicate and draw counts above 10**8,
arrays declaring more than 2**28 elements (refused from their shape, before any copy) and masked
arrays (whose mask would be dropped) are refused with one line naming the argument."""

from __future__ import annotations

import re
import time
import tracemalloc
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pytest

import wmaudit
from wmaudit.errors import WmauditError
from wmaudit.stats import _inputs
from wmaudit.stats._inputs import MAX_ELEMENTS, MAX_REPLICATES

E = np.random.default_rng(0).normal(size=(2, 6, 3))
ROWS = np.linspace(0.0, 1.0, 8)
SCORES = np.linspace(-1, 1, 8, dtype=np.float32)
HUGE = np.broadcast_to(0.0, (10**9,))  # 8 bytes of data declaring 10**9 float64 states
FRAME = {"bank": ["a"] * 4, "checkpoint": [0, 0, 1, 1], "state": [0, 1, 0, 1], "task": [0] * 4, "diff": [0.1, 0.2, 0.3, 0.4]}

Call = Callable[[], Any]

TOO_MANY_REPLICATES: list[tuple[str, Call]] = [
    ("clustered", lambda: wmaudit.bootstrap_clustered(E[0, :, 0], reps=MAX_REPLICATES + 1, seed=0)),
    ("stratified", lambda: wmaudit.bootstrap_stratified([E], reps=10**12, seed=0)),
    ("crossed", lambda: wmaudit.bootstrap_crossed([E, E], reps=MAX_REPLICATES + 1, seed=0)),
    ("bootstrap", lambda: wmaudit.bootstrap("bank-stratified", [E], reps=MAX_REPLICATES + 1, seed=0)),
    ("frame", lambda: wmaudit.bootstrap_frame(__import__("polars").DataFrame(FRAME), scheme="stratified",
                                              reps=MAX_REPLICATES + 1, seed=0)),
    ("break-even", lambda: wmaudit.stats.break_even("state-clustered", [E], [np.ones_like(E)], reps=2**62, seed=0)),
]


@pytest.mark.parametrize("call", [c for _, c in TOO_MANY_REPLICATES], ids=[n for n, _ in TOO_MANY_REPLICATES])
def test_reps_above_the_maximum_are_refused_at_once(call: Call) -> None:
    started = time.perf_counter()
    with pytest.raises(ValueError, match=rf"^reps: must be at most {MAX_REPLICATES}, got \d+$") as info:
        call()
    assert isinstance(info.value, WmauditError)
    assert time.perf_counter() - started < 5  # nothing sized by reps was allocated or filled


def test_draws_above_the_maximum_are_refused() -> None:
    with pytest.raises(ValueError, match=rf"^draws: must be at most {MAX_REPLICATES}, got {MAX_REPLICATES + 1}$"):
        wmaudit.matched_count_benchmark([ROWS], [ROWS], [3], 0.5, draws=MAX_REPLICATES + 1, seed=0)


def test_the_maximum_itself_and_other_counts_are_unchanged() -> None:
    assert _inputs.as_count("reps", MAX_REPLICATES) == MAX_REPLICATES
    assert _inputs.as_count("family_size", 10**12) == 10**12  # no maximum of its own
    with pytest.raises(ValueError, match="^reps: must be at least 1, got 0$"):
        _inputs.as_count("reps", 0)


HUGE_ARRAYS: list[tuple[str, str, Call]] = [
    ("clustered", "effects", lambda: wmaudit.bootstrap_clustered(HUGE, reps=10, seed=0)),
    ("stratified list", "banks[1]", lambda: wmaudit.bootstrap_stratified(
        [E, np.broadcast_to(0.0, (3, 10**8, 39))], reps=10, seed=0)),
    ("stratified stacked", "banks", lambda: wmaudit.bootstrap_stratified(
        np.broadcast_to(0.0, (10**9, 2, 2)), reps=10, seed=0)),
    ("crossed", "banks[0]", lambda: wmaudit.bootstrap_crossed([np.broadcast_to(0.0, (2, 10**9))], reps=10, seed=0)),
    ("bootstrap", "banks[0]", lambda: wmaudit.bootstrap("state-clustered", [HUGE], reps=10, seed=0)),
    ("matched count", "cost_medium[0]", lambda: wmaudit.matched_count_benchmark([HUGE], [HUGE], [3], 0.5, seed=0)),
    ("break-even", "regret[0]", lambda: wmaudit.stats.break_even(
        "state-clustered", [np.broadcast_to(0.0, (3, 10**8, 39))], [E], reps=10, seed=0)),
    ("select", "scores", lambda: wmaudit.select_threshold(np.broadcast_to(np.float32(0), (10**9,)), ROWS, ROWS)),
    ("replay", "scores", lambda: wmaudit.replay_thresholds(np.broadcast_to(np.float32(0), (10**9,)), "0.5")),
    ("thresholds", "thresholds", lambda: wmaudit.replay_thresholds(
        np.zeros(3, np.float32), cast(Any, np.broadcast_to(np.array("0.5"), (10**9,))))),
    ("mask", "mask", lambda: wmaudit.mask_digest(np.broadcast_to(False, (10**9,)))),
    ("empty but long", "banks", lambda: wmaudit.bootstrap_stratified(
        np.broadcast_to(0.0, (10**9, 0, 2)), reps=10, seed=0)),
]


@pytest.mark.parametrize("name,call", [(n, c) for _, n, c in HUGE_ARRAYS], ids=[i for i, _, _ in HUGE_ARRAYS])
def test_arrays_above_the_element_limit_are_refused_from_their_shape_without_a_copy(name: str, call: Call) -> None:
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=rf"^{re.escape(name)}: (holds|has) \d+ .*more than the {MAX_ELEMENTS} "
                                             r"\(2\*\*28\)") as info:
            call()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert isinstance(info.value, WmauditError)
    assert peak < 50 << 20, f"{peak} bytes allocated before the refusal"  # NumPy reports its buffers to tracemalloc


def test_the_element_limit_is_inclusive() -> None:
    _inputs._check_size("effects", (MAX_ELEMENTS,))
    _inputs._check_size("effects", (2**14, 2**14))
    with pytest.raises(ValueError, match=r"^effects: holds 268435457 elements \(shape \(268435457,\)\)"):
        _inputs._check_size("effects", (MAX_ELEMENTS + 1,))


def test_an_array_like_is_judged_by_its_shape_before_conversion() -> None:
    class Lazy:
        shape = (10**10,)

        def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
            raise AssertionError("converted before its size was checked")

    with pytest.raises(ValueError, match="^effects: holds 10000000000 elements"):
        wmaudit.bootstrap_clustered(Lazy(), reps=10, seed=0)


MASKED = np.ma.masked_array(E[0, :, 0], mask=[False, True, False, False, False, False])
MASKED_CALLS: list[tuple[str, str, Call]] = [
    ("clustered", "effects", lambda: wmaudit.bootstrap_clustered(MASKED, reps=10, seed=0)),
    ("stratified list", "banks[0]", lambda: wmaudit.bootstrap_stratified([np.ma.masked_array(E)], reps=10, seed=0)),
    ("stratified stacked", "banks", lambda: wmaudit.bootstrap_stratified(np.ma.masked_array([E, E]), reps=10, seed=0)),
    ("matched count", "cost_full[0]", lambda: wmaudit.matched_count_benchmark(
        [ROWS], [np.ma.masked_array(ROWS)], [3], 0.5, seed=0)),
    ("break-even", "latency[0]", lambda: wmaudit.stats.break_even(
        "state-clustered", [E], [np.ma.masked_array(E)], reps=10, seed=0)),
    ("select", "scores", lambda: wmaudit.select_threshold(np.ma.masked_array(SCORES), ROWS, ROWS)),
    ("replay", "scores", lambda: wmaudit.replay_thresholds(np.ma.masked_array(SCORES), "0.5")),
]


@pytest.mark.parametrize("name,call", [(n, c) for _, n, c in MASKED_CALLS], ids=[i for i, _, _ in MASKED_CALLS])
def test_masked_arrays_are_refused_saying_how_to_pass_the_data(name: str, call: Call) -> None:
    with pytest.raises(TypeError) as info:
        call()
    message = str(info.value)
    assert message.startswith(f"{name}: is a numpy masked array, whose mask would be ignored")
    assert ".filled(" in message and ".compressed()" in message and "\n" not in message
    assert isinstance(info.value, WmauditError)


def test_the_data_of_a_masked_array_passed_as_told_gives_the_plain_result() -> None:
    want = wmaudit.bootstrap_clustered(MASKED.compressed(), reps=50, seed=1)
    got = wmaudit.bootstrap_clustered(np.delete(E[0, :, 0], 1), reps=50, seed=1)
    assert want.point == got.point and want.upper == got.upper
