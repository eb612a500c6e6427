"""Held-out rows or held-out states for the routers' early stopping? Measured on a developed
run's development data only (issue 21, item 6).

    python studies/router_early_stopping.py RUN_DIR [--seeds 92002,...] [--routers ...] [--out table.md]

The router training rows are rebuilt exactly as ``wmaudit.pipeline.develop._fit_routers``
builds them, from the run's *frozen* development (its PCA, Medium/Full predictors, calibrators
and current-state projection, each loaded only after its bytes match ``seal.json``, as
``wmaudit.pipeline.audit.Frozen`` loads them) and its development banks' cached features. A fixed
10% of the router-training states (:func:`wmaudit.routing.routers.held_out_states` with the
study's own seed ``EVALUATION_SEED``) is set aside for evaluation and never given to a fit;
on the other 90%, per checkpoint seed and fitted score router, the router is fit twice — early
stopping on held-out rows (``true``, scikit-learn's) and on held-out states (``"states"``,
ours; its stopping split is drawn inside the 90%, from the router seed) — with the protocol's
hidden layers and iteration budget. Reported per fit: R² on its training rows, R² on the
evaluation states, the R² on its own stopping split at the chosen epoch, epochs run and chosen,
and — priced with the run's measured latencies at the primary price — the validation cost of
the threshold chosen on the router-validation states as develop chooses it (beside it the
same router never escalating: Medium plus the router's own latency). Nothing is written into
RUN_DIR; the table goes to stdout (and ``--out``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmaudit.adapters import adapter as make_adapter
from wmaudit.evaluation import bank_data
from wmaudit.evaluation.interface_rows import router_rows
from wmaudit.evaluation.model_views import latents, state_latents, true_losses
from wmaudit.evaluation.quality import r_squared
from wmaudit.linalg import PCA
from wmaudit.pipeline.audit import Frozen, _load_json, sealed_hashes
from wmaudit.pipeline.log import Log
from wmaudit.protocol import load_protocol
from wmaudit.routing import interfaces, routers
from wmaudit.routing.policies import path_costs, paths
from wmaudit.stats import select_threshold

EVALUATION_SEED = 20_261_217  # the study's: distinct from every router seed (the checkpoint seeds)
MODES = (True, routers.STATES)


def say(line: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {line}", file=sys.stderr, flush=True)


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*")) if p.is_file()}


def load(run_dir: Path) -> dict[str, Any]:
    """The run's protocol, adapter, development banks (cached features) and frozen development."""
    from wmaudit.models.encoders import load_encoder

    protocol = load_protocol(run_dir / "protocol.toml")
    adapter = make_adapter(protocol.environment, protocol.task_family)
    develop_dir = run_dir / "develop"
    develop = json.loads((develop_dir / "develop.json").read_text())
    hashes = sealed_hashes(json.loads((run_dir / "seal.json").read_text()))
    before = _snapshot(run_dir)
    encoder = None
    if protocol.trained_capacities:
        assert protocol.encoder is not None
        encoder = load_encoder(protocol.encoder, None, None, input_size=protocol.encoder_input_size or None)
    root, names = run_dir / "banks", bank_data.bank_names(protocol)
    for name, _ in names:
        for shard in protocol.development_shards:
            stem = root / name / "features" / f"shard-{shard:05d}"
            if encoder is not None and not stem.with_suffix(".npy").is_file():
                raise SystemExit(f"{stem}.npy: no cached features; this study writes nothing into the run")
    log = Log(None, quiet=True)
    banks = [bank_data.load_bank(protocol, adapter, encoder, name, regime, root / name, protocol.development_shards,
                                 root / name / "features", log, outcome_views=True, workers=1,
                                 frames=protocol.frozen_frames) for name, regime in names]
    projection = None
    if "develop/projection.json" in hashes:
        projection = interfaces.StateProjection.from_dict(_load_json(develop_dir / "projection.json",
                                                                     hashes["develop/projection.json"]))
    frozen = Frozen(develop_dir, hashes, develop["routers"], projection, None, plugins=protocol.architectures,
                    protocol=protocol, weights_root=run_dir / "weights", develop=develop)
    if protocol.frozen_capacities:
        lat = [state_latents(adapter, b) for b in banks]
    else:
        pca = PCA.from_dict(_load_json(develop_dir / "pca.json", hashes["develop/pca.json"]))
        lat = [latents(adapter, pca, b) for b in banks]
    if _snapshot(run_dir) != before:
        raise SystemExit(f"{run_dir}: changed while loading (a cache did not match and was rewritten)")
    say(f"loaded {', '.join(f'{b.name} ({b.states} states)' for b in banks)} and the frozen development of {run_dir}")
    return {"protocol": protocol, "adapter": adapter, "banks": banks, "frozen": frozen, "lat": lat, "develop": develop}


