"""``wmaudit run PROTOCOL --out DIR``: develop → seal → audit → infer → report → release.

Layout of a run directory::

    protocol.toml           the declared protocol (copied in; the seal hashes this copy)
    weights/                frozen models' weights files, copied in at their declared paths (sealed)
    banks/<bank>/           development banks (+ features/ cache)
    develop/                frozen models, calibrators, projection, routers, latency ledger, thresholds
    seal.json               written before any audit outcome exists
    audit-banks/<bank>/     sealed audit banks, generated only under the seal
    audit/                  rows.parquet (scores, regrets), audit.json (mask digests)
    infer/results.json      every statistic (format wmaudit-results/1)
    report/                 report.md and figures (PNG, SVG)
    release/                the compact wmaudit-release/1 release; `wmaudit verify release/manifest.json`
    stages/<stage>.json     what each stage consumed and produced (hashes), for skipping on rerun
    run.log                 what was done, with timestamps

Each stage builds in a staging directory and is renamed into place; on rerun a stage is skipped
when its recorded inputs and outputs still hash the same. One run at a time works in a directory:
``run`` holds an advisory lock on ``DIR/.wmaudit.lock`` throughout (see :func:`run_directory_lock`).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from wmaudit import plugins
from wmaudit._core import RNG_IDENTITY
from wmaudit._files import (
    WriteFailed,
    clear_staging_leftovers,
    sha256_file,
    write_bytes_atomically,
    write_text_atomically,
)
from wmaudit.adapters import adapter as make_adapter
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.evaluation import bank_data
from wmaudit.pipeline import STAGES
from wmaudit.pipeline.executor import executor as make_executor
from wmaudit.pipeline.log import Log
from wmaudit.pipeline.stages import StageDirectory, check_run_seal, developed_thresholds, sealed_thresholds, tree_hashes
from wmaudit.protocol import Protocol, check_environment, load_protocol, parse_protocol, read_protocol_file
from wmaudit.routing.policies import THRESHOLD_POLICIES
from wmaudit.seal import (
    SealError,
    Threshold,
    claim_outputs,
    code_fingerprint,
    write_seal,
)
from wmaudit.seeding import state_seed
from wmaudit.world.registry import load_world


class RunError(WmauditError, RuntimeError):
    """A run that cannot go on; the message names the file or stage."""


class RunDirectoryBusy(RunError):
    """Another process holds the run directory's lock; the message names the directory and it."""


LOCK_FILE = ".wmaudit.lock"

#: Descriptors of the locks this process holds. A forked child closes its copies at once: a
#: plain close never releases the parent's lock, but a lingering copy in a child that outlives
#: a killed parent would keep the directory locked for a process that is gone.
_held_locks: set[int] = set()


def _close_inherited_locks() -> None:
    for fd in _held_locks:
        try:
            os.close(fd)
        except OSError:
            pass
    _held_locks.clear()


os.register_at_fork(after_in_child=_close_inherited_locks)


