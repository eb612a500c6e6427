"""Where a V104E development's time goes on this machine: each step measured on a sample at the
protocol's real settings, then scaled to the protocol's counts (six regimes × 4,000 states,
five candidates, 81 tasks, three checkpoint pairs, 100 epochs).

    python benchmarks/v104e_profile.py [--protocol audit/pybullet-v104e.toml] [--states 24]

Steps: bank generation per regime (one worker: sampling, five candidate rollouts from the
restored state, and the duplicate replay), rendering (six frames a state, TinyRenderer),
encoding (EfficientNet-Lite0 at the protocol's input size, at several batch sizes), one training
epoch of each Transformer (rows/s at the protocol's batch size, on inputs of the protocol's
shapes), and one router epoch on router rows of the protocol's count and width. The latency
ledger is not profiled: it is a fixed 7,200 timed calls per component whatever the bank size
(its time is in the run log). The reference for each projected total is the protocol's own
count; the ratio column says how many times the measured step fits in 60 minutes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _bank(protocol: Any, states: int, out: Path) -> tuple[dict[str, float], Any]:
    from dataclasses import replace

    from wmaudit.adapters import EnvFactory
    from wmaudit.banks import generate_bank
    from wmaudit.evaluation.bank_data import bank_config, bank_names

    per_regime = {}
    for name, regime in bank_names(protocol):
        config = replace(bank_config(protocol, regime), states_per_shard=states)
        start = time.perf_counter()
        generate_bank(EnvFactory(protocol.environment, protocol.backend, regime), config, out / name, (0,), workers=1)
        per_regime[regime] = (time.perf_counter() - start) / states
    return per_regime, out / name


def _frames(protocol: Any, adapter: Any, bank_dir: Path) -> tuple[dict[int, float], Any]:
    """Seconds per frame rendering one shard's base and outcome frames, on 1 and 2 processes."""
    from wmaudit.banks import read_shard
    from wmaudit.adapters import EnvFactory
    from wmaudit.evaluation.bank_data import column_matrix, render_frames

    _, table = read_shard(bank_dir, 0)
    base = column_matrix(table["base_state"])
    outcomes = column_matrix(table["outcomes"]).reshape(base.shape[0], protocol.candidates, -1)
    factory = EnvFactory(protocol.environment, protocol.backend, protocol.regimes[-1])
    seconds = {}
    for workers in (1, 2):
        start = time.perf_counter()
        images = render_frames(adapter, factory, base, outcomes, workers)
        seconds[workers] = (time.perf_counter() - start) / images.shape[0]
    return seconds, images


def _encode(protocol: Any, images: Any) -> dict[int, float]:
    from wmaudit.models.encoders import load_encoder

    encoder = load_encoder(protocol.encoder, input_size=protocol.encoder_input_size, device="cpu")
    encoder.encode(images[:8])
    rates = {}
    for batch in (32, 64, 128, 256):
        start = time.perf_counter()
        encoder.encode(images, batch_size=batch)
        rates[batch] = (time.perf_counter() - start) / images.shape[0]
    return rates


