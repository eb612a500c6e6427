"""Command line: ``wmaudit demo``, ``run``, ``develop``, ``verify``, ``bank``, ``selfcheck`` and friends.

``demo`` runs the shipped ``pusht-demo`` protocol end to end and verifies its release; ``run``
does the same for any protocol file; ``selfcheck`` runs every statistic of the core on a seeded
synthetic paired audit and checks each against the NumPy reference; ``bootstrap`` re-runs a
bootstrap on arrays a study released.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit._core import __version__
from wmaudit._files import write_text_atomically
from wmaudit.pipeline import STAGES
from wmaudit.stats.bootstrap import SHORT_NAMES, bootstrap


def write_json_atomically(path: Path, payload: dict[str, Any]) -> None:
    write_text_atomically(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")


def load_banks(path: Path) -> list[np.ndarray]:
    """A ``.npy`` holds one array; an ``.npz`` holds one array per bank (in name order)."""
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    try:
        loaded = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable .npy/.npz array file ({err})") from None
    if isinstance(loaded, np.ndarray):
        return [loaded]
    with loaded:
        if not loaded.files:
            raise ValueError(f"{path}: the archive holds no arrays")
        return [loaded[name] for name in sorted(loaded.files)]


def run_bootstrap(args: argparse.Namespace) -> dict[str, Any]:
    banks = load_banks(args.path)
    try:
        if args.scheme == "clustered" and len(banks) != 1:
            raise ValueError(f"holds {len(banks)} arrays; the clustered scheme takes one")
        result = bootstrap(SHORT_NAMES[args.scheme], banks, reps=args.reps, seed=args.seed, alpha=args.alpha,
                           family_size=args.family_size)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{args.path}: {err}") from None
    return {"input": str(args.path), **result.to_dict()}


def run_verify(args: argparse.Namespace) -> int:
    """Exit 0 when every check passes, 1 when any fails, 2 when the input is unusable."""
    from wmaudit.release import ManifestError, verify

    try:
        report = verify(args.manifest)
    except ManifestError as err:
        print(f"wmaudit: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        for check in report.checks:
            print(check.line())
        failed = sum(not c.ok for c in report.checks)
        print(f"{len(report.checks) - failed} passed, {failed} failed")
    return 0 if report.ok else 1


def run_bank(args: argparse.Namespace) -> int:
    import functools

    from wmaudit.banks import BankConfig, BankError, EnvFactory, generate_bank
    from wmaudit.envs.kinematic import KinematicPush

    factory: EnvFactory = KinematicPush
    horizon = args.horizon or 30
    if args.environment == "pybullet":
        try:
            from wmaudit.envs.pybullet_push import REGIMES, PyBulletPush
        except ImportError:
            print("wmaudit: error: the pybullet environment needs the extra: pip install 'wmaudit[pybullet]'", file=sys.stderr)
            return 2
        if args.regime not in REGIMES:
            print(f"wmaudit: error: --regime: {args.regime!r} is not one of {', '.join(REGIMES)}", file=sys.stderr)
            return 2
        factory = functools.partial(PyBulletPush, regime=args.regime)
        horizon = args.horizon or REGIMES[args.regime].horizon
    if args.environment == "pusht" and args.backend == "rapier":
        from wmaudit.envs.pusht_rapier import PushTRapier

        factory = PushTRapier
    elif args.environment == "pusht":
        try:
            from wmaudit.envs.pusht_pymunk import PushTPymunk
        except ImportError:
            print("wmaudit: error: the pymunk PushT backend needs the extra: pip install 'wmaudit[pusht]'", file=sys.stderr)
            return 2
        factory = PushTPymunk
    for name, value in (("states", args.states), ("shards", args.shards), ("candidates", args.candidates),
                        ("horizon", horizon), ("workers", args.workers)):
        if value < 1:
            print(f"wmaudit: error: --{name}: must be at least 1", file=sys.stderr)
            return 2
    config = BankConfig(f"cli-{args.environment}", args.seed, args.states, args.candidates, horizon)
    started = time.perf_counter()
    try:
        manifests = generate_bank(factory, config, args.out, range(args.shards), workers=args.workers, executor=args.executor)
    except (BankError, OSError) as err:
        print(f"wmaudit: error: {err}", file=sys.stderr)
        return 1
    checked = sum(m["duplicate_replay"]["checked"] for m in manifests)
    resets = sorted({m["bank"]["reset"] for m in manifests})
    print(f"{len(manifests)} shards in {args.out}: {sum(m['rows'] for m in manifests)} states, "
          f"{checked} duplicate replays bit-identical, reset: {'; '.join(resets)} "
          f"({time.perf_counter() - started:.1f} s)")
    return 0


def run_fidelity(args: argparse.Namespace) -> int:
    try:
        from wmaudit.envs.fidelity import compare_pusht_backends
    except ImportError:
        print("wmaudit: error: the fidelity check needs the pymunk backend: pip install 'wmaudit[pusht]'", file=sys.stderr)
        return 2
    if args.queries < 1:
        print("wmaudit: error: --queries: must be at least 1", file=sys.stderr)
        return 2
    print(compare_pusht_backends(args.queries, args.seed).table())
    return 0


def run_protocol_check(args: argparse.Namespace) -> int:
    from wmaudit.protocol import ProtocolError, load_protocol

    status = 0
    for path in args.files:
        try:
            print(f"ok  {load_protocol(path).summary()}")
        except ProtocolError as err:
            print(f"wmaudit: error: {err}", file=sys.stderr)
            status = 2
    return status


def run_protocol(args: argparse.Namespace) -> int:
    """``run``, ``develop`` and ``demo``: a declared protocol through its stages."""
    from wmaudit.pipeline.run import RunError, run
    from wmaudit.protocol import ProtocolError
    from wmaudit.seal import SealError

    started = time.perf_counter()
    if args.command == "demo":
        protocol, until = Path(__file__).parent / "protocols" / "pusht-demo.toml", "release"
        weights, development, workers = None, None, 1
    else:
        protocol, until = args.protocol, "develop" if args.command == "develop" else args.until
        weights, workers = args.encoder_weights, args.workers
        development = getattr(args, "development_from", None)
    try:
        out = run(protocol, args.out, encoder_weights=str(weights) if weights else None, device=args.device, workers=workers,
                  development_from=str(development) if development else None, until=until)
    except ModuleNotFoundError as err:
        if err.name is None or err.name.split(".")[0] == "wmaudit":
            raise
        print(f"wmaudit: error: {err.name} is not installed; the full pipeline needs the extra: "
              "pip install 'wmaudit[models]'", file=sys.stderr)
        return 2
    except (ProtocolError, SealError, RunError, ValueError, OSError) as err:
        print(f"wmaudit: error: {err}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - started
    if until != "release":
        print(f"wmaudit: {args.command} finished in {elapsed:.0f} s: {out}")
        return 0
    from wmaudit.release.verify import verify

    report = verify(out / "release" / "manifest.json")
    failed = [c for c in report.checks if not c.ok]
    print(f"wmaudit: {protocol.name if isinstance(protocol, Path) else protocol} finished in {elapsed:.0f} s")
    print(f"  report:    {out / 'report' / 'report.md'}")
    print(f"  figures:   {out / 'report' / 'figures'}")
    print(f"  results:   {out / 'infer' / 'results.json'}")
    print(f"  manifest:  {out / 'release' / 'manifest.json'}")
    print(f"  verify:    {len(report.checks) - len(failed)} of {len(report.checks)} checks pass"
          f" (wmaudit verify {out / 'release' / 'manifest.json'})")
    return 0 if not failed else 1


def run_selfcheck(args: argparse.Namespace) -> int:
    from wmaudit.selfcheck import print_selfcheck
    from wmaudit.selfcheck import run_selfcheck as selfcheck

    try:
        report = selfcheck(args)
        print_selfcheck(report)
        if not all(report["identical_to_numpy_reference"].values()):
            print("wmaudit: error: a self-check failed (see above)", file=sys.stderr)
            return 1
        if args.out:
            write_json_atomically(args.out, report)
    except (ValueError, TypeError, OSError) as err:
        print(f"wmaudit: error: {err}", file=sys.stderr)
        return 2
    return 0


def run_bootstrap_command(args: argparse.Namespace) -> int:
    try:
        report = run_bootstrap(args)
        if args.out:
            write_json_atomically(args.out, report)
        else:
            print(json.dumps(report, indent=2, sort_keys=True))
    except (ValueError, TypeError, OSError) as err:
        print(f"wmaudit: error: {err}", file=sys.stderr)
        return 2
    return 0


def _add_pipeline_commands(commands: Any) -> None:
    demo = commands.add_parser("demo", help="run audit/pusht-demo.toml end to end, then verify its own release")
    demo.add_argument("--out", type=Path, default=Path("wmaudit-demo"), help="run directory (default: ./wmaudit-demo)")
    demo.add_argument("--device", help="torch device for encoder and predictors (default: cuda if available, else cpu)")

    run = commands.add_parser("run", help="run a declared protocol: develop, seal, audit, infer, report, release")
    run.add_argument("protocol", type=Path, help="protocol file (audit/*.toml)")
    run.add_argument("--out", type=Path, required=True, help="run directory (created; a rerun skips finished stages)")
    run.add_argument("--until", choices=STAGES, default="release", help="stop after this stage")
    run.add_argument("--encoder-weights", type=Path, help="local weights file (required for dinov2-vits14)")
    run.add_argument("--development-from", type=Path, help="run directory whose frozen development a confirmation reuses")
    run.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    run.add_argument("--workers", type=int, default=1, help="bank generation worker processes")

    develop = commands.add_parser("develop", help="only the develop stage: banks, features, models, routers, latency, thresholds")
    develop.add_argument("protocol", type=Path)
    develop.add_argument("--out", type=Path, required=True)
    develop.add_argument("--encoder-weights", type=Path)
    develop.add_argument("--device")
    develop.add_argument("--workers", type=int, default=1)


def _add_statistics_commands(commands: Any) -> None:
    selfcheck = commands.add_parser("selfcheck", help="check the statistics core against NumPy on a seeded synthetic audit")
    selfcheck.add_argument("--seed", type=int, default=2026)
    selfcheck.add_argument("--states", type=int, default=400)
    selfcheck.add_argument("--reps", type=int, default=20_000)
    selfcheck.add_argument("--draws", type=int, default=2_000)
    selfcheck.add_argument("--out", type=Path, help="also write the summary as JSON here")
    selfcheck.add_argument("--release", type=Path, help="keep the synthetic wmaudit-release/1 directory here (must not exist)")

    boot = commands.add_parser("bootstrap", help="bootstrap released effect arrays (.npy, or .npz with one array per bank)")
    boot.add_argument("path", type=Path)
    boot.add_argument("--scheme", choices=list(SHORT_NAMES), default="clustered")
    boot.add_argument("--reps", type=int, default=20_000)
    boot.add_argument("--seed", type=int, required=True)
    boot.add_argument("--alpha", type=float, default=0.05)
    boot.add_argument("--family-size", type=int, default=1)
    boot.add_argument("--out", type=Path, help="write the result as JSON here instead of stdout")

    check = commands.add_parser("verify", help="re-audit a wmaudit-release/1 directory from its arrays alone")
    check.add_argument("manifest", type=Path, help="the release's manifest.json (or its directory)")
    check.add_argument("--json", action="store_true", help="print the report as JSON")


def _add_simulation_commands(commands: Any) -> None:
    bank = commands.add_parser("bank", help="generate a candidate-complete exact-reset bank (Parquet shards)")
    bank.add_argument("environment", choices=["kinematic", "pybullet", "pusht"], help="environment")
    bank.add_argument("--backend", choices=["rapier", "pymunk"], default="rapier", help="PushT backend")
    bank.add_argument("--regime", default="in-distribution", help="PyBullet regime (one bank per regime)")
    bank.add_argument("--states", type=int, required=True, help="states per shard")
    bank.add_argument("--shards", type=int, required=True)
    bank.add_argument("--seed", type=int, required=True)
    bank.add_argument("--candidates", type=int, default=5)
    bank.add_argument("--horizon", type=int, help="control steps (default: 30, or the PyBullet regime's)")
    bank.add_argument("--workers", type=int, default=1)
    bank.add_argument("--executor", choices=["local", "ray"], default="local", help="local process pool or Ray (extra 'ray')")
    bank.add_argument("--out", type=Path, required=True)

    sim = commands.add_parser("sim", help="simulator checks")
    sim_commands = sim.add_subparsers(dest="sim_command", required=True)
    fidelity = sim_commands.add_parser("fidelity", help="rapier replica against pymunk on random PushT queries")
    fidelity.add_argument("--queries", type=int, default=500)
    fidelity.add_argument("--seed", type=int, default=0)

    proto = commands.add_parser("protocol", help="declared audit protocols (audit/*.toml)")
    proto_commands = proto.add_subparsers(dest="protocol_command", required=True)
    proto_check = proto_commands.add_parser("check", help="validate protocol files against the wmaudit-protocol/1 schema")
    proto_check.add_argument("files", type=Path, nargs="+")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wmaudit", description="Paired exact-reset audits of world-model cascades.")
    parser.add_argument("--version", action="version", version=f"wmaudit {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    _add_pipeline_commands(commands)
    _add_statistics_commands(commands)
    _add_simulation_commands(commands)
    return parser


COMMANDS = {
    "demo": run_protocol, "run": run_protocol, "develop": run_protocol, "selfcheck": run_selfcheck,
    "bootstrap": run_bootstrap_command, "verify": run_verify, "bank": run_bank, "sim": run_fidelity,
    "protocol": run_protocol_check,
}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return COMMANDS[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
