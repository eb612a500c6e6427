"""A protocol's banks: their names and configurations (from the environment's registry entry),
generated where missing, read as arrays with their frozen visual features.

A :class:`BankArrays` holds one bank's states in shard order: base states, candidate actions,
realized outcomes, and the encoder's pooled features of the base observation and of each
candidate's outcome observation. Features are cached per shard beside the run, keyed by the
shard table's SHA-256 and the encoder's identity (name, weights SHA-256, input size), and
re-hashed on every read. When no capacity is trained no encoder runs and a bank has no features;
when a frozen model observes frames, each base state's rendered frame is kept (cached likewise).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import sha256_file, write_atomically, write_text_atomically
from wmaudit.adapters import Adapter, EnvFactory
from wmaudit.banks import BankConfig, generate_bank, generate_banks, read_shard
from wmaudit.protocol import Protocol as AuditProtocol
from wmaudit.world.registry import load_world

#: Where progress lines go (a run's :class:`wmaudit.pipeline.log.Log`, or any callable).
Progress = Callable[[str], None]


class Encoder(Protocol):
    name: str
    feature_dim: int
    weights_sha256: str
    input_size: int

    def encode(self, images: NDArray[np.uint8], batch_size: int = 64) -> NDArray[np.float32]: ...


@dataclass(frozen=True)
class BankArrays:
    name: str
    regime: str | None
    state_ids: NDArray[np.int64]
    base: NDArray[np.float64]  # (N, S)
    actions: NDArray[np.float64]  # (N, C, H, A)
    outcomes: NDArray[np.float64]  # (N, C, F)
    # (N, 1 + C, D): base observation, then each candidate's outcome; audit banks (N, 1, D), the base only;
    # None when no encoder runs (no capacity is trained)
    features: NDArray[np.float32] | None
    shard_sha256: tuple[str, ...]
    # (N, H, W, 3): each base state's rendered frame, kept only for a frozen model that observes frames
    frames: NDArray[np.uint8] | None = None

    @property
    def states(self) -> int:
        return int(self.base.shape[0])

    def take(self, rows: slice) -> BankArrays:
        return BankArrays(self.name, self.regime, self.state_ids[rows], self.base[rows], self.actions[rows],
                          self.outcomes[rows], None if self.features is None else self.features[rows], self.shard_sha256,
                          None if self.frames is None else self.frames[rows])


def bank_names(protocol: AuditProtocol) -> list[tuple[str, str | None]]:
    """(bank name, regime) per bank, from the environment's registry entry: one bank per declared
    regime, or the one bank named after the environment."""
    return load_world(protocol.environment).banks(protocol.regimes)


def bank_config(protocol: AuditProtocol, regime: str | None) -> BankConfig:
    """A bank's configuration; a regime may set its own horizon."""
    horizon = load_world(protocol.environment).bank_horizon(regime, protocol.horizon)
    return BankConfig(protocol=protocol.id, seed=protocol.shard_seed, states_per_shard=protocol.states_per_shard,
                      candidates=protocol.candidates, horizon=horizon)


def ensure_bank(protocol: AuditProtocol, regime: str | None, out: Path, shards: tuple[int, ...], log: Progress,
                workers: int = 1, executor: str = "local") -> None:
    factory = EnvFactory(protocol.environment, protocol.backend, regime)
    generate_bank(factory, bank_config(protocol, regime), out, shards, workers=workers, progress=log, executor=executor)


def ensure_banks(protocol: AuditProtocol, banks: list[tuple[str | None, Path]], shards: tuple[int, ...], log: Progress,
                 workers: int, runner: Any) -> None:
    """Every bank's missing shards, those of all banks (regimes) side by side: in one local
    process pool of ``workers``, or as Ray tasks."""
    if runner.name != "ray":
        generate_banks([(EnvFactory(protocol.environment, protocol.backend, regime), bank_config(protocol, regime), out, shards)
                        for regime, out in banks], workers=workers, progress=log)
        return
    from concurrent.futures import ThreadPoolExecutor

    runner.connect()
    with ThreadPoolExecutor(max_workers=len(banks)) as pool:
        for done in [pool.submit(ensure_bank, protocol, regime, out, shards, log, workers, "ray") for regime, out in banks]:
            done.result()


def column_matrix(series: Any) -> NDArray[np.float64]:
    """A bank table's list/array column (``base_state``, ``actions``, ``outcomes``) as one float64
    array, rows first."""
    values = series.to_numpy()
    if values.dtype == object:
        values = np.stack(list(values))
    return np.asarray(values, dtype=np.float64)


