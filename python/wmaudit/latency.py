"""The latency ledger: measured per-decision-unit component latencies and the machine they
were measured on.

The protocol's measurement: ``warmups`` untimed calls, then ``rounds`` rounds of ``repeats``
timed calls cycling over ``queries`` sampled decision units; a component's latency is the
median of the round medians, and its p90 (a sealed sensitivity) the median of the round 90th
percentiles. Components that run on the CPU are measured single-threaded by the caller.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit._files import write_text_atomically

FORMAT = "wmaudit-latency-ledger/1"


@dataclass(frozen=True)
class Component:
    name: str
    median_ms: float
    p90_ms: float
    round_medians_ms: tuple[float, ...]
    warmups: int
    rounds: int
    repeats: int
    queries: int


def measure(
    name: str,
    call: Callable[[int], Any],
    *,
    queries: int,
    warmups: int = 200,
    rounds: int = 7,
    repeats: int = 1000,
    clock: Callable[[], int] = time.perf_counter_ns,
) -> Component:
    """Time ``call(query_index)`` for ``query_index`` cycling over ``range(queries)``."""
    for label, value in (("queries", queries), ("rounds", rounds), ("repeats", repeats)):
        if value < 1:
            raise ValueError(f"{label}: must be at least 1, got {value}")
    if warmups < 0:
        raise ValueError(f"warmups: must be >= 0, got {warmups}")
    for k in range(warmups):
        call(k % queries)
    medians, p90s = [], []
    k = 0
    for _ in range(rounds):
        samples = np.empty(repeats)
        for r in range(repeats):
            start = clock()
            call(k % queries)
            samples[r] = (clock() - start) / 1e6
            k += 1
        medians.append(float(np.median(samples)))
        p90s.append(float(np.quantile(samples, 0.9)))
    return Component(name, float(np.median(medians)), float(np.median(p90s)), tuple(medians), warmups, rounds, repeats, queries)


def hardware() -> dict[str, Any]:
    """CPU model, thread count, GPU (when torch sees one) and library versions."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    libraries = {}
    for package in ("wmaudit", "numpy", "polars", "torch", "timm", "scikit-learn"):
        try:
            libraries[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    gpu = None
    if "torch" in libraries:
        try:
            import torch

            if torch.cuda.is_available():
                gpu = torch.cuda.get_device_name(0)
        except Exception:  # a broken CUDA install must not break the ledger
            gpu = None
    return {"cpu": cpu, "threads": os.cpu_count(), "gpu": gpu, "python": platform.python_version(), "libraries": libraries}


@dataclass(frozen=True)
class Ledger:
    components: Mapping[str, Component]
    machine: dict[str, Any] = field(default_factory=hardware)

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "machine": self.machine,
                "components": {k: asdict(v) for k, v in sorted(self.components.items())}}

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write atomically (staging file, then rename)."""
        return write_text_atomically(path, json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Ledger:
        path = Path(path)
        try:
            raw = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: not a readable latency ledger ({err})") from None
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise ValueError(f"{path}: format: expected {FORMAT!r}")
        try:
            components = {
                name: Component(**{**c, "round_medians_ms": tuple(c["round_medians_ms"])}) for name, c in raw["components"].items()
            }
        except (KeyError, TypeError) as err:
            raise ValueError(f"{path}: components: malformed entry ({err})") from None
        return cls(components, raw.get("machine", {}))
