"""gymnasium bridges: from_gymnasium proves exactness, to_gymnasium round-trips, gym-pusht vs pymunk."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium import spaces  # noqa: E402

from wmaudit.banks import BankConfig, generate_bank, read_shard  # noqa: E402
from wmaudit.envs import ExactResetEnv  # noqa: E402
from wmaudit.envs.gymnasium import ExactnessError, check_exact, from_gymnasium, to_gymnasium  # noqa: E402
from wmaudit.envs.kinematic import KinematicPush  # noqa: E402
from wmaudit.world.pusht.gym_pusht import PUSHT_OUTCOME_FIELDS, pusht_outcome, pusht_reset_angle_first  # noqa: E402


def shard_tables(out, shards):
    """Each shard's Parquet bytes and its manifest."""
    tables = {}
    for shard in shards:
        manifest = json.loads((out / f"shard-{shard:05d}.json").read_text())
        tables[shard] = ((out / manifest["file"]["path"]).read_bytes(), manifest)
    return tables


def quiet(factory):
    return functools.partial(generate_bank, factory, progress=lambda line: None)


# -- a round trip through gymnasium ----------------------------------------------------------------


def kinematic_bridge(**kw):
    world = KinematicPush()
    return from_gymnasium(to_gymnasium(world, horizon=None), reset="state", sample_state=world.sample_state,
                          candidates=world.candidates, **{"after_done": "continue", **kw})


def test_round_trip_gives_the_same_bank_bytes(tmp_path):
    config = BankConfig("gym-roundtrip", seed=11, states_per_shard=6, candidates=4, horizon=7)
    quiet(KinematicPush)(config, tmp_path / "direct", [0, 1])
    bridge = kinematic_bridge()
    assert isinstance(bridge, ExactResetEnv)
    assert bridge.outcome_fields == ("obs[0]", "obs[1]", "obs[2]", "obs[3]", "obs[4]")
    quiet(lambda: bridge)(config, tmp_path / "bridged", [0, 1])
    direct, bridged = shard_tables(tmp_path / "direct", [0, 1]), shard_tables(tmp_path / "bridged", [0, 1])
    for shard in (0, 1):
        assert direct[shard][0] == bridged[shard][0]
        assert bridged[shard][1]["bank"]["environment"] == "gymnasium:ExactResetGymEnv"
        assert bridged[shard][1]["duplicate_replay"] == {"checked": 6, "mismatches": 0}


def test_to_gymnasium_env_api():
    world = KinematicPush()
    env = to_gymnasium(world, horizon=3, reward=lambda outcome: -float(outcome[4]), render_mode="rgb_array", render_size=32)
    assert env.action_space.shape == (2,) and env.observation_space.shape == (5,)
    first, info = env.reset(seed=5)
    again, info2 = env.reset(seed=5)
    assert np.array_equal(info["state"], info2["state"]) and first.tobytes() == again.tobytes()
    assert np.array_equal(info["state"], world.sample_state(info["state_seed"]))
    state = world.sample_state(9)
    obs, info = env.reset(options={"state": state})
    assert info["state_seed"] is None and obs in env.observation_space
    actions = world.candidates(state, 9, 1, 3)[0]
    for t, action in enumerate(actions, start=1):
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs.tobytes() == world.execute(state.copy(), actions[:t]).tobytes()
        assert reward == -obs[4] and not terminated and truncated == (t == 3) and info["step"] == t
    assert env.render().shape == (32, 32, 3)
    env.close()
    with pytest.raises(RuntimeError, match="reset"):
        to_gymnasium(world).step(np.zeros(2))


@pytest.mark.filterwarnings("ignore:.*(infinity|symmetric).*:UserWarning")
def test_to_gymnasium_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(to_gymnasium(KinematicPush(), horizon=5), skip_render_check=True)


# -- exactness is proven --------------------------------------------------------------------------


class LeakyWalk(gym.Env):
    """A 1-D walker whose reset to a state forgets to clear a drift left by the last episode."""

    def __init__(self):
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float64)
        self.x, self.drift = 0.0, 0.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(options["state"][0]) if options else 0.0
        return np.array([self.x]), {}

    def step(self, action):
        self.drift += 1e-9
        self.x += float(action[0]) + self.drift
        return np.array([self.x]), 0.0, False, False, {}


def test_an_inexact_env_is_refused_naming_state_and_field():
    with pytest.raises(ExactnessError, match=r"state 0 \(seed \d+, state \[.*\]\): candidate 2 replayed from the same "
                                             r"state gave a different outcome: obs\[0\] was .*, then .*does not reset exactly"):
        from_gymnasium(LeakyWalk(), reset="state", sample_state=lambda seed: [0.5])
    bridge = from_gymnasium(LeakyWalk(), reset="state", sample_state=lambda seed: [0.5], check_states=0)
    with pytest.raises(ExactnessError, match="obs\\[0\\]"):
        check_exact(bridge, states=1)


def cartpole_reset(env, state):
    env.reset(seed=0)
    env.unwrapped.state = np.array(state, dtype=np.float64)
    return np.array(state, dtype=np.float32), {}


def test_discrete_actions_and_termination():
    bridge = from_gymnasium("CartPole-v1", reset=cartpole_reset,
                            sample_state=lambda seed: np.random.default_rng(seed).uniform(-0.05, 0.05, 4))
    assert (bridge.action_dim, bridge.state_dim) == (1, 4)
    state = bridge.sample_state(3)
    actions = bridge.candidates(state, 3, 4, 60)
    assert set(np.unique(actions)) <= {0.0, 1.0}
    # Pushing one way topples the pole; "stop" takes the outcome at termination, so more of the
    # same actions change nothing.
    stopped = bridge.execute(state, np.ones((60, 1)))
    assert abs(stopped[2]) > 0.2 or abs(stopped[0]) > 2.4
    assert bridge.execute(state, np.ones((100, 1))).tobytes() == stopped.tobytes()
    assert bridge.execute(state, np.ones((5, 1))).tobytes() != stopped.tobytes()


