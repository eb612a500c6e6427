"""Measure the latency ledger's components on the real frozen parts.

Decision unit: one state, one task, all candidates. Queries are sampled (seeded) from the
validation rows. Components, per checkpoint seed where they depend on it:

- ``medium/<seed>``, ``full/<seed>``: predictor forward for every candidate (on the GPU when
  one is present), calibrator and decoding to outcome fields; for a frozen model
  (:mod:`wmaudit.models.frozen`) the user's own ``predict`` call on the one state and all its
  candidates, then its declared calibrator (if any) and decoding, timed the same way;
- ``task``: the task's losses over the candidates and the first-minimum decision;
- ``margin``: Medium's best-to-second margin;
- ``router:<interface>/<seed>``: building the interface row and scoring it.

Every component runs with one torch and one BLAS thread, pinned to one CPU core where the
OS allows it (recorded in the ledger's ``machine.measurement``), and the rounds of all
components are interleaved round-robin (:func:`wmaudit.latency.measure_interleaved`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from wmaudit.adapters import Adapter
from wmaudit.evaluation.bank_data import BankArrays
from wmaudit.evaluation.interface_rows import interface_inputs
from wmaudit.evaluation.model_views import Latents, ModelView, calibrator_inputs
from wmaudit.latency import Ledger, hardware, measure_interleaved
from wmaudit.linalg import Ridge
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol
from wmaudit.routing import interfaces
from wmaudit.routing.policies import SCORE_ROUTERS


def _queries(protocol: Protocol, banks: list[BankArrays], rows: slice, tasks: int) -> list[tuple[int, int, int]]:
    rng = np.random.default_rng([protocol.shard_seed, 0x1A7E])
    pool = [(k, i) for k, b in enumerate(banks) for i in range(*rows.indices(b.states))]
    picks = rng.choice(len(pool), size=protocol.latency["queries"], replace=len(pool) < protocol.latency["queries"])
    task_picks = rng.integers(0, tasks, size=picks.size)
    return [(pool[p][0], pool[p][1], int(t)) for p, t in zip(picks, task_picks)]


@contextmanager
def _pinned() -> Iterator[dict[str, Any]]:
    """One torch thread, one BLAS thread and (where the OS allows) one CPU core for the
    duration of the measurement; the previous settings come back afterwards."""
    torch: Any
    try:
        import torch
    except ImportError:  # a frozen-model audit may run without torch
        torch = None
    threads = torch.get_num_threads() if torch is not None else 1
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    if torch is not None:
        torch.set_num_threads(1)
    try:
        if affinity:
            os.sched_setaffinity(0, {affinity[0]})
        with threadpool_limits(1):
            yield {"torch_threads": 1, "blas_threads": 1, "cpu_affinity": [affinity[0]] if affinity else None,
                   "rounds": "interleaved round-robin across components"}
    finally:
        if torch is not None:
            torch.set_num_threads(threads)
        if affinity:
            os.sched_setaffinity(0, set(affinity))


def _predictor_calls(adapter: Adapter, banks: list[BankArrays], lat: list[Latents], queries: list[tuple[int, int, int]],
                     predictors: Mapping[tuple[str, int], Any], calibrators: Mapping[tuple[str, int], Ridge]
                     ) -> dict[str, Callable[[int], Any]]:
    from wmaudit.models.frozen import LoadedFrozenModel

    if any(isinstance(p, LoadedFrozenModel) for p in predictors.values()):
        return _frozen_calls(adapter, banks, queries, predictors, calibrators)
    import torch

    calls: dict[str, Callable[[int], Any]] = {}
    for (capacity, seed), predictor in predictors.items():
        calibrator = calibrators[(capacity, seed)]
        device = predictor.device
        z = [torch.from_numpy(lat[k].z[i]).to(device) for k, i, _ in queries]
        a = [torch.from_numpy(np.ascontiguousarray(lat[k].actions[i])).to(device) for k, i, _ in queries]
        ctx = [torch.from_numpy(lat[k].context[i]).to(device) if adapter.context_dim else None for k, i, _ in queries]
        z_np = [lat[k].z[i] for k, i, _ in queries]
        base = [banks[k].base[i] for k, i, _ in queries]

        def forward(j: int, predictor: Any = predictor, calibrator: Ridge = calibrator, z: Any = z, a: Any = a,
                    ctx: Any = ctx, z_np: Any = z_np, base: Any = base) -> Any:
            pred = predictor.forward_fn(z[j], a[j], ctx[j]).cpu().numpy()[None]
            consequence = calibrator.predict(calibrator_inputs(pred, z_np[j][None]))[None]
            return adapter.decode(consequence, base[j][None])

        calls[f"{capacity}/{seed}"] = forward
    return calls


def _frozen_calls(adapter: Adapter, banks: list[BankArrays], queries: list[tuple[int, int, int]],
                  predictors: Mapping[tuple[str, int], Any], calibrators: Mapping[tuple[str, int], Ridge]
                  ) -> dict[str, Callable[[int], Any]]:
    """A frozen model's component: the user's ``predict`` on one state and all its candidates
    (exactly the call the audit makes, batch of one), its calibrator if declared, and decoding."""
    from wmaudit.evaluation.model_views import frozen_observations

    calls: dict[str, Callable[[int], Any]] = {}
    for (capacity, seed), model in predictors.items():
        calibrator = calibrators.get((capacity, seed))
        observed = [frozen_observations(banks[k], model.spec.observation) for k, _, _ in queries]
        obs = [np.ascontiguousarray(observed[j][i:i + 1]) for j, (_, i, _) in enumerate(queries)]
        acts = [np.ascontiguousarray(banks[k].actions[i:i + 1]) for k, i, _ in queries]
        base = [banks[k].base[i][None] for k, i, _ in queries]
        for array in (*obs, *acts):
            array.flags.writeable = False  # what the audit hands the user's predict: read-only

        def forward(j: int, predict: Any = model.model.predict, calibrator: Ridge | None = calibrator, obs: Any = obs,
                    acts: Any = acts, base: Any = base) -> Any:
            consequence = predict(obs[j], acts[j])
            if calibrator is not None:
                consequence = calibrator.predict(consequence[0])[None]
            return adapter.decode(consequence, base[j])

        calls[f"{capacity}/{seed}"] = forward
    return calls


def _decision_calls(protocol: Protocol, adapter: Adapter, banks: list[BankArrays], lat: list[Latents],
                    queries: list[tuple[int, int, int]], views: Mapping[tuple[str, int], list[ModelView]],
                    fitted: Mapping[tuple[str, int], Any], projection: interfaces.StateProjection | None,
                    ) -> dict[str, Callable[[int], Any]]:
    family = adapter.family
    medium0 = views[("medium", protocol.checkpoint_seeds[0])]
    outcomes = [adapter.decode(medium0[k].consequence[i][None], banks[k].base[i][None])[0] for k, i, _ in queries]
    losses = [medium0[k].losses[i, :, t] for k, i, t in queries]

    def task(j: int) -> Any:
        k, i, t = queries[j]
        return int(np.argmin(family.losses(outcomes[j][None], banks[k].base[i][None])[0, :, t]))

    def margin(j: int) -> float:
        ordered = np.sort(losses[j])
        return float(ordered[1] - ordered[0])

    calls: dict[str, Callable[[int], Any]] = {"task": task, "margin": margin}
    for (policy, seed), model in fitted.items():
        interface = interfaces.INTERFACES[SCORE_ROUTERS[policy]]

        def route(j: int, interface: interfaces.Interface = interface, medium: list[ModelView] = views[("medium", seed)],
                  model: Any = model) -> float:
            k, i, t = queries[j]
            one = slice(i, i + 1)
            inputs = interface_inputs(interface, adapter, lat[k].take(one), medium[k].take(one), slice(t, t + 1))
            row = interfaces.build_rows(interface, inputs, states=1, projection=projection)
            return float(np.float32(model.predict(row)[0]))

        calls[f"router:{interface.name}/{seed}"] = route
    return calls


def measure_components(
    protocol: Protocol, adapter: Adapter, banks: list[BankArrays], lat: list[Latents],
    views: Mapping[tuple[str, int], list[ModelView]], predictors: Mapping[tuple[str, int], Any],
    calibrators: Mapping[tuple[str, int], Ridge], fitted: Mapping[tuple[str, int], Any],
    projection: interfaces.StateProjection | None, rows: slice, log: Log,
) -> Ledger:
    settings = {k: protocol.latency[k] for k in ("warmups", "rounds", "repeats")}
    queries = _queries(protocol, banks, rows, len(adapter.family.tasks))
    calls = {**_predictor_calls(adapter, banks, lat, queries, predictors, calibrators),
             **_decision_calls(protocol, adapter, banks, lat, queries, views, fitted, projection)}
    with _pinned() as measurement:
        components = measure_interleaved(calls, queries=len(queries), **settings)
    for name, c in components.items():
        log(f"latency: {name} {c.median_ms:.4f} ms (p90 {c.p90_ms:.4f}, round spread {100 * c.round_spread:.1f}%)")
    return Ledger(components, {**hardware(), "measurement": measurement})
