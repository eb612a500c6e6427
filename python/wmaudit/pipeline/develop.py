"""The develop stage: everything the seal freezes, fit on development states only.

Per bank, the development states (shard order) are split as the protocol declares
(:class:`wmaudit.protocol.Splits`): predictor training, calibration (both inside router
training), router validation (thresholds only) and predictor validation (epoch selection).

Then: PCA of the encoder features (training states), three checkpoint pairs of Medium/Full
predictors, their capacity-specific ridge calibrators (calibration states), the current-state
projection (training states), score routers (training rows), the latency ledger, and
thresholds chosen on validation rows only — for every checkpoint pair, router and price.

A protocol whose two capacities are frozen models (:mod:`wmaudit.models.frozen`) trains
nothing: no encoder, no PCA, no predictor. Each checkpoint's model is loaded from its weights
file (the run's copy, whose SHA-256 is recorded), predicts every bank in batches, and — when
the protocol declares ``calibrate = true`` — gets a ridge calibrator from its predicted to the
physical consequence (calibration states). Routers then see the state features as the current
state (:func:`wmaudit.evaluation.model_views.state_latents`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import sha256_file, write_text_atomically
from wmaudit.adapters import Adapter
from wmaudit.errors import ArgumentError, WmauditError
from wmaudit.evaluation.bank_data import BankArrays
from wmaudit.evaluation.interface_rows import margin_scores, router_rows
from wmaudit.evaluation.model_views import (
    Latents,
    ModelView,
    calibrator_inputs,
    frozen_consequences,
    frozen_view,
    latents,
    model_view,
    predicted_latents,
    predictor_data,
    state_latents,
    true_losses,
)
from wmaudit.linalg import PCA, Ridge
from wmaudit.pipeline import PLANNING_RECORD, PLANNING_ROWS
from wmaudit.pipeline.executor import LocalExecutor
from wmaudit.pipeline.frozen_load import load_frozen
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol, Splits
from wmaudit.routing import interfaces, routers
from wmaudit.routing.policies import MARGIN_ROUTER, SCORE_ROUTERS, path_costs, paths
from wmaudit.stats import rate_matched_threshold, select_threshold

ARCHITECTURES = {"residual-mlp": "residual-mlp", "token-transformer": "residual-transformer"}
CAPACITIES = ("medium", "full")


class DevelopError(WmauditError, RuntimeError):
    """Development that cannot go on; the message names the protocol field, capacity and seed."""


def predictor_spec(protocol: Protocol, adapter: Adapter, capacity: str) -> Any:
    from wmaudit.models.predictors import PredictorSpec

    model = protocol.trained(capacity)
    return PredictorSpec(architecture=ARCHITECTURES.get(model.architecture, model.architecture), width=model.width, layers=model.layers,  # type: ignore[arg-type]
                         heads=model.heads, action_dim=adapter.action_feature_dim, latent_dim=protocol.pca_dim,
                         context_dim=adapter.context_dim, options=dict(model.options))


def _concat(parts: list[NDArray[Any]]) -> NDArray[Any]:
    return np.concatenate(parts, axis=0)


@dataclass
class Development:
    """What develop fits, in memory, and the frozen artifacts written so far (name → SHA-256)."""

    protocol: Protocol
    adapter: Adapter
    banks: list[BankArrays]
    out: Path
    log: Log
    device: str | None
    splits: Splits
    artifacts: dict[str, str] = field(default_factory=dict)
    lat: list[Latents] = field(default_factory=list)
    views: dict[tuple[str, int], list[ModelView]] = field(default_factory=dict)
    predictors: dict[tuple[str, int], Any] = field(default_factory=dict)
    calibrators: dict[tuple[str, int], Ridge] = field(default_factory=dict)
    models: list[dict[str, Any]] = field(default_factory=list)
    projection: interfaces.StateProjection | None = None
    routers: dict[tuple[str, int], Any] = field(default_factory=dict)
    #: Per fitted router: what its early stopping did (:meth:`RouterFit.to_dict`).
    router_fits: list[dict[str, Any]] = field(default_factory=list)
    executor: Any = field(default_factory=LocalExecutor)

    def save_json(self, name: str, record: Any) -> None:
        path = self.out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(path, json.dumps(record, indent=2, sort_keys=True) + "\n")
        self.artifacts[name] = sha256_file(path)


def develop(protocol: Protocol, adapter: Adapter, banks: list[BankArrays], encoder_record: Mapping[str, Any] | None,
            out: Path, log: Log, device: str | None = None, executor: Any = None,
            weights_root: Path | None = None) -> dict[str, Any]:
    """Fit and freeze everything into ``out`` (a staging directory); returns the record.
    ``executor`` runs the per-checkpoint training and router fits (:mod:`wmaudit.pipeline.executor`;
    local by default); ``weights_root`` is where frozen models' weights files are (the run's
    ``weights/``), needed only when the protocol names frozen models."""
    need = protocol.training_states + protocol.validation_states + protocol.planning_states
    for bank in banks:
        if bank.states < need:
            raise ArgumentError(f"bank {bank.name}: {bank.states} development states, the splits need {need}")
    d = Development(protocol, adapter, banks, out, log, device, protocol.splits, executor=executor or LocalExecutor())
    if protocol.frozen_capacities:
        if weights_root is None:
            raise ArgumentError(f"{protocol.path}: models: frozen models need their weights files' folder (weights_root)")
        d.lat = [state_latents(adapter, b) for b in banks]
        for capacity in CAPACITIES:
            _load_frozen_capacity(d, capacity, weights_root)
    else:
        _fit_latents(d)
        checkpoints = _train_predictors(d)
        for capacity in CAPACITIES:
            _freeze_capacity(d, capacity, checkpoints)
    _fit_routers(d)
    from wmaudit.pipeline.timing import measure_components

    ledger = measure_components(protocol, adapter, banks, d.lat, d.views, d.predictors, d.calibrators, d.routers,
                                d.projection, d.splits.validation, log)
    ledger.save(out / "latency.json")
    d.artifacts["latency.json"] = sha256_file(out / "latency.json")
    components = {str(seed): _components(ledger, seed) for seed in protocol.checkpoint_seeds}
    components_p90 = {str(seed): _components(ledger, seed, "p90_ms") for seed in protocol.checkpoint_seeds}
    thresholds, validation_summary, grid = _choose_thresholds(d, components)
    d.save_json("thresholds.json", thresholds)
    planning = _planning_rows(d, weights_root) if protocol.planning_states else None
    record = {
        "format": "wmaudit-develop/1",
        "protocol": protocol.id,
        "encoder": None if encoder_record is None else dict(encoder_record),
        "splits": {k: [v.start, v.stop] for k, v in vars(d.splits).items()},
        "banks": [{"name": b.name, "regime": b.regime, "states": b.states, "shards_sha256": list(b.shard_sha256)} for b in banks],
        "models": d.models,
        "routers": protocol.score_routers,
        "router_fits": d.router_fits,
        "latency": components,
        "latency_p90": components_p90,
        "latency_spread": {name: c.round_spread for name, c in sorted(ledger.components.items())},
        "latency_measurement": ledger.machine.get("measurement"),
        "validation": validation_summary,
        "threshold_grid": grid,
        "artifacts": d.artifacts,
        "torch": _torch_version(),
    }
    if planning is not None:  # only then: a development without planning states is what it always was
        record["planning"] = planning
    write_text_atomically(out / "develop.json", json.dumps(record, indent=2, sort_keys=True) + "\n")
    return record


def planning_banks(protocol: Protocol, banks: list[BankArrays]) -> list[BankArrays]:
    """Each development bank's planning states (:attr:`Protocol.planning`) as an audit bank
    holds them: the base observation's features only."""
    rows = protocol.planning
    return [dataclasses.replace(b.take(rows), features=None if b.features is None else b.features[rows, :1])
            for b in banks]


