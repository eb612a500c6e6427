"""PushT Medium/Full ablation on development data: why the current design (push action
feature, early-stopped predictors, a strongly regularised calibrator) was chosen.

Reproduces, with the repository's own pipeline code (:mod:`wmaudit.pipeline.develop` /
:mod:`wmaudit.evaluation.model_views`, :func:`wmaudit.models.predictors.train_predictor`,
:class:`wmaudit.linalg.PCA` / :class:`~wmaudit.linalg.Ridge`), the key rows of the ablation that
led to the current PushT design (``/work/scratch/sci/REPORT.md``):

1. "protocol text": the end point ``actions[..., -1, :] / 512 - 0.5`` as action feature, 60
   epochs without early stopping, calibrator ridge alpha 10;
2. the push feature (the adapter's: last waypoint minus the approach end, pixels / 2), 60 epochs,
   alpha 10;
3. the push feature, a 400-epoch cap with early-stopping patience 40, alpha 10;
4. as 3, with the calibrators refit at alpha 1e4 ... 1e7 (the predictors of row 3 reused);
5. the ceiling: the calibrator applied to the TRUE future latent (teacher forcing), alpha 10
   and 1e6.

Per row it measures the mean regret of Medium and Full per checkpoint seed (task loss of the
decision minus the oracle minimum, averaged over states and the 39 tasks), its ratio to the
uniformly-random-candidate regret (the exact expectation over candidates of loss minus the
oracle minimum), the selected epoch / epochs run, and the R² of Full's decoded calibrated
prediction (block dx, dy and sin/cos of the turn). A second table gives the random and model
regrets in the current loss units (positions / 512 px, angles / 2π) and in the earlier ones
(100 px, π/4), computed by a local, labelled reimplementation of the pusht-39 loss with scale
arguments (checked against the family's own loss at the current scales).

Development data only. It reads ``RUN_DIR/protocol.toml`` and the development banks
``RUN_DIR/banks/<bank>/`` with their cached features (loaded with
:func:`wmaudit.evaluation.bank_data.load_bank` as ``Run.banks("development")`` does; a missing cache is
refused rather than written, and the bank folders are checked unchanged afterwards), never the
audit banks. The splits are the protocol's (``load_protocol(...).splits``): PCA on the training
states, predictors on predictor training with epoch selection on predictor validation,
calibrators on the calibration states, and every regret and R² on the router-validation split
(``splits.validation``). As declared by the protocols, predictor validation is the first states
of router validation, so the reported split overlaps the epoch-selection split, exactly as in
the develop stage's own validation summary (which row 4 at the protocol's alpha reproduces;
the script prints the comparison when ``RUN_DIR/develop/develop.json`` exists).

Usage::

    python studies/pusht_ablation.py RUN_DIR [--seeds 92002 2026 314159] [--out table.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.adapters import Adapter
from wmaudit.adapters import adapter as make_adapter
from wmaudit.linalg import PCA, Ridge
from wmaudit.evaluation import bank_data as data
from wmaudit.evaluation.model_views import (
    Latents,
    ModelView,
    calibrator_inputs,
    latents,
    model_view,
    predicted_latents,
    predictor_data,
)
from wmaudit.evaluation.quality import r_squared, random_candidate_regret
from wmaudit.pipeline.develop import CAPACITIES, predictor_spec
from wmaudit.pipeline.log import Log
from wmaudit.protocol import Protocol, load_protocol
from wmaudit.tasks.family import TaskFamily
from wmaudit.world.pusht import tasks as pusht39
from wmaudit.world.registry import load_world

F64 = NDArray[np.float64]
BASE_ALPHA = 10.0
CEILING_ALPHAS = (10.0, 1e6)
OLD_UNITS = (100.0, np.pi / 4)  # the earlier pusht-39 scales: px, rad
_START = time.perf_counter()


def say(line: str) -> None:
    """A progress line on stderr."""
    print(f"[{time.perf_counter() - _START:7.1f}s] {line}", file=sys.stderr, flush=True)


# --- action features (local variants; adapters.py is not edited) ---------------------------------

def end_point_features(actions: F64, base: F64) -> F64:
    """The protocol text's feature: where the push ends, in the 512-px world scaled to [-0.5, 0.5]."""
    return actions[..., -1, :] / 512.0 - 0.5


