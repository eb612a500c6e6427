"""Measure the latency ledger's components on the real frozen parts.

Decision unit: one state, one task, all candidates. Queries are sampled (seeded) from the
validation rows. Components, per checkpoint seed where they depend on it:

- ``medium/<seed>``, ``full/<seed>``: predictor forward for every candidate (on the GPU when
  one is present), calibrator and decoding to outcome fields;
- ``task``: the task's losses over the candidates and the first-minimum decision;
- ``margin``: Medium's best-to-second margin;
- ``router:<interface>/<seed>``: building the interface row and scoring it.

Task, margin and router components run single-threaded on the CPU (BLAS and torch limited
to one thread while measuring).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from wmaudit.adapters import Adapter
from wmaudit.latency import Component, Ledger, measure
from wmaudit.linalg import Ridge
from wmaudit.pipeline.data import BankArrays
from wmaudit.pipeline.evaluate import Latents, ModelView, calibrator_inputs
from wmaudit.pipeline.interface_rows import interface_inputs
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


def measure_components(
    protocol: Protocol, adapter: Adapter, banks: list[BankArrays], lat: list[Latents],
    views: Mapping[tuple[str, int], list[ModelView]], predictors: Mapping[tuple[str, int], Any],
    calibrators: Mapping[tuple[str, int], Ridge], fitted: Mapping[tuple[str, int], Any],
    projection: interfaces.StateProjection | None, rows: slice, log: Log,
) -> Ledger:
    import torch

    settings = {k: protocol.latency[k] for k in ("warmups", "rounds", "repeats")}
    family = adapter.family
    queries = _queries(protocol, banks, rows, len(family.tasks))
    q = len(queries)
    components: dict[str, Component] = {}

    def timed(name: str, call: Callable[[int], Any]) -> None:
        components[name] = measure(name, call, queries=q, **settings)
        log(f"latency: {name} {components[name].median_ms:.4f} ms (p90 {components[name].p90_ms:.4f})")

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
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

                timed(f"{capacity}/{seed}", forward)

            first = protocol.checkpoint_seeds[0]
            medium0 = views[("medium", first)]
            outcomes = [adapter.decode(medium0[k].consequence[i][None], banks[k].base[i][None])[0] for k, i, _ in queries]

            def task(j: int) -> Any:
                k, i, t = queries[j]
                return int(np.argmin(family.losses(outcomes[j][None], banks[k].base[i][None])[0, :, t]))

            timed("task", task)
            losses = [medium0[k].losses[i, :, t] for k, i, t in queries]

            def margin(j: int) -> float:
                ordered = np.sort(losses[j])
                return float(ordered[1] - ordered[0])

            timed("margin", margin)

            for (policy, seed), model in fitted.items():
                interface = interfaces.INTERFACES[SCORE_ROUTERS[policy]]
                medium = views[("medium", seed)]

                def route(j: int, interface: interfaces.Interface = interface, medium: list[ModelView] = medium,
                          model: Any = model) -> float:
                    k, i, t = queries[j]
                    one = slice(i, i + 1)
                    inputs = interface_inputs(interface, adapter, lat[k].take(one), medium[k].take(one), slice(t, t + 1))
                    row = interfaces.build_rows(interface, inputs, states=1, projection=projection)
                    return float(np.float32(model.predict(row)[0]))

                timed(f"router:{interface.name}/{seed}", route)
    finally:
        torch.set_num_threads(threads)
    return Ledger(components)