def _planning_rows(d: Development, weights_root: Path | None) -> dict[str, Any]:
    """The planning states scored by the frozen artifacts just written, with the audit stage's
    own function (:func:`wmaudit.pipeline.audit.scored_rows`): no fit or selection read them."""
    from wmaudit.pipeline.audit import scored_rows

    protocol = d.protocol
    hashes = {f"develop/{name}": sha for name, sha in d.artifacts.items()}
    for m in d.models:
        for w in (m.get("frozen") or {}).get("weights", []):
            hashes[f"weights/{w['path']}"] = w["sha256"]
    banks = planning_banks(protocol, d.banks)
    table = scored_rows(protocol, d.adapter, d.out, hashes, {"routers": protocol.score_routers, "models": d.models}, banks,
                        d.device, weights_root)
    path = d.out / PLANNING_ROWS
    path.parent.mkdir(parents=True, exist_ok=True)
    table.write_parquet(path)
    d.artifacts[PLANNING_ROWS] = sha256_file(path)
    rows = protocol.planning
    record = {"format": "wmaudit-planning/1", "protocol": protocol.id, "states": [rows.start, rows.stop],
              "rows": table.height, "rows_sha256": d.artifacts[PLANNING_ROWS],
              "banks": [{"name": b.name, "regime": b.regime, "states": b.states,
                         "state_ids": [int(i) for i in b.state_ids]} for b in banks]}
    d.save_json(PLANNING_RECORD, record)
    d.log(f"develop: {table.height:,} planning rows scored (states {rows.start}-{rows.stop - 1} of each bank, held out "
          "of every fit and selection)")
    return {"states": [rows.start, rows.stop], "rows": PLANNING_ROWS, "record": PLANNING_RECORD}