def push_features(actions: F64, base: F64) -> F64:
    """Reference copy of the adapter's push feature (checked equal to it before use)."""
    approach = max(1, actions.shape[-2] // 3)
    return (actions[..., -1, :] - actions[..., approach - 1, :]) / 2.0


# --- loss units (local reimplementation of the pusht-39 loss, scales as arguments) ---------------

def pusht_loss_in_units(position_scale: float, angle_scale: float) -> Callable[[F64, F64], F64]:
    """``wmaudit.world.pusht.tasks._loss`` with its POSITION_SCALE / ANGLE_SCALE as arguments."""

    def loss(outcomes: F64, states: F64) -> F64:
        base = states[..., 2:5]
        final = outcomes[..., None, 0:3]
        target = base[..., None, :] + pusht39.TARGETS
        p = np.hypot(final[..., 0] - target[..., 0], final[..., 1] - target[..., 1]) / position_scale
        turn = final[..., 2] - target[..., 2]
        a = np.arctan2(np.sin(turn), np.cos(turn)) / angle_scale
        per_loss = [w_p * p**2 + w_a * a**2 for w_p, w_a in pusht39.WEIGHTS]
        return np.stack(per_loss, axis=-1).reshape(*final.shape[:-2], 39)

    return loss


def family_in_units(family: TaskFamily, position_scale: float, angle_scale: float) -> TaskFamily:
    return dataclasses.replace(family, loss=pusht_loss_in_units(position_scale, angle_scale),
                               position_scale=position_scale, angle_scale=angle_scale)


def unit_systems(adapter: Adapter, bank: data.BankArrays) -> dict[str, Adapter]:
    """The adapter as is ("current") and with the old loss units ("old"); the reimplemented loss is
    first checked against the family's own at the current scales."""
    fam = adapter.family
    if fam.name != "pusht-39":
        raise SystemExit(f"task family {fam.name!r}: this study is for pusht-39")
    mine = family_in_units(fam, fam.position_scale, fam.angle_scale).losses(bank.outcomes, bank.base)
    if not np.allclose(mine, fam.losses(bank.outcomes, bank.base), rtol=1e-12, atol=0.0):
        raise SystemExit("the local pusht-39 loss does not reproduce wmaudit.world.pusht.tasks at its own scales")
    old = dataclasses.replace(adapter, family=family_in_units(fam, *OLD_UNITS))
    return {"current": adapter, "old": old}


def alpha_label(alpha: float) -> str:
    """``10``, ``1e4``, ``1e6`` ... (powers of ten from 1e3 in exponent form)."""
    exponent = np.log10(alpha) if alpha > 0 else 0.0
    return f"1e{round(exponent)}" if alpha >= 1e3 and np.isclose(exponent, round(exponent)) else f"{alpha:g}"


def units_label(family: TaskFamily) -> str:
    angle = {np.pi / 4: "π/4", 2 * np.pi: "2π", np.pi: "π"}.get(family.angle_scale, f"{family.angle_scale:.4g} rad")
    return f"{family.position_scale:g} px, {angle}"


# --- data (development banks only, read-only) -----------------------------------------------------

def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*")) if p.is_file()}


def _require_caches(root: Path, names: Sequence[tuple[str, str | None]], shards: Sequence[int]) -> None:
    for name, _ in names:
        for shard in shards:
            stem = root / name / "features" / f"shard-{shard:05d}"
            if not (stem.with_suffix(".json").is_file() and stem.with_suffix(".npy").is_file()):
                raise SystemExit(f"{stem}.npy: no cached features; this study reads a developed run and writes "
                                 "nothing into it (run `wmaudit run ... --until develop` first)")


def load_development(run_dir: Path, device: str | None, weights: str | None) -> tuple[Protocol, Adapter, list[data.BankArrays]]:
    """The protocol, its adapter and the development banks with their cached features."""
    from wmaudit.models.encoders import load_encoder

    protocol = load_protocol(run_dir / "protocol.toml")
    adapter = make_adapter(protocol.environment, protocol.task_family)  # as Run builds it
    root, names, shards = run_dir / "banks", data.bank_names(protocol), protocol.development_shards
    _require_caches(root, names, shards)
    before = _snapshot(root)
    encoder = load_encoder(protocol.encoder, weights, device, input_size=protocol.encoder_input_size or None)
    log = Log(None, quiet=True)
    banks = [data.load_bank(protocol, adapter, encoder, name, regime, root / name, shards, root / name / "features", log,
                            outcome_views=True, workers=1) for name, regime in names]
    if _snapshot(root) != before:
        raise SystemExit(f"{root}: changed while loading (a feature cache did not match and was rewritten)")
    say(f"loaded {', '.join(f'{b.name} ({b.states} states)' for b in banks)} from {root} (cached features, unchanged)")
    return protocol, adapter, banks


def fit_latents(protocol: Protocol, adapter: Adapter, banks: list[data.BankArrays]) -> list[Latents]:
    """PCA on the training states' observations, as the develop stage fits it."""
    rows = protocol.splits.training
    x = np.concatenate([b.features[rows].reshape(-1, b.features.shape[2]) for b in banks]).astype(np.float64)
    pca = PCA(protocol.pca_dim).fit(x)
    say(f"PCA {x.shape[1]} → {protocol.pca_dim} on {x.shape[0]} training-state observations")
    return [latents(adapter, pca, b) for b in banks]


def with_action_features(units: dict[str, Adapter], features: Callable[[F64, F64], F64], lat: list[Latents],
                         banks: list[data.BankArrays]) -> tuple[dict[str, Adapter], list[Latents]]:
    """The adapters with other action features (``dataclasses.replace``), and the latents with
    those features (same PCA projection)."""
    variants = {name: dataclasses.replace(a, action_features=features) for name, a in units.items()}
    current = variants["current"]
    return variants, [dataclasses.replace(one, actions=current.action_features(b.actions, b.base).astype(np.float32))
                      for one, b in zip(lat, banks)]


# --- models ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Config:
    name: str
    features: Callable[[F64, F64], F64] | None  # None: the adapter's own
    epochs: int
    patience: int


def train_all(protocol: Protocol, adapter: Adapter, lat: list[Latents], config: Config, seeds: Sequence[int],
              device: str | None) -> dict[tuple[str, int], Any]:
    """Every (capacity, seed) predictor of one configuration, with the protocol's batch size, lr and
    weight decay."""
    from wmaudit.models.predictors import train_predictor

    s, setup = protocol.splits, protocol.training
    train_rows, val_rows = predictor_data(lat, s.predictor_training), predictor_data(lat, s.predictor_validation)
    out = {}
    for capacity in CAPACITIES:
        for seed in seeds:
            start = time.perf_counter()
            ckpt = train_predictor(predictor_spec(protocol, adapter, capacity), train_rows, val_rows, seed=seed,
                                   epochs=config.epochs, batch_size=setup["batch_size"], lr=setup["learning_rate"],
                                   weight_decay=setup["weight_decay"], patience=config.patience, device=device)
            out[(capacity, seed)] = ckpt
            say(f"{config.name}: {capacity} seed {seed}: epoch {ckpt.selected_epoch} of {len(ckpt.validation_mse)} "
                f"selected ({len(train_rows):,} rows, {time.perf_counter() - start:.1f} s)")
    return out


class TeacherForced:
    """Stands in for a predictor: returns the TRUE future latents of ``lat`` (the ceiling), in the
    (state, candidate) row order :func:`predicted_latents` asks for."""

    def __init__(self, lat: Latents) -> None:
        self.z_next = lat.z_next.reshape(-1, lat.z_next.shape[-1])

    def predict(self, z: Any, a: Any, context: Any = None) -> NDArray[np.float32]:
        if len(z) != len(self.z_next):
            raise ValueError("TeacherForced: asked for other rows than it holds")
        return self.z_next


def fit_calibrator(adapter: Adapter, predictors: list[Any], lat: list[Latents], banks: list[data.BankArrays],
                   rows: slice, alpha: float) -> Ridge:
    """Ridge from ``[predicted latent, current latent]`` to the consequence on ``rows``, as develop
    fits it (one predictor per bank: a teacher is bank-specific)."""
    x = np.concatenate([calibrator_inputs(predicted_latents(p, one.take(rows)), one.z[rows]) for p, one in zip(predictors, lat)])
    y = np.concatenate([adapter.encode(b.outcomes[rows], b.base[rows]).reshape(-1, len(adapter.consequence_fields))
                        for b in banks])
    return Ridge(alpha).fit(x, y)


# --- measurement ----------------------------------------------------------------------------------

def decoded_r2(adapter: Adapter, views: list[ModelView], banks: list[data.BankArrays]) -> dict[str, float]:
    """R² of the decoded prediction against the realized outcome: block dx, dy, sin/cos of the turn."""
    parts: dict[str, list[F64]] = {k: [] for k in ("dx", "dy", "sin", "cos", "tdx", "tdy", "tsin", "tcos")}
    for view, b in zip(views, banks):
        decoded, base = adapter.decode(view.consequence, b.base), b.base[:, None, :]
        for prefix, outcome in (("", decoded), ("t", b.outcomes)):
            turn = outcome[..., 2] - base[..., 4]
            for key, value in (("dx", outcome[..., 0] - base[..., 2]), ("dy", outcome[..., 1] - base[..., 3]),
                               ("sin", np.sin(turn)), ("cos", np.cos(turn))):
                parts[prefix + key].append(value.ravel())
    return {k: r_squared(np.concatenate(parts["t" + k]), np.concatenate(parts[k])) for k in ("dx", "dy", "sin", "cos")}


@dataclass
class Measure:
    regret: dict[str, float]  # unit system -> mean regret on the validation split
    r2: dict[str, float]
    epoch: tuple[int, int] | None = None  # (selected, run)


def measure(units: dict[str, Adapter], predictors: list[Any], calibrator: Ridge, lat: list[Latents],
            banks: list[data.BankArrays], realized: dict[str, list[F64]], rows: slice) -> Measure:
    """One model's decisions on ``rows`` (per bank), scored in every unit system."""
    regret, r2 = {}, {}
    for name, adapter in units.items():
        views = [model_view(adapter, p, calibrator, one.take(rows), b.take(rows), r[rows])
                 for p, one, b, r in zip(predictors, lat, banks, realized[name])]
        regret[name] = float(np.concatenate([v.regret.ravel() for v in views]).mean())
        if name == "current":
            r2 = decoded_r2(adapter, views, [b.take(rows) for b in banks])
    return Measure(regret, r2)


# --- the study ------------------------------------------------------------------------------------

@dataclass
class Row:
    number: str
    label: str
    alpha: float
    models: dict[tuple[str, int | None], Measure]  # (capacity or "ceiling", seed) -> measure


def predictor_rows(config: Config, numbered: Sequence[tuple[str, float]], ctx: dict[str, Any],
                   seeds: Sequence[int], device: str | None) -> list[Row]:
    """One configuration's predictors, trained once, with a calibrator per (row number, alpha)."""
    from wmaudit.models.predictors import FrozenPredictor

    protocol, banks, s = ctx["protocol"], ctx["banks"], ctx["protocol"].splits
    units, lat = ctx["units"], ctx["lat"]
    if config.features is not None:
        units, lat = with_action_features(units, config.features, lat, banks)
    checkpoints = train_all(protocol, units["current"], lat, config, seeds, device)
    rows = [Row(number, config.name, alpha, {}) for number, alpha in numbered]
    for (capacity, seed), ckpt in checkpoints.items():
        frozen = [FrozenPredictor(ckpt, device)] * len(banks)
        for row in rows:
            calibrator = fit_calibrator(units["current"], frozen, lat, banks, s.calibration, row.alpha)
            m = measure(units, frozen, calibrator, lat, banks, ctx["realized"], s.validation)
            m.epoch = (ckpt.selected_epoch, len(ckpt.validation_mse))
            row.models[(capacity, seed)] = m
    return rows


def ceiling_rows(ctx: dict[str, Any]) -> list[Row]:
    s, lat, banks = ctx["protocol"].splits, ctx["lat"], ctx["banks"]
    teachers = [TeacherForced(one.take(s.calibration)) for one in lat]
    rows = []
    for alpha in CEILING_ALPHAS:
        calibrator = fit_calibrator(ctx["units"]["current"], teachers, lat, banks, s.calibration, alpha)
        m = measure(ctx["units"], [TeacherForced(one.take(s.validation)) for one in lat], calibrator, lat, banks,
                    ctx["realized"], s.validation)
        rows.append(Row("5", "ceiling: calibrator on the true future latent", alpha, {("ceiling", None): m}))
    return rows


def check_push_feature(adapter: Adapter, banks: list[data.BankArrays]) -> None:
    for b in banks:
        if not np.array_equal(adapter.action_features(b.actions, b.base), push_features(b.actions, b.base)):
            raise SystemExit("wmaudit.adapters' PushT action feature is no longer the push vector / 2; relabel the rows")


def run_study(args: argparse.Namespace) -> tuple[list[Row], dict[str, Any]]:
    protocol, adapter, banks = load_development(args.run_dir, args.device, args.encoder_weights)
    if load_world(protocol.environment).name != "pusht":
        raise SystemExit(f"{args.run_dir}: environment {protocol.environment!r}; this study is for PushT")
    check_push_feature(adapter, banks)
    s = protocol.splits
    units = unit_systems(adapter, banks[0])
    realized = {name: [a.family.losses(b.outcomes, b.base) for b in banks] for name, a in units.items()}
    ctx = {"protocol": protocol, "banks": banks, "units": units, "realized": realized,
           "lat": fit_latents(protocol, adapter, banks)}
    ctx["random"] = {name: float(np.mean([random_candidate_regret([r[s.validation]]) for r in rs])) for name, rs in realized.items()}
    say(f"splits: {', '.join(f'{k} {v.start}-{v.stop}' for k, v in vars(s).items())}; "
        f"random regret on validation: {ctx['random']}")
    fixed, cap = args.fixed_epochs, args.epochs_cap
    configs = [
        (Config(f"protocol text: end point /512 - 0.5, {fixed} epochs", end_point_features, fixed, 0), [("1", BASE_ALPHA)]),
        (Config(f"push vector / 2, {fixed} epochs", None, fixed, 0), [("2", BASE_ALPHA)]),
        (Config(f"push vector / 2, cap {cap} + patience {args.patience}", None, cap, args.patience),
         [("3", BASE_ALPHA), *(("4", alpha) for alpha in args.alphas)]),
    ]
    rows: list[Row] = []
    for config, numbered in configs:
        rows += predictor_rows(config, numbered, ctx, args.seeds, args.device)
    rows += ceiling_rows(ctx)
    ctx["develop_check"] = develop_check(args, protocol, rows)
    return rows, ctx


def develop_check(args: argparse.Namespace, protocol: Protocol, rows: list[Row]) -> str | None:
    """Row 3/4 at the protocol's own settings against the develop stage's recorded validation regret."""
    path = args.run_dir / "develop" / "develop.json"
    setup = protocol.training
    if not path.is_file() or (setup["epochs"], setup["patience"]) != (args.epochs_cap, args.patience):
        return None
    match = [r for r in rows if r.number in ("3", "4") and r.alpha == setup["calibrator_alpha"]]
    if not match:
        return None
    recorded = {int(v["checkpoint"]): v for v in json.loads(path.read_text())["validation"]}
    diffs = [abs(match[0].models[(cap, seed)].regret["current"] - recorded[seed][f"regret_{cap}"])
             for cap in CAPACITIES for seed in args.seeds if seed in recorded]
    if not diffs:
        return None
    return (f"Check: row {match[0].number} at α {alpha_label(setup['calibrator_alpha'])} is the protocol's own setting; against "
            f"`develop/develop.json`'s validation regret (seeds {', '.join(str(s) for s in args.seeds if s in recorded)}) "
            f"the largest absolute difference is {max(diffs):.3g}.")


# --- the tables -----------------------------------------------------------------------------------

def _per_seed(row: Row, capacity: str, seeds: Sequence[int], units: str = "current") -> list[float]:
    return [row.models[(capacity, seed)].regret[units] for seed in seeds]


def _cells(row: Row, capacity: str, seeds: Sequence[int], random: float) -> tuple[str, str, str]:
    if capacity == "medium" and ("ceiling", None) in row.models:
        return "—", "—", "—"
    key = [("ceiling", None)] if ("ceiling", None) in row.models else [(capacity, s) for s in seeds]
    values = [row.models[k].regret["current"] for k in key]
    epochs = [row.models[k].epoch for k in key]
    ep = "—" if epochs[0] is None else ", ".join(f"{e[0]}/{e[1]}" for e in epochs if e is not None)
    return " / ".join(f"{v:.4f}" for v in values), f"{np.mean(values) / random:.3f}", ep


def _full_r2(row: Row) -> dict[str, float]:
    fulls = [m.r2 for (capacity, _), m in row.models.items() if capacity in ("full", "ceiling")]
    return {k: float(np.mean([r[k] for r in fulls])) for k in fulls[0]}


def main_table(rows: list[Row], ctx: dict[str, Any], seeds: Sequence[int]) -> str:
    random = ctx["random"]["current"]
    lines = [(f"Regret on the router-validation split, current units ({units_label(ctx['units']['current'].family)}); "
             f"seeds {' / '.join(str(s) for s in seeds)}; random-candidate regret {random:.4f}, oracle 0."), "",
             ("| # | configuration | α | Medium regret | M ÷ random | Full regret | F ÷ random | epoch M (sel/run) "
             "| epoch F (sel/run) | Full R² dx / dy | Full R² sin / cos |"),
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        m, f = _cells(row, "medium", seeds, random), _cells(row, "full", seeds, random)
        r2 = _full_r2(row)
        lines.append(f"| {row.number} | {row.label} | {alpha_label(row.alpha)} | {m[0]} | {m[1]} | {f[0]} | {f[1]} | {m[2]} | {f[2]} "
                     f"| {r2['dx']:.2f} / {r2['dy']:.2f} | {r2['sin']:.2f} / {r2['cos']:.2f} |")
    return "\n".join(lines)


def units_table(rows: list[Row], ctx: dict[str, Any], seeds: Sequence[int], design_alpha: float) -> str:
    """Random and model regret in both unit systems (seed means; decisions are re-made per units)."""
    design = next(r for r in rows if r.number in ("3", "4") and r.alpha == design_alpha)
    protocol_text = next(r for r in rows if r.number == "1")
    ceiling = next(r for r in rows if r.number == "5" and r.alpha == 1e6)
    lines = [("Loss units: losses from a local reimplementation of the pusht-39 loss with scale arguments (identical to "
             "the family's at the current scales); decisions are re-made in each unit system. Model cells: mean over "
             "seeds of Medium, Full (÷ random)."), "",
             (f"| loss units | random | row 1 (protocol text) | row {design.number}, α {alpha_label(design_alpha)} (design) "
             "| row 5, α 1e6 (ceiling) |"), "|---|---|---|---|---|"]
    for name, adapter in ctx["units"].items():
        random = ctx["random"][name]
        cells = [f"{units_label(adapter.family)} ({name})", f"{random:.4f}"]
        for row in (protocol_text, design):
            mm, ff = np.mean(_per_seed(row, "medium", seeds, name)), np.mean(_per_seed(row, "full", seeds, name))
            cells.append(f"{mm:.4f}, {ff:.4f} ({mm / random:.3f}, {ff / random:.3f})")
        v = ceiling.models[("ceiling", None)].regret[name]
        cells.append(f"{v:.4f} ({v / random:.3f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render(rows: list[Row], ctx: dict[str, Any], args: argparse.Namespace) -> str:
    protocol = ctx["protocol"]
    s = protocol.splits
    own = protocol.training["calibrator_alpha"]
    design = own if own in (BASE_ALPHA, *args.alphas) else args.alphas[-1]
    notes = [
        (f"Development data of `{args.run_dir}` ({protocol.id}), splits as the protocol declares: PCA on states "
        f"{s.training.start}-{s.training.stop - 1}, predictors on {s.predictor_training.start}-{s.predictor_training.stop - 1} "
        f"(epoch selection on {s.predictor_validation.start}-{s.predictor_validation.stop - 1}), calibrators on "
        f"{s.calibration.start}-{s.calibration.stop - 1}; regret and R² on router validation "
        f"{s.validation.start}-{s.validation.stop - 1}. Audit banks are not read."),
        (f"Training: train_predictor with batch {protocol.training['batch_size']}, lr {protocol.training['learning_rate']:g}, "
        f"weight decay {protocol.training['weight_decay']:g}. Row 4 refits only the calibrators of row 3's predictors. "
        "Ceiling rows use no predictor (model-free; shown under Full). R² is of Full's decoded calibrated prediction "
        "(mean over seeds) against the realized outcome, over all validation candidates."),
    ]
    if ctx.get("develop_check"):
        notes.append(ctx["develop_check"])
    return "\n\n".join([main_table(rows, ctx, args.seeds), units_table(rows, ctx, args.seeds, design), *notes]) + "\n"


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="a developed `wmaudit run` directory (protocol.toml, banks/<bank>/features)")
    p.add_argument("--seeds", type=int, nargs="+", help="checkpoint seeds (default: the protocol's)")
    p.add_argument("--out", type=Path, help="also write the markdown tables here")
    p.add_argument("--fixed-epochs", type=int, default=60, help="epochs of rows 1-2 (no early stopping; default 60)")
    p.add_argument("--epochs-cap", type=int, default=400, help="epoch cap of rows 3-4 (default 400)")
    p.add_argument("--patience", type=int, default=40, help="early-stopping patience of rows 3-4 (default 40)")
    p.add_argument("--alphas", type=float, nargs="+", default=[1e4, 1e5, 1e6, 1e7], help="row 4 calibrator alphas")
    p.add_argument("--device", help="torch device (default: CUDA when available, else CPU)")
    p.add_argument("--encoder-weights", help="encoder weights file, as `wmaudit run --encoder-weights` (cache key only)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.seeds is None:
        args.seeds = list(load_protocol(args.run_dir / "protocol.toml").checkpoint_seeds)
    rows, ctx = run_study(args)
    text = render(rows, ctx, args)
    sys.stdout.write(text)
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")
        say(f"wrote {args.out}")
    say("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
