"""Float32 threshold replay, divergence counts and mask digests against NumPy."""

import hashlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import wmaudit
from wmaudit import _core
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


@pytest.mark.parametrize("text", ["inf", "-inf", "+inf", "2.5", "+2.5", "2.", ".5", "1e-50", "-0.0", "1E+2"])
def test_edge_texts_match_numpy(text):
    scores = np.array([-np.inf, -1.0, 0.0, 1.0, 3.0], dtype=np.float32)[1:4]
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, text), ref.replay_thresholds(scores, text))
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, text), scores > np.float32(text))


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


# ---- One threshold grammar in the core and the reference ---------------------------------------

NOT_A_THRESHOLD = "is not a threshold (a decimal number or inf, optionally signed)"
DIGITS = "0123456789"
# Characters the grammar refuses next to ones it takes: "_", white space, the letters of nan and
# infinity, other scripts' digits (float() takes all of these).
ALPHABET = DIGITS + "+-.eE_ \tnaifty٣３"


def bits(value):
    return int(np.array([value], dtype=np.float32).view(np.uint32)[0])


def parsed(parse, text):
    """The float32 bits of ``parse(text)``, or its ValueError's message."""
    try:
        return bits(parse(text))
    except ValueError as err:
        return str(err)


sign = st.sampled_from(["", "+", "-"])
digit_runs = st.one_of(
    st.text(DIGITS, min_size=1, max_size=30),
    st.builds(lambda zeros, tail: "0" * zeros + tail, st.integers(0, 400), st.text(DIGITS, min_size=1, max_size=3)),
    st.builds(lambda d, n: d * n, st.sampled_from("0159"), st.integers(300, 1500)),
)
mantissas = st.one_of(
    digit_runs,
    digit_runs.map(lambda d: d + "."),
    st.builds(lambda a, b: f"{a}.{b}", digit_runs, digit_runs),
    digit_runs.map(lambda d: "." + d),
)
exponent_digits = st.one_of(
    st.integers(0, 400).map(str),
    st.integers(0, 10**30).map(str),
    st.text(DIGITS, min_size=20, max_size=60),
)
exponents = st.one_of(
    st.just(""), st.builds(lambda e, s, d: e + s + d, st.sampled_from("eE"), sign, exponent_digits)
)
# float32 boundaries: the largest value, half an ulp above it (overflow), the subnormals.
boundaries = st.sampled_from([
    "3.4028234663852886e38", "3.4028235677973362e38", "3.4028235677973366e38", "3.40282357e38", "1e39",
    "1.401298464324817e-45", "7.006492321624085e-46", "7.006492321624087e-46", "1.1754942e-38", "1e-46",
])
grammar_strings = st.one_of(
    st.builds(lambda s, m, e: s + m + e, sign, mantissas, exponents),
    sign.map(lambda s: s + "inf"),
    st.builds(lambda s, b: s + b, sign, boundaries),
    st.floats(width=32, allow_nan=False).map(lambda v: repr(float(v))),
)


@st.composite
def near_misses(draw):
    """A grammar string with one character of ALPHABET inserted, replaced or removed."""
    text = draw(grammar_strings)
    at = draw(st.integers(0, len(text)))
    edit = draw(st.sampled_from(["insert", "replace", "remove"]))
    char = draw(st.sampled_from(ALPHABET))
    if edit == "insert":
        return text[:at] + char + text[at:]
    if edit == "replace":
        return text[:at] + char + text[at + 1:]
    return text[:at] + text[at + 1:]


@given(text=st.one_of(st.text(ALPHABET, max_size=12), grammar_strings, near_misses()))
def test_core_and_reference_parse_alike(text):
    core, reference = parsed(_core.parse_threshold, text), parsed(ref.parse_threshold, text)
    assert core == reference
    if ref.THRESHOLD.fullmatch(text) is None:
        assert core == f"threshold: {ascii(text)} {NOT_A_THRESHOLD}"
        return
    with np.errstate(over="ignore"):
        numpy = np.float32(text)
    if isinstance(core, str):
        assert "overflows float32" in core and np.isinf(numpy) and text.lstrip("+-") != "inf"
    else:
        assert core == bits(numpy)


@given(
    data=st.data(),
    scores=arrays(np.float32, st.integers(0, 40), elements=f32 | st.sampled_from([0.0, 1.0, -1.0, float(np.finfo(np.float32).max)])),
)
def test_core_and_reference_replay_alike(data, scores):
    text = data.draw(st.one_of(grammar_strings, near_misses()), label="shared")
    texts = data.draw(st.lists(st.one_of(grammar_strings, near_misses()), min_size=scores.size, max_size=scores.size))
    for thresholds in (text, texts):
        try:
            want = ref.replay_thresholds(scores, thresholds)
        except ValueError as err:
            with pytest.raises(ValueError) as got:
                wmaudit.replay_thresholds(scores, thresholds)
            assert str(got.value) == str(err)
            continue
        np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, thresholds), want)
        assert wmaudit.replay_divergence(scores, thresholds).__dict__ == ref.replay_divergence(scores, thresholds)