def _render_states(factory: EnvFactory, size: int, states: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Frames of ``states`` (rows first), in one environment (what a render worker runs)."""
    env = factory()
    try:
        return np.stack([env.render(state, size) for state in states])
    finally:
        close = getattr(env, "close", None)
        if close is not None:
            close()


def render_frames(adapter: Adapter, factory: EnvFactory, base: NDArray[np.float64], outcomes: NDArray[np.float64] | None,
                  workers: int = 1) -> NDArray[np.uint8]:
    """Each state's base frame, then (with ``outcomes``) each candidate's outcome frame; rendering
    is single-threaded per environment, so ``workers > 1`` splits the frames across processes
    (same frames, same order)."""
    if outcomes is None:
        states = base
    else:
        after = adapter.outcome_state(outcomes, base)  # (N, C, S)
        states = np.concatenate([base[:, None, :], after], axis=1).reshape(-1, base.shape[1])
    if workers <= 1 or states.shape[0] < 2 * workers:
        return _render_states(factory, adapter.render_size, states)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    chunks = np.array_split(states, workers)
    from wmaudit._workers import quiet_interrupt

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=quiet_interrupt) as pool:
        return np.concatenate(list(pool.map(_render_states, [factory] * workers, [adapter.render_size] * workers, chunks)))


def _encoder_key(encoder: Encoder) -> dict[str, Any]:
    return {"encoder": encoder.name, "weights_sha256": encoder.weights_sha256, "input_size": encoder.input_size}


def _read_cached(cache: Path, name: str, key: dict[str, Any]) -> NDArray[Any] | None:
    """The cached array ``name`` if its record has ``key`` and its bytes their recorded hash."""
    meta_path, array_path = cache / f"{name}.json", cache / f"{name}.npy"
    if meta_path.is_file() and array_path.is_file():
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("key") == key and sha256_file(array_path) == meta.get("sha256"):
                return np.load(array_path)  # type: ignore[no-any-return]
        except ValueError:
            pass
    return None


def _write_cached(cache: Path, name: str, key: dict[str, Any], array: NDArray[Any]) -> None:
    def save(staging: Path) -> None:
        with staging.open("wb") as handle:
            np.save(handle, array)

    array_path = cache / f"{name}.npy"
    write_atomically(array_path, save)
    write_text_atomically(cache / f"{name}.json", json.dumps({"key": key, "sha256": sha256_file(array_path)}, indent=2) + "\n")


def shard_frames(adapter: Adapter, factory: EnvFactory, table: Any, shard_sha: str, cache: Path, name: str, log: Progress,
                 workers: int = 1) -> NDArray[np.uint8]:
    """``(N, H, W, 3)`` rendered base frames of one shard (what a frozen model observing frames
    sees), cached beside the features."""
    key = {"shard_sha256": shard_sha, "render_size": adapter.render_size, "views": "base frames"}
    cached = _read_cached(cache, f"{name}.frames", key)
    if cached is not None:
        return cached
    start = time.perf_counter()
    frames = render_frames(adapter, factory, column_matrix(table["base_state"]), None, workers)
    _write_cached(cache, f"{name}.frames", key, frames)
    log(f"frames {cache.name}/{name}: {frames.shape[0]} base observations rendered in {time.perf_counter() - start:.1f} s")
    return frames


def shard_features(adapter: Adapter, factory: EnvFactory, encoder: Encoder, table: Any, shard_sha: str, cache: Path,
                   name: str, log: Progress, outcome_views: bool = True, workers: int = 1) -> NDArray[np.float32]:
    """``(N, views, D)`` features of one shard: the base observation and, with ``outcome_views``,
    every candidate's outcome observation (only development states need those: they are the
    predictors' training targets and the PCA's data)."""
    key = {"shard_sha256": shard_sha, **_encoder_key(encoder), "render_size": adapter.render_size,
           "views": "base+outcomes" if outcome_views else "base"}
    cached = _read_cached(cache, name, key)
    if cached is not None:
        return cached
    base = column_matrix(table["base_state"])
    candidates = column_matrix(table["outcomes"]).reshape(base.shape[0], -1, len(adapter.family.outcome_fields))
    start = time.perf_counter()
    images = render_frames(adapter, factory, base, candidates if outcome_views else None, workers)
    rendered = time.perf_counter()
    features = encoder.encode(images).reshape(base.shape[0], -1, encoder.feature_dim).astype(np.float32)
    encoded = time.perf_counter()
    _write_cached(cache, name, key, features)
    n = images.shape[0]
    log(f"features {cache.name}/{name}: {n} observations rendered in {rendered - start:.1f} s "
        f"({n / max(rendered - start, 1e-9):,.0f}/s), encoded with {encoder.name} in {encoded - rendered:.1f} s "
        f"({n / max(encoded - rendered, 1e-9):,.0f}/s)")
    return features


def load_bank(protocol: AuditProtocol, adapter: Adapter, encoder: Encoder | None, name: str, regime: str | None, bank_dir: Path,
              shards: tuple[int, ...], cache: Path, log: Progress, outcome_views: bool = True, workers: int = 1,
              frames: bool = False) -> BankArrays:
    """One bank's arrays; with no ``encoder`` nothing is encoded (``features`` is None), with
    ``frames`` each base state's rendered frame is kept."""
    factory = EnvFactory(protocol.environment, protocol.backend, regime)
    ids, base, actions, outcomes, features, hashes = [], [], [], [], [], []
    base_frames: list[NDArray[np.uint8]] = []
    for shard in shards:
        manifest, table = read_shard(bank_dir, shard)
        n = table.height
        ids.append(table["state_id"].to_numpy())
        base.append(column_matrix(table["base_state"]))
        actions.append(column_matrix(table["actions"]).reshape(n, protocol.candidates, -1, adapter.env_action_dim))
        outcomes.append(column_matrix(table["outcomes"]).reshape(n, protocol.candidates, -1))
        if encoder is not None:
            features.append(shard_features(adapter, factory, encoder, table, manifest["file"]["sha256"], cache,
                                           f"shard-{shard:05d}", log, outcome_views, workers))
        if frames:
            base_frames.append(shard_frames(adapter, factory, table, manifest["file"]["sha256"], cache, f"shard-{shard:05d}",
                                            log, workers))
        hashes.append(manifest["file"]["sha256"])
    return BankArrays(name, regime, np.concatenate(ids), np.concatenate(base), np.concatenate(actions),
                      np.concatenate(outcomes), np.concatenate(features) if encoder is not None else None, tuple(hashes),
                      np.concatenate(base_frames) if frames else None)


def digest_arrays(*arrays: NDArray[Any]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(str(a.dtype).encode() + str(a.shape).encode() + np.ascontiguousarray(a).tobytes())
    return h.hexdigest()
