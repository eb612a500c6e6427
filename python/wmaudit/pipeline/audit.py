"""The audit stage: every frozen policy on the sealed audit banks.

Runs only under a seal that still holds. The audit banks are generated after the seal, into a
directory claimed for it; frozen artifacts are loaded only after their bytes match the sealed
hashes. Router scores are float32, every escalation mask is replayed from the sealed threshold
strings (``wmaudit.replay_thresholds``) and its digest recorded.

Frozen models (:mod:`wmaudit.models.frozen`) are loaded from the run's copy of their weights
files, refused unless the bytes read hash to both the seal's and the development's record; they
predict the audit banks' states as they are (routers see the state features).

Output: ``rows.parquet`` in the release's canonical order (bank, checkpoint, state, task) with
both regrets, every router's score and the task's profile; ``audit.json`` with the masks.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from wmaudit._files import write_text_atomically
from wmaudit.adapters import Adapter
from wmaudit.errors import ArgumentError
from wmaudit.evaluation.bank_data import BankArrays
from wmaudit.evaluation.interface_rows import margin_scores, router_rows
from wmaudit.evaluation.model_views import ModelView, frozen_view, latents, model_view, state_latents, true_losses
from wmaudit.evaluation.quality import checkpoint_record, random_candidate_regret
from wmaudit.linalg import PCA, Ridge
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol
from wmaudit.routing import interfaces, routers
from wmaudit.routing.policies import MARGIN_ROUTER
from wmaudit.stats import mask_digest, replay_thresholds


def sealed_hashes(seal_record: Mapping[str, Any]) -> dict[str, str]:
    """Artifact name → sealed SHA-256."""
    return {entry["name"]: entry["sha256"] for entry in seal_record["artifacts"]}


def _load_json(path: Path, expected: str) -> Any:
    import hashlib

    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != expected:
        raise ArgumentError(f"{path}: changed since the seal")
    return json.loads(data)


def profile_names(adapter: Adapter) -> list[str]:
    """Each task's weight profile (PushT: its loss; PyBullet: its geometry)."""
    return [name.split("/", 1)[1] for name in adapter.family.tasks]


def audit(protocol: Protocol, adapter: Adapter, develop_dir: Path, seal_record: Mapping[str, Any], banks: list[BankArrays],
          out: Path, log: Log, device: str | None = None, weights_root: Path | None = None) -> dict[str, Any]:
    """Every policy on the sealed audit ``banks``; ``weights_root`` is where the run's copies of
    frozen models' weights files are (needed only for a protocol that names frozen models)."""
    hashes = sealed_hashes(seal_record)
    develop = json.loads((develop_dir / "develop.json").read_text())
    frozen, lat, realized = frozen_inputs(protocol, adapter, develop_dir, hashes, develop, banks, device, weights_root)
    masks: list[dict[str, Any]] = []
    per_seed: dict[int, dict[str, NDArray[Any]]] = {}
    quality: list[dict[str, Any]] = []
    for seed in protocol.checkpoint_seeds:
        per_seed[seed], checkpoint_quality = _score_checkpoint(protocol, adapter, frozen, seed, lat, banks, realized)
        quality.append(checkpoint_quality)
        for entry in seal_record["thresholds"]:
            policy = entry["policy"]
            if entry["checkpoint"] != seed or f"score.{policy}" not in per_seed[seed]:
                continue
            mask = replay_thresholds(per_seed[seed][f"score.{policy}"], entry["threshold"])
            masks.append({**entry, "escalations": int(mask.sum()), "rows": int(mask.size), "mask_sha256": mask_digest(mask)})
        log(f"audit: checkpoint pair {seed}: Medium regret {per_seed[seed]['regret_medium'].mean():.5f}, "
            f"Full regret {per_seed[seed]['regret_full'].mean():.5f}")
    table = _rows_table(protocol, adapter, banks, per_seed)
    out.mkdir(parents=True, exist_ok=True)
    table.write_parquet(out / "rows.parquet")
    record = {"format": "wmaudit-audit/1", "protocol": protocol.id, "rows": table.height,
              "banks": [{"name": b.name, "regime": b.regime, "states": b.states, "shards_sha256": list(b.shard_sha256)} for b in banks],
              "masks": masks,
              "model_quality": {"fields": list(adapter.consequence_fields),
                                "random_candidate_regret": random_candidate_regret(realized), "per_checkpoint": quality}}
    write_text_atomically(out / "audit.json", json.dumps(record, indent=2, sort_keys=True) + "\n")
    return record


