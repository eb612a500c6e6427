"""Argument checks shared by the public statistics API.

Everything the Rust core receives is converted here explicitly (never silently narrowed) or
refused with a message that names the argument. Sizes are checked before anything is allocated:
an array from its shape alone, before any conversion or copy (a zero-stride view may declare far
more elements than it stores), and replicate counts before the core sizes its output by them.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple, TypeAlias

import numpy as np
from numpy.typing import NDArray

from wmaudit.errors import ArgumentError, ArgumentTypeError, WmauditError

MAX_SEED = 2**128
#: The most elements one array argument may hold (2**28 float64 values are 2 GiB).
MAX_ELEMENTS = 2**28
#: The most bootstrap replicates (``reps``) or benchmark draws (``draws``) one call may ask for.
MAX_REPLICATES = 10**8
_COUNT_MAXIMA = {"reps": MAX_REPLICATES, "draws": MAX_REPLICATES}

#: What every seeded function takes: an integer in ``[0, 2**128)`` or a NumPy ``SeedSequence``.
Seed: TypeAlias = int | np.random.SeedSequence


class ArgumentTooLarge(WmauditError, ValueError):
    """An array or count beyond what one call may ask for; the message names the argument."""


class MaskedArrayRefused(WmauditError, TypeError):
    """A NumPy masked array, whose mask the statistics would silently drop."""


class SeedSpec(NamedTuple):
    """A checked seed: what a result records (``seed`` and ``spawn_key``, so that
    ``SeedSequence(seed, spawn_key=spawn_key)`` replays it) and what the core starts from
    (``pool``, the sequence's four mixed words; ``None`` for a plain integer seed, which the core
    mixes itself)."""

    seed: int
    spawn_key: tuple[int, ...]
    pool: tuple[int, int, int, int] | None


def _check_size(name: str, shape: Any) -> None:
    """Refuse a declared ``shape`` of more than :data:`MAX_ELEMENTS` elements, or as many entries
    along its first axis (split into one view per entry, an empty array can still cost memory).
    Anything that is not a shape is left for ``np.asarray`` to judge."""
    try:
        dims = [operator.index(d) for d in shape]
    except TypeError:
        return
    elements = math.prod(dims)
    if elements > MAX_ELEMENTS:
        raise ArgumentTooLarge(f"{name}: holds {elements} elements (shape {tuple(dims)}), more than the "
                               f"{MAX_ELEMENTS} (2**28) an array argument may hold")
    if dims and dims[0] > MAX_ELEMENTS:
        raise ArgumentTooLarge(f"{name}: has {dims[0]} entries along its first axis (shape {tuple(dims)}), more "
                               f"than the {MAX_ELEMENTS} (2**28) an array argument may have")


def as_array(name: str, values: Any) -> NDArray[Any]:
    """``values`` as an ndarray (an ndarray itself, not a copy), refused first if it is a masked
    array or declares too many elements."""
    if isinstance(values, np.ma.MaskedArray):
        raise MaskedArrayRefused(f"{name}: is a numpy masked array, whose mask would be ignored; pass its data "
                                 "explicitly: .filled(value) to replace the masked entries, or .compressed() to keep "
                                 "only the unmasked ones")
    _check_size(name, getattr(values, "shape", None))  # an array-like's own shape, before np.asarray converts it
    array = np.asarray(values)
    _check_size(name, array.shape)
    return array


def as_float64(name: str, values: Any) -> NDArray[np.float64]:
    """Real-valued input as a C-contiguous float64 array (ints and float32 widen exactly)."""
    array = as_array(name, values)
    if array.dtype == np.bool_ or array.dtype.kind not in "fiu":
        raise ArgumentTypeError(f"{name}: expected a real numeric array, got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=np.float64)


def as_float32_scores(name: str, values: Any) -> NDArray[np.float32]:
    """Router scores must already be float32: rounding them here would change decisions."""
    array = as_array(name, values)
    if array.dtype != np.float32:
        raise ArgumentTypeError(
            f"{name}: must be float32 (got {array.dtype}); round with np.float32(...) first "
            "if that is what the study did"
        )
    if array.ndim != 1:
        raise ArgumentError(f"{name}: must be 1-D (one score per row), got shape {array.shape}")
    return np.ascontiguousarray(array)


def as_mask(name: str, values: Any) -> NDArray[np.bool_]:
    array = as_array(name, values)
    if array.dtype != np.bool_:
        raise ArgumentTypeError(f"{name}: must be a boolean array, got dtype {array.dtype}")
    return np.ascontiguousarray(array)


def as_seed(name: str, seed: Any) -> int:
    if isinstance(seed, bool):
        raise ArgumentTypeError(f"{name}: must be an integer, got bool")
    try:
        value = operator.index(seed)
    except TypeError:
        raise ArgumentTypeError(f"{name}: must be an integer, got {type(seed).__name__}") from None
    if not 0 <= value < MAX_SEED:
        raise ArgumentError(f"{name}: must lie in [0, 2**128), got {value}")
    return value


def as_seed_spec(name: str, seed: Any) -> SeedSpec:
    """An integer seed or a NumPy ``SeedSequence`` (integer entropy, any spawn key). A
    ``Generator``, ``BitGenerator`` or ``RandomState`` is refused: its state moves as it is used,
    so a result could not record what it was drawn from."""
    if isinstance(seed, np.random.SeedSequence):
        entropy = seed.entropy
        if isinstance(entropy, (bool, np.bool_)) or not isinstance(entropy, (int, np.integer)):
            raise ArgumentTypeError(
                f"{name}: a SeedSequence is recorded by its integer entropy and spawn key; this one has "
                f"{type(entropy).__name__} entropy ({entropy!r}); build it from one integer"
            )
        if seed.pool_size != 4:
            raise ArgumentError(f"{name}: only SeedSequences with the default pool_size 4 are supported, got {seed.pool_size}")
        words = tuple(int(w) for w in seed.pool)
        return SeedSpec(int(entropy), tuple(int(k) for k in seed.spawn_key), (words[0], words[1], words[2], words[3]))
    if isinstance(seed, (np.random.Generator, np.random.BitGenerator, np.random.RandomState)):
        raise ArgumentTypeError(
            f"{name}: got a {type(seed).__module__}.{type(seed).__name__}, whose state moves as it is used, so it "
            "cannot be recorded and replayed; pass an int or a numpy.random.SeedSequence (for a Generator made by "
            "default_rng(s), its rng.bit_generator.seed_seq, which restarts its stream)"
        )
    return SeedSpec(as_seed(name, seed), (), None)


def as_count(name: str, value: Any, minimum: int = 1, maximum: int | None = None) -> int:
    """An integer count of at least ``minimum`` and at most ``maximum`` (by default the maximum
    this argument name has, if any: ``reps`` and ``draws`` at most :data:`MAX_REPLICATES`)."""
    if isinstance(value, bool):
        raise ArgumentTypeError(f"{name}: must be an integer, got bool")
    try:
        count = operator.index(value)
    except TypeError:
        raise ArgumentTypeError(f"{name}: must be an integer, got {type(value).__name__}") from None
    if count < minimum:
        raise ArgumentError(f"{name}: must be at least {minimum}, got {count}")
    maximum = _COUNT_MAXIMA.get(name) if maximum is None else maximum
    if maximum is not None and count > maximum:
        raise ArgumentTooLarge(f"{name}: must be at most {maximum}, got {count}")
    return count


def as_level(name: str, value: Any) -> float:
    try:
        level = float(value)
    except (TypeError, ValueError):
        raise ArgumentTypeError(f"{name}: must be a number, got {type(value).__name__}") from None
    return level


def as_interval(interval: Any) -> tuple[float, float]:
    if isinstance(interval, (str, bytes)) or not isinstance(interval, Sequence) or len(interval) != 2:
        raise ArgumentError(f"interval: must be a pair (low, high) of quantile levels, got {interval!r}")
    return as_level("interval", interval[0]), as_level("interval", interval[1])


def per_bank(name: str, banks: Any, *, min_ndim: int = 2) -> list[Any]:
    """The entries of a per-bank argument, in order: a list or tuple, a dict (insertion order;
    the keys are not recorded) or one ndarray whose leading axis is the bank axis."""
    expected = (f"{name}: must be a sequence (list or tuple) or a dict of per-bank arrays, or one array with a "
                f"leading bank axis and at least {min_ndim} dimensions")
    if isinstance(banks, np.ndarray):
        banks = as_array(name, banks)  # before it is split into one view per bank
        if banks.ndim < min_ndim:
            raise ArgumentTypeError(f"{expected}; got one array of shape {banks.shape} (pass [array] for a single bank)")
        return [banks[i] for i in range(banks.shape[0])]
    if isinstance(banks, Mapping):
        return list(banks.values())
    if isinstance(banks, (str, bytes)) or not isinstance(banks, Sequence):
        raise ArgumentTypeError(f"{expected}; got {type(banks).__name__}")
    return list(banks)


def as_bank_list(name: str, banks: Any) -> list[NDArray[np.float64]]:
    return [as_float64(f"{name}[{i}]", bank) for i, bank in enumerate(per_bank(name, banks))]


def as_thresholds(name: str, thresholds: Any, rows: int) -> str | list[str]:
    """One serialized threshold string, or one per row."""
    if isinstance(thresholds, str):
        return thresholds
    if isinstance(thresholds, np.ndarray):
        thresholds = as_array(name, thresholds)  # before tolist() makes one string per entry
        if thresholds.ndim != 1:
            raise ArgumentError(f"{name}: must be one string or a 1-D sequence of strings, got shape {thresholds.shape}")
        thresholds = thresholds.tolist()
    if isinstance(thresholds, Sequence) and not isinstance(thresholds, bytes):
        texts = list(thresholds)
        for i, text in enumerate(texts):
            if not isinstance(text, str):
                raise ArgumentTypeError(
                    f"{name}[{i}]: thresholds are serialized strings (see serialize_threshold), "
                    f"got {type(text).__name__}"
                )
        if len(texts) != rows:
            raise ArgumentError(f"{name}: has {len(texts)} entries but there are {rows} scores")
        return texts
    raise ArgumentTypeError(
        f"{name}: thresholds are serialized strings (see serialize_threshold), "
        f"got {type(thresholds).__name__}"
    )
