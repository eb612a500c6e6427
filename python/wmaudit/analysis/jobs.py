"""The units of work an analysis runs, each identified so that it runs once.

A :data:`Job` is a policy priced over every row at one price (:class:`Pricing`), one bootstrap
of a comparison's differences (:class:`Bootstrap`: all rows, or one checkpoint pair, bank or
task profile), the stepdown of a Romano–Wolf family (:class:`Stepdown`), a break-even price (:class:`BreakEven`), the matched-count benchmark
(:class:`MatchedCount`) or one of the gain statistics (:class:`GainShares`, :class:`Improvement`,
:class:`StateProfile`, :class:`Sweep`). ``verify`` schedules the jobs a release implies before reading it
(:mod:`wmaudit.release.work`) and runs no others.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from wmaudit.stats.bootstrap import CLUSTERED

FROZEN, RESELECTED = "frozen", "reselected"
#: The part of a comparison's differences a bootstrap resamples: all of them, or one checkpoint
#: pair or bank (by position) or task profile (by name).
Part = tuple[str] | tuple[str, int] | tuple[str, str]
ALL: tuple[str] = ("all",)
#: Each kind of robustness row, and the part of the differences one row selects.
ROW_KINDS = {"per_checkpoint": "checkpoint", "per_bank": "bank", "per_profile": "profile"}


@dataclass(frozen=True)
class Pricing:
    """One policy priced over every row at ``price`` (None: the primary price), with the primary
    price's thresholds (``frozen``) or those selected at ``price`` (``reselected``)."""

    policy: str
    price: float | None
    thresholds: str


@dataclass(frozen=True)
class Bootstrap:
    """One bootstrap of a comparison's differences at ``price`` under ``scheme``."""

    comparison: str
    scheme: str
    part: Part
    price: float | None
    thresholds: str
    family_size: int


@dataclass(frozen=True)
class Stepdown:
    """The Romano–Wolf stepdown of a family (its ``members``, comparisons of one declared scheme)
    bootstrapped under ``scheme``: every member's replicates, then the steps."""

    scheme: str
    members: tuple[str, ...]


@dataclass(frozen=True)
class BreakEven:
    comparison: str


@dataclass(frozen=True)
class MatchedCount:
    candidate: str


@dataclass(frozen=True)
class GainShares:
    """The candidate's shares of the Medium-to-clairvoyant and Medium-to-Full gaps (three
    bootstraps of per-row cost differences under the comparisons' resampling)."""

    candidate: str
    medium: str
    clairvoyant: str


@dataclass(frozen=True)
class Improvement:
    """A comparison's paired probability of improvement (one bootstrap of one value per state)."""

    comparison: str


@dataclass(frozen=True)
class StateProfile:
    """A comparison's per-state effect profile: the empirical CDF at fixed quantiles of its
    per-state effects (at quantile ``levels``), each point one bootstrap of one value per state."""

    comparison: str
    levels: tuple[float, ...]


@dataclass(frozen=True)
class Sweep:
    """The candidate's thresholds swept on the audit rows: each of ``settings`` (a label and one
    threshold per checkpoint pair) replayed and priced, the curve summarized as RouteLLM and
    RouterBench do, with intervals when ``intervals`` (each setting's cost and escalation rate,
    and Fixed Medium's and Fixed Full's cost, bootstrapped under the gain's resampling)."""

    candidate: str
    medium: str
    grid: str
    settings: tuple[tuple[str, tuple[str, ...]], ...]
    intervals: bool


Job = Pricing | Bootstrap | Stepdown | BreakEven | MatchedCount | GainShares | Improvement | StateProfile | Sweep


def pricing(policy: str, price: float | None, thresholds: str, primary: float | None) -> Pricing:
    """The pricing job, the primary price written as None (re-selected thresholds at the primary
    price are the primary thresholds)."""
    if price is not None and price == primary:
        price = None
    return Pricing(policy, price, FROZEN if price is None else thresholds)


def row_part(kind: str, label: int | str, banks: Sequence[str], checkpoints: Sequence[int]) -> Part:
    """The part of the differences the ``kind`` row labelled ``label`` selects: a checkpoint pair
    or a bank by its position among ``checkpoints`` (their labels) or ``banks``, a profile by name."""
    if kind == "per_bank":
        return ("bank", list(banks).index(str(label)))
    if kind == "per_checkpoint":
        return ("checkpoint", list(checkpoints).index(int(label)))
    return ("profile", str(label))


def row_scheme(kind: str, scheme: str) -> str:
    """Per-bank rows resample states within their bank; the others use the comparison's scheme."""
    return CLUSTERED if kind == "per_bank" else scheme


def row_job(comparison: str, scheme: str, kind: str, label: int | str, banks: Sequence[str],
            checkpoints: Sequence[int]) -> Bootstrap:
    """The bootstrap behind one robustness row (unadjusted: family size 1, the primary price)."""
    return Bootstrap(comparison, row_scheme(kind, scheme), row_part(kind, label, banks, checkpoints), None, FROZEN, 1)


def sensitivity_job(comparison: str, scheme: str, family_size: int, at: Pricing) -> Bootstrap:
    """The bootstrap behind one sensitivity point's difference; at the primary price it is the
    comparison's own (only its point and interval are read)."""
    return Bootstrap(comparison, scheme, ALL, at.price, at.thresholds, family_size if at.price is None else 1)


__all__ = ["ALL", "FROZEN", "RESELECTED", "ROW_KINDS", "BreakEven", "Bootstrap", "GainShares", "Improvement", "Job",
           "MatchedCount", "Part", "Pricing", "StateProfile", "Stepdown",
           "Sweep", "pricing", "row_job", "row_part", "row_scheme", "sensitivity_job"]
