"""The decision ledger (``wmaudit.routing.policies``: the code the pipeline prices with) and the
latency measurement protocol."""

import numpy as np
import pytest

from wmaudit.latency import Ledger, measure
from wmaudit.routing.policies import (
    POLICIES,
    THRESHOLD_POLICIES,
    Latencies,
    clairvoyant_cost,
    component_totals,
    fixed_cost,
    net_benefit,
    path_costs,
    paths,
    policy_cost,
    sequential_cost,
)

LAT = Latencies(medium=0.3, full=0.9, sequential=0.364, escalation=0.9)


def test_sequential_cost_is_the_ledger_identity():
    rng = np.random.default_rng(0)
    lm, lf = rng.gamma(2, 0.05, 1000), rng.gamma(2, 0.04, 1000)
    mask = rng.random(1000) < 0.4
    cost = sequential_cost(lm, lf, mask, LAT, 0.002)
    # C_G(pi) = L_M + λ s_G − pi B, with B = L_M − L_F − λ d_F.
    np.testing.assert_allclose(cost, lm + 0.002 * LAT.sequential - mask * net_benefit(lm, lf, LAT, 0.002), rtol=0, atol=1e-15)
    assert LAT.kappa == pytest.approx(0.364)
    # Accounting identity against Fixed Full: gain = E[(-b)+] - λ κ for the oracle rule on realized B.
    b = net_benefit(lm, lf, LAT, 0.002)
    oracle = sequential_cost(lm, lf, b > 0, LAT, 0.002)
    gain = fixed_cost(lf, LAT.full, 0.002).mean() - oracle.mean()
    assert gain == pytest.approx(np.maximum(-b, 0).mean() - 0.002 * LAT.kappa)


def test_clairvoyant_bound_is_below_every_policy():
    rng = np.random.default_rng(1)
    lm, lf = rng.gamma(2, 0.05, 500), rng.gamma(2, 0.04, 500)
    bound = clairvoyant_cost(lm, lf, LAT, 0.01)
    for mask in (np.zeros(500, bool), np.ones(500, bool), rng.random(500) < 0.5):
        assert np.all(bound <= sequential_cost(lm, lf, mask, LAT, 0.01) + 1e-15)
    assert np.all(bound <= fixed_cost(lm, LAT.medium, 0.01)) and np.all(bound <= fixed_cost(lf, LAT.full, 0.01))


COMPONENTS = {"medium": 0.25, "full": 0.5, "task": 0.03125, "margin": 0.0078125, "router:prediction": 0.0625,
              "router:task-only": 0.046875, "router:current-state-actions": 0.0546875}


def test_component_totals_are_the_ledger_of_the_prediction_router():
    totals = component_totals(COMPONENTS)
    c_m, c_f = 0.25 + 0.03125, 0.5 + 0.03125
    assert totals == {"medium": c_m, "full": c_f, "sequential": c_m + 0.0625, "escalation": c_f,
                      "kappa": c_m + 0.0625 + c_f - c_f}
    p = paths("prediction-router", COMPONENTS)
    assert (p.default_ms, p.escalated_ms) == (totals["sequential"], totals["sequential"] + totals["escalation"])


@pytest.mark.parametrize("policy,default_ms,escalated_ms", [
    ("fixed-medium", 0.28125, 0.53125),
    ("fixed-full", 0.28125, 0.53125),
    ("matched-random", 0.28125, 0.53125),
    ("clairvoyant", 0.28125, 0.53125),
    ("prediction-router", 0.28125 + 0.0625, 0.28125 + 0.0625 + 0.53125),
    ("medium-margin-router", 0.28125 + 0.0078125, 0.28125 + 0.0078125 + 0.53125),
    ("task-only-router", 0.046875 + 0.28125, 0.046875 + 0.53125),
    ("current-state-actions-router", 0.0546875 + 0.28125, 0.0546875 + 0.53125),
])
def test_every_policy_has_its_two_priced_paths(policy, default_ms, escalated_ms):
    p = paths(policy, COMPONENTS)
    assert (p.default_ms, p.escalated_ms) == (default_ms, escalated_ms)
    lm, lf = np.array([0.5, 0.125, 0.25]), np.array([0.25, 0.375, 0.25])
    default, escalated = path_costs(lm, lf, p, 0.01)
    np.testing.assert_array_equal(default, lm + 0.01 * default_ms)
    np.testing.assert_array_equal(escalated, lf + 0.01 * escalated_ms)
    mask = np.array([True, False, True])
    cost = policy_cost(policy, default, escalated, mask=mask, rate=0.25)
    expected = {"fixed-medium": default, "fixed-full": escalated, "clairvoyant": np.minimum(default, escalated),
                "matched-random": 0.25 * escalated + 0.75 * default}.get(policy, np.where(mask, escalated, default))
    np.testing.assert_array_equal(cost, expected)
    assert (policy in THRESHOLD_POLICIES) == POLICIES[policy].thresholded


