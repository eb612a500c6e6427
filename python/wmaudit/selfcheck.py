"""``wmaudit selfcheck``: every statistic of the core on a seeded synthetic paired audit (clearly
labelled as such), each checked against the plain NumPy reference, then written as a release and
re-audited with ``verify``."""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit._core import RNG_IDENTITY, __version__
from wmaudit.errors import ArgumentError
from wmaudit.release.verify import verify
from wmaudit.release.write import ComparisonSpec, GateSpec, PricedPolicy, write_release
from wmaudit.stats import (
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_stratified,
    mask_digest,
    matched_count_benchmark,
    replay_divergence,
    replay_thresholds,
    serialize_threshold,
)
from wmaudit.stats import reference as ref


def synthetic_audit(seed: int, states: int) -> dict[str, Any]:
    """A seeded stand-in for a released audit: paired cost differences D[r, i, t] for three
    checkpoint seeds and 39 tasks, six banks, router scores and per-row costs."""
    rng = np.random.default_rng(seed)
    state_shift = rng.normal(-0.002, 0.01, size=(1, states, 1))
    effects = state_shift + rng.normal(0.0, 0.02, size=(3, states, 39))
    banks = [rng.normal(-0.001 * b, 0.02, size=(3, states // 2, 9)) for b in range(6)]
    scores = rng.normal(0.0, 1.0, size=3 * states * 39).astype(np.float32)
    medium = [rng.gamma(2.0, 0.05, size=states * 39) for _ in range(3)]
    full = [m * rng.uniform(0.6, 1.1, size=m.size) + 0.002 for m in medium]
    return {"effects": effects, "banks": banks, "scores": scores, "medium": medium, "full": full}


def run_selfcheck(args: argparse.Namespace) -> dict[str, Any]:
    if args.release is not None and args.release.exists():
        raise ArgumentError(f"{args.release}: already exists; a release is written once")
    data = synthetic_audit(args.seed, args.states)
    checks: dict[str, bool] = {}
    report: dict[str, Any] = {"synthetic": True, "seed": args.seed, "states": args.states, "rng": RNG_IDENTITY}

    started = time.perf_counter()
    clustered = bootstrap_clustered(data["effects"], reps=args.reps, seed=args.seed, family_size=3)
    stratified = bootstrap_stratified(data["banks"], reps=args.reps // 4, seed=args.seed)
    crossed = bootstrap_crossed(data["banks"], reps=args.reps // 4, seed=args.seed)
    for name, result, want in (
        ("clustered", clustered, ref.clustered_replicates(data["effects"], args.reps, args.seed, chunk=500)),
        ("stratified", stratified, ref.stratified_replicates(data["banks"], args.reps // 4, args.seed)),
        ("crossed", crossed, ref.crossed_replicates(data["banks"], args.reps // 4, args.seed)),
    ):
        assert result.bootstrap_distribution is not None
        checks[name] = np.array_equal(result.bootstrap_distribution, want)

    threshold = serialize_threshold(np.quantile(data["scores"], 0.55))
    mask = replay_thresholds(data["scores"], threshold)
    checks["replay"] = np.array_equal(mask, ref.replay_thresholds(data["scores"], threshold))
    divergence = replay_divergence(data["scores"], threshold)

    rows = data["medium"][0].size
    counts = [int(mask[r * rows:(r + 1) * rows].sum()) for r in range(3)]
    candidate = float(np.mean([np.where(mask[r * rows:(r + 1) * rows], f, m).mean()
                               for r, (m, f) in enumerate(zip(data["medium"], data["full"]))]))
    matched = matched_count_benchmark(data["medium"], data["full"], counts, candidate, draws=args.draws, seed=args.seed)
    checks["matched_count"] = np.array_equal(
        matched.draw_costs, ref.matched_count_draws(data["medium"], data["full"], counts, args.draws, args.seed))

    report["release"] = selfcheck_release(args, data, threshold)
    checks["release_verified"] = report["release"]["ok"]
    report.update(
        clustered=clustered.to_dict(), stratified=stratified.to_dict(), crossed=crossed.to_dict(),
        threshold={"serialized": threshold, "escalations": int(mask.sum()), "rows": int(mask.size),
                   "mask_sha256": mask_digest(mask), **divergence.__dict__},
        matched_count={**matched.to_dict(), "counts": counts},
        identical_to_numpy_reference=checks, seconds=round(time.perf_counter() - started, 3),
    )
    return report


def selfcheck_release(args: argparse.Namespace, data: dict[str, Any], threshold: str) -> dict[str, Any]:
    """Write the synthetic audit as a release and verify it: its two costs are the capacities'
    regrets, priced with no latency (price 0), so each policy's cost is its regret."""

    keep = args.release is not None
    parent = None if keep else Path(tempfile.mkdtemp(prefix="wmaudit-selfcheck-"))
    target: Path = args.release if parent is None else parent / "release"
    try:
        medium = np.concatenate(data["medium"])
        paths: dict[str, Any] = {"default_ms": "no.latency", "escalated_ms": "no.latency"}
        manifest = write_release(
            target, banks=[("synthetic", args.states)], checkpoints=[0, 1, 2], tasks=39, price=0.0,
            columns={"regret_medium": medium, "regret_full": np.concatenate(data["full"]), "no.latency": np.zeros(medium.size),
                     "router.score": data["scores"]},
            policies=[PricedPolicy("fixed-medium", "medium", **paths), PricedPolicy("fixed-full", "full", **paths),
                      PricedPolicy("router", "threshold", score="router.score", threshold=[threshold] * 3, **paths)],
            comparisons=[ComparisonSpec("router-vs-full", "router", "fixed-full", "state-clustered",
                                        seed=args.seed, reps=args.reps, family_size=2),
                         ComparisonSpec("router-vs-medium", "router", "fixed-medium", "state-clustered",
                                        seed=args.seed + 1, reps=args.reps, family_size=2)],
            gates=[GateSpec("router-vs-full-upper", "router-vs-full", "upper_below"),
                   GateSpec("router-vs-medium-upper", "router-vs-medium", "upper_below")],
            study={"protocol": "wmaudit-demo (synthetic)"},
        )
        result = verify(manifest)
        failed = sum(not c.ok for c in result.checks)
        return {"manifest": str(manifest) if keep else None, "ok": result.ok,
                "checks": len(result.checks), "failed": failed}
    finally:
        if parent is not None:
            shutil.rmtree(parent, ignore_errors=True)


def print_selfcheck(report: dict[str, Any]) -> None:
    print(f"wmaudit {__version__} selfcheck: statistics core on a seeded synthetic audit "
          f"(seed {report['seed']}, {report['states']} states; not real study data)")
    print(f"{'scheme':<18}{'point':>12}{'low':>12}{'high':>12}{'upper':>12}  reps")
    for key in ("clustered", "stratified", "crossed"):
        r = report[key]
        print(f"{r['scheme']:<18}{r['point']:>12.6f}{r['low']:>12.6f}{r['high']:>12.6f}{r['upper']:>12.6f}  {r['reps']}"
              f"  (upper at {r['upper_level']:.5f})")
    t = report["threshold"]
    print(f"threshold {t['serialized']}: {t['escalations']}/{t['rows']} escalated, mask sha256 {t['mask_sha256'][:16]}…, "
          f"{t['equalities']} score=threshold ties, {t['flips']} float64 flips")
    m = report["matched_count"]
    print(f"matched-count random routing: expected cost {m['expected_cost']:.6f} vs candidate {m['candidate_cost']:.6f}, "
          f"plus-one tail fraction {m['tail_fraction']:.4f} over {m['draws']} draws")
    r = report["release"]
    where = f" at {r['manifest']}" if r["manifest"] else " (in a temporary directory; keep it with --release DIR)"
    print(f"release written{where} and verified: {r['checks'] - r['failed']} checks passed, {r['failed']} failed")
    same = report["identical_to_numpy_reference"]
    print("identical to the NumPy reference: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in same.items()
                                                           if k != "release_verified"))
    print(f"done in {report['seconds']} s")
