"""Write a ``wmaudit-release/3`` directory: one Parquet rows table, ``manifest.json``, the
study's ``seal.json`` and ``protocol.toml`` when given, and ``SHA256SUMS``.

Every number the manifest records is computed here by the analysis ``verify`` recomputes it
with (:mod:`wmaudit.release.recompute`), under the work schedule of the draft manifest. The
directory is assembled in a staging directory beside the target and renamed into place, so a
reader never sees a half-written release.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import ArrayLike

from wmaudit._core import __version__
from wmaudit._files import sha256_file, staged_directory
from wmaudit._records import Record
from wmaudit.analysis.design import BONFERRONI
from wmaudit.analysis.design import ComparisonSpec as Compared
from wmaudit.analysis.engines import CORE
from wmaudit.analysis.gain import PROFILE_FIELDS, PROFILE_LEVELS, SWEEP_METRICS
from wmaudit.errors import AlreadyWritten, ArgumentError
from wmaudit.release import work
from wmaudit.release.manifest import (
    FORMAT,
    KEY_COLUMNS,
    Bank,
    BankRow,
    BreakEven,
    CheckpointRow,
    Comparison,
    CreatedBy,
    Design,
    Difference,
    FileEntry,
    Gain,
    GainShare,
    Gate,
    ImprovementRow,
    ProfileCurve,
    Manifest,
    ManifestError,
    MatchedCount,
    Policy,
    ProfileRow,
    Recorded,
    RecordedRows,
    Regrets,
    Sensitivity,
    SweepMetric,
    SweepSetting,
    GainSweep,
    SweepCurvePoint,
    load_manifest,
    validate_manifest,
)
from wmaudit.release.recompute import priced_columns, record, release_analysis
from wmaudit.stats import serialize_threshold

ROWS_FILE = "arrays/rows.parquet"
SEAL_FILE = "seal.json"
PROTOCOL_FILE = "protocol.toml"
SUMS_FILE = "SHA256SUMS"


@dataclass(frozen=True)
class PricedPolicy:
    """A policy priced from the release's own columns (the decision ledger,
    :func:`wmaudit.routing.policies.price_rows`): both capacities' regrets (``regrets`` of
    :func:`write_release`), the latencies of its default and escalated paths (``default_ms``,
    ``escalated_ms`` columns), and its ``rule``: ``medium``, ``full``, ``threshold`` (``score``
    and per-checkpoint ``threshold`` strings, ``thresholds_by_price`` for the re-selected
    sensitivity), ``matched`` (the expectation at ``rate_of``'s per-checkpoint escalation rate)
    or ``cheaper``. Its regret, latency and cost columns are written by the release."""

    name: str
    rule: str
    default_ms: str
    escalated_ms: str
    score: str | None = None
    #: One threshold string per checkpoint pair (or float32 values, serialized here).
    threshold: Sequence[str] | None = None
    thresholds_by_price: Mapping[float, Sequence[str]] = field(default_factory=dict)
    rate_of: str | None = None


@dataclass(frozen=True)
class ComparisonSpec(Compared):
    """A comparison to release, and what it records beside its point, interval and bound."""

    #: Also record per-checkpoint, per-bank and (with profiles) per-profile points and intervals.
    rows: bool = False
    #: Also record the frozen-threshold break-even price (both policies priced from columns).
    break_even: bool = False


@dataclass(frozen=True)
class GateSpec:
    name: str
    comparison: str
    kind: str
    bound: float = 0.0


@dataclass(frozen=True)
class SensitivitySpec:
    """A declared price to record every comparison's difference at: with the primary-price
    thresholds (``frozen``) or the policies' ``thresholds_by_price`` (``reselected``)."""

    price: float
    thresholds: str = "frozen"


@dataclass(frozen=True)
class MatchedCountSpec:
    """The matched-count random-routing benchmark of ``candidate`` with ``policy``'s paths."""

    candidate: str
    policy: str
    draws: int
    seed: int


@dataclass(frozen=True)
class SweepSpec:
    """A sweep of the candidate to release: its settings (label, one threshold per checkpoint
    pair), what chose them, and whether it has intervals."""

    grid: str
    settings: tuple[tuple[str, tuple[str, ...]], ...]
    intervals: bool
    quantiles: int | None = None


@dataclass(frozen=True)
class GainSpec:
    """What the candidate recovers, to release: its gap shares (Fixed Medium's and Fixed Full's paths
    from ``medium``, the bound ``clairvoyant``) under one resampling, and the probability of
    improvement of each of ``comparisons`` under its own."""

    candidate: str
    medium: str
    clairvoyant: str
    scheme: str
    seed: int
    reps: int
    interval: tuple[float, float] = (0.025, 0.975)
    comparisons: tuple[str, ...] = ()
    sweeps: tuple[SweepSpec, ...] = ()


def write_release(
    out_dir: str | os.PathLike[str],
    *,
    banks: Sequence[tuple[str, int]],
    checkpoints: Sequence[int],
    tasks: int,
    columns: Mapping[str, ArrayLike],
    policies: Sequence[PricedPolicy],
    comparisons: Sequence[ComparisonSpec],
    price: float,
    gates: Sequence[GateSpec] = (),
    study: Mapping[str, str] | None = None,
    profiles: Sequence[str] | None = None,
    regrets: tuple[str, str] = ("regret_medium", "regret_full"),
    sensitivity: Sequence[SensitivitySpec] = (),
    matched_count: MatchedCountSpec | None = None,
    seal: str | os.PathLike[str] | None = None,
    protocol: str | os.PathLike[str] | None = None,
    gain: GainSpec | None = None,
) -> Path:
    """Compute every recorded statistic from ``columns`` (one value per row, rows in the
    canonical order bank, checkpoint pair, state, task) and write the release; returns the
    manifest path. ``checkpoints`` are the checkpoint pairs' seeds (how rows and thresholds
    name them); ``price`` is the primary compute price; ``profiles`` names each task's weight
    profile; ``seal`` and ``protocol`` are copied in so that ``verify`` can check the release
    against its preregistration. ``out_dir`` must not exist yet."""
    out = Path(out_dir)
    if out.exists():
        raise AlreadyWritten(f"{out}: already exists; a release is written once")
    if profiles is not None and len(profiles) != tasks:
        raise ArgumentError(f"profiles: {len(profiles)} names for {tasks} tasks")
    rows = _rows_table(expected_keys(banks, len(checkpoints), tasks), columns)
    optional: dict[str, Any] = {}
    if sensitivity:
        optional["sensitivity"] = tuple(Sensitivity.of(price=s.price, thresholds=s.thresholds, costs={}, differences={})
                                        for s in sensitivity)
    if matched_count is not None:
        optional["matched_count"] = MatchedCount.of(candidate=matched_count.candidate, policy=matched_count.policy,
                                                    draws=matched_count.draws, seed=matched_count.seed, counts=(),
                                                    candidate_cost=0.0, random_mean=0.0, p_bench=1.0)
    if gain is not None:
        share = GainShare.of(point=None, low=None, high=None, numerator=0.0, denominator=0.0, replicates_defined=0)
        zeros = (0.0,) * len(PROFILE_LEVELS)
        optional["gain"] = Gain.of(
            candidate=gain.candidate, medium=gain.medium, clairvoyant=gain.clairvoyant, scheme=gain.scheme,
            seed=gain.seed, reps=gain.reps, interval=tuple(gain.interval), gap_recovered=share, full_gap_recovered=share,
            improvement=tuple(ImprovementRow.of(comparison=name, point=0.0, low=0.0, high=0.0, tie_rate=0.0)
                              for name in gain.comparisons),
            profiles=tuple(ProfileCurve.of(comparison=name, levels=PROFILE_LEVELS, x=zeros, cdf=zeros, low=zeros, high=zeros)
                           for name in gain.comparisons),
            sweeps=tuple(_sweep_draft(spec) for spec in gain.sweeps))
    draft = Manifest.of(
        format=FORMAT, created_by=CreatedBy.of(package="wmaudit", version=__version__), study=dict(study or {}),
        files=(), rows=ROWS_FILE, design=_design(banks, checkpoints, tasks, profiles),
        policies=tuple(_policy_entry(p, len(checkpoints)) for p in policies),
        comparisons=tuple(_comparison_entry(c) for c in comparisons),
        gates=tuple(Gate.of(name=g.name, comparison=g.comparison, kind=g.kind, bound=g.bound, verdict="pass")
                    for g in gates),
        price=price, regrets=Regrets.of(medium=regrets[0], full=regrets[1]), **optional)
    return _write_directory(out, rows, draft, {c.name: (c.rows, c.break_even) for c in comparisons}, seal, protocol)


def _sweep_draft(spec: SweepSpec) -> GainSweep:
    none = SweepMetric.of(point=None, low=None, high=None)
    return GainSweep.of(grid=spec.grid, intervals=spec.intervals,
                        settings=tuple(SweepSetting.of(label=label, thresholds=tuple(texts)) for label, texts in spec.settings),
                        weak_cost=0.0, strong_cost=0.0, apgr=none, random_apgr=None, cpt50=none, cpt80=none, aiq=none,
                        replicates_defined=None, **({} if spec.quantiles is None else {"quantiles": spec.quantiles}))


def _sweeps_within_budget(draft: Manifest) -> Manifest:
    """The draft with its sweeps' intervals left out, then its sweeps, while verify's budget would
    refuse it: a release records what its verifier can recompute."""
    manifest = _checked(draft)
    if manifest.gain is None or not manifest.gain.sweeps or _within_budget(manifest):
        return draft
    gain = draft.gain
    assert gain is not None
    points_only = draft.replace(gain=gain.replace(sweeps=tuple(s.replace(intervals=False) for s in gain.sweeps)))
    return points_only if _within_budget(_checked(points_only)) else draft.replace(gain=gain.replace(sweeps=()))


def _within_budget(m: Manifest) -> bool:
    return work.work_units(m) <= work.MAX_WORK_UNITS and work.memory_bytes(m) <= work.MAX_MEMORY_BYTES


def expected_keys(banks: Sequence[tuple[str, int]], checkpoints: int, tasks: int) -> pl.DataFrame:
    """The canonical row order: bank (in order), checkpoint pair, state, task."""
    frames = []
    for name, states in banks:
        r, i, t = np.meshgrid(np.arange(checkpoints), np.arange(states), np.arange(tasks), indexing="ij")
        frames.append(pl.DataFrame({"bank": [name] * r.size, "checkpoint": r.ravel(), "state": i.ravel(), "task": t.ravel()}))
    return pl.concat(frames).with_columns(pl.col("checkpoint", "state", "task").cast(pl.Int64))


def _rows_table(keys: pl.DataFrame, columns: Mapping[str, ArrayLike]) -> pl.DataFrame:
    rows = keys
    for name, values in columns.items():
        if name in KEY_COLUMNS:
            raise ArgumentError(f"columns: {name!r} is a key column")
        array = np.asarray(values)
        if array.shape != (rows.height,):
            raise ArgumentError(f"columns[{name!r}]: needs one value per row ({rows.height}), got shape {array.shape}")
        rows = rows.with_columns(pl.Series(name, array))
    return rows


def _design(banks: Sequence[tuple[str, int]], seeds: Sequence[int], tasks: int, profiles: Sequence[str] | None) -> Design:
    return Design.of(checkpoints=len(seeds), tasks=tasks, banks=tuple(Bank.of(name=n, states=s) for n, s in banks),
                     **({} if profiles is None else {"profiles": tuple(profiles)}),
                     checkpoint_seeds=tuple(int(s) for s in seeds))


def _thresholds(name: str, value: Sequence[str], checkpoints: int) -> tuple[str, ...]:
    if isinstance(value, str):
        raise ArgumentError(f"policy {name}: give one threshold string per checkpoint pair, not one string")
    texts = tuple(t if isinstance(t, str) else serialize_threshold(t) for t in value)
    if len(texts) != checkpoints:
        raise ArgumentError(f"policy {name}: {len(texts)} thresholds for {checkpoints} checkpoints")
    return texts


def _policy_entry(p: PricedPolicy, checkpoints: int) -> Policy:
    """The manifest entry, with placeholders for what the recomputation fills in."""
    entry: dict[str, Any] = {"name": p.name, "rule": p.rule, "regret": f"{p.name}.regret", "latency": f"{p.name}.latency",
                             "cost": f"{p.name}.cost", "default_ms": p.default_ms, "escalated_ms": p.escalated_ms}
    if p.rule == "threshold":
        if p.score is None or p.threshold is None:
            raise ArgumentError(f"policy {p.name}: a threshold policy needs its score column and thresholds")
        entry |= {"score": p.score, "threshold": _thresholds(p.name, p.threshold, checkpoints), "mask_sha256": "0" * 64,
                  "escalations": 0}
        if p.thresholds_by_price:
            entry["thresholds_by_price"] = {float(k): _thresholds(p.name, v, checkpoints)
                                            for k, v in sorted(p.thresholds_by_price.items())}
    if p.rule == "matched":
        entry["rate_of"] = p.rate_of
    return Policy.of(**entry)


def _comparison_entry(c: ComparisonSpec) -> Comparison:
    """The manifest entry; a Bonferroni comparison leaves ``correction`` out (as releases before
    the stepdown did), a stepdown member records its hypothesis bound where it has one."""
    stepdown: dict[str, Any] = {}
    if c.correction != BONFERRONI:
        stepdown["correction"] = c.correction
        if c.hypothesis_bound is not None:
            stepdown["hypothesis_bound"] = c.hypothesis_bound
    return Comparison.of(name=c.name, candidate=c.candidate, reference=c.reference, scheme=c.scheme, seed=c.seed,
                         reps=c.reps, interval=tuple(c.interval), alpha=c.alpha, family_size=c.family_size,
                         rng="numpy-pcg64", recorded=Recorded.of(point=0.0, low=0.0, high=0.0, upper=0.0), **stepdown)


_ROW_RECORDS: dict[str, type[Record]] = {"per_checkpoint": CheckpointRow, "per_bank": BankRow, "per_profile": ProfileRow}


def _rows(rows: Mapping[str, Sequence[Mapping[str, Any]]]) -> RecordedRows:
    return RecordedRows.of(**{kind: tuple(_ROW_RECORDS[kind].of(**row) for row in entries) for kind, entries in rows.items()})


def _placeholders(draft: Manifest, extras: dict[str, tuple[bool, bool]]) -> Manifest:
    """The draft with every recorded field at its final shape, zeros for numbers: the rows,
    break-even prices, sensitivity costs and differences the release will record. The work
    schedule of the draft (:func:`wmaudit.release.work.schedule`) is then exactly what fills them
    in, and what ``verify`` reruns."""
    m = _checked(draft)
    zero = {"point": 0.0, "low": 0.0, "high": 0.0}
    comparisons = []
    for c in draft.comparisons:
        rows, break_even = extras[c.name]
        changes: dict[str, Any] = {}
        if rows:
            kinds = ["per_checkpoint", "per_bank"] + (["per_profile"] if m.profiles is not None else [])
            changes["rows"] = _rows({kind: [{kind.removeprefix("per_"): label, **zero} for label in work.row_labels(m, kind)]
                                     for kind in kinds})
        if break_even:
            changes["break_even"] = BreakEven.of(regret_difference=0.0, latency_difference_ms=0.0, status="", price=None,
                                                 root=None, low=None, high=None, replicates_slower=0,
                                                 replicates_crossing=0, reps=0, seed=0, scheme="")
        comparisons.append(c.replace(**changes))
    policies, compared = work.priced(m), work.sensitivity_comparisons(m)
    points = tuple(pt.replace(costs=dict.fromkeys(policies, 0.0), differences={name: Difference.of(**zero) for name in compared})
                   for pt in draft.sensitivity)
    return draft.replace(comparisons=tuple(comparisons), **({"sensitivity": points} if points else {}))


def _checked(draft: Manifest) -> Manifest:
    """The draft read back as a release's manifest is (what we write must pass our own reader)."""
    try:
        return validate_manifest(json.loads(json.dumps(draft.to_dict())))
    except ManifestError as err:
        raise ArgumentError(f"release: {err}") from None


def _write_directory(out: Path, rows: pl.DataFrame, draft: Manifest, extras: dict[str, tuple[bool, bool]],
                     seal: Any, protocol: Any) -> Path:
    """Assemble the release in a staging directory: copy the preregistration in, let the
    recomputation add the priced columns and fill in every recorded number, write the rows,
    check the manifest against the schema, write ``SHA256SUMS`` and rename the directory into
    place."""
    with staged_directory(out) as staging:
        listed = [ROWS_FILE]
        for key, source, name in (("seal", seal, SEAL_FILE), ("protocol", protocol, PROTOCOL_FILE)):
            if source is not None:
                shutil.copyfile(source, staging / name)
                draft = draft.replace(**{key: name})
                listed.append(name)
        draft = draft.replace(files=tuple(FileEntry.of(path=p, bytes=0, sha256="0" * 64) for p in listed))
        draft = _sweeps_within_budget(_placeholders(draft, extras))
        manifest = _checked(draft)
        plan = work.check_budget(manifest)
        added = priced_columns(manifest, release_analysis(manifest, rows, CORE, plan))
        rows = rows.with_columns(*(pl.Series(name, values) for name, values in added.items()))
        recorded = record(manifest, release_analysis(manifest, rows, CORE, plan))
        (staging / "arrays").mkdir()
        rows.write_parquet(staging / ROWS_FILE)
        draft = draft.replace(files=tuple(FileEntry.of(path=p, bytes=(staging / p).stat().st_size,
                                                       sha256=sha256_file(staging / p)) for p in listed))
        (staging / "manifest.json").write_text(json.dumps(_fill(draft, recorded).to_dict(), indent=2) + "\n")
        load_manifest(staging / "manifest.json")  # what we write must pass our own reader
        sums = [f"{sha256_file(staging / p)}  {p}" for p in [*listed, "manifest.json"]]
        (staging / SUMS_FILE).write_text("\n".join(sums) + "\n")
    return out / "manifest.json"


def _fill(draft: Manifest, recorded: Mapping[str, Any]) -> Manifest:
    """The draft manifest with every recomputed number written in."""
    policies = tuple(p.replace(**recorded["policies"].get(p.name, {})) for p in draft.policies)
    comparisons = []
    for c in draft.comparisons:
        values = recorded["comparisons"][c.name]
        changes: dict[str, Any] = {"scheme": values["scheme"], "recorded": Recorded.of(**values["recorded"])}
        if "rows" in values:
            changes["rows"] = _rows(values["rows"])
        if "break_even" in values:
            changes["break_even"] = BreakEven.of(**values["break_even"])
        comparisons.append(c.replace(**changes))
    gates = tuple(g.replace(verdict=recorded["gates"][g.name]) for g in draft.gates)
    points = tuple(pt.replace(costs=values["costs"], differences={name: Difference.of(**d) for name, d in
                                                                  values["differences"].items()})
                   for pt, values in zip(draft.sensitivity, recorded["sensitivity"]))
    changes = {"policies": policies, "comparisons": tuple(comparisons), "gates": gates}
    if points:
        changes["sensitivity"] = points
    if draft.matched_count is not None:
        values = recorded["matched_count"]
        changes["matched_count"] = draft.matched_count.replace(**{**values, "counts": tuple(values["counts"])})
    if draft.gain is not None:
        values = recorded["gain"]
        changes["gain"] = draft.gain.replace(
            gap_recovered=GainShare.of(**values["gap_recovered"]), full_gap_recovered=GainShare.of(**values["full_gap_recovered"]),
            improvement=tuple(ImprovementRow.of(**row) for row in values["improvement"]),
            profiles=tuple(ProfileCurve.of(comparison=row["comparison"], **{k: tuple(row[k]) for k in PROFILE_FIELDS})
                           for row in values["profiles"]),
            sweeps=tuple(_sweep_filled(sweep, got) for sweep, got in zip(draft.gain.sweeps, values["sweeps"])))
    return draft.replace(**changes)


def _sweep_filled(draft: GainSweep, got: Mapping[str, Any]) -> GainSweep:
    return draft.replace(
        points=tuple(SweepCurvePoint.of(**p) for p in got["points"]), weak_cost=got["weak_cost"],
        strong_cost=got["strong_cost"], random_apgr=got["random_apgr"], replicates_defined=got["replicates_defined"],
        **{key: SweepMetric.of(**got[key]) for key in SWEEP_METRICS})


__all__ = ["ComparisonSpec", "GainSpec", "SweepSpec", "GateSpec", "ManifestError", "MatchedCountSpec", "PricedPolicy", "SensitivitySpec",
           "expected_keys", "write_release"]
