"""Is ``wmaudit plan`` calibrated? Predicted against realized pass rates, on development data alone.

    python studies/plan_calibration.py OUT_DIR [--sizes 25,50,100] [--audits 200]

On the table example (:mod:`wmaudit.examples.llm_cascade`, its protocol with a larger planning
pool) it develops once — routers fitted and thresholds chosen on the example's usual fitting and
validation states — and splits the held-out planning states of each bank in two halves:

- the **planning half** is what ``wmaudit plan`` sees: for each size N it draws ``--audits``
  pseudo-audits of N states per bank from it, with replacement, and predicts each comparison's
  and gate's pass rate and the decision's;
- the **realized half** is cut into ``--audits`` *disjoint* audits of N fresh states per bank,
  each analysed exactly as a sealed audit would be (the declared scheme, replicates, family,
  gates), giving the realized pass rates.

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
from typing import Any

import numpy as np

from wmaudit.examples.llm_cascade import PROTOCOL, draw_table
from wmaudit.pipeline.audit_design import threshold_keys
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="directory for the study's tables, run and calibration.json")
    parser.add_argument("--sizes", default="25,50,100", help="audit sizes N per bank (comma-separated)")
    parser.add_argument("--audits", type=int, default=200, help="pseudo-audits and realized audits per size (>= 200)")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    half = max(sizes) * args.audits  # the realized half must hold --audits disjoint audits of the largest N
    args.out.mkdir(parents=True, exist_ok=True)
    protocol_path = args.out / PROTOCOL.name
    protocol_path.write_text(PROTOCOL.read_text().replace("planning_states = 200", f"planning_states = {2 * half}"))
    draw_table("development", FIT + 2 * half + VALIDATION, 11).write_parquet(args.out / "development.parquet")
    started = time.perf_counter()
    run_table(protocol_path, args.out / "run", until="develop", quiet=True)
    protocol = load_any(protocol_path)
    assert isinstance(protocol, TableProtocol)
    pool = planning_pool(protocol, args.out / "run")
    planning, realized = pool.subset(slice(0, half)), pool.subset(slice(half, 2 * half))
    thresholds = threshold_keys(json.loads((args.out / "run" / "develop" / "thresholds.json").read_text()))
    results = []
    for n in sizes:
        draws = (pseudo_audit_rows(planning, n, np.random.default_rng(np.random.SeedSequence([protocol.bootstrap_seed, n, k])))
                 for k in range(args.audits))
        predicted = size_summary(protocol, pool_design(protocol, planning, thresholds), n, draws)
        disjoint = (realized.subset(slice(k * n, (k + 1) * n)) for k in range(args.audits))
        outcomes = [size_summary(protocol, pool_design(protocol, audit, thresholds), n, [np.arange(audit.columns["bank"].size)])
                    for audit in disjoint]
        realized_rates = {key: sum(o_rows[key]["passes"] for o_rows in map(_table_rows, outcomes))
                          for key in _table_rows(outcomes[0])}
        for key, p in _table_rows(predicted).items():
            passes = realized_rates[key]
            low, high = wilson(passes, args.audits)
            r = {"rate": passes / args.audits, "low": low, "high": high, "passes": passes}
            results.append({"states_per_bank": n, "quantity": key, "predicted": p, "realized": r,
                            "agrees": _agrees(p, r, args.audits)})
        print(f"N = {n}: done ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    lines = ["| N per bank | Passes | Predicted (plan, planning half) | Realized (disjoint audits) | Agree |",
             "|---:|---|---:|---:|---|"]
    for row in results:
        p, r = row["predicted"], row["realized"]
        lines.append(f"| {row['states_per_bank']} | {row['quantity']} | {p['rate']:.1%} [{p['low']:.1%}, {p['high']:.1%}] | "
                     f"{r['rate']:.1%} [{r['low']:.1%}, {r['high']:.1%}] | {'yes' if row['agrees'] else 'no'} |")
    table = "\n".join(lines)
    print(table)
    (args.out / "calibration.json").write_text(json.dumps(
        {"protocol": protocol.id, "audits": args.audits, "half_states_per_bank": half, "sizes": sizes, "rows": results,
         "seconds": round(time.perf_counter() - started, 1)}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
