"""Loading a user's frozen model (:mod:`wmaudit.models.frozen`) from the run's copy of its
weights file, for the develop and audit stages alike (a module of its own, so that neither
stage imports the other to load one)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from wmaudit.adapters import Adapter
from wmaudit.protocol import Protocol


def frozen_spec(protocol: Protocol, adapter: Adapter, capacity: str, seed: int) -> Any:
    """What a frozen capacity's loader is told for checkpoint ``seed``."""
    from wmaudit.models.frozen import FrozenSpec

    model = protocol.frozen(capacity)
    return FrozenSpec(capacity=capacity, checkpoint=seed, observation=model.observation,  # type: ignore[arg-type]
                      consequence_fields=tuple(adapter.consequence_fields))


def load_frozen(protocol: Protocol, adapter: Adapter, capacity: str, index: int, weights_root: Path,
                sha256: str | None = None) -> tuple[Any, str, Path, str]:
    """The ``index``-th checkpoint's frozen model of ``capacity``, loaded from its weights file
    under ``weights_root`` (refused unless its bytes hash to ``sha256`` when given); returns the
    model, its weights file's declared path, the file and the SHA-256 of the bytes it was built from."""
    import hashlib

    from wmaudit.models.frozen import load_frozen_model, parse_weights, read_weights_bytes, weights_path

    model, seed = protocol.frozen(capacity), protocol.checkpoint_seeds[index]
    rel = model.weights_for(index)
    path = weights_path(weights_root, rel, f"models.{capacity}.weights")
    data = read_weights_bytes(path, sha256)  # read once: what is hashed is what is loaded
    loaded = load_frozen_model(model.loader, parse_weights(path, data), frozen_spec(protocol, adapter, capacity, seed))
    return loaded, rel, path, hashlib.sha256(data).hexdigest()


__all__ = ["frozen_spec", "load_frozen"]
