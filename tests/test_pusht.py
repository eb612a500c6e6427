"""PushT on the public pymunk simulator: world facts, exact reset, the 39 tasks, banks."""

import functools

import numpy as np
import pytest

pytest.importorskip("gym_pusht")

from wmaudit.banks import BankConfig, generate_bank, read_shard  # noqa: E402
from wmaudit.envs import ExactResetEnv  # noqa: E402
from wmaudit.tasks import decisions, regret  # noqa: E402
from wmaudit.world.pusht.pymunk_backend import PushTPymunk  # noqa: E402
from wmaudit.world.pusht.tasks import FAMILY, TARGETS  # noqa: E402


def test_world_facts_of_the_installed_package():
    env = PushTPymunk()
    assert isinstance(env, ExactResetEnv)
    space, agent, block = env._world(np.array([100.0, 100.0, 300.0, 300.0, 0.7]))
    assert block.moment == pytest.approx(3000.0) and tuple(block.center_of_gravity) == (0.0, 45.0) and block.mass == 1
    assert all(shape.friction == 0 for shape in block.shapes) and space.damping == 0.0
    assert agent.body_type == agent.KINEMATIC


def test_requested_pose_is_the_pose_obtained_and_replay_is_exact():
    env = PushTPymunk()
    for seed in range(5):
        state = env.sample_state(seed)
        space, _, block = env._world(state)
        # exact up to pymunk's centre-of-gravity transform (one rounding of the position)
        np.testing.assert_allclose([block.position.x, block.position.y, block.angle], state[2:5], rtol=0, atol=1e-9)
        actions = env.candidates(state, seed, 5, 30)
        first = [env.execute(state, a).tobytes() for a in actions]
        assert [env.execute(state, a).tobytes() for a in reversed(actions)] == first[::-1]
        assert len({np.frombuffer(f)[0].round(3) for f in first}) == 5, "candidates should displace the block differently"
    image = env.render(state)
    assert image.shape == (96, 96, 3) and env.render(state, 224).shape == (224, 224, 3)
    np.testing.assert_array_equal(image, env.render(state))


def test_coverage_matches_gym_pusht_definition():
    from gym_pusht.envs.pusht import PushTEnv, pymunk_to_shapely

    from wmaudit.world.pusht import geometry

    env = PushTPymunk()
    for seed in range(4):
        state = env.sample_state(seed)
        space, _, block = env._world(state)
        goal = PushTEnv.get_goal_pose_body(np.array([256.0, 256.0, np.pi / 4]))
        g = pymunk_to_shapely(goal, block.shapes)
        want = g.intersection(pymunk_to_shapely(block, block.shapes)).area / g.area
        assert geometry.coverage((block.position.x, block.position.y, block.angle)) == pytest.approx(want, abs=1e-12)
        ours = sorted(v for part in geometry.t_polygons((block.position.x, block.position.y, block.angle)) for v in part)
        theirs = sorted(tuple(block.local_to_world(v)) for shape in block.shapes for v in shape.get_vertices())
        np.testing.assert_allclose(ours, theirs, atol=1e-9)  # pymunk keeps shapes in a set and reorders vertices
    assert geometry.coverage((256.0, 256.0, np.pi / 4)) == pytest.approx(1.0, abs=1e-12)


def test_39_tasks_regret_and_descriptors():
    assert len(FAMILY.tasks) == 39 and FAMILY.descriptors.shape == (39, 22) and len(TARGETS) == 13
    env = PushTPymunk()
    choices = set()
    for seed in range(6):
        state = env.sample_state(seed)
        outcomes = np.stack([env.execute(state, a) for a in env.candidates(state, seed, 5, 30)])
        losses = FAMILY.losses(outcomes, state)
        assert losses.shape == (5, 39) and np.all(losses >= 0)
        oracle = decisions(losses, axis=0)
        assert np.all(regret(losses, oracle, axis=0) == 0)
        noisy = decisions(losses + np.random.default_rng(seed).normal(0, 0.05, losses.shape), axis=0)
        assert np.all(regret(losses, noisy, axis=0) >= 0)
        choices.update(oracle.tolist())
    assert len(choices) > 2, "different tasks should prefer different candidates"
    # staying put: a block that did not move has zero balanced loss for target 0
    state = env.sample_state(1)
    still = np.array([[*state[2:5], *state[0:2], 0.0]])
    assert FAMILY.losses(still, state)[0, 0] == 0.0


def test_pusht_banks_identical_across_workers(tmp_path):
    config = BankConfig("test", 5, 6, 5, 30)
    generate_bank(PushTPymunk, config, tmp_path / "a", [0, 1], progress=lambda line: None)
    generate_bank(functools.partial(PushTPymunk), config, tmp_path / "b", [0, 1], workers=2, progress=lambda line: None)
    for name in ("shard-00000.parquet", "shard-00001.parquet", "shard-00001.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    manifest, table = read_shard(tmp_path / "a", 0)
    assert manifest["bank"]["environment"] == "pusht-pymunk" and manifest["duplicate_replay"]["checked"] == 6
    assert np.stack(table["outcomes"].to_numpy()).shape == (6, 5 * 6)


def test_pusht_bank_cli(tmp_path, capsys):
    from wmaudit.cli import main

    out = tmp_path / "bank"
    assert main(["bank", "pusht", "--backend", "pymunk", "--states", "4", "--shards", "1", "--seed", "2", "--out", str(out)]) == 0
    assert "4 states, 4 duplicate replays bit-identical" in capsys.readouterr().out
    assert main(["bank", "pusht", "--backend", "rapier", "--states", "4", "--shards", "1", "--seed", "2", "--out", str(tmp_path / "r")]) == 0
    assert main(["sim", "fidelity", "--queries", "0"]) == 2
