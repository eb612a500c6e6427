"""A count too large for memory is a Python MemoryError from the core, never an abort.

Each call runs in a child interpreter, so that an abort fails its test instead of killing pytest,
under an address-space limit, so that the outcome does not depend on the machine's overcommit
policy (a reservation of terabytes fails either way; nothing the calls need comes near it).
"""

import subprocess
import sys
import textwrap

import pytest

ADDRESS_SPACE = 64 * 2**30
REPS = 10**12

CALLS = {
    "bootstrap_clustered": (
        f"_core.bootstrap_clustered(np.zeros(5), {REPS}, 1, (0.025, 0.975), 0.05, 1, False)",
        f"reps: cannot reserve {8 * REPS} bytes for the replicates",
    ),
    "bootstrap_stratified": (
        f"_core.bootstrap_banks('stratified', [np.zeros(5), np.ones(3)], {REPS}, 1, (0.025, 0.975), 0.05, 1, False)",
        f"reps: cannot reserve {8 * REPS} bytes for the replicates",
    ),
    "bootstrap_crossed": (
        f"_core.bootstrap_banks('crossed', [np.zeros((2, 5))], {REPS}, 1, (0.025, 0.975), 0.05, 1, True)",
        f"reps: cannot reserve {8 * REPS} bytes for the replicates",
    ),
    "break_even": (
        f"_core.break_even('state-clustered', [np.zeros(5)], [np.ones(5)], {REPS}, 1, (0.025, 0.975))",
        f"reps: cannot reserve {8 * REPS} bytes for the break-even roots",
    ),
    "matched_count_benchmark": (
        f"_core.matched_count_benchmark([np.zeros(5)], [np.ones(5)], [2], 0.5, {REPS}, 1)",
        f"draws: cannot reserve {8 * REPS} bytes for the draw costs",
    ),
    "select_threshold": (
        f"_core.select_threshold(np.zeros(5, np.float32), np.zeros(5), np.ones(5), {REPS})",
        f"quantiles: cannot reserve {4 * (REPS + 2)} bytes for the candidate thresholds",
    ),
    "Generator.integers": (
        f"_core.Generator(1).integers(7, {REPS})",
        f"size: cannot reserve {8 * REPS} bytes for the draws",
    ),
    "Generator.choice, tail shuffle": (
        f"_core.Generator(1).choice({REPS}, {REPS // 2})",
        f"population: cannot reserve {8 * REPS} bytes for the shuffled population",
    ),
    "Generator.choice, Floyd": (
        f"_core.Generator(1).choice({REPS}, {REPS // 100})",
        f"size: cannot reserve {8 * REPS // 100} bytes for the sample",
    ),
}

CHILD = """\
import resource
import numpy as np
import wmaudit
from wmaudit import _core

_, hard = resource.getrlimit(resource.RLIMIT_AS)
soft = {limit} if hard == resource.RLIM_INFINITY else min({limit}, hard)
resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
try:
{body}
except MemoryError as err:
    print("MemoryError:", err)
"""


def run_child(body: str) -> subprocess.CompletedProcess[str]:
    source = CHILD.format(limit=ADDRESS_SPACE, body=textwrap.indent(textwrap.dedent(body), "    "))
    return subprocess.run([sys.executable, "-c", source], capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(sys.platform == "win32", reason="needs resource.setrlimit")
@pytest.mark.parametrize("call,message", CALLS.values(), ids=CALLS.keys())
def test_huge_counts_raise_memory_error(call, message):
    child = run_child(call)
    assert child.returncode == 0, f"the child died (status {child.returncode}): {child.stderr[-2000:]}"
    assert child.stdout.strip() == f"MemoryError: {message}", child.stderr[-2000:]


@pytest.mark.skipif(sys.platform == "win32", reason="needs resource.setrlimit")
def test_the_public_api_refuses_huge_reps_without_aborting():
    # The Python layer may refuse first (ValueError), the core otherwise (MemoryError).
    child = run_child("""
        try:
            wmaudit.bootstrap_clustered(np.zeros(5), reps=10**12, seed=1)
        except ValueError as err:
            print("ValueError:", err)
    """)
    assert child.returncode == 0, f"the child died (status {child.returncode}): {child.stderr[-2000:]}"
    assert child.stdout.startswith(("MemoryError: reps:", "ValueError: reps:")), child.stdout + child.stderr[-2000:]


@pytest.mark.skipif(sys.platform == "win32", reason="needs resource.setrlimit")
def test_ordinary_calls_still_run_under_the_limit():
    child = run_child("print(_core.bootstrap_clustered(np.arange(50.0), 2000, 1, (0.025, 0.975), 0.05, 1, False)['reps'])")
    assert child.returncode == 0 and child.stdout.strip() == "2000", child.stderr[-2000:]
