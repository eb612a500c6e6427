"""Command line: ``wmaudit demo``, ``run``, ``develop``, ``verify``, ``bank``, ``selfcheck`` and friends.

``demo`` runs the shipped ``pusht-demo`` protocol end to end and verifies its release; ``run``
does the same for any protocol file; ``verify`` re-audits a release; ``selfcheck`` runs every
statistic of the core on a seeded synthetic paired audit against the NumPy reference;
``bootstrap`` re-runs a bootstrap on arrays a study released.

Every failure is one line on stderr (``wmaudit: error: ...``, naming the file and field) and a
non-zero exit status; ``--debug`` shows the traceback instead. Ctrl-C is one line too, and exit
status 130; a rerun of ``run``, ``develop`` or ``bank`` resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit._core import __version__
from wmaudit._files import write_text_atomically
from wmaudit._text import plain_numbers, printable
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.pipeline import STAGES
from wmaudit.stats.bootstrap import SHORT_NAMES, bootstrap

EXIT_CODES = """exit status:
  0  done; for verify, run and demo: every check of the release passed
  1  a check failed: a verify check, a self-check against NumPy, a bank's duplicate replay
  2  unusable input or a refused request, explained in one line naming the file and field
  3  an internal error (a bug in wmaudit; run again with --debug and report the traceback)
  130  interrupted (Ctrl-C); a rerun of run, develop or bank resumes"""


class CommandError(WmauditError):
    """A command that cannot go on: one line for the user and the exit status (2 unless a
    check failed: 1)."""

    def __init__(self, message: str, status: int = 2):
        super().__init__(message)
        self.status = status


def write_json_atomically(path: Path, payload: Any) -> None:
    write_text_atomically(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")


def emit_json(payload: Any) -> None:
    print(json.dumps(payload, indent=2, sort_keys=True))


def load_banks(path: Path) -> list[np.ndarray]:
    """A ``.npy`` holds one array; an ``.npz`` holds one array per bank, taken in the order they
    are stored in the archive (``np.savez(f, *banks)`` and ``np.savez(f, a=..., b=...)`` keep the
    order they were given in; name order would put ``arr_10`` before ``arr_2``). Read within
    bounds, headers first (:func:`wmaudit.arrays_file.load_arrays`)."""
    from wmaudit.arrays_file import load_arrays

    return load_arrays(path)


def run_bootstrap(args: argparse.Namespace) -> dict[str, Any]:
    banks = load_banks(args.path)
    try:
        if args.scheme == "clustered" and len(banks) != 1:
            raise ArgumentError(f"holds {len(banks)} arrays; the clustered scheme takes one")
        result = bootstrap(SHORT_NAMES[args.scheme], banks, reps=args.reps, seed=args.seed, alpha=args.alpha,
                           family_size=args.family_size)
    except (ValueError, TypeError) as err:
        raise CommandError(f"{args.path}: {err}") from None
    return {"input": str(args.path), **result.to_dict()}


def run_bootstrap_command(args: argparse.Namespace) -> int:
    report = run_bootstrap(args)
    if args.out:
        write_json_atomically(args.out, report)
    else:
        emit_json(report)
    return 0


def run_verify(args: argparse.Namespace) -> int:
    """Exit 0 when every check passes, 1 when any fails, 2 when the input is unusable."""
    from wmaudit.release.verify import verify

    report = verify(args.manifest, engine=args.engine)
    if args.json:
        emit_json(report.to_dict())
    else:
        for check in report.checks:
            print(printable(check.line()))
        for note in [f"recomputed with the {report.engine} engine", *report.notes]:
            print(printable(f"NOTE  {note}"))
        failed = sum(not c.ok for c in report.checks)
        print(f"{len(report.checks) - failed} passed, {failed} failed")
    return 0 if report.ok else 1


#: ``wmaudit bank``'s one environment outside the registry: the minimal reference world, which
#: has no task family and so cannot be audited.
KINEMATIC = "kinematic"


def _factory(args: argparse.Namespace) -> tuple[Any, int, str | None]:
    """The environment factory, the horizon and the pip extra the backend needs: for a registry
    entry (built-in or ``module:object``) its ``make_env(backend, regime)``."""
    from wmaudit.adapters import EnvFactory
    from wmaudit.world.registry import WorldError, load_world

    if args.environment == KINEMATIC:
        from wmaudit.envs.kinematic import KinematicPush

        return KinematicPush, args.horizon or 30, None
    world = load_world(args.environment)
    backend = args.backend or (world.backends[0] if world.backends else "default")
    if world.backends is not None and backend not in world.backends:
        raise CommandError(f"--backend: {backend!r} is not a backend of {world.name} (one of {', '.join(world.backends)})")
    regime = args.regime or (world.regimes[0].name if world.regimes else None)
    try:
        horizon = args.horizon or world.bank_horizon(regime, world.horizon)
    except WorldError as err:
        raise CommandError(f"--regime: {str(err).partition(': ')[2]}") from None
    return EnvFactory(args.environment, backend, regime), horizon, world.extras.get(backend)


def run_bank(args: argparse.Namespace) -> int:
    from wmaudit import plugins

    with plugins.search_path(None, args.plugin_path):
        return _run_bank(args)


def _run_bank(args: argparse.Namespace) -> int:
    from wmaudit.banks import BankConfig, BankError, generate_bank

    factory, horizon, extra = _factory(args)
    for name, value in (("states", args.states), ("shards", args.shards), ("candidates", args.candidates),
                        ("horizon", horizon), ("workers", args.workers)):
        if value < 1:
            raise CommandError(f"--{name}: must be at least 1")
    config = BankConfig(f"cli-{args.environment}", args.seed, args.states, args.candidates, horizon)
    started = time.perf_counter()
    try:
        manifests = generate_bank(factory, config, args.out, range(args.shards), workers=args.workers, executor=args.executor)
    except BankError as err:
        raise CommandError(str(err), status=1) from None
    except ModuleNotFoundError as err:
        if extra is None or err.name is None or err.name.split(".")[0] == "wmaudit":
            raise
        raise CommandError(f"{err.name} is not installed; {args.environment} needs the extra: "
                           f"pip install 'wmaudit[{extra}]'") from None
    checked = sum(m["duplicate_replay"]["checked"] for m in manifests)
    resets = sorted({m["bank"]["reset"] for m in manifests})
    seconds = time.perf_counter() - started
    if args.json:
        emit_json({"out": str(args.out), "shards": len(manifests), "states": sum(m["rows"] for m in manifests),
                   "duplicate_replays": checked, "reset": resets, "seconds": round(seconds, 3),
                   "files": [m["file"] for m in manifests]})
    else:
        print(f"{len(manifests)} shards in {args.out}: {sum(m['rows'] for m in manifests)} states, "
              f"{checked} duplicate replays bit-identical, reset: {'; '.join(resets)} ({seconds:.1f} s)")
    return 0


def run_fidelity(args: argparse.Namespace) -> int:
    try:
        from wmaudit.world.pusht.fidelity import compare_pusht_backends
    except ImportError:
        raise CommandError("the fidelity check needs the pymunk backend: pip install 'wmaudit[pusht]'") from None
    if args.queries < 1:
        raise CommandError("--queries: must be at least 1")
    result = compare_pusht_backends(args.queries, args.seed)
    if args.json:
        emit_json(result.to_dict())
    else:
        print(result.table())
    return 0


def run_protocol_check(args: argparse.Namespace) -> int:
    """Each file against the schema, then every plugin it names imported and tried on a few
    generated states (:func:`wmaudit.plugin_check.check_plugins`); a built-in protocol imports nothing."""
    from wmaudit import plugins
    from wmaudit.plugin_check import check_plugins
    from wmaudit.table.data import check_tables
    from wmaudit.table_protocol import TableProtocol, load_any

    status, checked = 0, []
    for path in args.files:
        try:
            protocol = load_any(path)
            if isinstance(protocol, TableProtocol):  # names no plugin; the tables that exist are read as the run will
                passed, lines = [], check_tables(protocol)
            else:
                with plugins.search_path(path, args.plugin_path):
                    passed = check_plugins(protocol)
                lines = [c.line() for c in passed]
            checked.append({"file": str(path), "ok": True, "summary": protocol.summary(),
                            "plugins": [{"field": c.field, "plugin": c.plugin, "checked": c.what} for c in passed]})
            if not args.json:
                print(printable(f"ok  {protocol.summary()}"))
                for line in lines:
                    print(printable(f"    {line}"))
        except WmauditError as err:
            checked.append({"file": str(path), "ok": False, "error": _one_line(err)})
            print(f"wmaudit: error: {_one_line(err)}", file=sys.stderr)
            status = 2
    if args.json:
        emit_json(checked)
    return status


def _is_table_audit(protocol: Path) -> bool:
    """Whether the protocol file declares ``[data]`` (an audit of logged outcomes); a file that
    cannot be read or parsed is the simulator path's to refuse, with its one line."""
    from wmaudit.protocol import ProtocolError, read_protocol_file
    from wmaudit.table_protocol import is_table_text

    try:
        return is_table_text(read_protocol_file(protocol))
    except ProtocolError:
        return False


