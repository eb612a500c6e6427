"""A researcher's frozen, already-trained predictor, audited as it is.

A protocol names one per capacity instead of an architecture for wmaudit to train::

    [models]
    medium = { frozen = "pkg.mod:load_medium", weights = "medium.safetensors", observation = "state" }

wmaudit reads the weights file itself, as data (:func:`read_weights`): ``.safetensors``
(safetensors' NumPy API), ``.npz`` (``np.load(allow_pickle=False)``) or ``.pt``/``.pth``
(``torch.load(weights_only=True)``, tensors converted to NumPy). Nothing is ever unpickled. It
calls the protocol's loader, a :class:`FrozenLoader`, with those arrays and a
:class:`FrozenSpec`, and audits the :class:`FrozenModel` the loader returns through
:class:`LoadedFrozenModel`, which checks every output against the adapter's consequence space.
What runs inside ``predict`` is the user's (NumPy, torch, JAX); wmaudit trains nothing.

A run copies each weights file into its directory (checked by :func:`weights_path`: relative,
inside the protocol file's directory, no symbolic link, a regular file), records its SHA-256 in
``develop.json``, seals the copy and reloads it in the audit only from bytes that hash to both
(``read_weights(path, sha256)``). The contract for users is ``docs/bring-your-own.md``.
"""

from __future__ import annotations

import hashlib
import io
import os
import stat
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from wmaudit import plugins
from wmaudit._files import open_regular_file
from wmaudit.errors import WmauditError

__all__ = [
    "OBSERVATIONS",
    "WEIGHTS_SUFFIXES",
    "FrozenLoader",
    "FrozenModel",
    "FrozenModelError",
    "FrozenSpec",
    "LoadedFrozenModel",
    "check_consequences",
    "load_frozen_model",
    "parse_weights",
    "read_weights",
    "read_weights_bytes",
    "weights_path",
]

Observation = Literal["state", "frames"]
#: What a frozen model may observe of a base state: the simulator state features the bank
#: records (``(N, S)`` float64), or the rendered frame (``(N, H, W, 3)`` uint8).
OBSERVATIONS: tuple[str, ...] = ("state", "frames")
#: The weights formats wmaudit reads as data.
WEIGHTS_SUFFIXES: tuple[str, ...] = (".safetensors", ".npz", ".pt", ".pth")
#: States per ``predict`` call when a whole bank is predicted.
BATCH_STATES = 256


class FrozenModelError(WmauditError, ValueError):
    """A frozen model that cannot be audited: its weights file, its loader or what it predicted.
    The message names the capacity and checkpoint, the loader and what to fix."""


@dataclass(frozen=True)
class FrozenSpec:
    """What a loader is told about the model it builds."""

    #: ``"medium"`` or ``"full"``.
    capacity: str
    #: The checkpoint pair's label (a ``[models] checkpoint_seeds`` entry).
    checkpoint: int
    #: What ``predict`` receives as observations: ``"state"`` or ``"frames"``.
    observation: Observation
    #: The adapter's consequence fields (``adapter.consequence_fields``): the last axis of what
    #: ``predict`` returns, in this order.
    consequence_fields: tuple[str, ...]


