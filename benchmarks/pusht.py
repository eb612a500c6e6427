"""PushT rollouts per second at horizon 30 from a reset: gym-pusht (the public simulator, the
reference) against wmaudit's pymunk backend (same physics, exact reset) and the rapier2d replica
(batched in Rust), on one thread and two.

    python benchmarks/pusht.py [--rollouts 300]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def queries(count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from wmaudit.world.pusht.pymunk_backend import PushTPymunk

    env = PushTPymunk()
    out = []
    for seed in range(count):
        state = env.sample_state(seed)
        out.append((state, env.candidates(state, seed, 1, 30)[0]))
    return out


def gym_pusht(work: list[tuple[np.ndarray, np.ndarray]]) -> float:
    import gymnasium as gym
    import gym_pusht  # noqa: F401  (registers the environment)

    env = gym.make("gym_pusht/PushT-v0", obs_type="state")
    start = time.perf_counter()
    for state, actions in work:
        env.reset(options={"reset_to_state": state})
        for action in actions:
            env.step(action)
    return len(work) / (time.perf_counter() - start)


def ours(work: list[tuple[np.ndarray, np.ndarray]]) -> float:
    from wmaudit.world.pusht.pymunk_backend import PushTPymunk

    env = PushTPymunk()
    start = time.perf_counter()
    for state, actions in work:
        env.execute(state, actions)
    return len(work) / (time.perf_counter() - start)


def _chunk(work: list[tuple[np.ndarray, np.ndarray]]) -> int:
    from wmaudit.world.pusht.pymunk_backend import PushTPymunk

    env = PushTPymunk()
    for state, actions in work:
        env.execute(state, actions)
    return len(work)


def ours_two_processes(work: list[tuple[np.ndarray, np.ndarray]]) -> float:
    import multiprocessing

    halves = [work[0::2], work[1::2]]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_chunk, [h[:2] for h in halves]))  # start-up outside the timing
        start = time.perf_counter()
        done = sum(pool.map(_chunk, halves))
    return done / (time.perf_counter() - start)


def rapier(work: list[tuple[np.ndarray, np.ndarray]], threads: int) -> float:
    """The replica's batched call in a subprocess with RAYON_NUM_THREADS set."""
    import json
    import os
    import subprocess
    import sys
    import tempfile

    states = np.stack([s for s, _ in work])
    actions = np.stack([a for _, a in work])[:, None]
    with tempfile.TemporaryDirectory() as tmp:
        np.save(f"{tmp}/s.npy", states)
        np.save(f"{tmp}/a.npy", actions)
        code = (
            "import json, time, numpy as np\n"
            "from wmaudit import _core\n"
            f"s, a = np.load('{tmp}/s.npy'), np.load('{tmp}/a.npy')\n"
            "_core.pusht_rapier_rollouts(s[:4], a[:4])\n"
            "t = time.perf_counter(); _core.pusht_rapier_rollouts(s, a)\n"
            "print(json.dumps(len(s) / (time.perf_counter() - t)))\n"
        )
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=300)
    args = parser.parse_args()
    work = queries(args.rollouts)
    reference = gym_pusht(work)
    single, double = ours(work), ours_two_processes(work)
    replica1, replica2 = rapier(work, 1), rapier(work, 2)
    print("| implementation | rollouts/s (horizon 30, from a reset) | × gym-pusht |")
    print("|---|---|---|")
    print(f"| gym-pusht 0.1.8 (reference) | {reference:.0f} | 1.0 |")
    print(f"| wmaudit pusht-pymunk, 1 process | {single:.0f} | {single / reference:.1f} |")
    print(f"| wmaudit pusht-pymunk, 2 processes | {double:.0f} | {double / reference:.1f} |")
    print(f"| wmaudit pusht-rapier replica, 1 thread | {replica1:.0f} | {replica1 / reference:.1f} |")
    print(f"| wmaudit pusht-rapier replica, 2 threads | {replica2:.0f} | {replica2 / reference:.1f} |")


if __name__ == "__main__":
    main()