def _torch_version() -> str | None:
    """torch's version (None when a frozen-model audit runs without torch installed)."""
    try:
        import torch
    except ImportError:
        return None
    return str(torch.__version__)


def _load_frozen_capacity(d: Development, capacity: str, weights_root: Path) -> None:
    """Each checkpoint of a frozen ``capacity``: loaded from its weights, every bank predicted
    (batched), the declared calibrator fit from the predicted to the physical consequence on
    the calibration states, and the decisions it implies. Nothing is trained."""
    s, protocol, adapter = d.splits, d.protocol, d.adapter
    declared = protocol.frozen(capacity)
    realized = [true_losses(adapter, b) for b in d.banks]
    fields = len(adapter.consequence_fields)
    record: dict[str, Any] = {"capacity": capacity, "architecture": declared.loader,
                              "checkpoints": list(protocol.checkpoint_seeds), "training": [],
                              "frozen": {"loader": declared.loader, "observation": declared.observation,
                                         "calibrate": declared.calibrate, "weights": []}}
    d.models.append(record)
    reported: dict[str, set[int | None]] = {"parameters": set(), "macs_per_candidate": set()}
    for index, seed in enumerate(protocol.checkpoint_seeds):
        model, rel, path, sha = load_frozen(protocol, adapter, capacity, index, weights_root)
        record["frozen"]["weights"].append({"checkpoint": seed, "path": rel, "sha256": sha, "bytes": path.stat().st_size})
        for key in reported:
            reported[key].add(getattr(model, key))
        calibrator = None
        if declared.calibrate:
            (d.out / "calibrators").mkdir(parents=True, exist_ok=True)
            x = _concat([frozen_consequences(model, b.take(s.calibration)).reshape(-1, fields) for b in d.banks])
            y = _concat([adapter.encode(b.outcomes[s.calibration], b.base[s.calibration]).reshape(-1, fields) for b in d.banks])
            calibrator = Ridge(protocol.training["calibrator_alpha"]).fit(x, y)
            d.save_json(f"calibrators/{capacity}-{seed}.json", calibrator.to_dict())
            d.calibrators[(capacity, seed)] = calibrator
        d.predictors[(capacity, seed)] = model
        d.views[(capacity, seed)] = [frozen_view(adapter, model, calibrator, b, r) for b, r in zip(d.banks, realized)]
        size = f", {model.parameters:,} parameters" if model.parameters is not None else ""
        d.log(f"develop: {capacity} checkpoint {seed}: frozen {declared.loader} from {rel} "
              f"(sha256 {sha[:12]}…){', calibrated' if calibrator is not None else ''}{size}; nothing trained")
    for key, values in reported.items():  # recorded only when every checkpoint reports the same number
        if len(values) == 1 and None not in values:
            record[key] = values.pop()


