"""Logged outcomes of a weak/strong language-model cascade, as a user's pipeline would log them.

This is the table path's example (``docs/bring-your-own.md``): no simulator, no predictor of
wmaudit's — only rows. Each row is one query (a *state*; here ``tasks = 1``) of one domain (a
*bank*: ``qa`` or ``code``) with what the user's pipeline measured:

- ``loss_medium`` / ``loss_full``: ``1 − answer score`` of the weak and the strong model;
- ``medium_ms`` / ``full_ms``: each model's measured latency for the query;
- ``prompt_tokens`` and ``difficulty_hint``: inputs known before either model runs (the
  ``difficulty`` router is fitted on them here);
- ``self_check``: the weak model's own doubt about its answer, known only after it ran, and
  ``self_check_ms``, what that check cost (the ``self-check`` router uses them as the user's
  score: higher means escalating is more worth it).

The numbers are synthetic but not arbitrary: a hidden difficulty drives both models' losses (the
strong model fails later and less), longer prompts cost more for both, and the hints are noisy
readings of the difficulty. ``write_study(DIR)`` writes ``llm-cascade.toml`` (this directory's
protocol, copied), ``development.parquet`` and ``audit.parquet`` into ``DIR``::

    python -m wmaudit.examples.llm_cascade my-study            # both tables
    python -m wmaudit.examples.llm_cascade my-study --only development
    wmaudit run my-study/llm-cascade.toml --out runs/llm        # stops after the seal until audit.parquet exists
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import polars as pl

from wmaudit._files import write_atomically

PROTOCOL = Path(__file__).with_name("llm-cascade.toml")
#: Queries per domain in each table, and the seeds that draw them (disjoint query ids).
DEVELOPMENT_STATES, AUDIT_STATES = 900, 600
SEEDS = {"development": 11, "audit": 12}
DOMAINS = {"qa": 0.0, "code": 0.6}  # the code domain is harder on average


def draw_table(part: str, states: int, seed: int) -> pl.DataFrame:
    """One table of logged outcomes: ``states`` queries per domain."""
    rng = np.random.default_rng(seed)
    frames = []
    for domain, shift in DOMAINS.items():
        difficulty = rng.normal(shift, 1.0, states)
        tokens = np.round(np.exp(rng.normal(5.5 + 0.3 * shift, 0.6, states))).astype(np.int64)
        weak = 1 / (1 + np.exp(-(1.6 * difficulty - 0.2)))
        strong = 1 / (1 + np.exp(-(1.6 * difficulty - 1.6)))
        frames.append(pl.DataFrame({
            "bank": [domain] * states,
            "state": [f"{part[:3]}-{domain}-{i:05d}" for i in range(states)],
            "task": np.zeros(states, dtype=np.int64),
            "checkpoint": np.zeros(states, dtype=np.int64),
            "loss_medium": np.clip(weak + rng.normal(0, 0.18, states), 0.0, 1.0),
            "loss_full": np.clip(strong + rng.normal(0, 0.18, states), 0.0, 1.0),
            "medium_ms": 60 + 0.08 * tokens + rng.gamma(4.0, 5.0, states),
            "full_ms": 420 + 0.9 * tokens + rng.gamma(4.0, 40.0, states),
            "prompt_tokens": tokens,
            "difficulty_hint": difficulty + rng.normal(0, 0.9, states),
            "self_check": weak - strong + rng.normal(0, 0.25, states),
            "self_check_ms": 8 + 0.01 * tokens + rng.gamma(2.0, 1.0, states),
        }))
    return pl.concat(frames)


def _write_parquet(frame: pl.DataFrame, path: Path) -> None:
    write_atomically(path, lambda staging: frame.write_parquet(staging))


def write_study(directory: str | Path, only: str | None = None) -> Path:
    """Write the protocol and the tables (``only``: ``"development"`` or ``"audit"``) into
    ``directory``; returns the protocol's path there."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    protocol = out / PROTOCOL.name
    shutil.copyfile(PROTOCOL, protocol)
    sizes = {"development": DEVELOPMENT_STATES, "audit": AUDIT_STATES}
    for part in (only,) if only else ("development", "audit"):
        _write_parquet(draw_table(part, sizes[part], SEEDS[part]), out / f"{part}.parquet")
    return protocol


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wmaudit.examples.llm_cascade", description=__doc__.split("\n\n")[0])
    parser.add_argument("directory", type=Path, help="where the protocol and tables are written")
    parser.add_argument("--only", choices=("development", "audit"), help="write one table only")
    args = parser.parse_args(argv)
    protocol = write_study(args.directory, args.only)
    print(f"wrote {protocol} and {'the ' + args.only + ' table' if args.only else 'both tables'}; "
          f"run: wmaudit run {protocol} --out RUN_DIR")
    return 0


if __name__ == "__main__":
    sys.exit(main())
