"""Frozen Medium/Full latent predictors: residual MLPs (PushT) and residual token Transformers
(PyBullet).

Every predictor maps a current latent ``z`` (``latent_dim`` float32, 64 in the protocol) and
one candidate's action features ``a`` (``action_dim``) — plus, optionally, a conditioning
``context`` vector such as a regime descriptor — to the predicted future latent, residually:
``z' = z + f(z, a[, context])``.

``residual-mlp``
    ``f`` is an MLP over ``concat(z, a[, context])`` with ``layers`` GELU hidden layers of
    ``width`` units and a linear output of ``latent_dim``. Medium is 256 x 2, Full 512 x 3; with
    a 64-D latent and two action features they have 99,392 / 592,448 parameters and 98,816 /
    590,848 MACs per candidate, the protocol's Table "Frozen predictive computations".

``residual-transformer``
    ``z`` is split into ``latent_dim / 8`` tokens of 8 dims, each embedded by one shared
    ``Linear(8, width)``; one action token (``Linear(action_dim, width)``) and, when
    ``context_dim > 0``, one context token (``Linear(context_dim, width)``) follow. Learned
    positional embeddings are added, ``layers`` pre-norm ``nn.TransformerEncoderLayer``s run
    (batch-first, GELU, feed-forward ``4 * width``, dropout 0), a final ``LayerNorm`` follows,
    and one shared ``Linear(width, 8)`` head maps each latent token back to its 8 dims of
    ``f``. Medium is width 192 / 4 heads / 2 layers, Full 384 / 6 / 3.

MACs per candidate (:func:`macs_per_candidate`) count one forward of one candidate with
nothing shared between the candidates of a query: every ``Linear`` contributes
``in_features * out_features`` per token it is applied to (biases, activations, normalisation,
softmax, positional and residual additions are not counted), and every attention layer adds
its two matmuls, ``q k^T`` and ``attn v``, at ``T * T * width`` MACs each for ``T`` tokens
(summed over heads).

Training (:func:`train_predictor`) is AdamW on the MSE of ``z'`` against the observed future
latent, keeping the weights of the epoch with the lowest validation MSE. It is deterministic:
the seed fixes initialisation and the shuffling order through local generators (the global
torch and NumPy RNG states are left as they were), data loading is plain tensor indexing in
this process, and dropout is zero — the same seed, data, device and thread count give
bit-identical weights. Checkpoints (:func:`save_checkpoint` / :func:`load_checkpoint`) are
safetensors files — the weights as tensors, the spec, seed and training history as JSON in the
metadata — so reading one executes nothing; they are written atomically and identified by the
SHA-256 of their bytes (torch-pickle checkpoints of older runs are refused). :class:`FrozenPredictor` is
a loaded checkpoint in eval mode with gradients off, for batch prediction and for one-query
latency measurement.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from wmaudit._files import write_bytes_atomically
from wmaudit.errors import ArgumentError, ArgumentTypeError
from wmaudit.models.determinism import deterministic

__all__ = [
    "ARCHITECTURES",
    "CHECKPOINT_FORMAT",
    "LATENT_TOKEN_DIM",
    "Checkpoint",
    "FrozenPredictor",
    "PredictorData",
    "PredictorSpec",
    "ResidualMLP",
    "ResidualTransformer",
    "build_predictor",
    "default_device",
    "load_checkpoint",
    "macs_per_candidate",
    "parameter_count",
    "preset_spec",
    "save_checkpoint",
    "train_predictor",
]

Architecture = Literal["residual-mlp", "residual-transformer"]
ARCHITECTURES: tuple[str, ...] = ("residual-mlp", "residual-transformer")
#: Dimensions of the latent per Transformer token (a 64-D latent is 8 tokens of 8).
LATENT_TOKEN_DIM = 8
CHECKPOINT_FORMAT = "wmaudit-predictor-checkpoint/2"
MAX_SEED = 2**128


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ArgumentError(f"{name}: must be a positive integer, got {value!r}")
    return value


@dataclass(frozen=True, kw_only=True)
class PredictorSpec:
    """One predictor's architecture; plain JSON-able values (see :meth:`to_dict`).

    A user's architecture (``models.<capacity>.architecture = "module:object"``) is a callable
    taking this spec and returning a ``torch.nn.Module`` whose ``forward(z, a, context)`` maps the
    current latent ``z`` ``(B, latent_dim)``, the action features ``a`` ``(B, action_dim)`` and
    the regime context ``(B, context_dim)`` (``None`` when ``context_dim`` is 0) to the predicted
    future latent ``(B, latent_dim)``. wmaudit trains it (``[models]`` epochs, batch size,
    learning rate, weight decay, early stopping on its validation states), counts its MACs with
    torch's ``FlopCounterMode`` and stores its weights with safetensors; ``protocol check`` builds
    it from the spec a run would build and runs one forward and backward pass.
    """

    #: ``residual-mlp``, ``residual-transformer`` or a user's ``module:object``.
    architecture: Architecture
    #: Hidden width and number of layers, as the protocol declares them.
    width: int
    layers: int
    #: The adapter's ``action_feature_dim``.
    action_dim: int
    #: Attention heads; required for ``residual-transformer``, must be ``None`` for the MLP.
    heads: int | None = None
    #: The encoder features' PCA dimension (``[encoder] pca_dim``).
    latent_dim: int = 64
    #: Length of the optional conditioning vector (0: no context input).
    context_dim: int = 0
    #: A user's architecture's own hyperparameters, as the protocol declares them
    #: (``models.<capacity>.options``): name → string, integer, number or boolean. Built-in
    #: architectures take none.
    options: Mapping[str, str | int | float | bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from wmaudit import plugins

        if self.architecture not in ARCHITECTURES and not plugins.is_plugin(self.architecture):
            raise ArgumentError(f"architecture: expected one of {ARCHITECTURES} or 'module:object', got {self.architecture!r}")
        for name in ("width", "layers", "action_dim", "latent_dim"):
            _positive_int(name, getattr(self, name))
        if isinstance(self.context_dim, bool) or not isinstance(self.context_dim, int) or self.context_dim < 0:
            raise ArgumentError(f"context_dim: must be a non-negative integer, got {self.context_dim!r}")
        if not isinstance(self.options, Mapping) or not all(
                isinstance(k, str) and isinstance(v, (str, int, float, bool)) for k, v in self.options.items()):
            raise ArgumentError(f"options: must map names to strings, integers, numbers or booleans, got {self.options!r}")
        if self.options and not plugins.is_plugin(self.architecture):
            raise ArgumentError(f"options: only a user's architecture takes options; {self.architecture} has none")
        if plugins.is_plugin(self.architecture):
            plugins.check_name(self.architecture, "architecture")
            if self.heads is not None:
                _positive_int("heads", self.heads)
            return
        if self.architecture == "residual-mlp":
            if self.heads is not None:
                raise ArgumentError(f"heads: only residual-transformer has heads, got {self.heads!r} for residual-mlp")
            return
        heads = _positive_int("heads", self.heads)
        if self.width % heads:
            raise ArgumentError(f"heads: width {self.width} is not divisible by {heads} heads")
        if self.latent_dim % LATENT_TOKEN_DIM:
            raise ArgumentError(f"latent_dim: must be a multiple of {LATENT_TOKEN_DIM} for residual-transformer, got {self.latent_dim}")

    @property
    def tokens(self) -> int:
        """Transformer sequence length: latent tokens, the action token, the context token."""
        if self.architecture != "residual-transformer":
            raise ArgumentError(f"tokens: {self.architecture} is not a token model")
        return self.latent_dim // LATENT_TOKEN_DIM + 1 + (1 if self.context_dim else 0)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["options"] = dict(self.options)
        if not self.options:  # a spec without options is written as before options existed
            del out["options"]
        return out

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> PredictorSpec:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise ArgumentError(f"spec: unknown field(s) {unknown}")
        try:
            return cls(**dict(raw))
        except TypeError as err:
            raise ArgumentError(f"spec: {err}") from None


def preset_spec(environment: str, capacity: str, *, action_dim: int, context_dim: int = 0, latent_dim: int = 64) -> PredictorSpec:
    """The protocol's capacity from the environment's registry entry (its ``presets``):
    ``preset_spec("pusht", "medium", action_dim=2)`` etc."""
    from wmaudit import plugins
    from wmaudit.world.registry import load_world

    world = load_world(environment if plugins.is_plugin(environment) else environment.lower())
    preset = world.presets.get(capacity.lower())
    if preset is None:
        raise ArgumentError(f"environment/capacity: {world.name} has presets {sorted(world.presets)}, not {capacity!r}")
    return PredictorSpec(architecture=preset.architecture, width=preset.width, layers=preset.layers,  # type: ignore[arg-type]
                         heads=preset.heads, action_dim=action_dim, latent_dim=latent_dim, context_dim=context_dim)


class ResidualMLP(nn.Module):
    """``z + MLP(concat(z, a[, context]))`` with GELU hidden layers."""

    def __init__(self, spec: PredictorSpec) -> None:
        super().__init__()
        self.spec = spec
        blocks: list[nn.Module] = []
        features = spec.latent_dim + spec.action_dim + spec.context_dim
        for _ in range(spec.layers):
            blocks += [nn.Linear(features, spec.width), nn.GELU()]
            features = spec.width
        self.hidden = nn.Sequential(*blocks)
        self.head = nn.Linear(features, spec.latent_dim)

    def delta(self, z: torch.Tensor, a: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """``f(z, a[, context])``: the predicted change of the latent."""
        parts = [z, a] if context is None else [z, a, context]
        return cast(torch.Tensor, self.head(self.hidden(torch.cat(parts, dim=-1))))

    def forward(self, z: torch.Tensor, a: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        return z + self.delta(z, a, context)


class ResidualTransformer(nn.Module):
    """``z + f(z, a[, context])`` with ``f`` a pre-norm token Transformer (see the module doc)."""

    def __init__(self, spec: PredictorSpec) -> None:
        super().__init__()
        assert spec.heads is not None  # PredictorSpec guarantees it for this architecture
        self.spec = spec
        width = spec.width
        self.latent_tokens = spec.latent_dim // LATENT_TOKEN_DIM
        self.latent_embed = nn.Linear(LATENT_TOKEN_DIM, width)
        self.action_embed = nn.Linear(spec.action_dim, width)
        self.context_embed = nn.Linear(spec.context_dim, width) if spec.context_dim else None
        self.position = nn.Parameter(torch.empty(spec.tokens, width))
        nn.init.normal_(self.position, std=0.02)
        # Separately constructed layers (nn.TransformerEncoder would deep-copy one layer, so
        # every layer would start from the same weights).
        self.blocks = nn.ModuleList(
            nn.TransformerEncoderLayer(width, spec.heads, dim_feedforward=4 * width, dropout=0.0,
                                       activation="gelu", batch_first=True, norm_first=True)
            for _ in range(spec.layers)
        )
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, LATENT_TOKEN_DIM)

    def delta(self, z: torch.Tensor, a: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """``f(z, a[, context])``: the predicted change of the latent."""
        n = z.shape[0]
        tokens = [self.latent_embed(z.reshape(n, self.latent_tokens, LATENT_TOKEN_DIM)), self.action_embed(a).unsqueeze(1)]
        if self.context_embed is not None:
            if context is None:
                raise ArgumentError(f"context: this predictor has context_dim {self.spec.context_dim}; a context is required")
            tokens.append(self.context_embed(context).unsqueeze(1))
        elif context is not None:
            raise ArgumentError("context: this predictor was built with context_dim 0; pass no context")
        x = torch.cat(tokens, dim=1) + self.position
        for block in self.blocks:
            x = block(x)
        out = self.head(self.norm(x[:, : self.latent_tokens]))
        return cast(torch.Tensor, out.reshape(n, self.spec.latent_dim))

    def forward(self, z: torch.Tensor, a: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        return z + self.delta(z, a, context)


def build_predictor(spec: PredictorSpec) -> nn.Module:
    """A freshly initialised predictor (PyTorch default initialisation; positional embeddings
    N(0, 0.02²)), drawing from the global torch RNG — :func:`train_predictor` seeds it locally.

    A ``module:object`` architecture is a user's: ``object(spec)`` must return an ``nn.Module``
    whose ``forward(z, a, context)`` returns the predicted future latent (``context`` is None when
    ``spec.context_dim`` is 0), built from the global torch RNG only."""
    from wmaudit import plugins

    if plugins.is_plugin(spec.architecture):
        module = plugins.resolve(spec.architecture, "architecture")(spec)
        if not isinstance(module, nn.Module):
            raise plugins.PluginError(f"architecture: {spec.architecture!r} returned a {type(module).__name__}, not a torch.nn.Module")
        return module
    if spec.architecture == "residual-mlp":
        return ResidualMLP(spec)
    return ResidualTransformer(spec)


def parameter_count(module: nn.Module) -> int:
    """Number of scalar parameters (``sum(p.numel())``)."""
    return sum(p.numel() for p in module.parameters())


def macs_per_candidate(spec: PredictorSpec) -> int:
    """Multiply-accumulates of one candidate's forward, by the rule in the module doc; for a
    user's architecture, half the floating-point operations torch's ``FlopCounterMode`` counts in
    one forward of one candidate (matrix products and convolutions)."""
    from wmaudit import plugins

    if plugins.is_plugin(spec.architecture):
        from torch.utils.flop_counter import FlopCounterMode

        module = build_predictor(spec).eval()
        context = torch.zeros(1, spec.context_dim) if spec.context_dim else None
        with FlopCounterMode(display=False) as counter, torch.no_grad():
            module(torch.zeros(1, spec.latent_dim), torch.zeros(1, spec.action_dim), context)
        return int(counter.get_total_flops()) // 2
    if spec.architecture == "residual-mlp":
        features = spec.latent_dim + spec.action_dim + spec.context_dim
        macs = 0
        for _ in range(spec.layers):
            macs += features * spec.width
            features = spec.width
        return macs + features * spec.latent_dim
    d, t = spec.width, spec.tokens
    latent_tokens = spec.latent_dim // LATENT_TOKEN_DIM
    embed = latent_tokens * LATENT_TOKEN_DIM * d + spec.action_dim * d + spec.context_dim * d
    # per layer: q, k, v and output projections (4 d^2), feed-forward (2 * 4 d^2) per token,
    # plus q k^T and attn v (t * t * d each).
    per_layer = t * 12 * d * d + 2 * t * t * d
    head = latent_tokens * d * LATENT_TOKEN_DIM
    return embed + spec.layers * per_layer + head


def default_device() -> str:
    """``"cuda"`` when torch sees a CUDA GPU, else ``"cpu"``."""
    return "cuda" if torch.cuda.is_available() else "cpu"


def _float32_matrix(name: str, values: Any, rows: int | None = None, cols: int | None = None) -> NDArray[np.float32]:
    array = np.asarray(values)
    if array.dtype != np.float32:
        raise ArgumentTypeError(f"{name}: must be float32, got {array.dtype}")
    if array.ndim != 2:
        raise ArgumentError(f"{name}: must be 2-D (rows x features), got shape {array.shape}")
    if rows is not None and array.shape[0] != rows:
        raise ArgumentError(f"{name}: has {array.shape[0]} rows, expected {rows}")
    if cols is not None and array.shape[1] != cols:
        raise ArgumentError(f"{name}: has {array.shape[1]} columns, expected {cols}")
    if not np.isfinite(array).all():
        bad = int(np.flatnonzero(~np.isfinite(array.ravel()))[0])
        raise ArgumentError(f"{name}: contains a non-finite value ({array.ravel()[bad]}) at flat index {bad}")
    return np.ascontiguousarray(array)


@dataclass(frozen=True, eq=False)
class PredictorData:
    """Transition rows: ``z`` (n x latent), ``a`` (n x action features), ``z_next`` (n x
    latent) and an optional ``context`` (n x c), all float32 and finite."""

    z: NDArray[np.float32]
    a: NDArray[np.float32]
    z_next: NDArray[np.float32]
    context: NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        z = _float32_matrix("z", self.z)
        if z.shape[0] < 1:
            raise ArgumentError("z: has no rows")
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "a", _float32_matrix("a", self.a, rows=z.shape[0]))
        object.__setattr__(self, "z_next", _float32_matrix("z_next", self.z_next, rows=z.shape[0], cols=z.shape[1]))
        if self.context is not None:
            object.__setattr__(self, "context", _float32_matrix("context", self.context, rows=z.shape[0]))

    def __len__(self) -> int:
        return int(self.z.shape[0])

    def check(self, name: str, spec: PredictorSpec) -> None:
        """Refuse data whose widths do not match ``spec``."""
        if self.z.shape[1] != spec.latent_dim:
            raise ArgumentError(f"{name}: z has {self.z.shape[1]} columns, the spec's latent_dim is {spec.latent_dim}")
        if self.a.shape[1] != spec.action_dim:
            raise ArgumentError(f"{name}: a has {self.a.shape[1]} columns, the spec's action_dim is {spec.action_dim}")
        width = 0 if self.context is None else self.context.shape[1]
        if width != spec.context_dim:
            raise ArgumentError(f"{name}: context has {width} columns, the spec's context_dim is {spec.context_dim}")


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A trained predictor: its spec, seed, validation-selected epoch (1-based), per-epoch MSE
    histories, the selected weights (CPU tensors) and the training settings."""

    spec: PredictorSpec
    seed: int
    selected_epoch: int
    train_mse: tuple[float, ...]
    validation_mse: tuple[float, ...]
    state_dict: dict[str, torch.Tensor]
    training: dict[str, Any] = field(default_factory=dict)

    @property
    def selected_validation_mse(self) -> float:
        return self.validation_mse[self.selected_epoch - 1]


