"""Time wmaudit's statistics core against the NumPy reference it reproduces (and scipy where it
can express the scheme), check identical output, and check identical bits across thread counts.

    python benchmarks/bootstrap.py            # the sizes of the core issue
    python benchmarks/bootstrap.py --quick    # small sizes, seconds

Reference: ``wmaudit.stats.reference`` (plain NumPy; the clustered reference is chunked over
replicates so memory stays bounded). Ratios are reference time / wmaudit time, best of
``--repeat`` runs each. wmaudit runs with rayon's default thread count here, and again in
subprocesses with ``RAYON_NUM_THREADS=1`` and ``2`` to compare bits.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import wmaudit
from wmaudit.stats import reference as ref

FULL = {
    "clustered": dict(seeds=3, states=1600, tasks=39, reps=20_000),
    "stratified": dict(banks=6, seeds=3, states=2000, tasks=9, reps=10_000),
    "crossed": dict(banks=6, seeds=3, states=2000, tasks=9, reps=10_000),
    # Escalation rates of the protocol's operating points (47%, 42%, 18%).
    "matched": dict(seeds=3, rows=62_400, rates=(0.472, 0.420, 0.178), draws=5_000),
}
QUICK = {
    "clustered": dict(seeds=3, states=400, tasks=39, reps=2_000),
    "stratified": dict(banks=6, seeds=3, states=500, tasks=9, reps=1_000),
    "crossed": dict(banks=6, seeds=3, states=500, tasks=9, reps=1_000),
    "matched": dict(seeds=3, rows=15_600, rates=(0.472, 0.420, 0.178), draws=300),
}


def make_inputs(scheme: str, p: dict[str, Any]) -> Any:
    rng = np.random.default_rng(20261214)
    if scheme == "clustered":
        return rng.standard_normal((p["seeds"], p["states"], p["tasks"]))
    if scheme in ("stratified", "crossed"):
        return [rng.standard_normal((p["seeds"], p["states"], p["tasks"])) * 0.1 + 0.01 * b for b in range(p["banks"])]
    medium = [rng.gamma(2.0, 0.05, p["rows"]) for _ in range(p["seeds"])]
    full = [m * rng.uniform(0.6, 1.1, p["rows"]) + 0.002 for m in medium]
    counts = [int(round(rate * p["rows"])) for rate in p["rates"]]
    return medium, full, counts


def run_wmaudit(scheme: str, p: dict[str, Any], data: Any) -> np.ndarray:
    if scheme == "clustered":
        return wmaudit.bootstrap_clustered(data, reps=p["reps"], seed=7).bootstrap_distribution
    if scheme == "stratified":
        return wmaudit.bootstrap_stratified(data, reps=p["reps"], seed=7).bootstrap_distribution
    if scheme == "crossed":
        return wmaudit.bootstrap_crossed(data, reps=p["reps"], seed=7).bootstrap_distribution
    medium, full, counts = data
    return wmaudit.matched_count_benchmark(medium, full, counts, 0.0, draws=p["draws"], seed=7).draw_costs


def run_reference(scheme: str, p: dict[str, Any], data: Any) -> np.ndarray:
    if scheme == "clustered":
        return ref.clustered_replicates(data, p["reps"], 7, chunk=500)
    if scheme == "stratified":
        return ref.stratified_replicates(data, p["reps"], 7)
    if scheme == "crossed":
        return ref.crossed_replicates(data, p["reps"], 7)
    medium, full, counts = data
    return ref.matched_count_draws(medium, full, counts, p["draws"], 7)


def run_scipy(scheme: str, p: dict[str, Any], data: Any) -> np.ndarray | None:
    """scipy.stats.bootstrap resamples one flat sample: it expresses only the clustered scheme."""
    if scheme != "clustered":
        return None
    from scipy import stats

    state = ref.state_effects(data)
    res = stats.bootstrap(
        (state,), np.mean, n_resamples=p["reps"], batch=500, vectorized=True, method="percentile",
        rng=np.random.default_rng(7),
    )
    return res.bootstrap_distribution


def best_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Best of ``repeat`` timed runs after one untimed warm-up run (thread start-up, caches)."""
    fn()
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def worker(scheme: str, sizes: dict[str, dict[str, Any]], repeat: int) -> None:
    p = sizes[scheme]
    data = make_inputs(scheme, p)
    seconds, out = best_time(lambda: run_wmaudit(scheme, p, data), repeat)
    print(json.dumps({"seconds": seconds, "digest": digest(out)}))


def in_subprocess(scheme: str, threads: int, quick: bool, repeat: int) -> dict[str, Any]:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = [sys.executable, __file__, "--worker", scheme, "--repeat", str(repeat)] + (["--quick"] if quick else [])
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def describe(scheme: str, p: dict[str, Any]) -> str:
    if scheme == "clustered":
        return f"{p['seeds']} seeds × {p['states']} states × {p['tasks']} tasks, {p['reps']} reps"
    if scheme in ("stratified", "crossed"):
        return f"{p['banks']} banks × {p['states']} states × {p['seeds']} seeds × {p['tasks']} tasks, {p['reps']} reps"
    return f"{p['seeds']} seeds × {p['rows']} rows, {p['draws']} draws, rates {p['rates']}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes for a smoke run")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs per timing")
    parser.add_argument("--only", choices=list(FULL), action="append", help="run only these schemes")
    parser.add_argument("--worker", choices=list(FULL), help=argparse.SUPPRESS)
    args = parser.parse_args()
    sizes = QUICK if args.quick else FULL
    if args.worker:
        worker(args.worker, sizes, args.repeat)
        return

    print(f"wmaudit {wmaudit.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs ({platform.processor() or platform.machine()})")
    print()
    print("| scheme | size | NumPy reference (s) | scipy (s) | wmaudit (s) | wmaudit 1 thread (s) | × NumPy | × scipy | identical to reference | 1 vs 2 threads |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    all_ok = True
    for scheme in args.only or list(sizes):
        p = sizes[scheme]
        data = make_inputs(scheme, p)
        t_ours, ours = best_time(lambda: run_wmaudit(scheme, p, data), args.repeat)
        t_ref, want = best_time(lambda: run_reference(scheme, p, data), args.repeat)
        identical = bool(np.array_equal(ours.view(np.uint64), want.view(np.uint64)))
        scipy_cell, scipy_ratio = "n/a", "n/a"
        try:
            t_scipy, theirs = best_time(lambda: run_scipy(scheme, p, data), args.repeat)
            if theirs is not None:
                scipy_cell = f"{t_scipy:.3f}"
                scipy_ratio = f"{t_scipy / t_ours:.1f}"
                identical = identical and bool(np.array_equal(theirs, ours))
        except ImportError:
            scipy_cell = "not installed"
        one, two = in_subprocess(scheme, 1, args.quick, args.repeat), in_subprocess(scheme, 2, args.quick, args.repeat)
        threads_same = one["digest"] == two["digest"] == digest(ours)
        all_ok = all_ok and identical and threads_same
        print(f"| {scheme} | {describe(scheme, p)} | {t_ref:.3f} | {scipy_cell} | {t_ours:.3f} | {one['seconds']:.3f} | "
              f"{t_ref / t_ours:.1f} | {scipy_ratio} | {'yes' if identical else 'NO'} | {'identical' if threads_same else 'DIFFER'} |",
              flush=True)
    if not all_ok:
        sys.exit("benchmark: outputs differ (see table)")


if __name__ == "__main__":
    main()
