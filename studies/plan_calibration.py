"""Is ``wmaudit plan`` calibrated? Predicted against realized pass rates, on development data alone.

    python studies/plan_calibration.py OUT_DIR [--sizes 25,50,100] [--audits 200]
    python studies/plan_calibration.py OUT_DIR --protocol P.toml --development-from RUN_DIR [--sizes ...] [--reps R]
        [--split contiguous|interleaved] [--draws conditional|predictive]

On the table example (:mod:`wmaudit.examples.llm_cascade`, its protocol with a larger planning
pool) it develops once — routers fitted and thresholds chosen on the example's usual fitting and
validation states — and splits the held-out planning states of each bank in two halves:

- the **planning half** is what ``wmaudit plan`` sees: for each size N it draws ``--audits``
  pseudo-audits of N states per bank from it, with replacement, and predicts each comparison's
  and gate's pass rate and the decision's;
- the **realized half** is cut into ``--audits`` *disjoint* audits of N fresh states per bank,
  each analysed exactly as a sealed audit would be (the declared scheme, replicates, family,
  gates), giving the realized pass rates.

With ``--protocol`` and ``--development-from`` it does the same on a simulator protocol's
finished development (``[shards] planning_states``; the planning rows ``wmaudit develop``
scored as the audit stage scores). A simulator development rarely holds ``--audits`` disjoint
audits of the larger sizes; the realized audits are then subsamples of the realized half without
replacement, which overlap, and the table says so (``realized_from``): their rate is that of an
audit drawn from that finite half, and its Wilson interval is narrower than it should be.
``--split interleaved`` gives the planner each bank's even pool positions and realizes the odd
ones (default: the first half plans, the second is realized), so a disagreement that one split
shows and the other does not is the two halves' own difference. ``--draws predictive`` plans
with ``wmaudit plan --draws predictive``.

Both rates carry 95% Wilson intervals; a row *agrees* when the two rates differ by less than
1.96 standard errors of their difference. The table (Markdown) goes to stdout and, with the
inputs, to ``OUT_DIR/calibration.json``. Deterministic: the tables are drawn from fixed seeds,
the plan's draws from the protocol's bootstrap seed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from wmaudit._files import write_text_atomically
from wmaudit.examples.llm_cascade import PROTOCOL, draw_table
from wmaudit.pipeline.audit_design import threshold_keys
from wmaudit.pipeline.plan import Pool, simulator_planning, with_reps
from wmaudit.protocol import load_protocol
from wmaudit.table.plan import planning_pool, pool_design, pseudo_audit_rows, size_summary, wilson
from wmaudit.table.run import run_table
from wmaudit.table_protocol import TableProtocol, load_any

FIT, VALIDATION = 400, 300  # per bank, as the example declares them


def _table_rows(size: dict[str, Any]) -> dict[str, dict[str, Any]]:
    rows = {"decision": size["decision"]} if size["decision"] is not None else {}
    rows |= {f"gate {name}": rate for name, rate in size["gates"].items()}
    rows |= {f"{name} upper < 0": c["upper_below_zero"] for name, c in size["comparisons"].items()}
    return rows


def _agrees(p: dict[str, Any], r: dict[str, Any], draws: int) -> bool:
    se = math.sqrt((p["rate"] * (1 - p["rate"]) + r["rate"] * (1 - r["rate"])) / draws)
    return abs(p["rate"] - r["rate"]) <= 1.96 * se if se > 0 else p["rate"] == r["rate"]


def realized_audits(realized: Pool, n: int, audits: int, seed: int) -> tuple[list[Pool], str]:
    """``audits`` audits of ``n`` fresh states per bank from the realized half: disjoint slices
    when the half holds them, else subsamples without replacement (audits overlap; said so)."""
    half = min(size for _, size in realized.banks)
    if audits * n <= half:
        return [realized.subset(slice(k * n, (k + 1) * n)) for k in range(audits)], "disjoint audits"
    rng = np.random.default_rng(np.random.SeedSequence([seed, n, 1]))
    return ([realized.subset(np.sort(rng.choice(half, size=n, replace=False))) for _ in range(audits)],
            f"subsamples of {half} states without replacement, overlapping")


def calibrate(protocol: Any, pool: Pool, design_for: Callable[[Pool], Any], sizes: list[int], audits: int,
              log: Callable[[str], None], how_drawn: str = "conditional",
              split: str = "contiguous") -> tuple[list[dict[str, Any]], int]:
    """Predicted (the plan on the planning half) against realized pass rates (audits of the other
    half) at each size; the per-bank half size."""
    half = min(size for _, size in pool.banks) // 2
    if split == "interleaved":  # even pool positions plan, odd ones are realized
        planning, realized = pool.subset(slice(0, 2 * half, 2)), pool.subset(slice(1, 2 * half, 2))
    else:
        planning, realized = pool.subset(slice(0, half)), pool.subset(slice(half, 2 * half))
    rows = []
    for n in sizes:
        draws = (pseudo_audit_rows(planning, n, np.random.default_rng(np.random.SeedSequence([protocol.bootstrap_seed, n, k])),
                                   how_drawn) for k in range(audits))
        predicted = size_summary(protocol, design_for(planning), n, draws)
        fresh, how = realized_audits(realized, n, audits, protocol.bootstrap_seed)
        outcomes = [size_summary(protocol, design_for(audit), n, [np.arange(audit.columns["bank"].size)])
                    for audit in fresh]
        realized_rates = {key: sum(o_rows[key]["passes"] for o_rows in map(_table_rows, outcomes))
                          for key in _table_rows(outcomes[0])}
        for key, p in _table_rows(predicted).items():
            passes = realized_rates[key]
            low, high = wilson(passes, audits)
            r = {"rate": passes / audits, "low": low, "high": high, "passes": passes}
            rows.append({"states_per_bank": n, "quantity": key, "predicted": p, "realized": r, "realized_from": how,
                         "agrees": _agrees(p, r, audits)})
        log(f"N = {n}: done ({how})")
    return rows, half


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| N per bank | Passes | Predicted (plan, planning half) | Realized (other half) | Agree |",
             "|---:|---|---:|---:|---|"]
    for row in rows:
        p, r = row["predicted"], row["realized"]
        lines.append(f"| {row['states_per_bank']} | {row['quantity']} | {p['rate']:.1%} [{p['low']:.1%}, {p['high']:.1%}] | "
                     f"{r['rate']:.1%} [{r['low']:.1%}, {r['high']:.1%}] | {'yes' if row['agrees'] else 'no'} |")
    return "\n".join(lines)


def _table_example(out: Path, sizes: list[int], audits: int) -> tuple[Any, Pool, Callable[[Pool], Any]]:
    """The table example developed with a planning pool of two halves of ``audits × max(N)``."""
    half = max(sizes) * audits  # the realized half must hold --audits disjoint audits of the largest N
    protocol_path = out / PROTOCOL.name
    protocol_path.write_text(PROTOCOL.read_text().replace("planning_states = 200", f"planning_states = {2 * half}"))
    draw_table("development", FIT + 2 * half + VALIDATION, 11).write_parquet(out / "development.parquet")
    run_table(protocol_path, out / "run", until="develop", quiet=True)
    protocol = load_any(protocol_path)
    assert isinstance(protocol, TableProtocol)
    thresholds = threshold_keys(json.loads((out / "run" / "develop" / "thresholds.json").read_text()))
    return protocol, planning_pool(protocol, out / "run"), lambda pool: pool_design(protocol, pool, thresholds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="directory for the study's tables, run and calibration.json")
    parser.add_argument("--sizes", default="25,50,100", help="audit sizes N per bank (comma-separated)")
    parser.add_argument("--audits", type=int, default=200, help="pseudo-audits and realized audits per size (>= 200)")
    parser.add_argument("--protocol", type=Path, help="a simulator protocol with [shards] planning_states (instead of "
                                                      "the table example); needs --development-from")
    parser.add_argument("--development-from", type=Path, help="its finished development (wmaudit develop)")
    parser.add_argument("--draws", choices=["conditional", "predictive"], default="conditional",
                        help="how the plan draws its pseudo-audits (as `wmaudit plan --draws`)")
    parser.add_argument("--split", choices=["contiguous", "interleaved"], default="contiguous",
                        help="planning half: the first half of each bank's pool (contiguous) or its even positions "
                             "(interleaved), the realized half the rest")
    parser.add_argument("--reps", type=int, help="bootstrap replicates of every pseudo-audit and realized audit "
                                                 "(default: the protocol's), as `wmaudit plan --reps`")
    args = parser.parse_args(argv)
    if (args.protocol is None) != (args.development_from is None):
        parser.error("--protocol and --development-from go together")
    sizes = [int(s) for s in args.sizes.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if args.protocol is None:
        protocol, pool, design_for = _table_example(args.out, sizes, args.audits)
    else:
        protocol = load_protocol(args.protocol)
        pool, design_for, _ = simulator_planning(protocol, args.development_from)
    protocol = with_reps(protocol, args.reps)
    rows, half = calibrate(protocol, pool, design_for, sizes, args.audits,
                           lambda line: print(f"{line} ({time.perf_counter() - started:.0f} s)", file=sys.stderr), args.draws,
                           args.split)
    table = markdown(rows)
    print(table)
    write_text_atomically(args.out / "calibration.json", json.dumps(
        {"protocol": protocol.id, "reps": protocol.reps, "draws": args.draws, "split": args.split, "audits": args.audits, "half_states_per_bank": half, "sizes": sizes, "rows": rows,
         "seconds": round(time.perf_counter() - started, 1)}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