def _run_table(args: argparse.Namespace, protocol: Path, until: str) -> Path:
    from wmaudit.table.run import run_table

    for flag in ("encoder_weights", "development_from", "ray", "device", "plugin_path"):
        if getattr(args, flag, None):
            raise CommandError(f"--{flag.replace('_', '-')}: {protocol} is an audit of logged outcomes ([data]); it runs "
                               "no simulator or model, so the flag does not apply")
    if getattr(args, "workers", 1) != 1:
        raise CommandError(f"--workers: {protocol} is an audit of logged outcomes ([data]); it generates no banks")
    return run_table(protocol, args.out, until=until)


def run_protocol(args: argparse.Namespace) -> int:
    """``run``, ``develop`` and ``demo``: a declared protocol through its stages."""
    from wmaudit.pipeline.run import run

    started = time.perf_counter()
    if args.command == "demo":
        protocol, until = Path(__file__).parent / "protocols" / "pusht-demo.toml", "release"
        weights, development, workers, ray = None, None, 1, None
    else:
        protocol, until = args.protocol, "develop" if args.command == "develop" else args.until
        weights, workers, development, ray = args.encoder_weights, args.workers, args.development_from, args.ray
    try:
        if _is_table_audit(protocol):
            out = _run_table(args, protocol, until)
        else:
            out = run(protocol, args.out, encoder_weights=str(weights) if weights else None, device=args.device,
                      workers=workers, development_from=str(development) if development else None, until=until, ray=ray,
                      plugin_path=getattr(args, "plugin_path", None) or ())
    except ModuleNotFoundError as err:
        if err.name is None or err.name.split(".")[0] == "wmaudit":
            raise
        raise CommandError(f"{err.name} is not installed; the full pipeline needs the extra: pip install 'wmaudit[models]'") from None
    elapsed = time.perf_counter() - started
    awaiting = until == "release" and not (out / "release" / "manifest.json").is_file()  # a table audit after its seal
    summary: dict[str, Any] = {"protocol": str(protocol), "out": str(out), "until": "seal" if awaiting else until,
                               "seconds": round(elapsed, 1)}
    if awaiting:
        summary["awaiting"] = "the audit table"
    if until != "release" or awaiting:
        if args.json:
            emit_json(summary)
        elif awaiting:
            print(f"wmaudit: {args.command} sealed {out} in {elapsed:.0f} s; the audit table is not there yet: deliver it "
                  "and rerun the same command")
        else:
            print(f"wmaudit: {args.command} finished in {elapsed:.0f} s: {out}")
        return 0
    from wmaudit.release.verify import verify

    report = verify(out / "release" / "manifest.json")
    failed = [c for c in report.checks if not c.ok]
    paths = {"report": out / "report" / "report.md", "figures": out / "report" / "figures",
             "results": out / "infer" / "results.json", "manifest": out / "release" / "manifest.json"}
    if args.json:
        emit_json({**summary, **{k: str(v) for k, v in paths.items()},
                   "verify": {"checks": len(report.checks), "failed": len(failed)}})
    else:
        print(f"wmaudit: {Path(protocol).name} finished in {elapsed:.0f} s")
        for key, value in paths.items():
            print(f"  {key + ':':<10} {value}")
        print(f"  verify:    {len(report.checks) - len(failed)} of {len(report.checks)} checks pass"
              f" (wmaudit verify {paths['manifest']})")
    return 0 if not failed else 1


