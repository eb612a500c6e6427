"""The rapier2d PushT replica: exact replay, batching, thread counts, fidelity to pymunk."""

import os
import subprocess
import sys

import numpy as np
import pytest

from wmaudit.envs import ExactResetEnv
from wmaudit.world.pusht.rapier_backend import PushTRapier


def queries(n, seed=0):
    env = PushTRapier()
    states = np.stack([env.sample_state(seed * 1000 + i) for i in range(n)])
    actions = np.stack([env.candidates(s, seed * 1000 + i, 5, 30) for i, s in enumerate(states)])
    return env, states, actions


def test_replay_and_batching_are_exact():
    env, states, actions = queries(6)
    assert isinstance(env, ExactResetEnv)
    batch = env.rollouts(states, actions)
    assert batch.shape == (6, 5, 6)
    assert batch.tobytes() == env.rollouts(states, actions).tobytes()
    single = np.stack([[env.execute(s, a) for a in acts] for s, acts in zip(states, actions)])
    assert single.tobytes() == batch.tobytes()
    assert np.ptp(batch[:, :, 0], axis=1).min() > 0.5, "candidates should move the block differently"
    assert env.render(states[0]).shape == (96, 96, 3)


def test_identical_bits_for_any_thread_count():
    script = (
        "import hashlib, numpy as np\n"
        "from wmaudit.world.pusht.rapier_backend import PushTRapier\n"
        "e = PushTRapier(); s = np.stack([e.sample_state(i) for i in range(8)])\n"
        "a = np.stack([e.candidates(x, i, 5, 30) for i, x in enumerate(s)])\n"
        "print(hashlib.sha256(e.rollouts(s, a).tobytes()).hexdigest())\n"
    )
    digests = {
        subprocess.run([sys.executable, "-c", script], env=dict(os.environ, RAYON_NUM_THREADS=t), capture_output=True,
                       text=True, check=True).stdout
        for t in ("1", "2")
    }
    assert len(digests) == 1


def test_bad_batches_are_refused():
    from wmaudit import _core

    with pytest.raises(ValueError, match=r"states: must be \(n_states, 5\)"):
        _core.pusht_rapier_rollouts(np.zeros((2, 4)), np.zeros((2, 1, 3, 2)))
    with pytest.raises(ValueError, match="actions: must be"):
        _core.pusht_rapier_rollouts(np.zeros((2, 5)), np.zeros((3, 1, 3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        _core.pusht_rapier_rollouts(np.full((1, 5), np.nan), np.zeros((1, 1, 3, 2)))


def test_fidelity_to_pymunk():
    pytest.importorskip("gym_pusht")
    from wmaudit.world.pusht.fidelity import compare_pusht_backends

    f = compare_pusht_backends(queries=40, seed=3)
    assert np.median(f.position_error) < 5.0 and np.median(f.angle_error) < 5.0
    assert f.agreement.mean() > 0.75
    assert "best-candidate agreement" in f.table()
