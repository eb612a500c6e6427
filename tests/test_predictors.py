"""Frozen Medium/Full latent predictors: sizes, residual structure, deterministic training with
validation selection, and hashed checkpoints."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from wmaudit.latency import measure  # noqa: E402
from wmaudit.models.predictors import (  # noqa: E402
    Checkpoint,
    FrozenPredictor,
    PredictorData,
    PredictorSpec,
    build_predictor,
    load_checkpoint,
    macs_per_candidate,
    parameter_count,
    preset_spec,
    save_checkpoint,
    train_predictor,
)

LATENT = 64
SMALL_MLP = PredictorSpec(architecture="residual-mlp", width=32, layers=2, action_dim=3)
SMALL_TRANSFORMER = PredictorSpec(architecture="residual-transformer", width=16, layers=1, heads=2, action_dim=3)


def transformer_parameters(d: int, layers: int, p: int, c: int) -> int:
    tokens = 8 + 1 + (1 if c else 0)
    embed = (8 * d + d) + (p * d + d) + ((c * d + d) if c else 0) + tokens * d
    # in_proj 3d^2+3d, out_proj d^2+d, linear1 4d^2+4d, linear2 4d^2+d, two LayerNorms 4d
    per_layer = 12 * d * d + 13 * d
    return embed + layers * per_layer + 2 * d + (8 * d + 8)


def transformer_macs(d: int, layers: int, p: int, c: int) -> int:
    tokens = 8 + 1 + (1 if c else 0)
    return 64 * d + p * d + c * d + layers * (tokens * 12 * d * d + 2 * tokens * tokens * d) + 8 * d * 8


def synthetic(n: int, spec: PredictorSpec, seed: int, noise: float = 0.01) -> PredictorData:
    """A learnable problem: z_next = z + W a (+ V context) + noise, W fixed across seeds."""
    rng = np.random.default_rng(seed)
    w = np.random.default_rng(99).normal(0, 0.5, size=(spec.action_dim, spec.latent_dim))
    z = rng.normal(size=(n, spec.latent_dim)).astype(np.float32)
    a = rng.normal(size=(n, spec.action_dim)).astype(np.float32)
    shift = a @ w
    context = None
    if spec.context_dim:
        context = rng.normal(size=(n, spec.context_dim)).astype(np.float32)
        shift += context @ np.random.default_rng(98).normal(0, 0.5, size=(spec.context_dim, spec.latent_dim))
    z_next = (z + shift + rng.normal(0, noise, size=z.shape)).astype(np.float32)
    return PredictorData(z, a, z_next, context)


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models train fastest on one thread, and far faster than two on a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# --------------------------------------------------------------------------- sizes


@pytest.mark.parametrize(("capacity", "params", "macs"), [("medium", 99_392, 98_816), ("full", 592_448, 590_848)])
def test_pusht_mlp_matches_the_protocol_table(capacity, params, macs):
    spec = preset_spec("pusht", capacity, action_dim=2)
    module = build_predictor(spec)
    assert parameter_count(module) == params
    assert macs_per_candidate(spec) == macs
    # MACs = sum of in x out over the Linear layers
    assert sum(m.in_features * m.out_features for m in module.modules() if isinstance(m, torch.nn.Linear)) == macs


@pytest.mark.parametrize("context_dim", [0, 6])
@pytest.mark.parametrize(("capacity", "width", "layers", "heads"), [("medium", 192, 2, 4), ("full", 384, 3, 6)])
def test_pybullet_transformer_counts(capacity, width, layers, heads, context_dim):
    spec = preset_spec("pybullet", capacity, action_dim=2, context_dim=context_dim)
    assert (spec.architecture, spec.width, spec.layers, spec.heads) == ("residual-transformer", width, layers, heads)
    module = build_predictor(spec)
    assert parameter_count(module) == sum(p.numel() for p in module.parameters())
    assert parameter_count(module) == transformer_parameters(width, layers, 2, context_dim)
    assert macs_per_candidate(spec) == transformer_macs(width, layers, 2, context_dim)


def test_known_transformer_sizes():
    medium, full = (preset_spec("pybullet", c, action_dim=2) for c in ("medium", "full"))
    assert (parameter_count(build_predictor(medium)), macs_per_candidate(medium)) == (895_688, 8_049_792)
    assert (parameter_count(build_predictor(full)), macs_per_candidate(full)) == (5_335_304, 48_012_288)


@pytest.mark.parametrize(
    "spec",
    [
        preset_spec("pusht", "medium", action_dim=2),
        preset_spec("pybullet", "medium", action_dim=2),
        preset_spec("pybullet", "medium", action_dim=4, context_dim=6),
    ],
    ids=["mlp", "transformer", "transformer-context"],
)
def test_macs_agree_with_torch_flop_counter(spec):
    """torch counts 2 FLOPs per MAC for Linear layers and both attention matmuls (train-mode
    path; the fused eval fast path is invisible to the counter)."""
    module = build_predictor(spec).train()
    k = 5
    context = torch.randn(k, spec.context_dim) if spec.context_dim else None
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        module(torch.randn(k, LATENT), torch.randn(k, spec.action_dim), context)
    assert counter.get_total_flops() == 2 * k * macs_per_candidate(spec)


# --------------------------------------------------------------------------- spec


def test_spec_validation_and_round_trip():
    with pytest.raises(ValueError, match="^heads: "):
        PredictorSpec(architecture="residual-transformer", width=16, layers=1, action_dim=2)
    with pytest.raises(ValueError, match="^heads: only residual-transformer"):
        PredictorSpec(architecture="residual-mlp", width=16, layers=1, action_dim=2, heads=2)
    with pytest.raises(ValueError, match="not divisible"):
        PredictorSpec(architecture="residual-transformer", width=10, layers=1, heads=4, action_dim=2)
    with pytest.raises(ValueError, match="^latent_dim: "):
        PredictorSpec(architecture="residual-transformer", width=16, layers=1, heads=2, action_dim=2, latent_dim=60)
    with pytest.raises(ValueError, match="^architecture: "):
        PredictorSpec(architecture="cnn", width=16, layers=1, action_dim=2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^width: "):
        PredictorSpec(architecture="residual-mlp", width=0, layers=1, action_dim=2)
    with pytest.raises(ValueError, match="^environment/capacity: "):
        preset_spec("pusht", "huge", action_dim=2)
    spec = preset_spec("pybullet", "full", action_dim=3, context_dim=5)
    assert PredictorSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match="^spec: unknown field"):
        PredictorSpec.from_dict({**spec.to_dict(), "dropout": 0.1})


# --------------------------------------------------------------------------- structure


@pytest.mark.parametrize("spec", [SMALL_MLP, SMALL_TRANSFORMER], ids=["mlp", "transformer"])
def test_residual_structure(spec):
    module = build_predictor(spec).eval()
    z, a = torch.randn(7, LATENT), torch.randn(7, spec.action_dim)
    with torch.no_grad():
        assert torch.equal(module(z, a), z + module.delta(z, a))
        assert not torch.allclose(module(z, a), z)  # f contributes at initialisation
        module.head.weight.zero_()
        module.head.bias.zero_()
        assert torch.equal(module(z, a), z)  # zero f: the identity


def test_transformer_context_token():
    spec = PredictorSpec(architecture="residual-transformer", width=16, layers=1, heads=2, action_dim=3, context_dim=4)
    module = build_predictor(spec).eval()
    z, a = torch.randn(5, LATENT), torch.randn(5, 3)
    with torch.no_grad():
        one, two = module(z, a, torch.zeros(5, 4)), module(z, a, torch.ones(5, 4))
        assert not torch.allclose(one, two)
        with pytest.raises(ValueError, match="^context: .*required"):
            module(z, a)
        with pytest.raises(ValueError, match="^context: .*context_dim 0"):
            build_predictor(SMALL_TRANSFORMER)(z, a, torch.zeros(5, 4))


def test_transformer_layers_start_from_different_weights():
    spec = PredictorSpec(architecture="residual-transformer", width=16, layers=2, heads=2, action_dim=3)
    blocks = build_predictor(spec).blocks
    assert not torch.equal(blocks[0].linear1.weight, blocks[1].linear1.weight)


# --------------------------------------------------------------------------- training


def _same_weights(x: Checkpoint, y: Checkpoint) -> bool:
    return x.state_dict.keys() == y.state_dict.keys() and all(torch.equal(x.state_dict[k], y.state_dict[k]) for k in x.state_dict)


@pytest.mark.parametrize("spec", [SMALL_MLP, SMALL_TRANSFORMER], ids=["mlp", "transformer"])
def test_training_is_deterministic_in_the_seed_and_leaves_global_rng_alone(spec):
    train, validation = synthetic(200, spec, 1), synthetic(64, spec, 2)
    torch.manual_seed(123)
    np.random.seed(7)
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state()
    one = train_predictor(spec, train, validation, seed=5, epochs=3, batch_size=64, device="cpu")
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.random.get_state()[1].tolist() == numpy_state[1].tolist()
    two = train_predictor(spec, train, validation, seed=5, epochs=3, batch_size=64, device="cpu")
    other = train_predictor(spec, train, validation, seed=6, epochs=3, batch_size=64, device="cpu")
    assert _same_weights(one, two)
    assert one.train_mse == two.train_mse and one.validation_mse == two.validation_mse
    assert not _same_weights(one, other)
    assert one.train_mse != other.train_mse
    big = train_predictor(spec, train, validation, seed=2**127 + 1, epochs=1, batch_size=64, device="cpu")
    assert big.seed == 2**127 + 1


def test_training_learns_a_learnable_problem():
    spec = SMALL_MLP
    train, validation = synthetic(512, spec, 1), synthetic(256, spec, 2)
    persistence = float(np.mean((validation.z_next - validation.z) ** 2))  # the f = 0 baseline
    seen: list[tuple[int, float, float]] = []
    ckpt = train_predictor(spec, train, validation, seed=0, epochs=20, batch_size=64, lr=3e-3, device="cpu",
                           progress=lambda e, t, v: seen.append((e, t, v)))
    assert [e for e, _, _ in seen] == list(range(1, 21))
    assert tuple(v for _, _, v in seen) == ckpt.validation_mse
    assert tuple(t for _, t, _ in seen) == ckpt.train_mse
    assert ckpt.validation_mse[-1] < 0.5 * ckpt.validation_mse[0]
    assert ckpt.selected_validation_mse < 0.1 * persistence
    assert ckpt.training["device"] == "cpu" and ckpt.training["train_rows"] == 512


def test_transformer_training_learns_to_use_the_action_token():
    """The action effect reaches the latent tokens only through attention: after the usual
    plateau the validation error falls well below the persistence baseline."""
    spec = PredictorSpec(architecture="residual-transformer", width=32, layers=1, heads=4, action_dim=3)
    train, validation = synthetic(384, spec, 1), synthetic(128, spec, 2)
    persistence = float(np.mean((validation.z_next - validation.z) ** 2))
    ckpt = train_predictor(spec, train, validation, seed=1, epochs=12, batch_size=32, lr=3e-3, device="cpu")
    assert ckpt.validation_mse[-1] < 0.7 * ckpt.validation_mse[0]
    assert ckpt.selected_validation_mse < 0.7 * persistence


def test_validation_selects_the_best_epoch():
    spec = SMALL_MLP
    train = synthetic(256, spec, 1)
    # Validation rows whose future is the current latent: learning the training shift makes
    # the predictor worse on them, so the best epoch is an early one, not the last.
    held = synthetic(128, spec, 2)
    validation = PredictorData(held.z, held.a, held.z.copy())
    ckpt = train_predictor(spec, train, validation, seed=3, epochs=8, batch_size=32, lr=3e-3, device="cpu")
    assert ckpt.selected_epoch == int(np.argmin(ckpt.validation_mse)) + 1
    assert ckpt.selected_epoch < 8
    assert ckpt.selected_validation_mse == min(ckpt.validation_mse)
    # the kept weights are the selected epoch's: they reproduce its validation MSE
    frozen = FrozenPredictor(ckpt, "cpu")
    mse = float(np.mean((frozen.predict(validation.z, validation.a).astype(np.float64) - validation.z_next) ** 2))
    assert mse == pytest.approx(ckpt.selected_validation_mse, rel=1e-5)
    assert mse < ckpt.validation_mse[-1]


def test_training_refuses_bad_input():
    train, validation = synthetic(32, SMALL_MLP, 1), synthetic(16, SMALL_MLP, 2)
    with pytest.raises(ValueError, match="^train: a has 3 columns, the spec's action_dim is 2"):
        train_predictor(PredictorSpec(architecture="residual-mlp", width=8, layers=1, action_dim=2), train, validation,
                        seed=0, epochs=1)
    with pytest.raises(ValueError, match="^validation: context has 0 columns"):
        ctx_spec = PredictorSpec(architecture="residual-mlp", width=8, layers=1, action_dim=3, context_dim=2)
        ctx_train = PredictorData(train.z, train.a, train.z_next, np.zeros((32, 2), np.float32))
        train_predictor(ctx_spec, ctx_train, validation, seed=0, epochs=1)
    with pytest.raises(ValueError, match="^seed: "):
        train_predictor(SMALL_MLP, train, validation, seed=-1, epochs=1)
    with pytest.raises(ValueError, match="^epochs: "):
        train_predictor(SMALL_MLP, train, validation, seed=0, epochs=0)
    with pytest.raises(TypeError, match="^z: must be float32, got float64"):
        PredictorData(train.z.astype(np.float64), train.a, train.z_next)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^z_next: has 31 rows, expected 32"):
        PredictorData(train.z, train.a, train.z_next[:31])
    bad = train.z.copy()
    bad[2, 5] = np.nan
    with pytest.raises(ValueError, match="^z: contains a non-finite value"):
        PredictorData(bad, train.a, train.z_next)


# --------------------------------------------------------------------------- checkpoints


@pytest.fixture(scope="module")
def trained() -> Checkpoint:
    spec = PredictorSpec(architecture="residual-transformer", width=16, layers=1, heads=2, action_dim=3, context_dim=2)
    return train_predictor(spec, synthetic(128, spec, 1), synthetic(32, spec, 2), seed=2**127 + 11, epochs=2, batch_size=64,
                           device="cpu")


def test_checkpoint_round_trip(tmp_path: Path, trained: Checkpoint):
    path = tmp_path / "sub" / "medium.safetensors"
    digest = save_checkpoint(trained, path)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    assert save_checkpoint(trained, tmp_path / "again.safetensors") == digest  # bytes do not depend on the name
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["medium.safetensors"]  # no staging file left
    loaded = load_checkpoint(path, expected_sha256=digest.upper())
    assert loaded.spec == trained.spec and loaded.seed == trained.seed
    assert loaded.selected_epoch == trained.selected_epoch
    assert loaded.train_mse == trained.train_mse and loaded.validation_mse == trained.validation_mse
    assert loaded.training == trained.training
    assert _same_weights(loaded, trained)
    assert loaded.seed == 2**127 + 11
    rows = synthetic(50, trained.spec, 5)
    rows.z.flags.writeable = False  # read-only inputs (e.g. memory-mapped) are fine
    a = FrozenPredictor(trained, "cpu").predict(rows.z, rows.a, rows.context)
    b = FrozenPredictor.load(path, digest, device="cpu").predict(rows.z, rows.a, rows.context)
    assert np.array_equal(a, b)


def test_checkpoint_refusals(tmp_path: Path, trained: Checkpoint):
    from safetensors.torch import save_file

    path = tmp_path / "ckpt.safetensors"
    digest = save_checkpoint(trained, path)
    with pytest.raises(ValueError, match=r"ckpt\.safetensors: sha256 [0-9a-f]{64} does not match the expected 00"):
        load_checkpoint(path, expected_sha256="00" * 32)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"junk\.safetensors: not a wmaudit predictor checkpoint"):
        load_checkpoint(junk)
    other = tmp_path / "other.safetensors"
    save_file({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match=r"other\.safetensors: not a wmaudit predictor checkpoint \(format"):
        load_checkpoint(other)
    old = tmp_path / "medium-0.pt"  # the torch-pickle checkpoints of older runs are never opened
    with open(old, "wb") as handle:
        pickle.dump({"format": "wmaudit-predictor-checkpoint/1", "x": Path("/")}, handle, protocol=2)
    with pytest.raises(ValueError, match=r"medium-0\.pt: a torch-pickle checkpoint .* never opened"):
        load_checkpoint(old)
    tampered = tmp_path / "tampered.safetensors"
    state = dict(trained.state_dict)
    state.pop("head.bias")
    save_checkpoint(Checkpoint(trained.spec, 1, 1, (1.0,), (1.0,), state), tampered)
    with pytest.raises(ValueError, match=r"tampered\.safetensors: state dict does not match its spec"):
        load_checkpoint(tampered)
    with pytest.raises(ValueError, match=r"missing\.safetensors: cannot read checkpoint"):
        load_checkpoint(tmp_path / "missing.safetensors", expected_sha256=digest)


def test_frozen_predictor(trained: Checkpoint):
    frozen = FrozenPredictor(trained, "cpu")
    assert frozen.device.type == "cpu" and not frozen.module.training
    assert not any(p.requires_grad for p in frozen.module.parameters())
    rows = synthetic(37, trained.spec, 6)
    out = frozen.predict(rows.z, rows.a, rows.context)
    assert out.dtype == np.float32 and out.shape == (37, LATENT)
    np.testing.assert_allclose(frozen.predict(rows.z, rows.a, rows.context, batch_size=5), out, rtol=0, atol=1e-5)
    # one query: a state and five candidates, on the device
    k = 5
    z_rep = np.repeat(rows.z[:1], k, axis=0)
    c_rep = np.repeat(rows.context[:1], k, axis=0)
    one = frozen.forward_fn(torch.from_numpy(rows.z[0]), torch.from_numpy(rows.a[:k]), torch.from_numpy(rows.context[0]))
    assert one.shape == (k, LATENT)
    np.testing.assert_allclose(one.numpy(), frozen.predict(z_rep, rows.a[:k], c_rep), rtol=0, atol=1e-5)
    call = frozen.latency_call(rows.z[:3], rows.a[:15].reshape(3, k, 3), rows.context[:3])
    component = measure("medium", call, queries=3, warmups=2, rounds=2, repeats=5)
    assert component.median_ms > 0
    with pytest.raises(ValueError, match="^context: .*required"):
        frozen.predict(rows.z, rows.a)
    with pytest.raises(ValueError, match="^a: has 3 columns, expected 2"):
        FrozenPredictor(train_predictor(PredictorSpec(architecture="residual-mlp", width=4, layers=1, action_dim=2),
                                        PredictorData(rows.z, rows.a[:, :2].copy(), rows.z_next),
                                        PredictorData(rows.z, rows.a[:, :2].copy(), rows.z_next),
                                        seed=0, epochs=1, device="cpu"), "cpu").predict(rows.z, rows.a)