def run_plan(args: argparse.Namespace) -> int:
    """``plan``: power of the declared comparisons and gates at audit sizes, from a development;
    a table audit's or a simulator audit's (``[shards] planning_states``)."""
    from wmaudit.pipeline.plan import PLAN_FILE, plan_simulator, plan_text
    from wmaudit.protocol import read_protocol_file
    from wmaudit.table.plan import plan_table
    from wmaudit.table_protocol import TableProtocol, parse_any

    protocol = parse_any(read_protocol_file(args.protocol), args.protocol)
    sizes = None
    if args.sizes:
        try:
            sizes = [int(part) for part in args.sizes.split(",")]
        except ValueError:
            raise CommandError(f"--sizes: {args.sizes!r} is not a comma-separated list of integers") from None
    record = args.development_from / PLAN_FILE
    if args.record and (args.development_from / "seal.json").exists():
        raise CommandError(f"{args.development_from / 'seal.json'}: --record: the run is already sealed; a plan is "
                           "recorded before the seal")
    draw = plan_table if isinstance(protocol, TableProtocol) else plan_simulator
    plan = draw(protocol, args.development_from, sizes=sizes, pseudo_audits=args.pseudo_audits,  # type: ignore[arg-type]
                seed=args.seed, reps=args.reps, draws=args.draws, progress=lambda line: print(line, file=sys.stderr))
    if args.out:
        write_json_atomically(args.out, plan)
    if args.record:
        write_json_atomically(record, plan)
        print(f"plan: recorded in {record}; the seal will record its SHA-256 and the audit size", file=sys.stderr)
    if args.json:
        emit_json(plan)
    else:
        print(plan_text(plan))
    return 0