def frozen_inputs(protocol: Protocol, adapter: Adapter, develop_dir: Path, hashes: Mapping[str, str],
                  develop: Mapping[str, Any], banks: list[BankArrays], device: str | None,
                  weights_root: Path | None) -> tuple[Frozen, list[Any], list[NDArray[np.float64]]]:
    """The frozen development under ``develop_dir`` (each file refused unless it hashes to
    ``hashes``, seal name → SHA-256), and ``banks``' latents and realized losses, as the audit
    reads them."""
    projection = None
    if "develop/projection.json" in hashes:
        projection = interfaces.StateProjection.from_dict(_load_json(develop_dir / "projection.json", hashes["develop/projection.json"]))
    frozen = Frozen(develop_dir, hashes, develop["routers"], projection, device, plugins=protocol.architectures,
                    protocol=protocol, weights_root=weights_root, develop=develop)
    if protocol.frozen_capacities:
        lat = [state_latents(adapter, b) for b in banks]
    else:
        pca = PCA.from_dict(_load_json(develop_dir / "pca.json", hashes["develop/pca.json"]))
        lat = [latents(adapter, pca, b) for b in banks]
    return frozen, lat, [true_losses(adapter, b) for b in banks]


def scored_rows(protocol: Protocol, adapter: Adapter, develop_dir: Path, hashes: Mapping[str, str],
                develop: Mapping[str, Any], banks: list[BankArrays], device: str | None = None,
                weights_root: Path | None = None) -> pl.DataFrame:
    """``banks`` scored by the frozen development exactly as :func:`audit` scores the audit
    banks (the same functions, float32 router scores), in the same rows table: what the
    planner's pseudo-audits are drawn from (``develop/planning/rows.parquet``)."""
    frozen, lat, realized = frozen_inputs(protocol, adapter, develop_dir, hashes, develop, banks, device, weights_root)
    per_seed = {seed: _score_checkpoint(protocol, adapter, frozen, seed, lat, banks, realized)[0]
                for seed in protocol.checkpoint_seeds}
    return _rows_table(protocol, adapter, banks, per_seed)