def test_bad_arguments():
    with pytest.raises(TypeError, match="env: must be a gymnasium.Env"):
        from_gymnasium(KinematicPush(), reset="state")
    with pytest.raises(ValueError, match="after_done"):
        kinematic_bridge(after_done="later")
    with pytest.raises(TypeError, match="unbounded Box; pass candidates"):
        from_gymnasium(to_gymnasium(KinematicPush()), reset="state", sample_state=KinematicPush().sample_state)
    with pytest.raises(ValueError, match="outcome_fields: 2 names for outcomes of 5 values"):
        kinematic_bridge(outcome_fields=("a", "b"))


# -- gym-pusht through the bridge against the pymunk backend --------------------------------------

PUSHT_CONFIG = BankConfig("gym-pusht-bridge", seed=5, states_per_shard=3, candidates=5, horizon=12)


def pusht_bridge(reset):
    pytest.importorskip("gym_pusht")
    import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)

    from wmaudit.world.pusht import geometry

    return from_gymnasium("gym_pusht/PushT-v0", reset=reset, sample_state=geometry.sample_state,
                          candidates=geometry.candidates, outcome=pusht_outcome, outcome_fields=PUSHT_OUTCOME_FIELDS,
                          after_done="continue", make_kwargs={"obs_type": "state"})


@pytest.fixture(scope="module")
def pymunk_bank(tmp_path_factory):
    pytest.importorskip("pymunk")
    pytest.importorskip("gym_pusht")
    from wmaudit.world.pusht.pymunk_backend import PushTPymunk

    out = tmp_path_factory.mktemp("pymunk")
    quiet(PushTPymunk)(PUSHT_CONFIG, out, [0, 1])
    return out


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gym_pusht_angle_first_bank_equals_pymunk_bit_for_bit(pymunk_bank, tmp_path):
    bridge = pusht_bridge(pusht_reset_angle_first)
    quiet(lambda: bridge)(PUSHT_CONFIG, tmp_path, [0, 1])
    ours, theirs = shard_tables(tmp_path, [0, 1]), shard_tables(pymunk_bank, [0, 1])
    for shard in (0, 1):
        assert ours[shard][0] == theirs[shard][0]
        assert ours[shard][1]["bank"]["outcome_fields"] == theirs[shard][1]["bank"]["outcome_fields"]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gym_pusht_reset_option_is_exact_but_starts_elsewhere(pymunk_bank, tmp_path):
    bridge = pusht_bridge("reset_to_state")  # construction proved it exact against itself
    quiet(lambda: bridge)(PUSHT_CONFIG, tmp_path / "a", [0, 1])
    quiet(lambda: bridge)(PUSHT_CONFIG, tmp_path / "b", [0, 1])
    a, b = shard_tables(tmp_path / "a", [0, 1]), shard_tables(tmp_path / "b", [0, 1])
    assert all(a[s][0] == b[s][0] for s in (0, 1))
    block_errors = []
    for shard in (0, 1):
        _, ours = read_shard(tmp_path / "a", shard)
        _, theirs = read_shard(pymunk_bank, shard)
        assert ours["base_state"].to_list() == theirs["base_state"].to_list()
        assert ours["actions"].to_list() == theirs["actions"].to_list()
        mine = np.stack(ours["outcomes"].to_numpy()).reshape(-1, 6)
        ref = np.stack(theirs["outcomes"].to_numpy()).reshape(-1, 6)
        # The agent is kinematic and PD-driven: identical bits; the block is not.
        assert mine[:, 3:5].tobytes() == ref[:, 3:5].tobytes()
        block_errors.append(np.hypot(*(mine[:, :2] - ref[:, :2]).T))
    errors = np.concatenate(block_errors)
    assert (errors > 0).all() and errors.max() < 512 * np.sqrt(2)
    # Why: gym-pusht sets the position before the angle, and the angle turns about the centre of
    # gravity (0, 45), so the block starts at requested + (I - R(angle)) (0, 45): up to 90 px away.
    env = bridge.env
    for seed in range(20):
        state = bridge.sample_state(seed)
        env.reset(seed=0, options={"reset_to_state": state})
        block = env.unwrapped.block
        c, s = np.cos(state[4]), np.sin(state[4])
        shift = np.array([0.0, 45.0]) - np.array([-s * 45.0, c * 45.0])
        np.testing.assert_allclose(np.array(block.position), state[2:4] + shift, rtol=0, atol=1e-9)
        assert block.angle == state[4] and np.hypot(*shift) <= 90.0
        np.testing.assert_allclose(np.hypot(*shift), 90.0 * abs(np.sin(state[4] / 2)), atol=1e-9)


def test_bring_your_own_example_banks_with_workers(tmp_path):
    from wmaudit.examples.byo import make_env

    config = BankConfig("byo-puck", seed=1, states_per_shard=8, candidates=5, horizon=20)
    quiet(make_env)(config, tmp_path / "one", [0, 1])
    quiet(make_env)(config, tmp_path / "two", [0, 1], workers=2)  # the factory pickles to worker processes
    one, two = shard_tables(tmp_path / "one", [0, 1]), shard_tables(tmp_path / "two", [0, 1])
    assert all(one[s] == two[s] for s in (0, 1))
    assert one[0][1]["bank"]["outcome_fields"] == ["x", "y", "vx", "vy"]
    assert one[0][1]["bank"]["reset"] == "gymnasium reset (option 'state', seed 0)"
