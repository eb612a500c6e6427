"""Does the Romano–Wolf stepdown keep the family-wise error, and what does it gain over Bonferroni?

    python studies/stepdown_null.py [--sims 1000] [--states 200,800] [--reps 2000] [--rho 0,0.5,0.9]
                                    [--configurations null,partial,"all false"] [--out DIR]

Simulated audits of one bank: ``m = 5`` comparisons (as V106's primary family), each a per-state
effect ``D_j(i) = theta_j + sigma (rho Z_0(i) + sqrt(1 − rho²) Z_j(i))`` with a shared factor
``Z_0`` (five comparisons of one candidate against five references share the candidate's noise),
each tested ``H_j: theta_j >= 0`` by its one-sided upper bound at ``alpha = 0.05``. Every study
bootstraps the five comparisons state-clustered with one seed (the same resamples, as an audit
does; ``wmaudit.bootstrap_clustered``) and applies both corrections to the same replicates:
Bonferroni's ``1 − alpha/m`` quantile and ``wmaudit.romano_wolf_stepdown``.

Configurations (``delta`` is the effect Bonferroni detects half the time, ``sigma/sqrt(n) · z_{1 − alpha/m}``):

- **null**: every ``theta_j = 0``; the family-wise error is the share of studies rejecting any;
- **partial**: two false hypotheses at ``−delta``, three true at 0; FWER over the true ones;
- **all false**: every ``theta_j = −delta``; power.

For rho in {0, 0.5, 0.9}. Rates carry 95% Wilson intervals. Deterministic in ``--seed``. The
Markdown table goes to stdout and, with the inputs, to ``OUT/stepdown_null.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np

import wmaudit
from wmaudit._files import write_text_atomically
from wmaudit.pipeline.plan import wilson

MEMBERS, ALPHA, SIGMA = 5, 0.05, 1.0
CONFIGURATIONS = ("null", "partial", "all false")
RHOS = (0.0, 0.5, 0.9)


def _thetas(configuration: str, delta: float) -> np.ndarray:
    false = {"null": 0, "partial": 2, "all false": MEMBERS}[configuration]
    return np.array([-delta] * false + [0.0] * (MEMBERS - false))


def one_study(rng: np.random.Generator, thetas: np.ndarray, rho: float, states: int, reps: int,
              seed: int) -> dict[str, np.ndarray]:
    """Both corrections' rejections (one per comparison) on one simulated audit."""
    shared = rng.normal(size=states)
    effects = [theta + SIGMA * (rho * shared + math.sqrt(1 - rho**2) * rng.normal(size=states)) for theta in thetas]
    replicates = np.stack([np.asarray(wmaudit.bootstrap_clustered(e, reps=reps, seed=seed, keep_replicates=True)
                                      .bootstrap_distribution) for e in effects])
    bonferroni = np.quantile(replicates, 1 - ALPHA / MEMBERS, axis=1) < 0
    stepdown = np.array(wmaudit.romano_wolf_stepdown(replicates, [0.0] * MEMBERS, ALPHA).rejected)
    return {"bonferroni": bonferroni, "romano-wolf": stepdown}


def _rate(count: int, trials: int) -> dict[str, Any]:
    low, high = wilson(count, trials)
    return {"rate": count / trials, "low": low, "high": high, "count": count, "trials": trials}


def _rates(rejections: list[np.ndarray], thetas: np.ndarray) -> dict[str, Any]:
    r = np.stack(rejections)
    true, false = thetas >= 0, thetas < 0
    sims = len(r)
    out: dict[str, Any] = {}
    if true.any():
        out["fwer"] = _rate(int(r[:, true].any(axis=1).sum()), sims)
    if false.any():
        out["power_each"] = _rate(int(r[:, false].sum()), sims * int(false.sum()))
        out["power_any"] = _rate(int(r[:, false].any(axis=1).sum()), sims)
        out["power_all"] = _rate(int(r[:, false].all(axis=1).sum()), sims)
    return out


def study(sims: int, sizes: list[int], reps: int, seed: int, progress: Any = None, rhos: tuple[float, ...] = RHOS,
          configurations: tuple[str, ...] = CONFIGURATIONS) -> list[dict[str, Any]]:
    rows = []
    z = NormalDist().inv_cdf(1 - ALPHA / MEMBERS)
    for states in sizes:
        delta = SIGMA / math.sqrt(states) * z
        for rho in rhos:
            for configuration in configurations:
                thetas = _thetas(configuration, delta)
                rng = np.random.default_rng([seed, states, int(rho * 10), CONFIGURATIONS.index(configuration)])
                found: dict[str, list[np.ndarray]] = {"bonferroni": [], "romano-wolf": []}
                for k in range(sims):
                    for name, rejected in one_study(rng, thetas, rho, states, reps, seed + k).items():
                        found[name].append(rejected)
                rows.append({"states": states, "rho": rho, "configuration": configuration, "delta": delta,
                             **{name: _rates(found[name], thetas) for name in found}})
                if progress:
                    progress(rows[-1])
    return rows


def _cell(rate: dict[str, Any] | None) -> str:
    if rate is None:
        return "–"
    return f"{rate['rate']:.3f} [{rate['low']:.3f}, {rate['high']:.3f}]"


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| states | ρ | configuration | FWER Bonferroni | FWER Romano–Wolf | power per false H, Bonferroni "
            "| power per false H, Romano–Wolf | all false rejected, Bonferroni | all false rejected, Romano–Wolf |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        b, s = r["bonferroni"], r["romano-wolf"]
        lines.append(f"| {r['states']} | {r['rho']:g} | {r['configuration']} | {_cell(b.get('fwer'))} | "
                     f"{_cell(s.get('fwer'))} | {_cell(b.get('power_each'))} | {_cell(s.get('power_each'))} | "
                     f"{_cell(b.get('power_all'))} | {_cell(s.get('power_all'))} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sims", type=int, default=1000, help="simulated audits per configuration")
    parser.add_argument("--states", default="200,800", help="states per audit (comma-separated)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap replicates per comparison")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--rho", default=",".join(f"{r:g}" for r in RHOS), help="shared-factor loadings (comma-separated)")
    parser.add_argument("--configurations", default=",".join(CONFIGURATIONS),
                        help=f"some of {', '.join(CONFIGURATIONS)} (comma-separated)")
    parser.add_argument("--out", type=Path, help="directory for stepdown_null.json")
    args = parser.parse_args(argv)
    if args.sims < 1 or args.reps < 1:
        parser.error("--sims and --reps must be at least 1")
    sizes = [int(s) for s in args.states.split(",")]
    rhos = tuple(float(r) for r in args.rho.split(","))
    configurations = tuple(c.strip() for c in args.configurations.split(","))
    if not set(configurations) <= set(CONFIGURATIONS) or not all(0 <= r < 1 for r in rhos):
        parser.error(f"--configurations takes {', '.join(CONFIGURATIONS)}; --rho values in [0, 1)")
    start = time.monotonic()

    def progress(row: dict[str, Any]) -> None:
        print(f"[{time.monotonic() - start:7.1f}s] {row['states']} states, rho {row['rho']:g}, {row['configuration']}",
              file=sys.stderr, flush=True)

    rows = study(args.sims, sizes, args.reps, args.seed, progress, rhos, configurations)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        record = {"sims": args.sims, "states": sizes, "reps": args.reps, "seed": args.seed, "members": MEMBERS, "rho": rhos,
                  "alpha": ALPHA, "rows": rows, "seconds": time.monotonic() - start}
        write_text_atomically(args.out / "stepdown_null.json", json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