class FrozenModel(Protocol):
    """What a loader returns: a batched predictor on NumPy arrays.

    Optional attributes, recorded in ``develop.json`` and the report only when present (wmaudit
    does not guess them): ``parameters`` (an int, the model's parameter count) and
    ``macs_per_candidate`` (an int, multiply-accumulates of one candidate's prediction).
    """

    def predict(self, observations: NDArray[Any], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """The predicted consequence of every candidate of every state.

        ``observations``: ``(N, S)`` float64 state features, or ``(N, H, W, 3)`` uint8 frames
        (the spec's ``observation``); ``actions``: ``(N, C, T, A)`` float64, each state's ``C``
        candidate action sequences of ``T`` steps. Both are read-only. Returns ``(N, C, K)`` float64, finite, in
        the adapter's consequence space: what ``adapter.encode(outcomes, base)`` gives for the
        true outcomes and ``adapter.decode`` turns back into outcome fields.
        """
        ...


class FrozenLoader(Protocol):
    """The protocol's ``frozen = "pkg.mod:loader"``: builds the model from its weights.

    ``weights`` holds the weights file's arrays by name (a ``.pt`` state dict's nested
    dictionaries flattened with ``"."``); the loader may keep or convert them (to torch tensors,
    JAX arrays). It is called once per checkpoint in development and again in the sealed audit
    (from the same bytes, re-hashed), so it must build the same model from the same arrays.
    """

    def __call__(self, weights: dict[str, NDArray[Any]], spec: FrozenSpec) -> FrozenModel: ...


def _one_line(err: BaseException) -> str:
    return " ".join(f"{type(err).__name__}: {err}".split())


def weights_path(root: Path, declared: str, field: str) -> Path:
    """``root / declared`` for a weights file a protocol declares (``field`` is what errors
    name, e.g. ``models.medium.weights``): a relative path that stays inside ``root``, through
    no symbolic link, to a regular file; else a :class:`FrozenModelError` of one line."""
    pure = PurePosixPath(declared)
    if pure.is_absolute() or ".." in pure.parts or not pure.parts or "\\" in declared:
        raise FrozenModelError(f"{field}: {declared!r} must be a relative path below the protocol file's directory "
                               "(no absolute path, no '..')")
    path = root
    for part in pure.parts:
        path = path / part
        try:
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            raise FrozenModelError(f"{field}: {path} does not exist (weights paths are relative to the protocol file's "
                                   "directory)") from None
        except OSError as err:
            raise FrozenModelError(f"{field}: {path} cannot be read ({err.strerror})") from None
        if stat.S_ISLNK(mode):
            raise FrozenModelError(f"{field}: {path} is a symbolic link; name the weights file itself")
    if not stat.S_ISREG(mode):
        raise FrozenModelError(f"{field}: {path} is not a regular file")
    return path


def read_weights_bytes(path: Path, sha256: str | None = None) -> bytes:
    """The bytes of the weights file ``path`` (a regular file, read once); with ``sha256``, refused
    with a :class:`FrozenModelError` naming the file unless they hash to it."""
    try:
        with open_regular_file(path) as handle:
            data = handle.read()
    except FileNotFoundError:
        raise FrozenModelError(f"weights file {path} does not exist (paths are relative to the protocol file's "
                               "directory)") from None
    except OSError as err:
        raise FrozenModelError(f"weights file {path} cannot be read ({err.strerror or err})") from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise FrozenModelError(f"weights file {path} changed since it was recorded (sha256 {sha256[:12]}… expected); "
                               "restore it or start a new run directory")
    return data


def read_weights(path: Path, sha256: str | None = None) -> dict[str, NDArray[Any]]:
    """The arrays of a weights file, read as data, by name: ``.safetensors``, ``.npz``
    (``allow_pickle=False``) or ``.pt``/``.pth`` (``torch.load(weights_only=True)``, nested
    dictionaries flattened with ``"."``). With ``sha256`` the bytes read must hash to it. A
    :class:`FrozenModelError` of one line for a missing file, an unknown format, or anything that
    is a pickle."""
    _check_suffix(path)
    return parse_weights(path, read_weights_bytes(path, sha256))


def _check_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in WEIGHTS_SUFFIXES:
        raise FrozenModelError(f"weights file {path} is not one of {', '.join(WEIGHTS_SUFFIXES)}; weights are read as "
                               "data, never unpickled")
    return suffix


def parse_weights(path: Path, data: bytes) -> dict[str, NDArray[Any]]:
    """The arrays of the weights file ``path`` whose bytes are ``data`` (already read and, where
    it matters, hashed), by the file's suffix; see :func:`read_weights`."""
    suffix = _check_suffix(path)
    if suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.numpy import load

        try:
            return dict(load(data))
        except (SafetensorError, OSError, ValueError) as err:
            raise FrozenModelError(f"weights file {path} is not a safetensors file ({_one_line(err)[:200]})") from None
    if suffix == ".npz":
        return _read_npz(path, data)
    return _read_torch(path, data)


_PICKLE_FIX = ("wmaudit reads weights as data only: save NumPy arrays with np.savez or safetensors.numpy.save_file, "
               "or torch tensors with torch.save(state_dict) or safetensors.torch.save_file")


def _read_npz(path: Path, data: bytes) -> dict[str, NDArray[Any]]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise FrozenModelError(f"weights file {path} holds one array, not named arrays; save them with np.savez")
            return {name: archive[name] for name in archive.files}
    except ValueError as err:
        if "pickle" in str(err):
            raise FrozenModelError(f"weights file {path} is a pickle or holds pickled objects; {_PICKLE_FIX}") from None
        raise FrozenModelError(f"weights file {path} is not an .npz archive ({_one_line(err)[:200]})") from None
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise FrozenModelError(f"weights file {path} is not an .npz archive ({_one_line(err)[:200]})") from None
    except AttributeError:  # np.load returned a single array (an .npy file named .npz)
        raise FrozenModelError(f"weights file {path} holds one array, not named arrays; save them with np.savez") from None


def _read_torch(path: Path, data: bytes) -> dict[str, NDArray[Any]]:
    import pickle

    try:
        import torch
    except ImportError:
        raise FrozenModelError(f"weights file {path} is a torch file and torch is not installed; install torch or save "
                               "the weights with safetensors.numpy.save_file") from None
    try:
        loaded = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, AttributeError, TypeError, ValueError, EOFError) as err:
        raise FrozenModelError(f"weights file {path} is a pickle that torch.load(weights_only=True) refuses "
                               f"({_one_line(err)[:200]}); {_PICKLE_FIX}") from None
    if not isinstance(loaded, Mapping):
        raise FrozenModelError(f"weights file {path} holds a {type(loaded).__name__}, not a dictionary of tensors")
    out: dict[str, NDArray[Any]] = {}
    _flatten(path, loaded, "", out, torch)
    return out