def run_selfcheck(args: argparse.Namespace) -> int:
    from wmaudit.selfcheck import print_selfcheck
    from wmaudit.selfcheck import run_selfcheck as selfcheck

    report = selfcheck(args)
    print_selfcheck(report)
    if not all(report["identical_to_numpy_reference"].values()):
        raise CommandError("a self-check failed (see above)", status=1)
    if args.out:
        write_json_atomically(args.out, report)
    return 0


# --- the parser ----------------------------------------------------------------------------------


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after every option's help; epilogs kept as written."""


def _parser(commands: Any, name: str, help: str) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = commands.add_parser(name, help=help, description=help, epilog=EXIT_CODES,
                                                          formatter_class=_Formatter)
    return parser


def _json_flag(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON on stdout instead of text")


PLUGIN_PATH_HELP = ("a directory the protocol's 'module:object' plugins are imported from (repeatable), besides the "
                    "protocol file's own directory and sys.path; also for the processes the run starts")


def _plugin_path_flag(parser: argparse.ArgumentParser, help: str = PLUGIN_PATH_HELP) -> None:
    parser.add_argument("--plugin-path", metavar="DIR", action="append", default=[], help=help)


def _add_pipeline_commands(commands: Any) -> None:
    demo = _parser(commands, "demo", "run audit/pusht-demo.toml end to end, then verify its own release")
    demo.add_argument("--out", type=Path, default=Path("wmaudit-demo"), help="run directory (a rerun skips finished stages)")
    demo.add_argument("--device", help="torch device for encoder and predictors (default: cuda if available, else cpu)")
    _json_flag(demo, "where the outputs are and the verify summary")

    for name, help in (("run", "run a declared protocol: develop, seal, audit, infer, report, release"),
                       ("develop", "only the develop stage: banks, features, models, routers, latency, thresholds")):
        run = _parser(commands, name, help)
        run.add_argument("protocol", type=Path, help="protocol file (audit/*.toml)")
        run.add_argument("--out", type=Path, required=True, help="run directory (created; a rerun skips finished stages)")
        if name == "run":
            run.add_argument("--until", choices=STAGES, default="release", help="stop after this stage")
        run.add_argument("--encoder-weights", type=Path, help="local encoder weights file (required for dinov2-vits14)")
        run.add_argument("--development-from", type=Path,
                         help="finished run directory whose frozen development a confirmation protocol reuses")
        run.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
        run.add_argument("--workers", type=int, default=1, help="bank generation worker processes")
        run.add_argument("--ray", metavar="ADDRESS", help="run bank shards and per-checkpoint development as Ray tasks on "
                                                          "this cluster ('auto', 'local' or host:port); same outputs")
        _plugin_path_flag(run)
        _json_flag(run, "where the outputs are and the verify summary")


def _add_plan_command(commands: Any) -> None:
    plan = _parser(commands, "plan", "power of each declared comparison and gate at audit sizes N, from development "
                                     "states held out of fitting and selection")
    plan.add_argument("protocol", type=Path, help="the protocol file (a table audit declaring data.planning_states, or a "
                                                  "simulator audit declaring shards.planning_states)")
    plan.add_argument("--development-from", type=Path, required=True,
                      help="run directory with the protocol's finished development (wmaudit develop PROTOCOL --out DIR)")
    plan.add_argument("--sizes", help="audit sizes N (states per bank), comma-separated (default: the declared N "
                                      "× 1/4, 1/2, 1, 2, 4)")
    plan.add_argument("--pseudo-audits", type=int, default=200, help="pseudo-audits drawn per size (default 200)")
    plan.add_argument("--seed", type=int, help="seed of the draws (default: the protocol's bootstrap seed)")
    plan.add_argument("--draws", choices=["conditional", "predictive"], default="conditional",
                      help="conditional: pseudo-audits drawn from the planning states as they are (power at their "
                           "mean effect); predictive: from a bootstrap copy of them drawn first (power averaged over "
                           "the uncertainty of that effect; wider, honest for a small pool)")
    plan.add_argument("--reps", type=int, help="bootstrap replicates of each pseudo-audit (default: the protocol's); "
                                               "fewer are faster and make each pseudo-audit's bound noisier; recorded")
    plan.add_argument("--out", type=Path, help="also write the plan (wmaudit-plan/1 JSON) to this file")
    plan.add_argument("--record", action="store_true", help="also write the plan to DIR/plan.json (before the seal), "
                                                            "which the seal then records (its SHA-256 and the audit size)")
    _json_flag(plan, "the plan")


def _add_statistics_commands(commands: Any) -> None:
    selfcheck = _parser(commands, "selfcheck", "check the statistics core against NumPy on a seeded synthetic audit")
    selfcheck.add_argument("--seed", type=int, default=2026, help="seed of the synthetic audit and of every statistic")
    selfcheck.add_argument("--states", type=int, default=400, help="physical states of the synthetic audit")
    selfcheck.add_argument("--reps", type=int, default=20_000, help="bootstrap replicates")
    selfcheck.add_argument("--draws", type=int, default=2_000, help="matched-count benchmark draws")
    selfcheck.add_argument("--out", type=Path, help="also write the summary as JSON here")
    selfcheck.add_argument("--release", type=Path, help="keep the synthetic release directory here (must not exist)")

    boot = _parser(commands, "bootstrap", "bootstrap released effect arrays (.npy, or .npz with one array per bank)")
    boot.add_argument("path", type=Path, help=".npy (one bank) or .npz (one array per bank, in stored order)")
    boot.add_argument("--scheme", choices=list(SHORT_NAMES), default="clustered", help="resampling scheme")
    boot.add_argument("--reps", type=int, default=20_000, help="bootstrap replicates")
    boot.add_argument("--seed", type=int, required=True, help="seed (NumPy SeedSequence entropy, 0 <= seed < 2**128)")
    boot.add_argument("--alpha", type=float, default=0.05, help="one-sided level of the upper bound")
    boot.add_argument("--family-size", type=int, default=1, help="Bonferroni family size of the upper bound")
    boot.add_argument("--out", type=Path, help="write the result as JSON here instead of stdout")

    check = _parser(commands, "verify", "re-audit a release from its arrays, seal and protocol alone")
    check.add_argument("manifest", type=Path, help="the release's manifest.json (or its directory)")
    check.add_argument("--engine", choices=["core", "reference"], default="core",
                       help="recompute with the Rust core, or with the plain NumPy scripts and no compiled core")
    _json_flag(check, "every check")


def _add_simulation_commands(commands: Any) -> None:
    bank = _parser(commands, "bank", "generate a candidate-complete exact-reset bank (Parquet shards)")
    bank.add_argument("environment", help="a registered environment (pusht, pybullet), a user's 'module:object', "
                                           "or kinematic (the minimal reference world)")
    bank.add_argument("--backend", help="simulator backend (default: the environment's first; PushT: rapier or pymunk)")
    bank.add_argument("--regime", help="regime, for an environment with regimes (one bank per regime; default: its "
                                       "first, PyBullet's in-distribution)")
    bank.add_argument("--states", type=int, required=True, help="states per shard")
    bank.add_argument("--shards", type=int, required=True, help="shards to generate (0 .. shards-1)")
    bank.add_argument("--seed", type=int, required=True, help="bank seed (every state's seed derives from it)")
    bank.add_argument("--candidates", type=int, default=5, help="candidate action sequences per state")
    bank.add_argument("--horizon", type=int, help="control steps (default: the regime's, else the environment's: 30 for PushT)")
    bank.add_argument("--workers", type=int, default=1, help="worker processes (or Ray tasks at a time)")
    bank.add_argument("--executor", choices=["local", "ray"], default="local", help="local process pool or Ray (extra 'ray')")
    bank.add_argument("--out", type=Path, required=True, help="bank directory (a rerun skips complete shards)")
    _plugin_path_flag(bank, "a directory a 'module:object' environment is imported from (repeatable), besides sys.path")
    _json_flag(bank, "the shards written")

    sim = _parser(commands, "sim", "simulator checks")
    sim_commands = sim.add_subparsers(dest="sim_command", required=True, metavar="check")
    fidelity = _parser(sim_commands, "fidelity", "rapier replica against pymunk on random PushT queries")
    fidelity.add_argument("--queries", type=int, default=500, help="random PushT queries to compare")
    fidelity.add_argument("--seed", type=int, default=0, help="seed of the queries")
    _json_flag(fidelity, "the fidelity table")

    proto = _parser(commands, "protocol", "declared audit protocols (audit/*.toml)")
    proto_commands = proto.add_subparsers(dest="protocol_command", required=True, metavar="action")
    proto_check = _parser(proto_commands, "check", "validate protocol files against the wmaudit-protocol/1 schema, then "
                          "import every 'module:object' plugin they name and try it on a few generated states (shapes, "
                          "dtypes, finiteness, task count and scales, exact-reset replay); nothing is written")
    proto_check.add_argument("files", type=Path, nargs="+", help="protocol files")
    _plugin_path_flag(proto_check)
    _json_flag(proto_check, "one record per file")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wmaudit", description="Paired exact-reset audits of world-model cascades.",
                                     epilog=EXIT_CODES, formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"wmaudit {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more progress output (debug messages)")
    parser.add_argument("-q", "--quiet", action="count", default=0, help="only warnings and errors on stderr")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure instead of one line")
    commands = parser.add_subparsers(dest="command", required=True, metavar="command")
    _add_pipeline_commands(commands)
    _add_plan_command(commands)
    _add_statistics_commands(commands)
    _add_simulation_commands(commands)
    return parser