def _seeds(seed: int) -> tuple[int, int]:
    """Independent 63-bit seeds for initialisation and shuffling, derived from ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < MAX_SEED:
        raise ArgumentError(f"seed: must be an integer in [0, 2**128), got {seed!r}")
    state = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint64)
    return int(state[0] >> np.uint64(1)), int(state[1] >> np.uint64(1))


def _tensor(array: NDArray[np.float32], device: torch.device) -> torch.Tensor:
    """``array`` on ``device`` (read-only arrays are copied: torch tensors are writable)."""
    return torch.from_numpy(array if array.flags.writeable else array.copy()).to(device)


def _tensors(data: PredictorData, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    context = None if data.context is None else _tensor(data.context, device)
    return _tensor(data.z, device), _tensor(data.a, device), _tensor(data.z_next, device), context


def _mse(module: nn.Module, data: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None], batch_size: int) -> float:
    z, a, z_next, context = data
    total = torch.zeros((), dtype=torch.float64, device=z.device)
    for start in range(0, z.shape[0], batch_size):
        end = start + batch_size
        pred = module(z[start:end], a[start:end], None if context is None else context[start:end])
        total += (pred - z_next[start:end]).double().square().sum()
    return float(total.item()) / z_next.numel()


def _check_budget(epochs: int, batch_size: int, patience: int, lr: float, weight_decay: float) -> None:
    _positive_int("epochs", epochs)
    _positive_int("batch_size", batch_size)
    if isinstance(patience, bool) or not isinstance(patience, int) or patience < 0:
        raise ArgumentError(f"patience: must be a non-negative integer, got {patience!r}")
    if not (math.isfinite(lr) and lr > 0):
        raise ArgumentError(f"lr: must be a positive finite number, got {lr!r}")
    if not (math.isfinite(weight_decay) and weight_decay >= 0):
        raise ArgumentError(f"weight_decay: must be a non-negative finite number, got {weight_decay!r}")


def _train_epoch(module: nn.Module, optimizer: torch.optim.Optimizer, tensors: tuple[Any, ...],
                 order: torch.Tensor, batch_size: int) -> float:
    """One pass over the training rows in ``order``; the batch-size-weighted mean minibatch MSE."""
    z, a, z_next, context = tensors
    module.train()
    running = torch.zeros((), dtype=torch.float64, device=z.device)
    for start in range(0, order.numel(), batch_size):
        idx = order[start : start + batch_size]
        pred = module(z[idx], a[idx], None if context is None else context[idx])
        loss = nn.functional.mse_loss(pred, z_next[idx])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        running += loss.detach().double() * idx.numel()
    return float(running.item()) / order.numel()


def train_predictor(
    spec: PredictorSpec,
    train: PredictorData,
    validation: PredictorData,
    *,
    seed: int,
    epochs: int,
    batch_size: int = 256,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    patience: int = 0,
    device: str | None = None,
    progress: Callable[[int, float, float], None] | None = None,
) -> Checkpoint:
    """Train ``spec`` with AdamW on the MSE of ``z'`` and keep the epoch of lowest validation MSE.

    ``epochs`` is the budget; with ``patience > 0`` training stops early once the validation MSE
    has not improved for ``patience`` epochs (so the selected epoch is a true minimum of the
    run, not the budget's last epoch).

    Each epoch visits the training rows once in a seeded random order, in minibatches of
    ``batch_size`` (the last one may be smaller). ``train_mse[e]`` is the epoch's mean
    minibatch loss weighted by batch size; ``validation_mse[e]`` the MSE of the weights at the
    end of the epoch (eval mode, float64 accumulation). The earliest epoch with the lowest
    validation MSE is selected. ``progress(epoch, train_mse, validation_mse)`` is called after
    each epoch (1-based). ``device`` defaults to CUDA when available.
    """
    init_seed, shuffle_seed = _seeds(seed)
    _check_budget(epochs, batch_size, patience, lr, weight_decay)
    train.check("train", spec)
    validation.check("validation", spec)
    dev = torch.device(device if device is not None else default_device())

    with torch.random.fork_rng(devices=[]):  # initialise on the CPU from a local seed
        torch.manual_seed(init_seed)
        module = build_predictor(spec)
    module.to(dev)
    optimizer = torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay)
    shuffle = torch.Generator(device="cpu").manual_seed(shuffle_seed)
    train_t, validation_t = _tensors(train, dev), _tensors(validation, dev)
    n = len(train)

    train_history: list[float] = []
    validation_history: list[float] = []
    best: dict[str, torch.Tensor] | None = None
    best_epoch = 0
    with deterministic(dev):
        for epoch in range(1, epochs + 1):
            order = torch.randperm(n, generator=shuffle).to(dev)
            train_history.append(_train_epoch(module, optimizer, train_t, order, batch_size))
            module.eval()
            with torch.inference_mode():
                validation_history.append(_mse(module, validation_t, 4096))
            if best is None or validation_history[-1] < validation_history[best_epoch - 1]:
                best_epoch = epoch
                best = {k: v.detach().to("cpu", copy=True) for k, v in module.state_dict().items()}
            if progress is not None:
                progress(epoch, train_history[-1], validation_history[-1])
            if patience and epoch - best_epoch >= patience:
                break

    assert best is not None
    training = {"epochs": epochs, "batch_size": batch_size, "lr": lr, "weight_decay": weight_decay,
                "patience": patience, "epochs_run": len(validation_history),
                "optimizer": "AdamW", "loss": "mse", "device": str(dev), "train_rows": n,
                "validation_rows": len(validation), "torch": str(torch.__version__),
                "threads": torch.get_num_threads()}
    return Checkpoint(spec, seed, best_epoch, tuple(train_history), tuple(validation_history), best, training)


def _plain(name: str, value: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON round trip: only plain values travel in a checkpoint's metadata."""
    try:
        return cast(dict[str, Any], json.loads(json.dumps(dict(value), allow_nan=False)))
    except (TypeError, ValueError) as err:
        raise ArgumentError(f"{name}: must hold only JSON values ({err})") from None


def save_checkpoint(checkpoint: Checkpoint, path: str | os.PathLike[str]) -> str:
    """Write ``checkpoint`` atomically as a safetensors file — the weights as tensors, everything
    else as JSON in its metadata — and return the SHA-256 hex of the bytes written. The same
    checkpoint always gives the same bytes; reading it back executes nothing."""
    from safetensors.torch import save

    record = {
        "format": CHECKPOINT_FORMAT,
        "spec": checkpoint.spec.to_dict(),
        "seed": int(checkpoint.seed),
        "selected_epoch": int(checkpoint.selected_epoch),
        "train_mse": [float(x) for x in checkpoint.train_mse],
        "validation_mse": [float(x) for x in checkpoint.validation_mse],
        "training": _plain("training", checkpoint.training),
    }
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in checkpoint.state_dict.items()}
    data = save(tensors, metadata={"wmaudit": json.dumps(record, sort_keys=True)})
    write_bytes_atomically(path, data)
    return hashlib.sha256(data).hexdigest()


