"""The develop stage: everything the seal freezes, fit on development states only.

Per bank, the development states (shard order) are split as the protocol declares::

    [0, P)                 predictor training        (P = predictor_training_states)
    [P, P + K)             calibration               (K = calibration_states)
    [0, T)                 router training           (T = training_states; holds the two above)
    [T, T + V)             router validation          (V = validation_states; thresholds only)
    [T, T + Pv)            predictor validation       (epoch selection)

Then: PCA of the encoder features (training states), three checkpoint pairs of Medium/Full
predictors, their capacity-specific ridge calibrators (calibration states), the current-state
projection (training states), score routers (training rows), the latency ledger, and
thresholds chosen on validation rows only — for every checkpoint pair, router and price.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import sha256_file, write_text_atomically
from wmaudit.adapters import Adapter
from wmaudit.linalg import PCA, Ridge
from wmaudit.pipeline.data import BankArrays
from wmaudit.pipeline.evaluate import Latents, ModelView, calibrator_inputs, latents, model_view, predicted_latents, true_losses
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol
from wmaudit.routing import interfaces, routers
from wmaudit.routing.policies import SCORE_ROUTERS, path_costs, paths
from wmaudit.stats import select_threshold, serialize_threshold

ARCHITECTURES = {"residual-mlp": "residual-mlp", "token-transformer": "residual-transformer"}
CAPACITIES = ("medium", "full")


@dataclass(frozen=True)
class Split:
    predictor_training: slice
    calibration: slice
    training: slice
    validation: slice
    predictor_validation: slice


def split(protocol: Protocol) -> Split:
    p, k = protocol.predictor_training_states, protocol.calibration_states
    t, v = protocol.training_states, protocol.validation_states
    return Split(slice(0, p), slice(p, p + k), slice(0, t), slice(t, t + v), slice(t, t + protocol.predictor_validation_states))


def needed_policies(protocol: Protocol) -> set[str]:
    used = {protocol.router_candidate}
    for c in protocol.comparisons:
        used |= {c.candidate, c.reference}
    return used


def needed_routers(protocol: Protocol) -> list[str]:
    """Score routers to fit, candidate first."""
    used = needed_policies(protocol) | set(protocol.router_fit)
    return [p for p in dict.fromkeys([protocol.router_candidate, *SCORE_ROUTERS]) if p in used and p in SCORE_ROUTERS]


def predictor_spec(protocol: Protocol, adapter: Adapter, capacity: str) -> Any:
    from wmaudit.models.predictors import PredictorSpec

    model = protocol.medium if capacity == "medium" else protocol.full
    return PredictorSpec(architecture=ARCHITECTURES[model.architecture], width=model.width, layers=model.layers,  # type: ignore[arg-type]
                         heads=model.heads, action_dim=adapter.action_feature_dim, latent_dim=protocol.pca_dim,
                         context_dim=adapter.context_dim)


def _concat(parts: list[NDArray[Any]]) -> NDArray[Any]:
    return np.concatenate(parts, axis=0)


def _transitions(lat: list[Latents], rows: slice) -> Any:
    from wmaudit.models.predictors import PredictorData

    z, a, z_next, context = [], [], [], []
    for one in lat:
        n, c, p = one.actions[rows].shape
        z.append(np.repeat(one.z[rows], c, axis=0))
        a.append(one.actions[rows].reshape(n * c, p))
        z_next.append(one.z_next[rows].reshape(n * c, -1))
        context.append(np.repeat(one.context[rows], c, axis=0))
    ctx = _concat(context)
    return PredictorData(z=_concat(z), a=_concat(a), z_next=_concat(z_next), context=ctx if ctx.shape[1] else None)


def interface_inputs(interface: interfaces.Interface, adapter: Adapter, lat: Latents, medium: ModelView | None,
                     tasks: slice = slice(None)) -> dict[str, NDArray[np.float64]]:
    """Exactly the groups ``interface`` declares — nothing else is handed over — for ``tasks``."""
    available: dict[str, Any] = {"task": adapter.family.descriptors[tasks]}
    if "medium_consequence" in interface.groups:
        assert medium is not None
        available["medium_consequence"] = medium.consequence
        available["medium_losses"] = medium.losses[:, :, tasks]
    if "current_latent" in interface.groups:
        available["current_latent"] = lat.z
        available["candidate_actions"] = lat.actions
    if adapter.context_dim:
        available["context"] = lat.context
    return available


def router_rows(policy: str, adapter: Adapter, lat: Latents, medium: ModelView,
                projection: interfaces.StateProjection | None, states: slice) -> NDArray[np.float64]:
    interface = interfaces.INTERFACES[SCORE_ROUTERS[policy]]
    sub, view = lat.take(states), medium.take(states)
    inputs = interface_inputs(interface, adapter, sub, view)
    return interfaces.build_rows(interface, inputs, states=sub.z.shape[0], projection=projection)


def margin_scores(medium: ModelView) -> NDArray[np.float32]:
    """Medium-margin router score: the negated margin (escalate the least decisive rows)."""
    return (-interfaces.medium_margin(medium.losses)).astype(np.float32)


def rate_matched_threshold(scores: NDArray[np.float32], escalations: int) -> str:
    """A threshold under which at most ``escalations`` rows (exactly, barring ties) score above it."""
    if escalations <= 0:
        return serialize_threshold(np.float32(np.inf))
    if escalations >= scores.size:
        return serialize_threshold(np.float32(-np.inf))
    ordered = np.sort(scores)[::-1]
    return serialize_threshold(ordered[escalations])


def develop(protocol: Protocol, adapter: Adapter, banks: list[BankArrays], encoder_record: Mapping[str, Any], out: Path,
            log: Log, device: str | None = None) -> dict[str, Any]:
    """Fit and freeze everything into ``out`` (a staging directory); returns the record."""
    import torch

    from wmaudit.models.predictors import FrozenPredictor, macs_per_candidate, parameter_count, save_checkpoint, train_predictor
    from wmaudit.models.predictors import build_predictor as build

    s = split(protocol)
    for bank in banks:
        need = protocol.training_states + protocol.validation_states
        if bank.states < need:
            raise ValueError(f"bank {bank.name}: {bank.states} development states, the splits need {need}")
    artifacts: dict[str, str] = {}

    def save_json(name: str, record: Any) -> None:
        path = out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(path, json.dumps(record, indent=2, sort_keys=True) + "\n")
        artifacts[name] = sha256_file(path)

    # Latents: PCA fit on the training states' observations only (base and candidate outcomes).
    train_features = _concat([b.features[s.training].reshape(-1, b.features.shape[2]) for b in banks]).astype(np.float64)
    pca = PCA(protocol.pca_dim).fit(train_features)
    save_json("pca.json", pca.to_dict())
    lat = [latents(adapter, pca, b) for b in banks]
    realized = [true_losses(adapter, b) for b in banks]
    log(f"develop: PCA {train_features.shape[1]} → {protocol.pca_dim} on {train_features.shape[0]} training-state observations")

    # Predictors and calibrators, one pair per checkpoint seed.
    train_rows, val_rows = _transitions(lat, s.predictor_training), _transitions(lat, s.predictor_validation)
    views: dict[tuple[str, int], list[ModelView]] = {}
    frozen_models: dict[tuple[str, int], Any] = {}
    calibrators: dict[tuple[str, int], Ridge] = {}
    models: list[dict[str, Any]] = []
    setup = protocol.training
    (out / "models").mkdir(parents=True, exist_ok=True)
    (out / "calibrators").mkdir(parents=True, exist_ok=True)
    for capacity in CAPACITIES:
        spec = predictor_spec(protocol, adapter, capacity)
        params = parameter_count(build(spec))
        models.append({"capacity": capacity, "architecture": spec.architecture, "spec": spec.to_dict(), "parameters": params,
                       "macs_per_candidate": macs_per_candidate(spec), "checkpoints": list(protocol.checkpoint_seeds)})
        for seed in protocol.checkpoint_seeds:
            bar = iter(log.bar(range(setup["epochs"]), f"{capacity} seed {seed}"))

            def tick(epoch: int, train_mse: float, val_mse: float) -> None:
                next(bar, None)

            ckpt = train_predictor(spec, train_rows, val_rows, seed=seed, epochs=setup["epochs"], batch_size=setup["batch_size"],
                                   lr=setup["learning_rate"], weight_decay=setup["weight_decay"], device=device, progress=tick)
            name = f"models/{capacity}-{seed}.pt"
            artifacts[name] = save_checkpoint(ckpt, out / name)
            frozen = FrozenPredictor(ckpt, device)
            # Calibrator: ridge from [predicted latent, current latent] to the physical consequence.
            x = _concat([calibrator_inputs(predicted_latents(frozen, one.take(s.calibration)), one.z[s.calibration])
                         for one in lat])
            y = _concat([adapter.encode(b.outcomes[s.calibration], b.base[s.calibration]).reshape(-1, len(adapter.consequence_fields))
                         for b in banks])
            calibrator = Ridge(setup["calibrator_alpha"]).fit(x, y)
            save_json(f"calibrators/{capacity}-{seed}.json", calibrator.to_dict())
            frozen_models[(capacity, seed)], calibrators[(capacity, seed)] = frozen, calibrator
            views[(capacity, seed)] = [model_view(adapter, frozen, calibrator, one, b, r) for one, b, r in zip(lat, banks, realized)]
            log(f"develop: {capacity} seed {seed}: epoch {ckpt.selected_epoch} selected (validation MSE "
                f"{ckpt.selected_validation_mse:.4g}), {params:,} parameters")

    # Score routers on training rows, per checkpoint pair; the current-state projection first.
    wanted = needed_routers(protocol)
    projection = None
    block = interfaces.prediction_block_dim(protocol.candidates, len(adapter.consequence_fields))
    if "current-state-actions-router" in wanted:
        projection = interfaces.StateProjection(block).fit(
            _concat([one.z[s.training] for one in lat]), _concat([one.actions[s.training] for one in lat]))
        save_json("projection.json", projection.to_dict())
    (out / "routers").mkdir(parents=True, exist_ok=True)
    fitted: dict[tuple[str, int], Any] = {}
    for seed in protocol.checkpoint_seeds:
        medium, full = views[("medium", seed)], views[("full", seed)]
        target = _concat([(m.regret[s.training] - f.regret[s.training]).ravel() for m, f in zip(medium, full)])
        for policy in wanted:
            x = _concat([router_rows(policy, adapter, one, m, projection, s.training) for one, m in zip(lat, medium)])
            model = routers.fit_router(x, target, hidden=protocol.router_hidden, seed=seed, max_iter=protocol.router_max_iter,
                                       early_stopping=protocol.router_early_stopping)
            name = f"routers/{policy}-{seed}.pkl"
            artifacts[name] = routers.save_router(model, out / name)
            fitted[(policy, seed)] = model
            log(f"develop: router {policy} seed {seed} fit on {x.shape[0]:,} training rows × {x.shape[1]} features")

    # Latency ledger of the real components.
    from wmaudit.pipeline.timing import measure_components

    ledger = measure_components(protocol, adapter, banks, lat, views, frozen_models, calibrators, fitted, projection,
                                s.validation, log)
    ledger.save(out / "latency.json")
    artifacts["latency.json"] = sha256_file(out / "latency.json")
    components = {str(seed): _components(ledger, seed) for seed in protocol.checkpoint_seeds}

    # Thresholds on validation rows only.
    thresholds: list[dict[str, Any]] = []
    validation_summary: list[dict[str, Any]] = []
    for seed in protocol.checkpoint_seeds:
        medium, full = views[("medium", seed)], views[("full", seed)]
        lm = _concat([m.regret[s.validation].ravel() for m in medium])
        lf = _concat([f.regret[s.validation].ravel() for f in full])
        scores = {policy: routers.scores(fitted[(policy, seed)], _concat(
            [router_rows(policy, adapter, one, m, projection, s.validation) for one, m in zip(lat, medium)]))
            for policy in wanted}
        margin = _concat([margin_scores(m.take(s.validation)) for m in medium])
        for price in protocol.price_grid:
            chosen: dict[str, Any] = {}
            for policy in wanted:
                default, escalated = path_costs(lm, lf, paths(policy, components[str(seed)]), price)
                pick = select_threshold(scores[policy], escalated, default, quantiles=protocol.threshold_quantiles)
                chosen[policy] = pick
                thresholds.append({"policy": policy, "checkpoint": seed, "price": price, "threshold": pick.threshold,
                                   "validation_cost": pick.cost, "validation_escalations": pick.escalations, "rows": pick.rows})
            if "medium-margin-router" in needed_policies(protocol):
                target_count = chosen[protocol.router_candidate].escalations
                text = rate_matched_threshold(margin, target_count)
                thresholds.append({"policy": "medium-margin-router", "checkpoint": seed, "price": price, "threshold": text,
                                   "validation_cost": None, "validation_escalations": int((margin > np.float32(text)).sum()),
                                   "rows": int(margin.size)})
        validation_summary.append({"checkpoint": seed, "regret_medium": float(lm.mean()), "regret_full": float(lf.mean())})
    save_json("thresholds.json", thresholds)

    record = {
        "format": "wmaudit-develop/1",
        "protocol": protocol.id,
        "encoder": dict(encoder_record),
        "splits": {k: [v.start, v.stop] for k, v in vars(s).items()},
        "banks": [{"name": b.name, "regime": b.regime, "states": b.states, "shards_sha256": list(b.shard_sha256)} for b in banks],
        "models": models,
        "routers": wanted,
        "latency": components,
        "validation": validation_summary,
        "artifacts": artifacts,
        "torch": torch.__version__,
    }
    write_text_atomically(out / "develop.json", json.dumps(record, indent=2, sort_keys=True) + "\n")
    return record


def _components(ledger: Any, seed: int) -> dict[str, float]:
    c = ledger.components
    out = {"medium": c[f"medium/{seed}"].median_ms, "full": c[f"full/{seed}"].median_ms, "task": c["task"].median_ms,
           "margin": c["margin"].median_ms}
    for policy, interface in SCORE_ROUTERS.items():
        key = f"router:{interface}/{seed}"
        if key in c:
            out[f"router:{interface}"] = c[key].median_ms
    return out