def state_ids(banks: list[Any], states: slice, tasks: int) -> np.ndarray:
    """One id per router row (bank-major, then state-major over tasks): bank index × states + state."""
    width = max(b.states for b in banks)
    return np.concatenate([np.repeat(k * width + np.arange(b.states)[states], tasks) for k, b in enumerate(banks)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a developed and sealed run directory (read only)")
    parser.add_argument("--seeds", default=None, help="checkpoint seeds (comma-separated; default: the protocol's)")
    parser.add_argument("--routers", default=None, help="score routers (default: every router the run fitted)")
    parser.add_argument("--max-iter", type=int, default=None, help="iteration budget (default: the protocol's)")
    parser.add_argument("--out", type=Path, default=None, help="also write the Markdown table (and a .json beside it)")
    args = parser.parse_args(argv)
    ctx = load(args.run)
    protocol, adapter, banks, frozen, lat = ctx["protocol"], ctx["adapter"], ctx["banks"], ctx["frozen"], ctx["lat"]
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else list(protocol.checkpoint_seeds)
    wanted = args.routers.split(",") if args.routers else list(ctx["develop"]["routers"])
    max_iter = args.max_iter or protocol.router_max_iter
    training, validation = protocol.splits.training, protocol.splits.validation
    tasks = len(adapter.family.tasks)
    groups = state_ids(banks, training, tasks)
    evaluation = routers.held_out_states(groups, EVALUATION_SEED)
    fit_rows = ~evaluation
    say(f"router training rows {groups.size:,} ({np.unique(groups).size} states); evaluation states "
        f"{np.unique(groups[evaluation]).size} ({int(evaluation.sum()):,} rows), never fit on")
    realized = [true_losses(adapter, b) for b in banks]
    price = protocol.primary_price
    results: list[dict[str, Any]] = []
    for seed in seeds:
        medium = frozen.view(adapter, "medium", seed, lat, banks, realized)
        full = frozen.view(adapter, "full", seed, lat, banks, realized)
        target = np.concatenate([(m.regret[training] - f.regret[training]).ravel() for m, f in zip(medium, full)])
        lm = np.concatenate([m.regret[validation].ravel() for m in medium])
        lf = np.concatenate([f.regret[validation].ravel() for f in full])
        components = ctx["develop"]["latency"][str(seed)]
        for policy in wanted:
            x = np.concatenate([router_rows(policy, adapter, one, m, frozen.projection, training) for one, m in zip(lat, medium)])
            xv = np.concatenate([router_rows(policy, adapter, one, m, frozen.projection, validation) for one, m in zip(lat, medium)])
            default, escalated = path_costs(lm, lf, paths(policy, components), price)
            for mode in MODES:
                started = time.perf_counter()
                fit = routers.fit_router_record(x[fit_rows], target[fit_rows], hidden=protocol.router_hidden, seed=seed,
                                                max_iter=max_iter, early_stopping=mode, groups=groups[fit_rows])
                seconds = time.perf_counter() - started
                pick = select_threshold(routers.scores(fit.router, xv), escalated, default,
                                        quantiles=protocol.threshold_quantiles)
                row = {"checkpoint": seed, "router": policy, "early_stopping": fit.mode, "rows": int(fit_rows.sum()),
                       "features": int(x.shape[1]),
                       "training_r2": r_squared(target[fit_rows], fit.router.predict(x[fit_rows])),
                       "evaluation_r2": r_squared(target[evaluation], fit.router.predict(x[evaluation])),
                       "stopping_r2": fit.held_out_r2, "epochs_run": fit.epochs_run, "chosen_epoch": fit.chosen_epoch,
                       "curve": list(fit.curve), "validation_cost": pick.cost, "validation_escalations": pick.escalations,
                       "validation_rows": pick.rows, "never_escalating_cost": float(default.mean()), "seconds": seconds}
                results.append(row)
                say(f"{seed} {policy} {fit.mode}: train R² {row['training_r2']:.4f}, evaluation-state R² "
                    f"{row['evaluation_r2']:.4f}, stopping R² {row['stopping_r2']:.4f}, epochs {fit.epochs_run} "
                    f"(chosen {fit.chosen_epoch}), validation cost {pick.cost:.5f} ({seconds:.0f} s)")
    table = markdown(results, price, max_iter)
    print(table)
    if args.out is not None:
        args.out.write_text(table + "\n")
        args.out.with_suffix(".json").write_text(json.dumps({"run": str(args.run), "evaluation_seed": EVALUATION_SEED,
                                                             "price": price, "max_iter": max_iter,
                                                             "results": results}, indent=2) + "\n")
    return 0


def markdown(results: list[dict[str, Any]], price: float, max_iter: int) -> str:
    lines = [f"| checkpoint | router | early stopping | training R² | evaluation-state R² | stopping-split R² | "
             f"epochs run / chosen (of {max_iter}) | validation cost at λ = {price} | never escalating |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['checkpoint']} | {r['router']} | {r['early_stopping']} | {r['training_r2']:.4f} | "
                     f"{r['evaluation_r2']:.4f} | {r['stopping_r2']:.4f} | {r['epochs_run']} / {r['chosen_epoch']} | "
                     f"{r['validation_cost']:.5f} | {r['never_escalating_cost']:.5f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