def _fit_latents(d: Development) -> None:
    """PCA fit on the training states' observations only (base and candidate outcomes)."""
    training = d.splits.training
    features = []
    for b in d.banks:
        if b.features is None:
            raise ArgumentError(f"bank {b.name}: has no encoder features; the predictors train on them")
        features.append(b.features[training].reshape(-1, b.features.shape[2]))
    train_features = _concat(features).astype(np.float64)
    pca = PCA(d.protocol.pca_dim).fit(train_features)
    d.save_json("pca.json", pca.to_dict())
    d.lat = [latents(d.adapter, pca, b) for b in d.banks]
    d.log(f"develop: PCA {train_features.shape[1]} → {d.protocol.pca_dim} on {train_features.shape[0]} training-state observations")


def _train(spec: Any, train_rows: Any, val_rows: Any, seed: int, setup: Mapping[str, Any], device: str | None) -> Any:
    """One predictor, trained: what a Ray task runs."""
    from wmaudit.models.predictors import train_predictor

    return train_predictor(spec, train_rows, val_rows, seed=seed, epochs=setup["epochs"], batch_size=setup["batch_size"],
                           lr=setup["learning_rate"], weight_decay=setup["weight_decay"], patience=setup["patience"],
                           device=device)


def _train_predictors(d: Development) -> dict[tuple[str, int], Any]:
    """Every (capacity, checkpoint seed) predictor, on the executor."""
    s = d.splits
    train_rows, val_rows = predictor_data(d.lat, s.predictor_training), predictor_data(d.lat, s.predictor_validation)
    keys = [(capacity, seed) for capacity in CAPACITIES for seed in d.protocol.checkpoint_seeds]
    d.log(f"develop: training {len(keys)} predictors on {len(train_rows):,} rows ({d.executor.name})")
    calls = [(predictor_spec(d.protocol, d.adapter, c), train_rows, val_rows, seed, d.protocol.training, d.device)
             for c, seed in keys]
    trained = {}
    for (capacity, seed), checkpoint in zip(keys, d.executor.map(_train, calls)):
        trained[(capacity, seed)] = checkpoint
        d.log(f"develop: {capacity} seed {seed} trained ({len(checkpoint.validation_mse)} epochs)")
    return trained


def _freeze_capacity(d: Development, capacity: str, checkpoints: Mapping[tuple[str, int], Any]) -> None:
    """Each checkpoint of ``capacity`` saved, with its ridge calibrator from ``[predicted latent,
    current latent]`` to the physical consequence, and the decisions it implies."""
    from wmaudit.models.predictors import (
        FrozenPredictor,
        macs_per_candidate,
        parameter_count,
        save_checkpoint,
    )
    from wmaudit.models.predictors import build_predictor as build

    s, setup, protocol, adapter = d.splits, d.protocol.training, d.protocol, d.adapter
    realized = [true_losses(adapter, b) for b in d.banks]
    spec = predictor_spec(protocol, adapter, capacity)
    params = parameter_count(build(spec))
    record: dict[str, Any] = {"capacity": capacity, "architecture": spec.architecture, "spec": spec.to_dict(),
                              "parameters": params, "macs_per_candidate": macs_per_candidate(spec),
                              "checkpoints": list(protocol.checkpoint_seeds), "training": []}
    d.models.append(record)
    (d.out / "models").mkdir(parents=True, exist_ok=True)
    (d.out / "calibrators").mkdir(parents=True, exist_ok=True)
    for seed in protocol.checkpoint_seeds:
        ckpt = checkpoints[(capacity, seed)]
        name = f"models/{capacity}-{seed}.safetensors"
        d.artifacts[name] = save_checkpoint(ckpt, d.out / name)
        frozen = FrozenPredictor(ckpt, d.device)
        x = _concat([calibrator_inputs(predicted_latents(frozen, one.take(s.calibration)), one.z[s.calibration]) for one in d.lat])
        bad = ~np.isfinite(x).all(axis=1)
        if bad.any():
            raise DevelopError(
                f"{protocol.path}: models.{capacity}: checkpoint seed {seed} ({spec.architecture}, epoch "
                f"{ckpt.selected_epoch} selected) predicts a non-finite latent for {int(bad.sum())} of {len(bad)} "
                "calibration rows; lower models.learning_rate if training diverged, or check the architecture's "
                "forward for divisions, logarithms and square roots (wmaudit protocol check tries it on a dummy batch)")
        y = _concat([adapter.encode(b.outcomes[s.calibration], b.base[s.calibration]).reshape(-1, len(adapter.consequence_fields))
                     for b in d.banks])
        calibrator = Ridge(setup["calibrator_alpha"]).fit(x, y)
        d.save_json(f"calibrators/{capacity}-{seed}.json", calibrator.to_dict())
        d.predictors[(capacity, seed)], d.calibrators[(capacity, seed)] = frozen, calibrator
        d.views[(capacity, seed)] = [model_view(adapter, frozen, calibrator, one, b, r) for one, b, r in zip(d.lat, d.banks, realized)]
        record["training"].append({"checkpoint": seed, "selected_epoch": ckpt.selected_epoch,
                                   "epochs_run": len(ckpt.validation_mse), "epochs": setup["epochs"],
                                   "validation_mse": ckpt.selected_validation_mse})
        d.log(f"develop: {capacity} seed {seed}: epoch {ckpt.selected_epoch} of {len(ckpt.validation_mse)} selected "
              f"(validation MSE {ckpt.selected_validation_mse:.4g}), {params:,} parameters")