def _train(protocol: Any, adapter: Any, rows: int) -> dict[str, float]:
    from wmaudit.models.predictors import PredictorData, train_predictor
    from wmaudit.pipeline.develop import predictor_spec

    rng = np.random.default_rng(0)
    def data(n: int) -> PredictorData:
        return PredictorData(z=rng.normal(size=(n, protocol.pca_dim)).astype(np.float32),
                             a=rng.normal(size=(n, adapter.action_feature_dim)).astype(np.float32),
                             z_next=rng.normal(size=(n, protocol.pca_dim)).astype(np.float32),
                             context=rng.normal(size=(n, adapter.context_dim)).astype(np.float32))
    train, validation = data(rows), data(rows // 4)
    setup = protocol.training
    seconds = {}
    for capacity in ("medium", "full"):
        start = time.perf_counter()
        train_predictor(predictor_spec(protocol, adapter, capacity), train, validation, seed=0, epochs=1,
                        batch_size=setup["batch_size"], lr=setup["learning_rate"], device="cpu")
        seconds[capacity] = (time.perf_counter() - start) / rows
    return seconds


def _router(protocol: Any, rows: int) -> float:
    from wmaudit.routing import routers

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(rows, 62)), rng.normal(size=rows)
    start = time.perf_counter()
    routers.fit_router(x, y, hidden=tuple(protocol.router_hidden), seed=0, max_iter=1, early_stopping=False)
    return (time.perf_counter() - start) / rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="audit/pybullet-v104e.toml")
    parser.add_argument("--states", type=int, default=24, help="states per regime in the bank sample")
    parser.add_argument("--rows", type=int, default=4096, help="training rows in the one-epoch sample")
    parser.add_argument("--router-rows", type=int, default=None,
                        help="router rows in the one-epoch sample (default: the protocol's count)")
    args = parser.parse_args()

    import torch

    from wmaudit.adapters import adapter as make_adapter
    from wmaudit.protocol import load_protocol

    protocol = load_protocol(Path(args.protocol))
    adapter = make_adapter(protocol.environment)
    print(f"torch {torch.__version__}: {torch.get_num_threads()} threads; protocol {protocol.id}")
    states = protocol.states_per_shard * (len(protocol.development_shards) + len(protocol.audit_shards))
    regimes = len(protocol.regimes)
    seeds = len(protocol.checkpoint_seeds)
    dev_rows = protocol.predictor_training_states * regimes * protocol.candidates
    router_rows = protocol.training_states * regimes * len(adapter.family.tasks)
    dev_states = protocol.states_per_shard * len(protocol.development_shards)
    audit_states = protocol.states_per_shard * len(protocol.audit_shards)
    frames = regimes * (dev_states * (1 + protocol.candidates) + audit_states)  # audit banks: base frames only
    rows: list[tuple[str, str, float, float]] = []  # step, unit rate, projected seconds

    with tempfile.TemporaryDirectory() as tmp:
        per_state, sample_dir = _bank(protocol, args.states, Path(tmp))
        for regime, seconds in per_state.items():
            rows.append((f"bank {regime}", f"{1 / seconds:,.1f} states/s", seconds * states, 0.0))
        render, images = _frames(protocol, adapter, sample_dir)
    for workers, seconds in render.items():
        rows.append((f"render, {workers} process(es)", f"{1 / seconds:,.0f} frames/s", seconds * frames, 0.0))
    for batch, seconds in _encode(protocol, images).items():
        rows.append((f"encode, batch {batch}", f"{1 / seconds:,.0f} images/s", seconds * frames, 0.0))
    for capacity, seconds in _train(protocol, adapter, args.rows).items():
        epochs = protocol.training["epochs"]
        rows.append((f"train {capacity} (1 epoch sample)", f"{1 / seconds:,.0f} rows/s",
                     seconds * dev_rows * epochs * seeds, 0.0))
    router = _router(protocol, args.router_rows or router_rows)
    rows.append(("router (1 epoch sample)", f"{1 / router:,.0f} rows/s",
                 router * router_rows * protocol.router_max_iter * seeds * len(protocol.score_routers), 0.0))

    print(f"\n{'step':34} {'measured rate':>18} {'V104E total':>14} {'of 60 min':>10}")
    for step, rate, projected, _ in rows:
        print(f"{step:34} {rate:>18} {projected / 60:>11.1f} min {projected / 3600:>9.2f}×")
    print(f"\ncounts: {regimes} regimes × {states:,} states, {frames:,} frames, {dev_rows:,} predictor rows × "
          f"{protocol.training['epochs']} epochs × {seeds} seeds, {router_rows:,} router rows × "
          f"{protocol.router_max_iter} iterations × {len(protocol.score_routers)} routers × {seeds} seeds")


if __name__ == "__main__":
    main()
