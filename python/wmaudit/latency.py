"""The latency ledger: measured per-decision-unit component latencies and the machine they
were measured on.

The protocol's measurement: ``warmups`` untimed calls, then ``rounds`` rounds of ``repeats``
timed calls cycling over ``queries`` sampled decision units; a component's latency is the
median of the round medians, and its p90 (a sealed sensitivity) the median of the round 90th
percentiles. Components that run on the CPU are measured single-threaded by the caller.

:func:`measure_interleaved` times several components round-robin — round 1 of every component,
then round 2 of every component, the starting component rotating — so that drift of the
machine over the minutes a ledger takes hits every component alike instead of whichever was
measured last. Each component records its round spread (``(max − min) / median`` of its round
medians).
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
from numpy.typing import NDArray

from wmaudit._files import write_text_atomically
from wmaudit.errors import ArgumentError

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
    #: ``(max − min) / median`` of the round medians: how much the rounds disagreed.
    round_spread: float = 0.0


def _check(queries: int, warmups: int, rounds: int, repeats: int) -> None:
    for label, value in (("queries", queries), ("rounds", rounds), ("repeats", repeats)):
        if value < 1:
            raise ArgumentError(f"{label}: must be at least 1, got {value}")
    if warmups < 0:
        raise ArgumentError(f"warmups: must be >= 0, got {warmups}")


def _round(call: Callable[[int], Any], start: int, repeats: int, queries: int, clock: Callable[[], int]) -> NDArray[np.float64]:
    samples = np.empty(repeats)
    for r in range(repeats):
        begin = clock()
        call((start + r) % queries)
        samples[r] = (clock() - begin) / 1e6
    return samples


def _component(name: str, rounds: list[NDArray[np.float64]], warmups: int, repeats: int, queries: int) -> Component:
    medians = [float(np.median(samples)) for samples in rounds]
    p90s = [float(np.quantile(samples, 0.9)) for samples in rounds]
    median = float(np.median(medians))
    spread = (max(medians) - min(medians)) / median if median > 0 else 0.0
    return Component(name, median, float(np.median(p90s)), tuple(medians), warmups, len(rounds), repeats, queries, spread)


def measure_interleaved(
    calls: Mapping[str, Callable[[int], Any]],
    *,
    queries: int,
    warmups: int = 200,
    rounds: int = 7,
    repeats: int = 1000,
    clock: Callable[[], int] = time.perf_counter_ns,
) -> dict[str, Component]:
    """Time every ``call(query_index)`` of ``calls`` with the protocol's measurement, their
    rounds interleaved round-robin (the first component of round ``k`` is component ``k``
    modulo their number). Warm-ups run for every component before the first timed round."""
    _check(queries, warmups, rounds, repeats)
    names = list(calls)
    for name in names:
        for k in range(warmups):
            calls[name](k % queries)
    samples: dict[str, list[NDArray[np.float64]]] = {name: [] for name in names}
    for k in range(rounds):
        for name in names[k % len(names):] + names[:k % len(names)]:
            samples[name].append(_round(calls[name], k * repeats, repeats, queries, clock))
    return {name: _component(name, samples[name], warmups, repeats, queries) for name in names}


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
    return measure_interleaved({name: call}, queries=queries, warmups=warmups, rounds=rounds, repeats=repeats,
                               clock=clock)[name]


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
            raise ArgumentError(f"{path}: not a readable latency ledger ({err})") from None
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise ArgumentError(f"{path}: format: expected {FORMAT!r}")
        try:
            components = {
                name: Component(**{**c, "round_medians_ms": tuple(c["round_medians_ms"])}) for name, c in raw["components"].items()
            }
        except (KeyError, TypeError) as err:
            raise ArgumentError(f"{path}: components: malformed entry ({err})") from None
        return cls(components, raw.get("machine", {}))