def _fit_router(x: Any, target: Any, hidden: tuple[int, ...], seed: int, max_iter: int,
                early_stopping: bool | str, groups: Any = None) -> tuple[Any, tuple[int, int]]:
    """One router, fitted (what a Ray task runs): its :class:`~wmaudit.routing.routers.RouterFit`
    and the shape of its training rows."""
    return routers.fit_router_record(x, target, hidden=hidden, seed=seed, max_iter=max_iter,
                                     early_stopping=early_stopping, groups=groups), x.shape


def router_groups(banks: list[BankArrays], states: slice, tasks: int) -> NDArray[np.int64]:
    """The state id of every router row of ``states`` (banks in order, each state-major over its
    ``tasks``, as :func:`~wmaudit.evaluation.interface_rows.router_rows` builds them): bank index ×
    the largest bank's states + the state's index, distinct across banks."""
    width = max(b.states for b in banks)
    return _concat([np.repeat(k * width + np.arange(b.states, dtype=np.int64)[states], tasks) for k, b in enumerate(banks)])


def _fit_routers(d: Development) -> None:
    """Score routers on training rows, per checkpoint pair (fits on the executor); the
    current-state projection first. What each router's early stopping did is recorded in
    ``d.router_fits`` (develop.json's ``router_fits``)."""
    wanted, training = d.protocol.score_routers, d.splits.training
    block = interfaces.prediction_block_dim(d.protocol.candidates, len(d.adapter.consequence_fields))
    if "current-state-actions-router" in wanted:
        z, actions = _concat([one.z[training] for one in d.lat]), _concat([one.actions[training] for one in d.lat])
        if d.protocol.frozen_capacities:  # the state features may be fewer than the block: project onto all of them
            block = min(block, z.shape[1] + actions.shape[1] * actions.shape[2], z.shape[0])
        d.projection = interfaces.StateProjection(block).fit(z, actions)
        d.save_json("projection.json", d.projection.to_dict())
    (d.out / "routers").mkdir(parents=True, exist_ok=True)
    keys = [(policy, seed) for seed in d.protocol.checkpoint_seeds for policy in wanted]
    stopping = d.protocol.router_early_stopping
    groups = router_groups(d.banks, training, len(d.adapter.family.tasks)) if stopping == routers.STATES else None

    def calls() -> Iterator[tuple[Any, ...]]:  # built one at a time: a local run holds one feature matrix
        for policy, seed in keys:
            medium, full = d.views[("medium", seed)], d.views[("full", seed)]
            target = _concat([(m.regret[training] - f.regret[training]).ravel() for m, f in zip(medium, full)])
            x = _concat([router_rows(policy, d.adapter, one, m, d.projection, training) for one, m in zip(d.lat, medium)])
            if groups is not None and groups.shape != target.shape:
                raise DevelopError(f"router {policy}: {groups.size} state ids for {target.size} training rows")
            yield x, target, tuple(d.protocol.router_hidden), seed, d.protocol.router_max_iter, stopping, groups

    for (policy, seed), (fit, shape) in zip(keys, d.executor.map(_fit_router, calls())):
        name = f"routers/{policy}-{seed}.json"
        d.artifacts[name] = routers.save_router(fit.router, d.out / name)
        d.routers[(policy, seed)] = fit.router
        d.router_fits.append({"policy": policy, "checkpoint": seed, **fit.to_dict()})
        r2 = "" if fit.held_out_r2 is None else f", held-out {fit.mode} R² {fit.held_out_r2:.4f}"
        d.log(f"develop: router {policy} seed {seed} fit on {shape[0]:,} training rows × {shape[1]} features "
              f"(early stopping {fit.mode}: epoch {fit.chosen_epoch} of {fit.epochs_run}{r2})")


