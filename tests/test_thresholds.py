"""Float32 threshold replay, divergence counts and mask digests against NumPy."""

import hashlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import wmaudit
from wmaudit.stats import reference as ref

f32 = st.floats(-1e6, 1e6, width=32, allow_nan=False, allow_infinity=False)
texts = st.one_of(
    f32.map(lambda v: repr(float(np.float32(v)))),
    st.floats(-1e6, 1e6, allow_nan=False).map(repr),
    st.decimals(-1000, 1000, allow_nan=False, allow_infinity=False, places=30).map(str),
)


@given(scores=arrays(np.float32, st.integers(0, 200), elements=f32), text=texts)
def test_shared_threshold_matches_numpy(scores, text):
    mask = wmaudit.replay_thresholds(scores, text)
    np.testing.assert_array_equal(mask, ref.replay_thresholds(scores, text))
    assert wmaudit.mask_digest(mask) == ref.mask_digest(mask)
    assert wmaudit.replay_divergence(scores, text).__dict__ == ref.replay_divergence(scores, text)


@given(data=st.data(), n=st.integers(0, 60))
def test_per_row_thresholds_match_numpy(data, n):
    scores = data.draw(arrays(np.float32, n, elements=f32))
    thresholds = data.draw(st.lists(texts, min_size=n, max_size=n))
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, thresholds), ref.replay_thresholds(scores, thresholds))
    assert wmaudit.replay_divergence(scores, thresholds).__dict__ == ref.replay_divergence(scores, thresholds)


def test_double_rounding_and_strictness():
    text = "1.0000000596046447753906250001"
    assert np.float32(text) == np.float32(1.0)
    scores = np.array([1.0, np.nextafter(np.float32(1), np.float32(2))], dtype=np.float32)
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, text), [False, True])
    d = wmaudit.replay_divergence(scores, text)
    # float64 sees the threshold above 1.0, so score 1.0 is not an equality there: one equality, no flip.
    assert (d.rows, d.equalities, d.flips) == (2, 1, 0)
    d = wmaudit.replay_divergence(np.array([0.1], dtype=np.float32), "0.1")
    assert (d.equalities, d.flips, d.escalations_float32, d.escalations_float64) == (1, 1, 0, 1)


@given(value=f32)
def test_serialized_thresholds_round_trip(value):
    text = wmaudit.serialize_threshold(value)
    assert np.float32(text) == np.float32(value)
    score = np.array([value], dtype=np.float32)
    assert not wmaudit.replay_thresholds(score, text)[0]
    assert wmaudit.replay_thresholds(np.nextafter(score, np.float32(np.inf)), text)[0]


def test_mask_digest_is_sha256_of_uint8_c_order():
    mask = np.array([[True, False, True], [False, False, True]])
    assert wmaudit.mask_digest(mask) == hashlib.sha256(mask.astype(np.uint8).tobytes()).hexdigest()
    assert wmaudit.mask_digest(mask.T) == hashlib.sha256(mask.T.astype(np.uint8).tobytes()).hexdigest()
    assert wmaudit.mask_digest(np.zeros(0, dtype=bool)) == hashlib.sha256(b"").hexdigest()


def test_threshold_arrays_of_strings_are_accepted():
    scores = np.array([0.1, 0.5, 0.9], dtype=np.float32)
    texts = ["0.2", "0.5", "0.2"]
    want = [False, False, True]
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, np.array(texts)), want)
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, np.array(texts, dtype=object)), want)
    with pytest.raises(TypeError, match=r"thresholds\[0\]: thresholds are serialized strings"):
        wmaudit.replay_thresholds(scores, np.array([0.2, 0.5, 0.2]))


@pytest.mark.parametrize("text", ["inf", "-inf", " 2.5 ", "1e-50", "-0.0"])
def test_edge_texts_match_numpy(text):
    scores = np.array([-np.inf, -1.0, 0.0, 1.0, 3.0], dtype=np.float32)[1:4]
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, text), ref.replay_thresholds(scores, text))


@given(
    data=st.data(),
    n=st.integers(1, 300),
    quantiles=st.sampled_from([0, 1, 2, 11, 101]),
)
def test_threshold_selection_matches_reference(data, n, quantiles):
    scores = data.draw(arrays(np.float32, n, elements=st.floats(-3, 3, width=32) | st.sampled_from([0.0, 1.0])))
    escalated = data.draw(arrays(np.float64, n, elements=st.floats(0, 1)))
    default = data.draw(arrays(np.float64, n, elements=st.floats(0, 1)))
    got = wmaudit.select_threshold(scores, escalated, default, quantiles=quantiles)
    index, candidates, costs = ref.select_threshold(scores, escalated, default, quantiles)
    assert got.index == index
    assert [np.float32(t) for t in got.candidates] == candidates
    assert got.costs.tolist() == costs
    mask = wmaudit.replay_thresholds(scores, got.threshold)
    assert int(mask.sum()) == got.escalations
    assert np.where(mask, escalated, default).mean() == got.cost


def test_threshold_selection_prefers_endpoints_on_ties_and_finds_the_gain():
    rng = np.random.default_rng(0)
    benefit = rng.normal(0, 1, 5000)
    default = rng.gamma(2, 0.05, 5000)
    escalated = default - 0.01 * benefit
    scores = (benefit + rng.normal(0, 0.5, 5000)).astype(np.float32)
    sel = wmaudit.select_threshold(scores, escalated, default)
    assert len(sel.candidates) == 103 and sel.candidates[:2] == ("inf", "-inf")
    assert 0 < sel.escalation_rate < 1 and sel.cost < min(default.mean(), escalated.mean())
    flat = wmaudit.select_threshold(scores, default, default)
    assert (flat.index, flat.threshold, flat.escalations) == (0, "inf", 0)
    with pytest.raises(ValueError, match="cost_default: has 4999 rows"):
        wmaudit.select_threshold(scores, escalated, default[1:])
