"""The one gate evaluator that inference, the release writer, verify and the report share."""

import pytest

from wmaudit.gates import GATE_KINDS, GateStatistics, passes, recorded_statistics, verdict

S = GateStatistics(point=-0.002, upper=-0.0005, checkpoint_points=[-0.003, -0.001],
                   bank_points=[-0.002, -0.0001], bank_lows=[-0.004, -0.0002],
                   profile_points=[-0.001, 0.0005], profile_lows=[-0.002, -0.0001])


@pytest.mark.parametrize("kind,bound,expected", [
    ("point_below", 0.0, True), ("point_below", -0.002, False),  # strict: equal to the bound fails
    ("upper_below", 0.0, True), ("upper_below", -0.001, False),
    ("every_checkpoint_point_below", 0.0, True), ("every_checkpoint_point_below", -0.002, False),
    ("every_bank_point_below", 0.0, True), ("every_bank_point_below", -0.0001, False),
    ("no_bank_interval_above", 0.0, True), ("no_bank_interval_above", -0.0002, True), ("no_bank_interval_above", -0.001, False),
    ("every_profile_point_below", 0.0, False), ("every_profile_point_below", 0.001, True),
    ("no_profile_interval_above", 0.0, True), ("no_profile_interval_above", -0.0005, False),
])
def test_every_kind(kind, bound, expected):
    assert passes(kind, bound, S) is expected


def test_a_gate_over_several_comparisons_needs_every_one():
    worse = GateStatistics(point=0.001, upper=0.002)
    assert verdict("point_below", 0.0, [S]) == "pass"
    assert verdict("point_below", 0.0, [S, worse]) == "fail"
    with pytest.raises(ValueError, match="kind"):
        passes("vibes", 0.0, S)
    assert len(GATE_KINDS) == 7


def test_statistics_as_results_record_them():
    c = {"point": -0.1, "upper": 0.2, "per_checkpoint": [{"checkpoint": 1, "point": -0.3, "low": -0.4, "high": 0.1}],
         "per_bank": [{"bank": "a", "point": -0.2, "low": -0.5, "high": 0.1}],
         "per_profile": [{"profile": "balanced", "point": 0.1, "low": None, "high": None}]}
    s = recorded_statistics(c)
    assert (s.point, s.upper, list(s.checkpoint_points), list(s.bank_points), list(s.bank_lows)) == (-0.1, 0.2, [-0.3], [-0.2], [-0.5])
    assert list(s.profile_points) == [0.1] and list(s.profile_lows) == []
