"""Write a ``wmaudit-release/1`` directory: one Parquet rows table and ``manifest.json``.

The directory is assembled in a staging directory beside the target and renamed into place,
so a reader never sees a half-written release.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from typing import Any

import numpy as np
import polars as pl
from numpy.typing import ArrayLike, NDArray

from wmaudit._core import __version__
from wmaudit._files import sha256_file
from wmaudit.gates import passes
from wmaudit.release import compute
from wmaudit.release.manifest import FORMAT, KEY_COLUMNS, ManifestError, load_manifest
from wmaudit.routing.policies import routed_cost
from wmaudit.stats import mask_digest, serialize_threshold
from wmaudit.stats.bootstrap import BootstrapResult, bootstrap
from wmaudit.stats.thresholds import replay_per_checkpoint

ROWS_FILE = "arrays/rows.parquet"


@dataclass(frozen=True)
class FixedPolicy:
    """A policy whose per-row cost is given (Fixed Medium, Fixed Full, clairvoyant, ...)."""

    name: str
    cost: str


@dataclass(frozen=True)
class ThresholdPolicy:
    """A router that escalates a row when ``score > float32(threshold)``; its cost is the
    ``escalated`` column there and the ``default`` column elsewhere."""

    name: str
    score: str
    #: One serialized threshold, or one per checkpoint.
    threshold: str | Sequence[str]
    escalated: str
    default: str

    @property
    def cost(self) -> str:
        return f"{self.name}.cost"


@dataclass(frozen=True)
class ComparisonSpec:
    name: str
    candidate: str
    reference: str
    scheme: str
    seed: int
    reps: int = 20_000
    interval: tuple[float, float] = (0.025, 0.975)
    alpha: float = 0.05
    family_size: int = 1


@dataclass(frozen=True)
class GateSpec:
    name: str
    comparison: str
    kind: str
    bound: float = 0.0


def write_release(
    out_dir: str | os.PathLike[str],
    *,
    banks: Sequence[tuple[str, int]],
    checkpoints: int,
    tasks: int,
    columns: Mapping[str, ArrayLike],
    policies: Sequence[FixedPolicy | ThresholdPolicy],
    comparisons: Sequence[ComparisonSpec],
    gates: Sequence[GateSpec] = (),
    study: Mapping[str, str] | None = None,
) -> Path:
    """Compute every recorded statistic from ``columns`` (one value per row, rows in the
    canonical order bank, checkpoint, state, task) and write the release; returns the
    manifest path. ``out_dir`` must not exist yet."""
    out = Path(out_dir)
    if out.exists():
        raise FileExistsError(f"{out}: already exists; a release is written once")
    rows = _rows_table(compute.expected_keys(banks, checkpoints, tasks), columns)
    rows, recorded_policies, costs = _record_policies(rows, policies, checkpoints)
    recorded_comparisons, results = _record_comparisons(comparisons, costs, banks, checkpoints, tasks)
    recorded_gates = _record_gates(gates, results)
    design = {"checkpoints": checkpoints, "tasks": tasks, "banks": [{"name": n, "states": s} for n, s in banks]}
    manifest = {
        "format": FORMAT,
        "created_by": {"package": "wmaudit", "version": __version__},
        "study": dict(study or {}),
        "files": [],
        "rows": ROWS_FILE,
        "design": design,
        "policies": recorded_policies,
        "comparisons": recorded_comparisons,
        "gates": recorded_gates,
    }
    return _write_directory(out, rows, manifest)


def _rows_table(keys: pl.DataFrame, columns: Mapping[str, ArrayLike]) -> pl.DataFrame:
    rows = keys
    for name, values in columns.items():
        if name in KEY_COLUMNS:
            raise ValueError(f"columns: {name!r} is a key column")
        array = np.asarray(values)
        if array.shape != (rows.height,):
            raise ValueError(f"columns[{name!r}]: needs one value per row ({rows.height}), got shape {array.shape}")
        rows = rows.with_columns(pl.Series(name, array))
    return rows


def _record_policies(
    rows: pl.DataFrame, policies: Sequence[FixedPolicy | ThresholdPolicy], checkpoints: int
) -> tuple[pl.DataFrame, list[dict[str, Any]], dict[str, NDArray[np.float64]]]:
    """Every policy's cost column (routers: replayed from their scores and thresholds), and its
    manifest entry."""
    recorded, costs = [], {}
    for policy in policies:
        if isinstance(policy, ThresholdPolicy):
            threshold: str | list[str]
            if isinstance(policy.threshold, str):
                threshold = policy.threshold
            else:
                threshold = [t if isinstance(t, str) else serialize_threshold(t) for t in policy.threshold]
                if len(threshold) != checkpoints:
                    raise ValueError(f"policy {policy.name}: {len(threshold)} thresholds for {checkpoints} checkpoints")
            mask = replay_per_checkpoint(compute.value_column(rows, policy.score, np.float32), threshold,
                                         rows["checkpoint"].to_numpy())
            cost = routed_cost(mask, compute.value_column(rows, policy.escalated, np.float64),
                               compute.value_column(rows, policy.default, np.float64))
            rows = rows.with_columns(pl.Series(policy.cost, cost))
            recorded.append({"name": policy.name, "cost": policy.cost, "score": policy.score, "threshold": threshold,
                             "escalated": policy.escalated, "default": policy.default,
                             "mask_sha256": mask_digest(mask), "escalations": int(mask.sum())})
        else:
            cost = compute.value_column(rows, policy.cost, np.float64)
            recorded.append({"name": policy.name, "cost": policy.cost})
        costs[policy.name] = cost
    return rows, recorded, costs


def _record_comparisons(
    comparisons: Sequence[ComparisonSpec], costs: Mapping[str, NDArray[np.float64]], banks: Sequence[tuple[str, int]],
    checkpoints: int, tasks: int,
) -> tuple[list[dict[str, Any]], dict[str, tuple[BootstrapResult, list[NDArray[np.float64]]]]]:
    recorded, results = [], {}
    for spec in comparisons:
        if spec.candidate not in costs or spec.reference not in costs:
            raise ValueError(f"comparison {spec.name}: candidate and reference must be listed policies")
        diff = compute.difference_banks(costs[spec.candidate], costs[spec.reference], banks, checkpoints, tasks)
        result = bootstrap(spec.scheme, diff, reps=spec.reps, seed=spec.seed, interval=spec.interval, alpha=spec.alpha,
                           family_size=spec.family_size)
        results[spec.name] = (result, diff)
        recorded.append(
            {"name": spec.name, "candidate": spec.candidate, "reference": spec.reference, "scheme": result.scheme,
             "seed": spec.seed, "reps": spec.reps, "interval": list(spec.interval), "alpha": spec.alpha,
             "family_size": spec.family_size, "rng": result.rng,
             "recorded": {"point": result.point, "low": result.low, "high": result.high, "upper": result.upper}}
        )
    return recorded, results


def _record_gates(
    gates: Sequence[GateSpec], results: Mapping[str, tuple[BootstrapResult, list[NDArray[np.float64]]]]
) -> list[dict[str, Any]]:
    recorded = []
    for gate in gates:
        if gate.comparison not in results:
            raise ValueError(f"gate {gate.name}: {gate.comparison!r} is not a listed comparison")
        ok = passes(gate.kind, gate.bound, compute.gate_statistics(*results[gate.comparison]))
        recorded.append({"name": gate.name, "comparison": gate.comparison, "kind": gate.kind,
                         "bound": gate.bound, "verdict": "pass" if ok else "fail"})
    return recorded


def _write_directory(out: Path, rows: pl.DataFrame, manifest: dict[str, Any]) -> Path:
    """Write the rows table and the manifest into a staging directory beside ``out``, check the
    manifest against the schema, and rename the directory into place."""
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".staging", dir=out.parent))
    try:
        (staging / "arrays").mkdir()
        rows.write_parquet(staging / ROWS_FILE)
        manifest["files"] = [{"path": ROWS_FILE, "bytes": (staging / ROWS_FILE).stat().st_size,
                              "sha256": sha256_file(staging / ROWS_FILE)}]
        (staging / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        load_manifest(staging / "manifest.json")  # what we write must pass our own schema
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out / "manifest.json"


__all__ = ["ComparisonSpec", "FixedPolicy", "GateSpec", "ManifestError", "ThresholdPolicy", "write_release"]