def test_routers_need_their_mask_and_random_its_rate():
    with pytest.raises(ValueError, match="needs an escalation mask"):
        policy_cost("prediction-router", np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="escalation rate"):
        policy_cost("matched-random", np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="unknown policy"):
        paths("oracle", COMPONENTS)


@pytest.mark.parametrize("call,words", [
    (lambda: Latencies(0.3, -1.0, 0.4, 0.9), "latencies.full"),
    (lambda: sequential_cost([0.1], [0.1, 0.2], [True], LAT, 0.002), "regret_full: shape"),
    (lambda: sequential_cost([0.1], [0.1], [1], LAT, 0.002), "escalate: must be a boolean array"),
    (lambda: fixed_cost([0.1], 0.3, -0.002), "price: must be a finite number"),
    (lambda: clairvoyant_cost([np.nan], [0.1], LAT, 0.002), "regret_medium: contains NaN"),
])
def test_bad_ledger_input(call, words):
    with pytest.raises((ValueError, TypeError), match=words):
        call()


def test_measure_follows_the_protocol_with_a_known_clock(tmp_path):
    ticks = iter(range(0, 10**9, 1000))  # every timed call takes exactly 1000 ns
    calls = []
    component = measure("task", calls.append, queries=5, warmups=3, rounds=2, repeats=4, clock=lambda: next(ticks))
    assert calls == [0, 1, 2] + [0, 1, 2, 3, 4, 0, 1, 2]
    assert component.median_ms == component.p90_ms == 0.001 and component.round_medians_ms == (0.001, 0.001)
    ledger = Ledger({"task": component})
    assert ledger.machine["threads"] >= 1 and "numpy" in ledger.machine["libraries"]
    back = Ledger.load(ledger.save(tmp_path / "ledger.json"))
    assert back.components == ledger.components


def test_measure_times_real_work():
    x = np.random.default_rng(0).standard_normal((64, 64))
    component = measure("matmul", lambda q: x @ x, queries=8, warmups=5, rounds=3, repeats=20)
    assert 0 < component.median_ms <= component.p90_ms * 1.0000001 and len(component.round_medians_ms) == 3
    with pytest.raises(ValueError, match="repeats: must be at least 1"):
        measure("x", lambda q: None, queries=1, repeats=0)


def test_bad_ledger_files_name_the_file(tmp_path):
    path = tmp_path / "ledger.json"
    path.write_text('{"format": "something-else"}')
    with pytest.raises(ValueError, match=r"ledger.json: format: expected"):
        Ledger.load(path)
    path.write_text('{"format": "wmaudit-latency-ledger/1", "components": {"task": {"name": "task"}}}')
    with pytest.raises(ValueError, match=r"ledger.json: components: malformed"):
        Ledger.load(path)


def test_interleaved_rounds_rotate_through_every_component():
    from wmaudit.latency import measure_interleaved

    order = []
    calls = {name: (lambda q, name=name: order.append(name)) for name in ("a", "b", "c")}
    ticks = iter(range(0, 10**9, 1000))
    out = measure_interleaved(calls, queries=2, warmups=1, rounds=3, repeats=2, clock=lambda: next(ticks))
    assert order[:3] == ["a", "b", "c"]  # warm-ups first
    assert order[3:] == ["a", "a", "b", "b", "c", "c", "b", "b", "c", "c", "a", "a", "c", "c", "a", "a", "b", "b"]
    assert all(c.rounds == 3 and c.round_spread == 0.0 and c.median_ms == 0.001 for c in out.values())


def test_round_spread_is_max_minus_min_over_the_median():
    from wmaudit.latency import measure

    durations = iter([1000, 1000, 3000, 3000, 2000, 2000])  # round medians 1, 3, 2 µs

    class Clock:
        now = 0

        def __call__(self) -> int:
            return self.now

    clock = Clock()

    def call(q: int) -> None:
        clock.now += next(durations)

    component = measure("x", call, queries=1, warmups=0, rounds=3, repeats=2, clock=clock)
    assert component.round_medians_ms == (0.001, 0.003, 0.002)
    assert component.round_spread == pytest.approx((0.003 - 0.001) / 0.002)
