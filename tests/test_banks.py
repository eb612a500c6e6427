"""Banks: candidate-complete shards, exact replay, atomic writes, reruns, corruption checks."""

import json

import numpy as np
import pytest

from wmaudit.banks import BankConfig, BankError, check_shard, generate_bank, read_shard, state_seed
from wmaudit.envs import ExactResetEnv
from wmaudit.envs.kinematic import KinematicPush

CONFIG = BankConfig(protocol="test", seed=7, states_per_shard=20, candidates=5, horizon=12)


def quiet(_line):
    pass


def test_kinematic_push_implements_the_protocol_and_resets_exactly():
    env = KinematicPush()
    assert isinstance(env, ExactResetEnv)
    state = env.sample_state(3)
    actions = env.candidates(state, 3, 5, 12)
    outcomes = [env.execute(state, a) for a in actions]
    assert [o.tobytes() for o in outcomes] == [env.execute(state, a).tobytes() for a in actions]
    assert len({round(o[4], 6) for o in outcomes}) > 1, "candidates should move the disc differently"
    assert env.render(state).shape == (96, 96, 3) and env.render(state, 224).shape == (224, 224, 3)


def test_bank_shards_are_candidate_complete(tmp_path):
    manifests = generate_bank(KinematicPush, CONFIG, tmp_path, range(3), progress=quiet)
    assert [m["shard"] for m in manifests] == [0, 1, 2]
    manifest, table = read_shard(tmp_path, 1)
    assert manifest["rows"] == table.height == 20 and manifest["duplicate_replay"] == {"checked": 20, "mismatches": 0}
    assert manifest["bank"]["environment"] == "kinematic-push" and manifest["bank"]["outcome_fields"][0] == "disc_x"
    assert table["state_id"].to_list() == list(range(20, 40))
    assert table["state_seed"].to_list() == [state_seed(7, 1, i) for i in range(20)]
    env = KinematicPush()
    row = table.row(5, named=True)
    state = np.asarray(row["base_state"])
    actions = np.asarray(row["actions"]).reshape(5, 12, 2)
    outcomes = np.asarray(row["outcomes"]).reshape(5, 5)
    np.testing.assert_array_equal(state, env.sample_state(row["state_seed"]))
    np.testing.assert_array_equal(outcomes, np.stack([env.execute(state, a) for a in actions]))


def test_rerun_skips_good_shards_and_regenerates_damaged_ones_identically(tmp_path):
    generate_bank(KinematicPush, CONFIG, tmp_path, range(3), progress=quiet)
    original = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    lines = []
    generate_bank(KinematicPush, CONFIG, tmp_path, range(3), progress=lines.append)
    assert all("skipped" in line for line in lines)
    table = tmp_path / "shard-00001.parquet"
    table.write_bytes(table.read_bytes()[:-10])  # truncated
    with pytest.raises(BankError, match="truncated or corrupted"):
        check_shard(tmp_path, 1)
    (tmp_path / "shard-00002.json").unlink()  # an interrupted write leaves no manifest
    lines = []
    generate_bank(KinematicPush, CONFIG, tmp_path, range(3), progress=lines.append)
    assert sum("skipped" in line for line in lines) == 1
    assert "shard 1: 10/20 states" in lines and "shard 2: 20/20 states" in lines
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == original


def test_worker_processes_write_identical_bytes(tmp_path):
    generate_bank(KinematicPush, CONFIG, tmp_path / "one", range(4), progress=quiet)
    generate_bank(KinematicPush, CONFIG, tmp_path / "two", range(4), workers=2, progress=quiet)
    for name in sorted(p.name for p in (tmp_path / "one").iterdir()):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_a_changed_configuration_regenerates(tmp_path):
    generate_bank(KinematicPush, CONFIG, tmp_path, [0], progress=quiet)
    lines = []
    generate_bank(KinematicPush, BankConfig("test", 8, 20, 5, 12), tmp_path, [0], progress=lines.append)
    assert "written" in lines[-1] and not any("skipped" in line for line in lines)
    assert json.loads((tmp_path / "shard-00000.json").read_text())["bank"]["seed"] == 8


class Drifting(KinematicPush):
    """Not exact-reset: every execution nudges the next one."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def execute(self, state, actions):
        self.calls += 1
        return super().execute(state + 1e-12 * self.calls, actions)


def test_inexact_reset_stops_generation_naming_shard_and_state(tmp_path):
    with pytest.raises(BankError, match=r"shard 0 state 0 \(seed \d+\): candidate 0 replayed"):
        generate_bank(Drifting, CONFIG, tmp_path, [0], progress=quiet)
    assert not list(tmp_path.glob("shard-*"))


def test_bad_candidate_shapes_are_refused(tmp_path):
    class Wrong(KinematicPush):
        def candidates(self, state, seed, count, horizon):
            return super().candidates(state, seed, count, horizon)[:, :, :1]

    with pytest.raises(BankError, match=r"candidates have shape \(5, 12, 1\)"):
        generate_bank(Wrong, CONFIG, tmp_path, [0], progress=quiet)


def test_bank_cli(tmp_path):
    from wmaudit.cli import main

    out = tmp_path / "bank"
    assert main(["bank", "kinematic", "--states", "10", "--shards", "2", "--seed", "3", "--horizon", "8", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["shard-00000.json", "shard-00000.parquet", "shard-00001.json", "shard-00001.parquet"]
    assert main(["bank", "kinematic", "--states", "0", "--shards", "2", "--seed", "3", "--out", str(out)]) == 2


def test_ray_executor_writes_the_same_bytes_as_the_local_one(tmp_path):
    pytest.importorskip("ray")
    generate_bank(KinematicPush, CONFIG, tmp_path / "local", range(3), progress=quiet)
    lines = []
    generate_bank(KinematicPush, CONFIG, tmp_path / "ray", range(3), workers=2, executor="ray", progress=lines.append)
    assert sum("(ray)" in line for line in lines) == 3
    for name in sorted(p.name for p in (tmp_path / "local").iterdir()):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes(), name
    with pytest.raises(ValueError, match="executor: must be"):
        generate_bank(KinematicPush, CONFIG, tmp_path / "x", [0], executor="dask", progress=quiet)
