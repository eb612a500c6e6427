"""The controlled PyBullet world: regimes, exact reset, the 81-task family, banks and CLI."""

import functools

import numpy as np
import pytest

pytest.importorskip("pybullet")

from wmaudit.banks import BankConfig, check_shard, generate_bank, read_shard, state_seed  # noqa: E402
from wmaudit.envs import ExactResetEnv  # noqa: E402
from wmaudit.tasks import decisions, regret  # noqa: E402
from wmaudit.world.pybullet.pybullet_backend import PyBulletPush  # noqa: E402
from wmaudit.world.pybullet.regimes import REGIMES  # noqa: E402
from wmaudit.world.pybullet.tasks import FAMILY, GEOMETRIES  # noqa: E402


def quiet(_line):
    pass


def test_six_regimes_with_descriptors():
    assert list(REGIMES) == ["in-distribution", "longer-horizon", "faster-pusher", "more-obstacles", "horizon+velocity", "all-three"]
    descriptors = {name: tuple(r.descriptor) for name, r in REGIMES.items()}
    assert len(set(descriptors.values())) == 6
    np.testing.assert_array_equal(REGIMES["in-distribution"].descriptor, [1.0, 1.0, 1 / 3])


def test_rebuilt_scenes_replay_bit_for_bit():
    env = PyBulletPush("more-obstacles", reset_method="rebuild")
    assert isinstance(env, ExactResetEnv)
    state = env.sample_state(5)
    actions = env.candidates(state, 5, 5, env.regime.horizon)
    first = [env.execute(state, a).tobytes() for a in actions]
    assert [env.execute(state, a).tobytes() for a in reversed(actions)] == first[::-1]
    # an uninterrupted run in a fresh environment is the same rollout
    assert PyBulletPush("more-obstacles", reset_method="rebuild").execute(state, actions[2]).tobytes() == first[2]
    assert env.render(state).shape == (64, 64, 3)
    np.testing.assert_array_equal(env.render(state), env.render(state))


@pytest.mark.parametrize("regime", list(REGIMES))
def test_every_regime_generates_a_checked_shard(tmp_path, regime):
    config = BankConfig("test", 3, 6, 5, REGIMES[regime].horizon)
    [manifest] = generate_bank(functools.partial(PyBulletPush, regime=regime), config, tmp_path, [0], progress=quiet)
    assert manifest["duplicate_replay"] == {"checked": 6, "mismatches": 0}
    assert manifest["bank"]["environment"] == f"pybullet-push/{regime}"
    assert manifest["bank"]["reset"].startswith(("restore", "rebuild"))
    check_shard(tmp_path, 0)
    _, table = read_shard(tmp_path, 0)
    outcomes = np.stack(table["outcomes"].to_numpy()).reshape(6, 5, 7)
    assert np.all(np.isfinite(outcomes)) and np.ptp(outcomes[:, :, 6], axis=1).max() > 0.01  # candidates differ


def test_shards_are_identical_across_reruns_and_workers(tmp_path):
    factory = functools.partial(PyBulletPush, regime="all-three")
    config = BankConfig("test", 4, 5, 5, REGIMES["all-three"].horizon)
    generate_bank(factory, config, tmp_path / "a", [0, 1], progress=quiet)
    generate_bank(factory, config, tmp_path / "b", [0, 1], workers=2, progress=quiet)
    for name in ("shard-00000.parquet", "shard-00001.parquet", "shard-00000.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_task_family_regret_and_the_safety_loss_sees_obstacles():
    assert len(FAMILY.tasks) == 81 and FAMILY.descriptors.shape == (81, 11)
    env = PyBulletPush("more-obstacles", reset_method="rebuild")
    safety = GEOMETRIES.index("safety-penalized")
    iso = GEOMETRIES.index("isotropic")
    gaps, touched = [], 0
    for i in range(8):
        seed = state_seed(9, 0, i)
        state = env.sample_state(seed)
        outcomes = np.stack([env.execute(state, a) for a in env.candidates(state, seed, 5, env.regime.horizon)])
        touched += int(np.sum(outcomes[:, 5] < 0.05))
        losses = FAMILY.losses(outcomes, state)  # (5, 81)
        chosen = decisions(losses, axis=0)
        r = regret(losses, chosen, axis=0)
        assert np.all(r == 0)  # deciding on the true consequence is the oracle
        noisy = decisions(losses + np.random.default_rng(i).normal(0, 1e-3, losses.shape), axis=0)
        assert np.all(regret(losses, noisy, axis=0) >= 0)
        gaps.append(losses[:, safety::9] - losses[:, iso::9])
    assert touched > 0, "obstacles should come within the safety margin on some pushes"
    assert np.max(gaps) > 0 and np.min(gaps) == 0


def test_pybullet_bank_cli(tmp_path, capsys):
    from wmaudit.cli import main

    out = tmp_path / "bank"
    assert main(["bank", "pybullet", "--regime", "faster-pusher", "--states", "4", "--shards", "1", "--seed", "2", "--out", str(out)]) == 0
    assert "4 states, 4 duplicate replays bit-identical" in capsys.readouterr().out
    assert main(["bank", "pybullet", "--regime", "sideways", "--states", "4", "--shards", "1", "--seed", "2", "--out", str(out)]) == 2