#: What the one line of an interrupted command adds: how to go on.
INTERRUPTED = {command: "; finished stages and bank shards are kept: run the same command again to resume"
               for command in ("demo", "run", "develop")} | {"bank": "; complete shards are kept: run the same command "
                                                                    "again to resume"}

COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "demo": run_protocol, "run": run_protocol, "develop": run_protocol, "selfcheck": run_selfcheck,
    "bootstrap": run_bootstrap_command, "verify": run_verify, "bank": run_bank, "sim": run_fidelity,
    "protocol": run_protocol_check, "plan": run_plan,
}


def exit_status(err: BaseException) -> int:
    """The exit status of a failure: a command's own (1 when a check failed), 2 for anything
    wmaudit refuses on purpose and for a file the system would not read or write, 3 for a bug."""
    if isinstance(err, CommandError):
        return err.status
    return 2 if isinstance(err, (WmauditError, OSError)) else 3


def main(argv: list[str] | None = None) -> int:
    from wmaudit.pipeline.log import configure

    args = build_parser().parse_args(argv)
    configure(args.verbose - args.quiet)
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"wmaudit: interrupted{INTERRUPTED.get(args.command, '')}", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            raise
        status = exit_status(err)
        if status == 3:  # a bug: still one line, with the way to the traceback
            print(f"wmaudit: internal error: {type(err).__name__}: {_one_line(err)} "
                  "(run again with --debug for the traceback)", file=sys.stderr)
        else:
            print(f"wmaudit: error: {_one_line(err) or type(err).__name__}", file=sys.stderr)
        return status


def _one_line(err: BaseException) -> str:
    """An error's message on one line, safe to print (it may quote a release's strings), with
    NumPy scalars' reprs as plain numbers (``np.float64(0.5)`` as ``0.5``)."""
    return printable(plain_numbers(" ".join(str(err).split())))


if __name__ == "__main__":
    sys.exit(main())
