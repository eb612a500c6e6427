"""Candidate-complete paired banks on disk (format ``wmaudit-bank-shard/1``).

A bank is a directory of shards. A shard is a Parquet table with one row per state — its id,
seed, base state, every candidate's actions and every candidate's outcome, all executed from the
same exactly restored state — plus a JSON manifest with the bank's configuration, the row count
and the SHA-256 of the table. Shards are written to staging files and renamed into place
(table first, manifest last), so a manifest exists only for a complete shard; a rerun skips
shards whose manifest and hash match and regenerates the rest. See ``docs/bank-format.md``.
"""

from __future__ import annotations

import hashlib
import io
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wmaudit._files import sha256_file, write_bytes_atomically, write_text_atomically
from wmaudit._workers import quiet_interrupt
from wmaudit.envs.base import ExactResetEnv
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.seeding import state_seed as state_seed  # a bank's state seeds, also wmaudit.seeding's

FORMAT = "wmaudit-bank-shard/1"
EnvFactory = Callable[[], ExactResetEnv]


class BankError(WmauditError, RuntimeError):
    """A shard that cannot be trusted (replay mismatch, corruption); names shard and state."""


@dataclass(frozen=True)
class BankConfig:
    protocol: str
    seed: int
    states_per_shard: int
    candidates: int
    horizon: int
    duplicate_replay: bool = True


def shard_name(shard: int) -> str:
    return f"shard-{shard:05d}"


def _header(env: ExactResetEnv, config: BankConfig) -> dict[str, Any]:
    return {
        **asdict(config),
        "environment": env.name,
        "version": env.version,
        "reset": getattr(env, "reset_method", "unspecified"),
        "state_dim": env.state_dim,
        "action_dim": env.action_dim,
        "outcome_fields": list(env.outcome_fields),
    }


def _state_rows(env: ExactResetEnv, config: BankConfig, shard: int, index: int) -> tuple[int, Any, Any, Any, bool]:
    """One state's row; the last item says whether the duplicate replay matched."""
    seed = state_seed(config.seed, shard, index)
    state = np.asarray(env.sample_state(seed), dtype=np.float64)
    actions = np.asarray(env.candidates(state, seed, config.candidates, config.horizon), dtype=np.float64)
    expected = (config.candidates, config.horizon, env.action_dim)
    if actions.shape != expected:
        raise BankError(f"shard {shard} state {index}: candidates have shape {actions.shape}, expected {expected}")
    outcomes = np.stack([np.asarray(env.execute(state.copy(), a), dtype=np.float64) for a in actions])
    matched = True
    if config.duplicate_replay:
        c = index % config.candidates
        again = np.asarray(env.execute(state.copy(), actions[c]), dtype=np.float64)
        matched = again.tobytes() == outcomes[c].tobytes()
    return seed, state, actions, outcomes, matched


