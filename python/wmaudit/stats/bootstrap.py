"""Bootstrap schemes of the protocol: state-clustered, bank-stratified and crossed.

Each call is computed by the Rust core and equals, bit for bit, the NumPy script of the same
name in :mod:`wmaudit.stats.reference`. Results are shaped like ``scipy.stats.bootstrap``'s
(``confidence_interval``, ``bootstrap_distribution``, ``standard_error``) on top of the
protocol's fields (``point``, ``low``/``high``, the one-sided ``upper`` bound).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wmaudit import _core
from wmaudit.errors import ArgumentError, ArgumentTypeError
from wmaudit.stats._inputs import (
    Seed,
    SeedSpec,
    as_bank_list,
    as_count,
    as_float64,
    as_interval,
    as_level,
    as_seed_spec,
)

if TYPE_CHECKING:
    import polars as pl

DEFAULT_INTERVAL = (0.025, 0.975)
CLUSTERED, STRATIFIED, CROSSED = "state-clustered", "bank-stratified", "crossed-seed-state"
#: Every scheme's name, as results, releases and protocols spell it (the core reports the same).
SCHEMES = (CLUSTERED, STRATIFIED, CROSSED)
#: Schemes a protocol may declare as primary; the crossed one is a sensitivity only.
PRIMARY_SCHEMES = (CLUSTERED, STRATIFIED)
#: The command line's short names.
SHORT_NAMES = {"clustered": CLUSTERED, "stratified": STRATIFIED, "crossed": CROSSED}

BankArrays = Sequence[ArrayLike] | Mapping[Any, ArrayLike] | NDArray[Any]


class ConfidenceInterval(NamedTuple):
    """``(low, high)``, as ``scipy.stats.bootstrap``'s ``ConfidenceInterval``."""

    low: float
    high: float