def _read_safetensors(path: Path, data: bytes) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The JSON record in a safetensors file's metadata, and its tensors."""
    from safetensors.torch import load

    if len(data) < 8:
        raise ArgumentError("too short")
    size = int.from_bytes(data[:8], "little")
    if size > len(data) - 8 or size > 1 << 24:
        raise ArgumentError("header size out of range")
    header = json.loads(data[8:8 + size])
    record = json.loads(header.get("__metadata__", {}).get("wmaudit", "null"))
    return record, load(data)


def load_checkpoint(path: str | os.PathLike[str], expected_sha256: str | None = None,
                    plugins: tuple[str, ...] = ()) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; refuse (``ValueError`` naming the
    file) a hash other than ``expected_sha256``, a torch-pickle checkpoint of an older wmaudit,
    anything that is not such a checkpoint, or one whose architecture is a ``module:object``
    not listed in ``plugins`` (reading a checkpoint imports no module the caller did not name)."""
    path = Path(path)
    if path.suffix in (".pt", ".pth"):
        raise ArgumentError(f"{path}: a torch-pickle checkpoint from an older wmaudit; predictor checkpoints are "
                         "safetensors files now and pickles are never opened — develop the run again")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ArgumentError(f"{path}: cannot read checkpoint ({err.strerror or err})") from None
    if expected_sha256 is not None:
        actual = hashlib.sha256(data).hexdigest()
        if actual != expected_sha256.strip().lower():
            raise ArgumentError(f"{path}: sha256 {actual} does not match the expected {expected_sha256}")
    try:
        raw, state = _read_safetensors(path, data)
    except Exception as err:  # corrupt headers, truncated files
        raise ArgumentError(f"{path}: not a wmaudit predictor checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(raw, dict) or raw.get("format") != CHECKPOINT_FORMAT:
        raise ArgumentError(f"{path}: not a wmaudit predictor checkpoint (format is not {CHECKPOINT_FORMAT!r})")
    try:
        spec = PredictorSpec.from_dict(raw["spec"])
        seed, selected = raw["seed"], raw["selected_epoch"]
        train_mse = tuple(float(x) for x in raw["train_mse"])
        validation_mse = tuple(float(x) for x in raw["validation_mse"])
        training = dict(raw.get("training", {}))
    except (KeyError, TypeError, ValueError) as err:
        raise ArgumentError(f"{path}: malformed predictor checkpoint ({err})") from None
    if ":" in spec.architecture and spec.architecture not in plugins:
        raise ArgumentError(f"{path}: its architecture {spec.architecture!r} is a user module the caller did not name; "
                         "not importing it")
    if not isinstance(seed, int) or not isinstance(selected, int) or not 1 <= selected <= len(validation_mse):
        raise ArgumentError(f"{path}: malformed predictor checkpoint (seed/selected_epoch)")
    with torch.device("meta"):
        expected = build_predictor(spec).state_dict()
    if set(state) != set(expected):
        missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
        raise ArgumentError(f"{path}: state dict does not match its spec (missing {missing}, unexpected {extra})")
    for key, tensor in state.items():
        if tensor.shape != expected[key].shape or tensor.dtype != torch.float32:
            raise ArgumentError(f"{path}: state dict entry {key!r} does not match its spec")
    return Checkpoint(spec, seed, selected, train_mse, validation_mse, state, training)


class FrozenPredictor:
    """A checkpoint's predictor, frozen: eval mode, ``requires_grad_(False)``, inference only."""

    def __init__(self, checkpoint: Checkpoint, device: str | torch.device | None = None) -> None:
        self.checkpoint = checkpoint
        self.spec = checkpoint.spec
        self.device = torch.device(device if device is not None else default_device())
        with torch.device("meta"):
            module = build_predictor(self.spec)
        module = module.to_empty(device=self.device)
        module.load_state_dict(checkpoint.state_dict, strict=True)
        module.eval()
        module.requires_grad_(False)
        self.module = module

    @classmethod
    def load(cls, path: str | os.PathLike[str], expected_sha256: str | None = None,
             device: str | torch.device | None = None, plugins: tuple[str, ...] = ()) -> FrozenPredictor:
        return cls(load_checkpoint(path, expected_sha256, plugins), device)

    def _context(self, context: Any, rows: int) -> NDArray[np.float32] | None:
        if self.spec.context_dim == 0:
            if context is not None:
                raise ArgumentError("context: this predictor has context_dim 0; pass no context")
            return None
        if context is None:
            raise ArgumentError(f"context: this predictor has context_dim {self.spec.context_dim}; a context is required")
        return _float32_matrix("context", context, rows=rows, cols=self.spec.context_dim)

    def predict(self, z: Any, a: Any, context: Any = None, batch_size: int = 4096) -> NDArray[np.float32]:
        """Predicted future latents for rows ``(z[i], a[i][, context[i]])``, shape ``(n, latent_dim)``."""
        z_arr = _float32_matrix("z", z, cols=self.spec.latent_dim)
        a_arr = _float32_matrix("a", a, rows=z_arr.shape[0], cols=self.spec.action_dim)
        c_arr = self._context(context, z_arr.shape[0])
        _positive_int("batch_size", batch_size)
        out = np.empty_like(z_arr)
        with torch.inference_mode():
            for start in range(0, z_arr.shape[0], batch_size):
                end = start + batch_size
                zt = _tensor(z_arr[start:end], self.device)
                at = _tensor(a_arr[start:end], self.device)
                ct = None if c_arr is None else _tensor(c_arr[start:end], self.device)
                out[start:end] = self.module(zt, at, ct).cpu().numpy()
        return out

    def forward_fn(self, z: torch.Tensor, a_candidates: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """One query: ``z`` (latent_dim,), ``a_candidates`` (k, action_dim) and optional
        ``context`` (context_dim,), already on :attr:`device`; returns the (k, latent_dim)
        predictions on the device (asynchronously on CUDA). No checks, for latency measurement."""
        k = a_candidates.shape[0]
        with torch.inference_mode():
            ctx = None if context is None else context.expand(k, -1)
            return cast(torch.Tensor, self.module(z.expand(k, -1), a_candidates, ctx))

    def latency_call(self, z: Any, a_candidates: Any, context: Any = None) -> Callable[[int], None]:
        """A ``call(query_index)`` for :func:`wmaudit.latency.measure`: ``z`` (Q, latent_dim),
        ``a_candidates`` (Q, k, action_dim), ``context`` (Q, context_dim) or ``None`` are
        staged on the device once; each call runs :meth:`forward_fn` on one query and waits
        for the device to finish."""
        z_arr = _float32_matrix("z", z, cols=self.spec.latent_dim)
        a_arr = np.asarray(a_candidates)
        if a_arr.ndim != 3 or a_arr.shape[0] != z_arr.shape[0] or a_arr.shape[2] != self.spec.action_dim:
            raise ArgumentError(f"a_candidates: expected shape ({z_arr.shape[0]}, k, {self.spec.action_dim}), got {a_arr.shape}")
        _float32_matrix("a_candidates", a_arr.reshape(-1, a_arr.shape[2]))
        c_arr = self._context(context, z_arr.shape[0])
        zt = _tensor(z_arr, self.device)
        at = _tensor(np.ascontiguousarray(a_arr, dtype=np.float32), self.device)
        ct = None if c_arr is None else _tensor(c_arr, self.device)
        sync = torch.cuda.synchronize if self.device.type == "cuda" else None
        forward = self.forward_fn

        def call(query: int) -> None:
            forward(zt[query], at[query], None if ct is None else ct[query])
            if sync is not None:
                sync(self.device)

        return call