def _choose_thresholds(d: Development, components: Mapping[str, Mapping[str, float]]
                       ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Every router's threshold per checkpoint pair and price, on validation rows only; the
    Medium-margin router is matched to the candidate's validation escalation count. Also the
    whole validation grid each score router's thresholds were chosen from, per checkpoint pair
    (the endpoints and the float32 validation-score quantiles; the same at every price): the
    sweep metrics replay it on the audit rows (:mod:`wmaudit.analysis.gain`)."""
    protocol, validation = d.protocol, d.splits.validation
    thresholds: list[dict[str, Any]] = []
    summary: list[dict[str, Any]] = []
    grid: list[dict[str, Any]] = []
    for seed in protocol.checkpoint_seeds:
        medium, full = d.views[("medium", seed)], d.views[("full", seed)]
        lm = _concat([m.regret[validation].ravel() for m in medium])
        lf = _concat([f.regret[validation].ravel() for f in full])
        scores = {policy: routers.scores(d.routers[(policy, seed)], _concat(
            [router_rows(policy, d.adapter, one, m, d.projection, validation) for one, m in zip(d.lat, medium)]))
            for policy in protocol.score_routers}
        margin = _concat([margin_scores(m.take(validation)) for m in medium])
        for price in protocol.price_grid:
            chosen: dict[str, Any] = {}
            for policy in protocol.score_routers:
                default, escalated = path_costs(lm, lf, paths(policy, components[str(seed)]), price)
                pick = select_threshold(scores[policy], escalated, default, quantiles=protocol.threshold_quantiles)
                chosen[policy] = pick
                if price == protocol.price_grid[0]:
                    grid.append({"policy": policy, "checkpoint": seed, "candidates": list(pick.candidates)})
                thresholds.append({"policy": policy, "checkpoint": seed, "price": price, "threshold": pick.threshold,
                                   "validation_cost": pick.cost, "validation_escalations": pick.escalations, "rows": pick.rows})
            if MARGIN_ROUTER in protocol.policies_used:
                text = rate_matched_threshold(margin, chosen[protocol.router_candidate].escalations)
                thresholds.append({"policy": MARGIN_ROUTER, "checkpoint": seed, "price": price, "threshold": text,
                                   "validation_cost": None, "validation_escalations": int((margin > np.float32(text)).sum()),
                                   "rows": int(margin.size)})
        summary.append({"checkpoint": seed, "regret_medium": float(lm.mean()), "regret_full": float(lf.mean())})
    return thresholds, summary, grid


def _components(ledger: Any, seed: int, statistic: str = "median_ms") -> dict[str, float]:
    """One checkpoint pair's component latencies (ms): the median of round medians, or ``p90_ms``."""
    c = ledger.components
    out = {name: getattr(c[key], statistic) for name, key in
           (("medium", f"medium/{seed}"), ("full", f"full/{seed}"), ("task", "task"), ("margin", "margin"))}
    for interface in SCORE_ROUTERS.values():
        key = f"router:{interface}/{seed}"
        if key in c:
            out[f"router:{interface}"] = getattr(c[key], statistic)
    return out