@dataclass(frozen=True)
class BootstrapResult:
    """Point estimate, percentile interval and one-sided upper bound of a bootstrap.

    ``low``/``high`` (also ``confidence_interval``) are ``np.quantile(bootstrap_distribution,
    interval)``; ``upper`` is ``np.quantile(bootstrap_distribution, 1 - alpha / family_size)``.
    ``bootstrap_distribution`` holds the replicates (kept unless ``keep_replicates=False``) and
    ``standard_error`` is their ``np.std(..., ddof=1)`` as SciPy reports it (NaN for one
    replicate, None when they were dropped).

    ``seed`` and ``spawn_key`` replay the stream: ``np.random.SeedSequence(seed,
    spawn_key=spawn_key)`` (see :attr:`seed_sequence`); ``rng_algorithm`` names the generator
    (``"numpy-pcg64"``).
    """

    point: float
    low: float
    high: float
    upper: float
    reps: int
    seed: int
    scheme: str
    rng_algorithm: str
    interval: tuple[float, float] = DEFAULT_INTERVAL
    alpha: float = 0.05
    family_size: int = 1
    spawn_key: tuple[int, ...] = ()
    bootstrap_distribution: NDArray[np.float64] | None = field(default=None, compare=False, repr=False)
    upper_level: float = field(init=False)
    confidence_interval: ConfidenceInterval = field(init=False)
    standard_error: float | None = field(init=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "upper_level", 1 - self.alpha / self.family_size)
        object.__setattr__(self, "confidence_interval", ConfidenceInterval(self.low, self.high))
        distribution = self.bootstrap_distribution
        object.__setattr__(self, "standard_error", None if distribution is None else _standard_error(distribution))

    @property
    def seed_sequence(self) -> np.random.SeedSequence:
        """``SeedSequence(seed, spawn_key=spawn_key)``: ``default_rng`` of it is the stream the
        replicates were drawn from."""
        return np.random.SeedSequence(self.seed, spawn_key=self.spawn_key)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (replicates left out); ``"spawn_key"`` appears only when there is one."""
        out: dict[str, Any] = {
            "scheme": self.scheme,
            "point": self.point,
            "low": self.low,
            "high": self.high,
            "upper": self.upper,
            "reps": self.reps,
            "seed": self.seed,
            "rng_algorithm": self.rng_algorithm,
            "interval": list(self.interval),
            "alpha": self.alpha,
            "family_size": self.family_size,
            "upper_level": self.upper_level,
            "standard_error": _finite_or_none(self.standard_error),
        }
        if self.spawn_key:
            out["spawn_key"] = list(self.spawn_key)
        return out


def _standard_error(distribution: NDArray[np.float64]) -> float:
    if distribution.size < 2:
        return float("nan")
    return float(np.std(distribution, ddof=1))


def _finite_or_none(value: float | None) -> float | None:
    return value if value is not None and np.isfinite(value) else None


def _levels(interval: Any, alpha: Any, family_size: Any) -> tuple[tuple[float, float], float, int]:
    return as_interval(interval), as_level("alpha", alpha), as_count("family_size", family_size)


def _result(raw: dict[str, Any], spec: SeedSpec, interval: tuple[float, float], alpha: float,
            family_size: int) -> BootstrapResult:
    raw = dict(raw)
    distribution = raw.pop("replicates")
    raw["rng_algorithm"] = raw.pop("rng")  # the core's name for it
    raw["seed"] = spec.seed
    return BootstrapResult(**raw, interval=interval, alpha=alpha, family_size=family_size, spawn_key=spec.spawn_key,
                           bootstrap_distribution=distribution)


def _core_seed(spec: SeedSpec) -> int:
    """The integer the core records (the Python layer records the real seed); with a pool the core
    ignores it for the stream."""
    return spec.seed if spec.pool is None else 0


def _bank_scheme(
    scheme: str, banks: Any, reps: Any, seed: Any, interval: Any, alpha: Any, family_size: Any,
    keep_replicates: bool,
) -> BootstrapResult:
    levels = _levels(interval, alpha, family_size)
    spec = as_seed_spec("seed", seed)
    count = as_count("reps", reps)  # before any array is converted or copied
    raw = _core.bootstrap_banks(
        scheme, as_bank_list("banks", banks), count, _core_seed(spec), *levels, bool(keep_replicates), spec.pool,
    )
    return _result(raw, spec, *levels)


def bootstrap_clustered(
    effects: ArrayLike,
    *,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = True,
) -> BootstrapResult:
    """State-clustered bootstrap of the mean state effect.

    ``effects`` is ``(n_states,)`` state effects or ``(n_seeds, n_states, n_tasks)`` paired
    differences ``D[r, i, t]``, reduced to states by ``mean(axis=2).mean(axis=0)``. ``seed`` is an
    integer in ``[0, 2**128)`` or a ``numpy.random.SeedSequence`` (the stream is exactly
    ``default_rng(seed)``'s). ``keep_replicates=False`` drops the bootstrap distribution.
    """
    levels = _levels(interval, alpha, family_size)
    spec = as_seed_spec("seed", seed)
    count = as_count("reps", reps)  # before the effects are converted or copied
    raw = _core.bootstrap_clustered(
        as_float64("effects", effects), count, _core_seed(spec), *levels, bool(keep_replicates), spec.pool,
    )
    return _result(raw, spec, *levels)


def bootstrap_clustered_shared(
    effects: Sequence[ArrayLike],
    *,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_sizes: Sequence[int],
    keep_replicates: bool = False,
) -> list[BootstrapResult]:
    """:func:`bootstrap_clustered` of each of ``effects`` (arrays over the same states) with one
    seed, each at its own family size: the resample indices depend only on the seed and the
    state count, so the core draws them once for all. Each result equals that array's own
    :func:`bootstrap_clustered` bit for bit."""
    if len(family_sizes) != len(effects):
        raise ArgumentError(f"family_sizes: {len(family_sizes)} for {len(effects)} effect arrays")
    levels = [_levels(interval, alpha, m) for m in family_sizes]
    spec = as_seed_spec("seed", seed)
    count = as_count("reps", reps)
    arrays = [as_float64(f"effects[{j}]", e) for j, e in enumerate(effects)]
    raws = _core.bootstrap_clustered_many(arrays, count, _core_seed(spec), levels[0][0], levels[0][1],
                                          [m for _, _, m in levels], bool(keep_replicates), spec.pool)
    return [_result(raw, spec, *level) for raw, level in zip(raws, levels)]


def bootstrap_stratified(
    banks: BankArrays,
    *,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = True,
) -> BootstrapResult:
    """Bank-stratified bootstrap: states resampled within each bank, equal bank weights.

    Each bank is 1-D state effects or a 3-D ``(n_seeds, n_states, n_tasks)`` array; ``banks`` is a
    list, a tuple, a dict (taken in insertion order) or one array with a leading bank axis.
    """
    return _bank_scheme("stratified", banks, reps, seed, interval, alpha, family_size, keep_replicates)


def bootstrap_crossed(
    banks: BankArrays,
    *,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = True,
) -> BootstrapResult:
    """Crossed seed × state bootstrap (Owen's pigeonhole scheme).

    Each bank is ``(n_seeds, n_states)`` or ``(n_seeds, n_states, n_tasks)`` (tasks averaged
    first); all banks share the seed count. Per replicate one resampled seed vector is shared by
    all banks, and within a bank one state-index vector is shared by the sampled seeds. ``banks``
    is a list, a tuple, a dict (insertion order) or one array with a leading bank axis.
    """
    return _bank_scheme("crossed", banks, reps, seed, interval, alpha, family_size, keep_replicates)


def scheme_name(scheme: str) -> str:
    """The full name of ``scheme``, given in full or by its short name (``clustered``, ...)."""
    if scheme in SCHEMES:
        return scheme
    if isinstance(scheme, str) and scheme in SHORT_NAMES:
        return SHORT_NAMES[scheme]
    raise ArgumentError(f"scheme: {scheme!r} is not one of {', '.join(SCHEMES)} (or {', '.join(SHORT_NAMES)})")


def bootstrap(
    scheme: str,
    banks: BankArrays,
    *,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = True,
) -> BootstrapResult:
    """The bootstrap named ``scheme`` (one of :data:`SCHEMES`, or a short name) over ``banks``:
    the one dispatch that inference, releases, ``verify`` and the command line share. The
    state-clustered scheme takes exactly one bank."""
    scheme = scheme_name(scheme)
    arrays = as_bank_list("banks", banks)
    if scheme == CLUSTERED:
        if len(arrays) != 1:
            raise ArgumentError(f"scheme: {CLUSTERED} takes one bank, got {len(arrays)}")
        return bootstrap_clustered(arrays[0], reps=reps, seed=seed, interval=interval, alpha=alpha,
                                   family_size=family_size, keep_replicates=keep_replicates)
    return _bank_scheme(_BANK_SCHEMES[scheme], arrays, reps, seed, interval, alpha, family_size, keep_replicates)


#: The core's name of each scheme over several banks (``_core.bootstrap_banks``).
_BANK_SCHEMES = {STRATIFIED: "stratified", CROSSED: "crossed"}


# -- long-format frames ------------------------------------------------------------------------


def _as_polars(df: Any) -> pl.DataFrame:
    import polars as pl

    if isinstance(df, pl.LazyFrame):
        return df.collect()
    if isinstance(df, pl.DataFrame):
        return df
    if type(df).__module__.split(".")[0] == "pandas":
        try:
            return pl.from_pandas(df)
        except ImportError:  # string columns need pyarrow there; go through NumPy column by column
            return pl.DataFrame([pl.Series(str(c), df[c].to_numpy()) for c in df.columns])
    raise ArgumentTypeError(f"df: must be a polars or pandas DataFrame, got {type(df).__name__}")


def frame_banks(
    df: Any, value: str = "diff", *, bank: str = "bank", checkpoint: str = "checkpoint", state: str = "state",
    task: str = "task", same_checkpoints: bool = False,
) -> dict[Any, NDArray[np.float64]]:
    """The per-bank ``(checkpoints, states, tasks)`` arrays of a long-format frame (one row per
    bank × checkpoint × state × task, any row order): banks in order of first appearance,
    checkpoints, states and tasks sorted within each bank. Refuses missing columns, nulls,
    non-numeric or non-finite values, duplicated rows and incomplete designs, naming the column.
    With ``same_checkpoints`` every bank must have the same checkpoint labels."""
    import polars as pl

    frame = _as_polars(df)
    keys = [bank, checkpoint, state, task]
    for column in (value, *keys):
        if column not in frame.columns:
            raise ArgumentError(f"{column}: no such column (columns: {', '.join(frame.columns)})")
    if len(set(keys + [value])) != 5:
        raise ArgumentError(f"value, bank, checkpoint, state and task must name five different columns, got {[value, *keys]}")
    for column in (value, *keys):
        nulls = frame[column].null_count()
        if nulls:
            raise ArgumentError(f"{column}: {nulls} null value(s)")
    values = frame[value]
    if not (values.dtype.is_integer() or values.dtype.is_float()):
        raise ArgumentTypeError(f"{value}: expected a real numeric column, got dtype {values.dtype}")
    floats = values.cast(pl.Float64).to_numpy()
    bad = np.flatnonzero(~np.isfinite(floats))
    if bad.size:
        raise ArgumentError(f"{value}: contains a non-finite value ({floats[bad[0]]}) at row {bad[0]}")
    frame = frame.select(*keys, pl.col(value).cast(pl.Float64))
    counts = frame.group_by(keys, maintain_order=True).len(name="__rows").filter(pl.col("__rows") > 1)
    if counts.height:
        row = counts.row(0, named=True)
        where = ", ".join(f"{k}={row[k]!r}" for k in keys)
        raise ArgumentError(f"{', '.join(keys)}: duplicated design: {row['__rows']} rows for {where}")
    out: dict[Any, NDArray[np.float64]] = {}
    first: tuple[Any, list[Any]] | None = None
    for name in frame[bank].unique(maintain_order=True).to_list():
        rows = frame.filter(pl.col(bank) == name)
        levels = [rows[c].unique().sort().to_list() for c in (checkpoint, state, task)]
        if same_checkpoints:
            if first is None:
                first = (name, levels[0])
            elif levels[0] != first[1]:
                raise ArgumentError(f"{checkpoint}: {bank} {name!r} has checkpoints {levels[0]} but {bank} {first[0]!r} has "
                                 f"{first[1]} (the crossed scheme pairs checkpoints across banks)")
        shape = tuple(len(level) for level in levels)
        if rows.height != shape[0] * shape[1] * shape[2]:
            raise ArgumentError(_missing(rows, name, bank, (checkpoint, state, task), levels))
        ordered = rows.sort([checkpoint, state, task])
        out[name] = np.ascontiguousarray(ordered[value].to_numpy().reshape(shape), dtype=np.float64)
    if not out:
        raise ArgumentError(f"{bank}: the frame has no rows")
    return out


def _missing(rows: pl.DataFrame, name: Any, bank: str, columns: tuple[str, str, str], levels: list[list[Any]]) -> str:
    """The message for an incomplete bank: its first missing combination, led by the column whose
    value is absent where the columns before it are present."""
    present = set(rows.select(columns).iter_rows())
    c, s, t = next(k for k in itertools.product(*levels) if k not in present)
    checkpoint, state, task = columns
    if not any(k[0] == c for k in present):
        column = checkpoint
    elif not any(k[:2] == (c, s) for k in present):
        column = state
    else:
        column = task
    expected = " × ".join(str(len(level)) for level in levels)
    return (f"{column}: incomplete design in {bank} {name!r}: no row for {checkpoint}={c!r}, {state}={s!r}, "
            f"{task}={t!r} ({rows.height} rows where {checkpoint} × {state} × {task} = {expected} are needed)")


def bootstrap_frame(
    df: Any,
    value: str = "diff",
    *,
    bank: str = "bank",
    checkpoint: str = "checkpoint",
    state: str = "state",
    task: str = "task",
    scheme: str,
    reps: int = 20_000,
    seed: Seed,
    interval: tuple[float, float] = DEFAULT_INTERVAL,
    alpha: float = 0.05,
    family_size: int = 1,
    keep_replicates: bool = True,
) -> BootstrapResult:
    """The bootstrap named ``scheme`` over a long-format polars (or pandas) DataFrame.

    ``df`` has one row per bank × checkpoint × state × task, in any order, with the paired
    difference in column ``value``. Each bank becomes a ``(checkpoints, states, tasks)`` array
    with checkpoints, states and tasks sorted; **banks are taken in order of first appearance**
    in the frame. The result equals, bit for bit, :func:`bootstrap` on those arrays (see
    :func:`frame_banks`). ``scheme`` is a full name (``state-clustered``, ``bank-stratified``,
    ``crossed-seed-state``) or a short one (``clustered``, ``stratified``, ``crossed``); the
    crossed scheme needs every bank to have the same checkpoints. Incomplete or duplicated
    designs raise ``ValueError`` naming the column.
    """
    full = scheme_name(scheme)
    banks = frame_banks(df, value, bank=bank, checkpoint=checkpoint, state=state, task=task,
                        same_checkpoints=full == CROSSED)
    return bootstrap(full, list(banks.values()), reps=reps, seed=seed, interval=interval, alpha=alpha,
                     family_size=family_size, keep_replicates=keep_replicates)