@dataclass(frozen=True)
class Frozen:
    """Where the sealed development's models, calibrators and routers are, and their sealed hashes."""

    develop_dir: Path
    hashes: Mapping[str, str]
    routers: list[str]
    projection: interfaces.StateProjection | None
    device: str | None
    #: ``module:object`` architectures the protocol declares (the only ones a checkpoint may name).
    plugins: tuple[str, ...] = ()
    #: For frozen models: the protocol, where the weights files are, and the development record.
    protocol: Protocol | None = None
    weights_root: Path | None = None
    develop: Mapping[str, Any] | None = None

    def view(self, adapter: Adapter, capacity: str, seed: int, lat: list[Any], banks: list[BankArrays],
             realized: list[NDArray[np.float64]]) -> list[ModelView]:
        if self.protocol is not None and capacity in self.protocol.frozen_capacities:
            return self._frozen_view(adapter, capacity, seed, banks, realized)
        from wmaudit.models.predictors import FrozenPredictor

        name = f"models/{capacity}-{seed}.safetensors"
        predictor = FrozenPredictor.load(self.develop_dir / name, self.hashes[f"develop/{name}"], self.device,
                                          plugins=self.plugins)
        calibration = f"calibrators/{capacity}-{seed}.json"
        calibrator = Ridge.from_dict(_load_json(self.develop_dir / calibration, self.hashes[f"develop/{calibration}"]))
        return [model_view(adapter, predictor, calibrator, one, b, r) for one, b, r in zip(lat, banks, realized)]

    def _frozen_view(self, adapter: Adapter, capacity: str, seed: int, banks: list[BankArrays],
                     realized: list[NDArray[np.float64]]) -> list[ModelView]:
        """A frozen model's decisions on the audit banks: loaded from the weights file whose bytes
        hash to what the seal and the development recorded, calibrated if it was."""
        from wmaudit.pipeline.frozen_load import load_frozen

        assert self.protocol is not None and self.develop is not None
        if self.weights_root is None:
            raise ArgumentError(f"{self.protocol.path}: models.{capacity}: a frozen model needs its weights files' folder")
        index = self.protocol.checkpoint_seeds.index(seed)
        rel = self.protocol.frozen(capacity).weights_for(index)
        record = next(m for m in self.develop["models"] if m["capacity"] == capacity)
        developed = next(w for w in record["frozen"]["weights"] if w["checkpoint"] == seed)
        sealed = self.hashes.get(f"weights/{rel}")
        if developed["path"] != rel or sealed != developed["sha256"]:
            raise ArgumentError(f"{self.weights_root / rel}: models.{capacity}.weights of checkpoint {seed} is not the "
                                f"file the development used ({developed['path']}, sha256 {developed['sha256'][:12]}…)")
        model, _, _, _ = load_frozen(self.protocol, adapter, capacity, index, self.weights_root, sha256=sealed)
        calibrator = None
        if record["frozen"]["calibrate"]:
            calibration = f"calibrators/{capacity}-{seed}.json"
            calibrator = Ridge.from_dict(_load_json(self.develop_dir / calibration, self.hashes[f"develop/{calibration}"]))
        return [frozen_view(adapter, model, calibrator, b, r) for b, r in zip(banks, realized)]

    def router(self, policy: str, seed: int) -> Any:
        name = f"routers/{policy}-{seed}.json"
        return routers.load_router(self.develop_dir / name, self.hashes[f"develop/{name}"])


def _score_checkpoint(protocol: Protocol, adapter: Adapter, frozen: Frozen, seed: int, lat: list[Any], banks: list[BankArrays],
                      realized: list[NDArray[np.float64]]) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Both regrets and every router's float32 score for one checkpoint pair, bank after bank,
    and how well its two models inform decisions."""
    medium = frozen.view(adapter, "medium", seed, lat, banks, realized)
    full = frozen.view(adapter, "full", seed, lat, banks, realized)
    out = {"regret_medium": np.concatenate([m.regret.ravel() for m in medium]),
           "regret_full": np.concatenate([f.regret.ravel() for f in full])}
    for policy in frozen.routers:
        model = frozen.router(policy, seed)
        out[f"score.{policy}"] = np.concatenate([routers.scores(model, router_rows(policy, adapter, one, m, frozen.projection, slice(None)))
                                                 for one, m in zip(lat, medium)])
    if MARGIN_ROUTER in protocol.policies_used:
        out[f"score.{MARGIN_ROUTER}"] = np.concatenate([margin_scores(m) for m in medium])
    return out, checkpoint_record(adapter, seed, {"medium": medium, "full": full}, banks, realized)


def _rows_table(protocol: Protocol, adapter: Adapter, banks: list[BankArrays],
                per_seed: Mapping[int, Mapping[str, NDArray[Any]]]) -> pl.DataFrame:
    """The rows in the release's canonical order: bank, checkpoint, state, task."""
    tasks = len(adapter.family.tasks)
    frames = []
    profiles = profile_names(adapter)
    at = 0
    for b in banks:
        rows = b.states * tasks
        for r, seed in enumerate(protocol.checkpoint_seeds):
            block = {name: values[at:at + rows] for name, values in per_seed[seed].items()}
            frames.append(pl.DataFrame({
                "bank": [b.name] * rows, "checkpoint": np.full(rows, r, np.int64),
                "state": np.repeat(np.arange(b.states, dtype=np.int64), tasks),
                "task": np.tile(np.arange(tasks, dtype=np.int64), b.states),
                "state_id": np.repeat(b.state_ids, tasks), "profile": [profiles[t] for t in range(tasks)] * b.states,
                **block,
            }))
        at += rows
    return pl.concat(frames)
