"""Time ``wmaudit plan`` on a finished development, with each pseudo-audit's bootstraps drawn on
shared resamples (what the plan does) against the same plan with every bootstrap drawn alone
(the reference: ``Analysis.bootstrap_together`` disabled), and check the two plans are identical.

    python benchmarks/plan.py PROTOCOL RUN_DIR [--sizes 50,800] [--pseudo-audits 50] [--reps R]

``RUN_DIR`` is a ``wmaudit develop`` of a protocol declaring ``planning_states`` (a simulator or a
table protocol). Prints wall seconds of each and the ratio reference / shared, best of
``--repeat`` runs each.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from wmaudit.analysis.compute import Analysis
from wmaudit.pipeline.plan import plan_simulator
from wmaudit.protocol import read_protocol_file
from wmaudit.table.plan import plan_table
from wmaudit.table_protocol import TableProtocol, parse_any


def timed(draw: Any, repeat: int) -> tuple[float, dict[str, Any]]:
    best, plan = float("inf"), {}
    for _ in range(repeat):
        started = time.perf_counter()
        plan = draw()
        best = min(best, time.perf_counter() - started)
    return best, plan


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("protocol", type=Path)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--sizes", help="audit sizes N per bank (default: the plan's grid)")
    parser.add_argument("--pseudo-audits", type=int, default=50)
    parser.add_argument("--reps", type=int, help="bootstrap replicates (default: the protocol's)")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args(argv)
    protocol = parse_any(read_protocol_file(args.protocol), args.protocol)
    plan = plan_table if isinstance(protocol, TableProtocol) else plan_simulator
    sizes = None if args.sizes is None else [int(n) for n in args.sizes.split(",")]

    def draw() -> dict[str, Any]:
        return plan(protocol, args.run_dir, sizes=sizes, pseudo_audits=args.pseudo_audits, reps=args.reps)  # type: ignore[arg-type]

    shared_s, shared = timed(draw, args.repeat)
    together = Analysis.bootstrap_together
    Analysis.bootstrap_together = lambda self, jobs: None  # type: ignore[method-assign,assignment]
    try:
        alone_s, alone = timed(draw, args.repeat)
    finally:
        Analysis.bootstrap_together = together  # type: ignore[method-assign]
    same = json.dumps(shared, sort_keys=True) == json.dumps(alone, sort_keys=True)
    print(f"plan of {shared['protocol']}: sizes {[s['states_per_bank'] for s in shared['sizes']]}, "
          f"{args.pseudo_audits} pseudo-audits each, {shared['reps']} reps")
    print(f"bootstraps drawn alone (reference): {alone_s:.1f} s")
    print(f"bootstraps on shared resamples:     {shared_s:.1f} s  (ratio {alone_s / shared_s:.2f}x)")
    print(f"identical plans: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
