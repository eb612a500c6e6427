"""Banks as arrays, and their frozen visual features.

A :class:`BankArrays` holds one bank's states in shard order: base states, candidate actions,
realized outcomes, and the encoder's pooled features of the base observation and of each
candidate's outcome observation. Features are cached per shard beside the run, keyed by the
shard table's SHA-256 and the encoder's identity (name, weights SHA-256, input size), and
re-hashed on every read.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import sha256_file, write_atomically, write_text_atomically
from wmaudit.adapters import Adapter
from wmaudit.banks import BankConfig, generate_bank, read_shard
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol as AuditProtocol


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
    features: NDArray[np.float32]  # (N, 1 + C, D): base observation, then each candidate's outcome
    shard_sha256: tuple[str, ...]

    @property
    def states(self) -> int:
        return int(self.base.shape[0])

    def take(self, rows: slice) -> BankArrays:
        return BankArrays(self.name, self.regime, self.state_ids[rows], self.base[rows], self.actions[rows],
                          self.outcomes[rows], self.features[rows], self.shard_sha256)


def bank_names(protocol: AuditProtocol) -> list[tuple[str, str | None]]:
    """(bank name, regime): PushT has one bank; PyBullet one per declared regime."""
    if protocol.environment == "pybullet":
        return [(regime.replace("+", "-"), regime) for regime in protocol.regimes]
    return [(protocol.environment, None)]


def bank_config(protocol: AuditProtocol, regime: str | None) -> BankConfig:
    horizon = protocol.horizon
    if regime is not None:
        from wmaudit.envs.pybullet_push import REGIMES

        horizon = REGIMES[regime].horizon
    return BankConfig(protocol=protocol.id, seed=protocol.shard_seed, states_per_shard=protocol.states_per_shard,
                      candidates=protocol.candidates, horizon=horizon)


@dataclass(frozen=True)
class EnvFactory:
    """Picklable environment factory (bank generation may spawn workers)."""

    environment: str
    backend: str
    regime: str | None

    def __call__(self) -> Any:
        from wmaudit.adapters import adapter

        return adapter(self.environment).make_env(self.backend, self.regime)


def ensure_bank(protocol: AuditProtocol, regime: str | None, out: Path, shards: tuple[int, ...], log: Log,
                workers: int = 1) -> None:
    factory = EnvFactory(protocol.environment, protocol.backend, regime)
    generate_bank(factory, bank_config(protocol, regime), out, shards, workers=workers, progress=log)


def _matrix(series: Any) -> NDArray[np.float64]:
    """A list/array column as one float64 array (rows first)."""
    values = series.to_numpy()
    if values.dtype == object:
        values = np.stack(list(values))
    return np.asarray(values, dtype=np.float64)


def _images(adapter: Adapter, env: Any, base: NDArray[np.float64], outcomes: NDArray[np.float64]) -> NDArray[np.uint8]:
    states = adapter.outcome_state(outcomes, base)  # (N, C, S)
    frames = []
    for i in range(base.shape[0]):
        frames.append(env.render(base[i], adapter.render_size))
        frames.extend(env.render(states[i, c], adapter.render_size) for c in range(states.shape[1]))
    return np.stack(frames)


def _encoder_key(encoder: Encoder) -> dict[str, Any]:
    return {"encoder": encoder.name, "weights_sha256": encoder.weights_sha256, "input_size": encoder.input_size}


def shard_features(adapter: Adapter, env: Any, encoder: Encoder, table: Any, shard_sha: str, cache: Path, name: str,
                   log: Log) -> NDArray[np.float32]:
    meta_path, array_path = cache / f"{name}.json", cache / f"{name}.npy"
    key = {"shard_sha256": shard_sha, **_encoder_key(encoder), "render_size": adapter.render_size}
    if meta_path.is_file() and array_path.is_file():
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("key") == key and sha256_file(array_path) == meta.get("sha256"):
                return np.load(array_path)
        except ValueError:
            pass
    base = _matrix(table["base_state"])
    candidates = _matrix(table["outcomes"]).reshape(base.shape[0], -1, len(adapter.family.outcome_fields))
    images = _images(adapter, env, base, candidates)
    features = encoder.encode(images).reshape(base.shape[0], 1 + candidates.shape[1], -1).astype(np.float32)
    def save(staging: Path) -> None:
        with staging.open("wb") as handle:
            np.save(handle, features)

    write_atomically(array_path, save)
    write_text_atomically(meta_path, json.dumps({"key": key, "sha256": sha256_file(array_path)}, indent=2) + "\n")
    log(f"features {cache.name}/{name}: {images.shape[0]} observations encoded with {encoder.name}")
    return features


def load_bank(protocol: AuditProtocol, adapter: Adapter, encoder: Encoder, name: str, regime: str | None, bank_dir: Path,
              shards: tuple[int, ...], cache: Path, log: Log) -> BankArrays:
    env = EnvFactory(protocol.environment, protocol.backend, regime)()
    ids, base, actions, outcomes, features, hashes = [], [], [], [], [], []
    try:
        for shard in shards:
            manifest, table = read_shard(bank_dir, shard)
            n = table.height
            ids.append(table["state_id"].to_numpy())
            base.append(_matrix(table["base_state"]))
            actions.append(_matrix(table["actions"]).reshape(n, protocol.candidates, -1, adapter.env_action_dim))
            outcomes.append(_matrix(table["outcomes"]).reshape(n, protocol.candidates, -1))
            features.append(shard_features(adapter, env, encoder, table, manifest["file"]["sha256"], cache, f"shard-{shard:05d}", log))
            hashes.append(manifest["file"]["sha256"])
    finally:
        close = getattr(env, "close", None)
        if close is not None:
            close()
    return BankArrays(name, regime, np.concatenate(ids), np.concatenate(base), np.concatenate(actions),
                      np.concatenate(outcomes), np.concatenate(features), tuple(hashes))


def digest_arrays(*arrays: NDArray[Any]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(str(a.dtype).encode() + str(a.shape).encode() + np.ascontiguousarray(a).tobytes())
    return h.hexdigest()