def generate_shard(
    env: ExactResetEnv, config: BankConfig, out_dir: Path, shard: int, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Generate one shard and move it into place; returns its manifest.

    A replay mismatch stops generation, unless the environment can fall back to a slower exact
    reset (``fallback_to_rebuild()``): then the shard restarts with it, and the manifest's
    ``bank.reset`` says so.
    """
    while True:
        rows: dict[str, list[Any]] = {"state_id": [], "state_seed": [], "base_state": [], "actions": [], "outcomes": []}
        mismatch = None
        for index in range(config.states_per_shard):
            seed, state, actions, outcomes, matched = _state_rows(env, config, shard, index)
            if not matched:
                mismatch = (index, seed)
                break
            rows["state_id"].append(shard * config.states_per_shard + index)
            rows["state_seed"].append(seed)
            rows["base_state"].append(state)
            rows["actions"].append(actions.ravel())
            rows["outcomes"].append(outcomes.ravel())
            if progress is not None and (index + 1) % max(1, config.states_per_shard // 10) == 0:
                progress(f"shard {shard}: {index + 1}/{config.states_per_shard} states")
        if mismatch is None:
            break
        index, seed = mismatch
        fallback = getattr(env, "fallback_to_rebuild", None)
        if fallback is None or not fallback(f"shard {shard} state {index}"):
            raise BankError(
                f"shard {shard} state {index} (seed {seed}): candidate {index % config.candidates} replayed from the "
                "restored state gave a different outcome; the environment does not reset exactly"
            )
    checked = len(rows["state_id"]) if config.duplicate_replay else 0
    table = pl.DataFrame(
        {
            "state_id": pl.Series(rows["state_id"], dtype=pl.Int64),
            "state_seed": pl.Series(rows["state_seed"], dtype=pl.UInt64),
            "base_state": pl.Series(np.stack(rows["base_state"])),
            "actions": pl.Series(np.stack(rows["actions"])),
            "outcomes": pl.Series(np.stack(rows["outcomes"])),
        }
    )
    buffer = io.BytesIO()
    table.write_parquet(buffer)
    data = buffer.getvalue()
    manifest = {
        "format": FORMAT,
        "bank": _header(env, config),  # after generation: records a reset fallback
        "shard": shard,
        "rows": table.height,
        "file": {"path": f"{shard_name(shard)}.parquet", "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()},
        "duplicate_replay": {"checked": checked, "mismatches": 0},
    }
    return _place_shard(out_dir, data, manifest)


def check_shard(out_dir: Path, shard: int, header: dict[str, Any] | None = None) -> dict[str, Any]:
    """The shard's manifest if its table matches it (and ``header``, when given); else raise."""
    name = shard_name(shard)
    manifest_path = out_dir / f"{name}.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError) as err:
        raise BankError(f"{manifest_path}: no readable shard manifest ({err})") from None
    if manifest.get("format") != FORMAT:
        raise BankError(f"{manifest_path}: not a {FORMAT} manifest")
    recorded = {k: v for k, v in (manifest.get("bank") or {}).items() if k != "reset"}
    if header is not None and recorded != {k: v for k, v in header.items() if k != "reset"}:
        raise BankError(f"{manifest_path}: written for another bank configuration")
    table = out_dir / manifest["file"]["path"]
    if not table.is_file() or table.stat().st_size != manifest["file"]["bytes"] or sha256_file(table) != manifest["file"]["sha256"]:
        raise BankError(f"{table}: missing, truncated or corrupted (size or SHA-256 differs from {manifest_path.name})")
    return manifest


def _worker(factory: EnvFactory, config: BankConfig, out_dir: str, shard: int) -> dict[str, Any]:
    return generate_shard(factory(), config, Path(out_dir), shard)


def _detached_shard(factory: EnvFactory, config: BankConfig, shard: int) -> tuple[bytes, dict[str, Any]]:
    """Generate a shard on any machine and return its bytes, so the driver writes it: Ray
    workers need no shared filesystem with the output directory."""
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        manifest = generate_shard(factory(), config, Path(scratch), shard)
        return (Path(scratch) / manifest["file"]["path"]).read_bytes(), manifest


def _place_shard(out_dir: Path, table: bytes, manifest: dict[str, Any]) -> dict[str, Any]:
    name = shard_name(manifest["shard"])
    if len(table) != manifest["file"]["bytes"] or hashlib.sha256(table).hexdigest() != manifest["file"]["sha256"]:
        raise BankError(f"shard {manifest['shard']}: bytes received from the worker do not match its manifest")
    # The table first, its manifest last: a manifest exists only for a complete shard.
    write_bytes_atomically(out_dir / manifest["file"]["path"], table)
    write_text_atomically(out_dir / f"{name}.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


def _run_on_ray(factory: EnvFactory, config: BankConfig, out: Path, todo: list[int], workers: int,
                say: Callable[[str], None]) -> dict[int, dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise BankError("executor ray: Ray is not installed (pip install 'wmaudit[ray]')") from None
    started_here = not ray.is_initialized()
    if started_here:
        from wmaudit.plugins import ray_runtime_env

        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False, **ray_runtime_env())
    try:
        remote = ray.remote(_detached_shard)
        pending = {shard: remote.remote(factory, config, shard) for shard in todo}
        done = {}
        for shard, ref in pending.items():
            table, manifest = ray.get(ref)
            done[shard] = _place_shard(out, table, manifest)
            say(f"shard {shard}: {config.states_per_shard} states written (ray)")
        return done
    finally:
        if started_here:
            ray.shutdown()


def _pending(factory: EnvFactory, config: BankConfig, out: Path, shards: Iterable[int],
             say: Callable[[str], None]) -> tuple[list[int], dict[int, dict[str, Any]]]:
    """The shards of one bank still to generate, and the manifests of those up to date."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".shard-*.staging"):
        stale.unlink()
    header = _header(factory(), config)
    todo, done = [], {}
    for shard in sorted(set(shards)):
        try:
            done[shard] = check_shard(out, shard, header)
            say(f"shard {shard}: up to date, skipped")
        except BankError:
            todo.append(shard)
    return todo, done


def generate_bank(
    factory: EnvFactory,
    config: BankConfig,
    out_dir: str | os.PathLike[str],
    shards: Iterable[int],
    *,
    workers: int = 1,
    executor: str = "local",
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Generate the missing or stale ``shards`` of a bank; up-to-date shards are skipped.

    ``factory`` builds the environment in each worker (it must be picklable for ``workers > 1``
    or Ray). ``executor`` is ``"local"`` (a process pool of ``workers``) or ``"ray"`` (tasks on
    the Ray cluster the process is connected to, or a local one with ``workers`` CPUs; workers
    send shard bytes back and the driver writes them). Shard bytes depend on neither.
    """
    if executor not in ("local", "ray"):
        raise ArgumentError(f"executor: must be 'local' or 'ray', got {executor!r}")
    if executor == "local":
        return generate_banks([(factory, config, out_dir, shards)], workers=workers, progress=progress)[0]
    out = Path(out_dir)
    say = progress or (lambda line: print(line, file=sys.stderr))
    todo, done = _pending(factory, config, out, shards, say)
    if todo:
        done.update(_run_on_ray(factory, config, out, todo, workers, say))
    return [done[s] for s in sorted(done)]


def generate_banks(
    banks: Iterable[tuple[EnvFactory, BankConfig, str | os.PathLike[str], Iterable[int]]],
    *,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[list[dict[str, Any]]]:
    """Several banks' missing shards, ``(factory, config, out_dir, shards)`` each, in one local
    process pool of ``workers``: shards of different banks run side by side, so six one-shard
    regimes keep every worker busy. Each bank's manifests, in shard order; the bytes are those
    each bank would get alone."""
    say = progress or (lambda line: print(line, file=sys.stderr))
    jobs = [(factory, config, Path(out_dir), *_pending(factory, config, Path(out_dir), shards, say))
            for factory, config, out_dir, shards in banks]
    todo = [(k, shard) for k, (_, _, _, pending, _) in enumerate(jobs) for shard in pending]
    started = time.perf_counter()
    if workers <= 1 or len(todo) <= 1:
        for k, shard in todo:
            factory, config, out, _, done = jobs[k]
            done[shard] = generate_shard(factory(), config, out, shard, progress=say)
            say(f"shard {shard}: {config.states_per_shard} states written ({time.perf_counter() - started:.1f} s)")
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=quiet_interrupt) as pool:
            futures = [(k, shard, pool.submit(_worker, jobs[k][0], jobs[k][1], str(jobs[k][2]), shard)) for k, shard in todo]
            for k, shard, future in futures:
                jobs[k][4][shard] = future.result()
                say(f"{jobs[k][2].name} shard {shard}: {jobs[k][1].states_per_shard} states written "
                    f"({time.perf_counter() - started:.1f} s)")
    return [[done[s] for s in sorted(done)] for *_, done in jobs]


def read_shard(out_dir: str | os.PathLike[str], shard: int) -> tuple[dict[str, Any], pl.DataFrame]:
    """A verified shard: its manifest and its table."""
    out = Path(out_dir)
    manifest = check_shard(out, shard)
    return manifest, pl.read_parquet(out / manifest["file"]["path"])