@pytest.mark.parametrize(
    "text,want",
    [
        ("0." + "0" * 10**6 + "1e1000005", 1e4),  # Rust's own parser says 0.0
        ("1" + "0" * 10**6 + "e-1000000", 1.0),  # ... and inf
        ("0" * 10**6 + ".1" + "0" * 10**6, np.float32(0.1)),
        ("1e" + "0" * 10**5 + "3", 1e3),
        ("1." + "0" * 2000 + "1", 1.0),
        ("1.000000059604644775390625" + "0" * 2000 + "1", 1.0),  # nearest float64 is float32's midpoint
        ("-0e-" + "9" * 50, -0.0),
        ("1e-" + "9" * 50, 0.0),
    ],
)
def test_long_digit_strings_and_exponents(text, want):
    assert parsed(_core.parse_threshold, text) == parsed(ref.parse_threshold, text) == bits(np.float32(text)) == bits(want)


@pytest.mark.parametrize("text", ["1e" + "9" * 50, "-" + "9" * 400, "1" + "0" * 39])
def test_float32_overflow_is_refused_alike(text):
    sign = "-" if text.startswith("-") else ""
    want = f"threshold: {ascii(text)} overflows float32 (write {sign}inf for an infinite threshold)"
    assert parsed(_core.parse_threshold, text) == parsed(ref.parse_threshold, text) == want


@pytest.mark.parametrize("text", [" 0.5", "0.5 ", "1_000", "١٢", "３", "nan", "-nan", "infinity", "Inf", "", ".", "e3", "1e"])
def test_strings_float_accepts_are_refused_alike(text):
    want = f"thresholds: {ascii(text)} {NOT_A_THRESHOLD}"
    scores = np.zeros(3, dtype=np.float32)
    for replay in (wmaudit.replay_thresholds, ref.replay_thresholds, wmaudit.replay_divergence, ref.replay_divergence):
        with pytest.raises(ValueError) as err:
            replay(scores, text)
        assert str(err.value) == want
    with pytest.raises(ValueError) as err:
        wmaudit.replay_thresholds(scores, ["0.5", "inf", text])
    assert str(err.value) == f"thresholds[2]: {ascii(text)} {NOT_A_THRESHOLD}"
    with pytest.raises(ValueError, match=r"^thresholds\[2\]: "):
        ref.replay_thresholds(scores, ["0.5", "inf", text])


def test_refusals_are_one_line_and_quote_like_python():
    assert parsed(_core.parse_threshold, "1_000") == f"threshold: '1_000' {NOT_A_THRESHOLD}"
    for text in ["a\nb", "it's", "\x00\x7f", "é😀", "\\"]:
        message = parsed(_core.parse_threshold, text)
        assert message == parsed(ref.parse_threshold, text) == f"threshold: {ascii(text)} {NOT_A_THRESHOLD}"
        assert "\n" not in message


FLOAT32_CLASSES = {
    "+0": 0x00000000, "-0": 0x80000000, "smallest subnormal": 0x00000001, "largest subnormal": 0x007FFFFF,
    "smallest normal": 0x00800000, "one": 0x3F800000, "after one": 0x3F800001, "largest": 0x7F7FFFFF,
    "-smallest subnormal": 0x80000001, "-largest": 0xFF7FFFFF, "+inf": 0x7F800000, "-inf": 0xFF800000,
}


def check_serialized(pattern):
    value = np.array([pattern], dtype=np.uint32).view(np.float32)[0]
    text = wmaudit.serialize_threshold(value)
    assert ref.THRESHOLD.fullmatch(text), text
    assert parsed(_core.parse_threshold, text) == parsed(ref.parse_threshold, text) == bits(np.float32(text)) == pattern


@pytest.mark.parametrize("pattern", FLOAT32_CLASSES.values(), ids=FLOAT32_CLASSES.keys())
def test_serialized_thresholds_are_grammar_strings_of_every_float32_class(pattern):
    check_serialized(pattern)


@given(pattern=st.integers(0, 2**32 - 1).filter(lambda p: (p & 0x7F800000) != 0x7F800000 or (p & 0x7FFFFF) == 0))
def test_serialized_thresholds_are_grammar_strings(pattern):
    check_serialized(pattern)


def test_nan_is_not_serialized():
    with pytest.raises(ValueError, match="cannot be NaN"):
        wmaudit.serialize_threshold(np.float32("nan"))
