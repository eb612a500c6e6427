"""Bootstraps that share one draw of resamples equal each array's own bootstrap, bit for bit."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import wmaudit
from wmaudit.analysis.engines import ENGINES
from wmaudit.errors import ArgumentError
from wmaudit.stats import reference as ref
from wmaudit.stats.bootstrap import bootstrap_clustered_shared

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@st.composite
def same_states(draw):
    """2-4 arrays over one state count, 1-D or (seeds, states, tasks)."""
    n = draw(st.integers(1, 40))
    shapes = st.one_of(st.just((n,)), st.tuples(st.integers(1, 4), st.just(n), st.integers(1, 9)))
    return [draw(arrays(np.float64, draw(shapes), elements=finite)) for _ in range(draw(st.integers(2, 4)))]


@given(effects=same_states(), reps=st.integers(1, 300), seed=st.integers(0, 2**128 - 1),
       sizes=st.lists(st.integers(1, 9), min_size=4, max_size=4))
def test_each_shared_bootstrap_is_its_own_bootstrap_and_the_reference(effects, reps, seed, sizes):
    sizes = sizes[:len(effects)]
    shared = bootstrap_clustered_shared(effects, reps=reps, seed=seed, family_sizes=sizes, keep_replicates=True)
    for e, m, got in zip(effects, sizes, shared):
        alone = wmaudit.bootstrap_clustered(e, reps=reps, seed=seed, family_size=m)
        assert got == alone
        want = ref.summarize(ref.state_effects(e).mean(), ref.clustered_replicates(e, reps, seed), interval=(0.025, 0.975),
                             alpha=0.05, family_size=m)
        assert np.float64(got.upper).tobytes() == np.float64(want["upper"]).tobytes()


def test_engines_agree_on_shared_bootstraps_and_refuse_mismatched_inputs():
    rng = np.random.default_rng(3)
    members = [[rng.standard_normal((3, 50, 4))], [rng.standard_normal((3, 50, 2))], [rng.standard_normal((3, 50, 4))]]
    kwargs = dict(reps=400, seed=106031, interval=(0.025, 0.975), alpha=0.05)
    core = ENGINES["core"].bootstrap_shared("state-clustered", members, [5, 5, 1], **kwargs)
    assert core == ENGINES["reference"].bootstrap_shared("state-clustered", members, [5, 5, 1], **kwargs)
    assert core == [ENGINES["core"].bootstrap("state-clustered", m, family_size=f, **kwargs)
                    for m, f in zip(members, [5, 5, 1])]
    # other state counts or schemes fall back to one bootstrap each
    mixed = [[rng.standard_normal(50)], [rng.standard_normal(51)]]
    assert ENGINES["core"].bootstrap_shared("state-clustered", mixed, [1, 1], **kwargs) == [
        ENGINES["core"].bootstrap("state-clustered", m, **kwargs) for m in mixed]
    with pytest.raises(ArgumentError, match="family_sizes"):
        bootstrap_clustered_shared([np.zeros(3)], seed=1, family_sizes=[1, 2])
    with pytest.raises(ValueError, match=r"effects\[1\].*one state count"):
        bootstrap_clustered_shared([np.zeros(3), np.zeros(4)], seed=1, family_sizes=[1, 1])