def _flatten(path: Path, tree: Mapping[Any, Any], prefix: str, out: dict[str, NDArray[Any]], torch: Any) -> None:
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            _flatten(path, value, f"{name}.", out, torch)
        elif isinstance(value, torch.Tensor):
            if value.dtype == torch.bfloat16:
                raise FrozenModelError(f"weights file {path}: {name!r} is bfloat16, which NumPy cannot hold; save it as "
                                       "float32")
            out[name] = value.detach().cpu().numpy()
        elif isinstance(value, (bool, int, float)):
            out[name] = np.asarray(value)
        else:
            raise FrozenModelError(f"weights file {path}: {name!r} is a {type(value).__name__}, not a tensor or a number")


def check_consequences(label: str, loader: str, out: Any, shape: tuple[int, int, int],
                       fields: tuple[str, ...]) -> NDArray[np.float64]:
    """``out`` if it is what ``predict`` must return for ``shape`` (states, candidates, fields),
    else a :class:`FrozenModelError` naming ``label`` and ``loader`` and what to fix."""
    need = f"the adapter's consequence space needs {shape} (states, candidates, fields {', '.join(fields)})"
    if not isinstance(out, np.ndarray):
        raise FrozenModelError(f"{label}: {loader} returned a {type(out).__name__}, not a NumPy array; {need}, float64")
    if out.shape != shape:
        raise FrozenModelError(f"{label}: {loader} returned consequences of shape {out.shape}; {need}")
    if out.dtype != np.float64:
        raise FrozenModelError(f"{label}: {loader} returned consequences of dtype {out.dtype}; the adapter's consequence "
                               "space is float64 (return .astype(np.float64))")
    bad = np.argwhere(~np.isfinite(out))
    if bad.size:
        i, c, k = (int(v) for v in bad[0])
        raise FrozenModelError(f"{label}: {loader} returned {len(bad)} non-finite consequence(s), the first {float(out[i, c, k])} "
                               f"at state {i}, candidate {c}, field {fields[k]!r}; every consequence must be finite")
    return out


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True)
class LoadedFrozenModel:
    """A loader's model as wmaudit audits it: every ``predict`` output checked."""

    #: ``"medium checkpoint 2026"``: what errors name.
    label: str
    loader: str
    spec: FrozenSpec
    model: FrozenModel
    #: What the model reports of itself (``None``: not reported, not recorded).
    parameters: int | None
    macs_per_candidate: int | None

    def predict(self, observations: NDArray[Any], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Checked consequences ``(N, C, K)`` of ``observations`` and ``actions`` ``(N, C, T, A)``,
        ``BATCH_STATES`` states per call of the user's ``predict``."""
        n, c = actions.shape[:2]
        parts = [self._call(_read_only(observations[start:start + BATCH_STATES]), _read_only(actions[start:start + BATCH_STATES]))
                 for start in range(0, n, BATCH_STATES)]
        return np.concatenate(parts, axis=0) if parts else np.zeros((0, c, len(self.spec.consequence_fields)))

    def _call(self, observations: NDArray[Any], actions: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            out = self.model.predict(observations, actions)
        except Exception as err:  # the user's code: one line naming it, not a traceback
            raise FrozenModelError(f"{self.label}: {self.loader}: predict raised {_one_line(err)}") from None
        shape = (actions.shape[0], actions.shape[1], len(self.spec.consequence_fields))
        return check_consequences(self.label, self.loader, out, shape, self.spec.consequence_fields)


def _reported(label: str, loader: str, model: Any, name: str) -> int | None:
    value = getattr(model, name, None)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise FrozenModelError(f"{label}: {loader} returned a model whose {name} is {value!r}, not a non-negative integer")
    return int(value)


def load_frozen_model(loader: str, weights: dict[str, NDArray[Any]], spec: FrozenSpec) -> LoadedFrozenModel:
    """``loader(weights, spec)``, checked: it must return an object with a ``predict`` method."""
    label = f"{spec.capacity} checkpoint {spec.checkpoint}"
    build = plugins.resolve(loader, f"models.{spec.capacity}.frozen")
    if not callable(build):
        raise FrozenModelError(f"{label}: {loader} is a {type(build).__name__}, not a callable loader(weights, spec)")
    try:
        model = build(weights, spec)
    except FrozenModelError:
        raise
    except Exception as err:  # the user's code (its own WmauditError too: the line must name the capacity)
        raise FrozenModelError(f"{label}: {loader} raised {_one_line(err)} while loading") from None
    if not callable(getattr(model, "predict", None)):
        raise FrozenModelError(f"{label}: {loader} returned a {type(model).__name__} with no predict(observations, actions) "
                               "method")
    return LoadedFrozenModel(label, loader, spec, model, _reported(label, loader, model, "parameters"),
                             _reported(label, loader, model, "macs_per_candidate"))