def _lock_holder(fd: int) -> dict[str, Any] | None:
    """Who the lock file says holds it. The holder writes its record just after taking the lock,
    so an empty record, or one naming a process gone from this host, is read again briefly."""
    record: dict[str, Any] | None = None
    for _ in range(20):
        try:
            parsed = json.loads(os.pread(fd, 4096, 0))
            record = parsed if isinstance(parsed, dict) and isinstance(parsed.get("pid"), int) else None
        except ValueError:
            record = None
        if record is not None and (record.get("host") != socket.gethostname() or _alive(record["pid"])):
            return record
        time.sleep(0.05)
    return record


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def run_directory_lock(out: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the run directory ``out`` (created if missing) for one process: an exclusive
    non-blocking ``flock`` on ``out/.wmaudit.lock``, whose text records the holder's pid, host
    and start time. While another process holds it this raises :class:`RunDirectoryBusy` at once
    and changes nothing. The lock, not the file, is what counts: the kernel releases it when its
    holder exits or is killed, so a lock file left by a dead run blocks nobody. The file is kept
    (removing it would let two processes lock two different files of that name)."""
    directory = Path(out)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(fd)
            who = ("pid unknown" if holder is None else
                   f"pid {holder['pid']} on {holder.get('host', '?')}, since {holder.get('since', '?')}")
            raise RunDirectoryBusy(f"{directory}: another wmaudit run ({who}) is using this run directory; "
                                   "wait for it to finish or choose another --out") from None
        _held_locks.add(fd)
        record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                             "since": time.strftime("%Y-%m-%d %H:%M:%S")}).encode()
        try:
            os.pwrite(fd, record, 0)  # written before truncating: a reader never sees it empty
            os.ftruncate(fd, len(record))
        except OSError as err:
            raise WriteFailed(path, err.strerror or str(err), err.errno) from err
        try:
            yield path
        finally:
            _held_locks.discard(fd)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _digest(record: Any) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


@dataclass
class Run:
    protocol: Protocol
    dir: Path
    log: Log
    encoder_weights: Path | None = None
    device: str | None = None
    workers: int = 1
    development_from: Path | None = None
    #: Ray address for bank shards and per-checkpoint development (None: this process).
    ray: str | None = None

    def __post_init__(self) -> None:
        self.world = load_world(self.protocol.environment)
        self.adapter = make_adapter(self.protocol.environment, self.protocol.task_family)
        check_environment(self.protocol, self.world, self.adapter.family)
        self._encoder: Any = None
        self.executor = make_executor(self.ray or self.protocol.ray)

    # --- stage bookkeeping (pipeline.stages) -------------------------------------------------------

    def up_to_date(self, stage: str, inputs: dict[str, Any]) -> bool:
        return StageDirectory(self.dir, self.log, self.check_seal).up_to_date(stage, inputs)

    def stage(self, stage: str, inputs: dict[str, Any], build: Callable[[Path], None]) -> Path:
        """Build ``DIR/<stage>`` in a staging directory and rename it into place, or skip it
        (:class:`wmaudit.pipeline.stages.StageDirectory`: under a seal, the seal is checked again
        before the stage's record is written)."""
        return StageDirectory(self.dir, self.log, self.check_seal).stage(stage, inputs, build)

    # --- shared pieces -------------------------------------------------------------------------

    @property
    def encoder(self) -> Any:
        if self._encoder is None:
            from wmaudit.models.encoders import load_encoder

            size = self.protocol.encoder_input_size or None
            if self.protocol.encoder is None:
                raise RunError(f"{self.protocol.path}: encoder: none is declared (no capacity is trained)")
            if self.protocol.encoder == "dinov2-vits14" and self.encoder_weights is None:
                raise RunError(f"{self.protocol.path}: encoder.name: dinov2-vits14 loads a local weights file; "
                               "pass --encoder-weights PATH (e.g. dinov2_vits14_pretrain.pth)")
            self._encoder = load_encoder(self.protocol.encoder, self.encoder_weights, self.device, input_size=size)
            self.log(f"encoder: {self._encoder.name} ({self._encoder.feature_dim}-D, input {self._encoder.input_size} px, "
                     f"weights {self._encoder.weights_sha256[:12]}…, {self._encoder.device})")
        return self._encoder

    def encoder_record(self) -> dict[str, Any] | None:
        """The encoder's identity; None when no capacity is trained (no encoder runs)."""
        if self.protocol.encoder is None:
            return None
        e = self.encoder
        return {"name": e.name, "weights_sha256": e.weights_sha256, "input_size": e.input_size, "feature_dim": e.feature_dim}

    def banks(self, kind: str) -> list[bank_data.BankArrays]:
        """Development or audit banks, generated where missing, with their features."""
        shards = self.protocol.development_shards if kind == "development" else self.protocol.audit_shards
        root = self.dir / ("banks" if kind == "development" else "audit-banks")
        names = bank_data.bank_names(self.protocol)
        bank_data.ensure_banks(self.protocol, [(regime, root / name) for name, regime in names], shards, self.log, self.workers,
                          self.executor)
        encoder = self.encoder if self.protocol.trained_capacities else None
        return [bank_data.load_bank(self.protocol, self.adapter, encoder, name, regime, root / name, shards,
                               root / name / "features", self.log, outcome_views=kind == "development",
                               workers=self.workers, frames=self.protocol.frozen_frames) for name, regime in names]

    @property
    def weights_root(self) -> Path:
        """Where the run's copies of the frozen models' weights files are (:func:`copy_weights`)."""
        return self.dir / WEIGHTS_DIR

    def weights_artifacts(self) -> dict[str, Path]:
        """Seal name → path of every frozen model's weights file (the run's copy)."""
        return {f"{WEIGHTS_DIR}/{rel}": self.weights_root / rel for rel in declared_weights(self.protocol)}

    def audit_seed_manifest(self) -> dict[str, Any]:
        p = self.protocol
        seeds = [state_seed(p.shard_seed, shard, i) for shard in p.audit_shards for i in range(p.states_per_shard)]
        return {"bank_seed": p.shard_seed, "shards": list(p.audit_shards), "states_per_shard": p.states_per_shard,
                "banks": [n for n, _ in bank_data.bank_names(p)], "states": len(seeds),
                "state_seeds_sha256": hashlib.sha256(json.dumps(seeds).encode()).hexdigest()}

    def bootstrap_record(self) -> dict[str, Any]:
        p = self.protocol
        return {"scheme": p.scheme, "reps": p.reps, "seed": p.bootstrap_seed, "interval": list(p.interval), "alpha": p.alpha,
                "correction": p.correction, "family_size": p.family_size, "crossed_sensitivity": p.crossed_sensitivity,
                "matched_count_draws": p.matched_count_draws, "rng": RNG_IDENTITY}

    def thresholds(self) -> list[dict[str, Any]]:
        return developed_thresholds(self.dir)

    def sealed_thresholds(self) -> list[Threshold]:
        return sealed_thresholds(self.dir)

    def check_seal(self) -> Any:
        return check_run_seal(self.dir)

    # --- the stages ----------------------------------------------------------------------------

    def develop(self) -> None:
        protocol_sha = sha256_file(self.dir / "protocol.toml")
        if self.protocol.development_from is not None:
            self._copy_development(protocol_sha)
            return
        inputs = {"protocol_sha256": protocol_sha, "encoder": self.encoder_record(), "code": code_fingerprint()}
        if self.protocol.frozen_capacities:
            inputs["weights"] = {name: sha256_file(path) for name, path in self.weights_artifacts().items()}
        if (self.dir / "seal.json").exists():
            if not self.up_to_date("develop", inputs):
                self.log("develop: sealed run; not redeveloped (the seal stage checks every frozen artifact)")
            else:
                self.log("develop: up to date, skipped")
            return
        if self.up_to_date("develop", inputs):
            self.log("develop: up to date, skipped")
            return
        banks = self.banks("development")

        def build(staging: Path) -> None:
            from wmaudit.pipeline.develop import develop

            develop(self.protocol, self.adapter, banks, self.encoder_record(), staging, self.log, self.device, self.executor,
                    weights_root=self.weights_root)

        self.stage("develop", inputs, build)

    def _copy_development(self, protocol_sha: str) -> None:
        source = self.development_from
        if source is None:
            raise RunError(f"{self.protocol.path}: protocol.development_from is {self.protocol.development_from!r}; "
                           "pass --development-from RUN_DIR (a finished run of that protocol)")
        record_path = source / "develop" / "develop.json"
        try:
            record = json.loads(record_path.read_text())
        except (OSError, ValueError) as err:
            raise RunError(f"{record_path}: cannot read the development record ({err})") from None
        if record.get("protocol") != self.protocol.development_from:
            raise RunError(f"{record_path}: protocol is {record.get('protocol')!r}, expected {self.protocol.development_from!r}")
        for rel, sha in record["artifacts"].items():
            if sha256_file(source / "develop" / rel) != sha:
                raise RunError(f"{source / 'develop' / rel}: changed since its development stage recorded it")
        seeds = record["models"][0]["checkpoints"]
        if list(self.protocol.checkpoint_seeds) != seeds:
            raise RunError(f"{self.protocol.path}: models.checkpoint_seeds {list(self.protocol.checkpoint_seeds)} differ from "
                           f"the development's {seeds}")
        thresholds = json.loads((source / "develop" / "thresholds.json").read_text())
        have = {(t["policy"], int(t["checkpoint"]), float(t["price"])) for t in thresholds}
        for policy in sorted(self.protocol.policies_used):
            if policy not in THRESHOLD_POLICIES:
                continue
            for seed in self.protocol.checkpoint_seeds:
                for price in self.protocol.price_grid:
                    if (policy, seed, price) not in have:
                        raise RunError(f"{source / 'develop' / 'thresholds.json'}: no frozen threshold for {policy} "
                                       f"checkpoint {seed} price {price}; the development did not fit it")
        inputs = {"protocol_sha256": protocol_sha, "development_from": str(source.resolve()),
                  "develop_sha256": sha256_file(record_path)}

        def build(staging: Path) -> None:
            shutil.copytree(source / "develop", staging, dirs_exist_ok=True)

        self.stage("develop", inputs, build)

    def seal(self) -> Any:
        seal_path = self.dir / "seal.json"
        if seal_path.exists():
            sealed = self.check_seal()
            self.log(f"seal: {seal_path} holds ({sealed.digest[:12]}…)")
            return sealed
        if (self.dir / "audit-banks").exists() or (self.dir / "audit").exists():
            raise SealError(f"{self.dir}: audit outputs exist from before the seal; start a new run directory")
        develop = self.dir / "develop"
        artifacts: dict[str, Path] = {f"develop/{rel}": develop / rel for rel in tree_hashes(develop)}
        artifacts.update(self.weights_artifacts())  # a frozen model's weights, as the run copied them
        plan = self.plan_entry()
        sealed = write_seal(self.dir, protocol=self.dir / "protocol.toml", artifacts=artifacts,
                            thresholds=self.sealed_thresholds(), audit_seeds=self.audit_seed_manifest(),
                            bootstrap=self.bootstrap_record(), plan=plan)
        self.log(f"seal: wrote {seal_path} ({len(artifacts)} artifacts, {len(self.thresholds())} thresholds, "
                 f"sha256 {sealed.digest[:12]}…)")
        if plan is not None:
            self.log(f"seal: recorded the plan {plan['path']} (sha256 {plan['sha256'][:12]}…, audit N = "
                     f"{plan['states_per_bank']} states per bank)")
        return sealed

    def plan_entry(self) -> dict[str, Any] | None:
        """What the seal records of ``DIR/plan.json`` (``wmaudit plan --record``), None without one."""
        from wmaudit.pipeline import PLANNING_ROWS
        from wmaudit.pipeline.plan import plan_seal_entry, simulator_states_per_bank

        if not (self.dir / "plan.json").is_file():
            return None
        develop = self.dir / "develop"
        inputs = {"protocol_sha256": sha256_file(self.dir / "protocol.toml"),
                  "develop_sha256": sha256_file(develop / "develop.json")}
        if (develop / PLANNING_ROWS).is_file():
            inputs["planning_rows_sha256"] = sha256_file(develop / PLANNING_ROWS)
        return plan_seal_entry(self.dir, inputs, simulator_states_per_bank(self.protocol))

    def audit(self) -> Any:
        sealed = self.check_seal()
        inputs = {"seal_sha256": sealed.digest}
        if (self.dir / "audit").exists() and not self.up_to_date("audit", inputs):
            raise SealError(f"{self.dir / 'audit'}: audit outputs exist that were not produced under this seal")
        if self.up_to_date("audit", inputs):
            self.log("audit: up to date, skipped")
            return sealed
        developed = json.loads((self.dir / "develop" / "develop.json").read_text())["encoder"]
        if developed != self.encoder_record():
            sealed_as = "no encoder" if developed is None else f"{developed['name']} weights {developed['weights_sha256'][:12]}…"
            raise SealError(f"{self.dir / 'develop' / 'develop.json'}: the encoder differs from the sealed development "
                            f"({sealed_as} sealed)")
        claim_outputs(sealed, self.dir / "audit-banks")
        banks = self.banks("audit")
        self.check_seal()  # nothing moved while generating

        def build(staging: Path) -> None:
            from wmaudit.pipeline.audit import audit

            audit(self.protocol, self.adapter, self.dir / "develop", sealed.record, banks, staging, self.log, self.device,
                  weights_root=self.weights_root)

        self.stage("audit", inputs, build)
        return sealed

    def infer(self, sealed: Any) -> None:
        self.check_seal()
        audit_dir = self.dir / "audit"
        inputs = {"seal_sha256": sealed.digest, "rows_sha256": sha256_file(audit_dir / "rows.parquet"),
                  "audit_sha256": sha256_file(audit_dir / "audit.json")}

        def build(staging: Path) -> None:
            from wmaudit.pipeline.infer import infer
            from wmaudit.pipeline.plan import sealed_plan
            from wmaudit.results import results_text

            results = infer(self.protocol, pl.read_parquet(audit_dir / "rows.parquet"),
                            json.loads((audit_dir / "audit.json").read_text()),
                            json.loads((self.dir / "develop" / "develop.json").read_text()), self.thresholds(),
                            sha256_file(self.dir / "protocol.toml"), self.log)
            plan = sealed_plan(self.dir, sealed.record)
            if plan is not None:
                results["plan"] = plan
            write_text_atomically(staging / "results.json", results_text(results))

        self.stage("infer", inputs, build)

    def report(self) -> None:
        results_path = self.dir / "infer" / "results.json"
        inputs = {"results_sha256": sha256_file(results_path)}

        def build(staging: Path) -> None:
            from wmaudit.report import write_report

            write_report(json.loads(results_path.read_text()), staging)

        self.stage("report", inputs, build)

    def release(self, sealed: Any) -> None:
        results_path = self.dir / "infer" / "results.json"
        inputs = {"results_sha256": sha256_file(results_path), "rows_sha256": sha256_file(self.dir / "audit" / "rows.parquet")}

        def build(staging: Path) -> None:
            from wmaudit.pipeline.publish import write_run_release

            staging.rmdir()  # write_release creates its directory
            write_run_release(self.protocol, self.dir, staging, sealed.digest)

        self.stage("release", inputs, build)


def sealed(out: Path) -> bool:
    """Whether anything in the run directory ``out`` is sealed (a seal, or audit outputs)."""
    return any((out / name).exists() for name in ("seal.json", "audit-banks", "audit"))


def prepare(protocol_path: Path, out: Path, note: Callable[[str], None] | None = None) -> Protocol:
    """Copy the protocol into the run directory, and the frozen models' weights files beside it
    (:func:`copy_weights`). A directory holding another protocol's text is refused once anything
    in it is sealed, or when it is another protocol (another ``protocol.id``); before the seal, a
    fixed text of the same protocol replaces the copy (a run refused before the seal leaves
    ``--out`` reusable): every stage and bank shard keyed by the old text is then redone, as its
    recorded inputs no longer match."""
    new = load_protocol(protocol_path)  # validate before creating anything
    sources = weights_sources(new, protocol_path)
    out.mkdir(parents=True, exist_ok=True)
    copy = out / "protocol.toml"
    text = read_protocol_file(protocol_path)
    if copy.exists():
        old = copy.read_bytes()
        if old != text:
            if sealed(out):
                raise RunError(f"{copy}: this run directory was sealed under a different protocol text; use a new --out")
            try:
                old_id: str | None = parse_protocol(old, copy).id
            except WmauditError:
                old_id = None
            if old_id is not None and old_id != new.id:
                raise RunError(f"{copy}: this run directory belongs to protocol {old_id!r}, not {new.id!r}; use a new --out")
            write_bytes_atomically(copy, text)
            if note is not None:
                note(f"run: {copy} replaced by the new text of {protocol_path} (nothing was sealed; stages of the old "
                     "text are redone)")
    else:
        write_bytes_atomically(copy, text)
    copy_weights(sources, out)
    return load_protocol(copy)


def preflight(protocol: Protocol) -> list[Any]:
    """Everything a run can refuse before it creates its directory: the user's entry against the
    protocol (:func:`wmaudit.protocol.check_environment`) and every plugin tried on a few states
    (:func:`wmaudit.plugin_check.check_plugins`); what passed. Call it inside
    :func:`wmaudit.plugins.search_path`."""
    from wmaudit.plugin_check import check_plugins

    check_environment(protocol, load_world(protocol.environment),
                      make_adapter(protocol.environment, protocol.task_family).family)
    return check_plugins(protocol)


#: The run directory's folder of frozen models' weights files, at their declared relative paths.
WEIGHTS_DIR = "weights"


def declared_weights(protocol: Protocol) -> list[str]:
    """Every weights file the protocol's frozen capacities name (relative paths, in order, once)."""
    return list(dict.fromkeys(rel for capacity in protocol.frozen_capacities
                              for rel in protocol.frozen(capacity).weights))


def weights_sources(protocol: Protocol, protocol_file: Path) -> dict[str, tuple[str, Path]]:
    """Declared relative path → (the field naming it, the file) of every weights file, checked
    (:func:`wmaudit.models.frozen.weights_path`): relative to ``protocol_file``'s directory and
    inside it, no symbolic link, a regular file."""
    from wmaudit.models.frozen import weights_path

    out: dict[str, tuple[str, Path]] = {}
    for capacity in protocol.frozen_capacities:
        for rel in protocol.frozen(capacity).weights:
            field = f"{protocol_file}: models.{capacity}.weights"
            out.setdefault(rel, (field, weights_path(protocol_file.parent, rel, field)))
    return out


def copy_weights(sources: dict[str, tuple[str, Path]], out: Path) -> None:
    """Copy each weights file of :func:`weights_sources` to ``out/weights/`` at its declared
    relative path, so the run directory holds what it audits (the seal hashes these copies);
    refuse a file that differs from the run's existing copy (it changed since this run began)."""
    for rel, (field, original) in sources.items():
        copy = out / WEIGHTS_DIR / rel
        sha = sha256_file(original)
        if copy.is_file() or copy.is_symlink():
            if copy.is_symlink() or sha256_file(copy) != sha:
                raise RunError(f"{field}: {original} changed since this run directory copied it ({copy}); the run was "
                               "developed on the old file: restore it or use a new --out")
            continue
        copy.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomically(copy, original.read_bytes())
        if sha256_file(copy) != sha:
            raise RunError(f"{field}: {original} changed while it was copied to {copy}")


def run(protocol_path: str | os.PathLike[str], out: str | os.PathLike[str], *, encoder_weights: str | None = None,
        device: str | None = None, workers: int = 1, development_from: str | None = None, until: str = "release",
        quiet: bool = False, ray: str | None = None, plugin_path: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """Run the protocol's stages up to ``until``; returns the run directory. ``ray`` (an address,
    ``"auto"`` or ``"local"``) runs bank shards and per-checkpoint development as Ray tasks.
    The user's plugins are imported from the protocol file's directory and ``plugin_path``
    (:func:`wmaudit.plugins.search_path`, in this process and those the run starts), and tried
    before anything is created (:func:`preflight`). The run holds the directory's lock throughout
    (:class:`RunDirectoryBusy` if another run has it) and first tidies what killed runs left
    (:func:`wmaudit._files.clear_staging_leftovers`)."""
    if until not in STAGES:
        raise ArgumentError(f"until: must be one of {', '.join(STAGES)}")
    out_dir = Path(out)
    declared = load_protocol(Path(protocol_path))  # validate before creating anything
    weights_sources(declared, Path(protocol_path))
    with plugins.search_path(protocol_path, plugin_path):
        checked = preflight(declared)
        with run_directory_lock(out_dir):
            log = Log(out_dir / "run.log", quiet=quiet)
            protocol = prepare(Path(protocol_path), out_dir, log)
            for line in clear_staging_leftovers(out_dir):
                log(f"run: {line}")
            for passed in checked:
                log(f"plugin check: {passed.line()}")
            r = Run(protocol, out_dir, log, Path(encoder_weights) if encoder_weights else None,
                    device, workers, Path(development_from) if development_from else None, ray)
            r.log(f"run: {protocol.summary()}")
            try:
                _stages(r, STAGES[: STAGES.index(until) + 1])
            finally:
                r.executor.close()
    return out_dir


def _stages(r: Run, steps: tuple[str, ...]) -> None:
    r.develop()
    if "seal" not in steps:
        return
    sealed = r.seal()
    if "audit" not in steps:
        return
    sealed = r.audit()
    if "infer" in steps:
        r.infer(sealed)
    if "report" in steps:
        r.report()
    if "release" in steps:
        r.release(sealed)
