"""The release manifest ``wmaudit-release/3``, defined once, as typed records
(:mod:`wmaudit._records`): they read and check an untrusted manifest, the writer builds the
manifest it writes from them, and they generate ``release/schema.json`` and the field tables of
``docs/release-format.md`` (``python -m wmaudit.release.manifest --schema --docs``).

A manifest is data, never code: it is read by handle with a size limit and parsed as strict JSON
(:mod:`wmaudit.release.untrusted`); its records refuse unknown keys, bound every list, object and
string, match names, digests, paths and thresholds in full and type-check every field before
anything uses it, and their ``check`` methods then check what spans fields (listed files, policy
links, one entry per checkpoint pair, unique names, the design's size). Anything else is a
:class:`ManifestError` naming the file and field. The work it asks of ``verify`` is counted by
:mod:`wmaudit.release.work` before any is done.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any

from wmaudit._records import (
    NO_NULL,
    NONEMPTY,
    Keys,
    MappingRecord,
    OneOf,
    Pattern,
    Range,
    Reading,
    Record,
    Size,
    Valid,
    When,
    json_schema,
    regenerate,
    render_tables,
    whole,
)
from wmaudit._schema import Node
from wmaudit.analysis.design import CORRECTIONS
from wmaudit.analysis.gain import SWEEP_GRIDS
from wmaudit.gates import GATE_KINDS
from wmaudit.release.files import ReleaseDirectory, ReleaseFile, check_relative
from wmaudit.release.untrusted import MAX_ENTRIES, NAME, SHA256, ManifestError, fail, parse_json
from wmaudit.routing.policies import RULES
from wmaudit.stats.bootstrap import SCHEMES
from wmaudit.stats.reference import THRESHOLD, parse_threshold

FORMAT = "wmaudit-release/3"
MAX_MANIFEST_BYTES = 4 * 2**20
MAX_FILES = 64
MAX_FILE_BYTES = 8 * 2**30
MAX_POLICIES = 64
MAX_COMPARISONS = 256
MAX_GATES = 1024
MAX_SENSITIVITY = 256
#: Settings one sweep may list (verify replays and prices each over every row).
MAX_SWEEP_SETTINGS = 1024
#: Characters of any string in a manifest, unless its field says fewer.
MAX_CHARS = 4096
#: Rows of the rows table (checkpoints × states × tasks): the largest shipped protocol's release,
#: V104E, has 2,916,000.
MAX_ROWS = 2**25
KEY_COLUMNS = ("bank", "checkpoint", "state", "task")
VERDICTS = ("pass", "fail")
SENSITIVITY_THRESHOLDS = ("frozen", "reselected")

#: ``python -m wmaudit.release.manifest --schema`` writes it; a test checks it is up to date.
SCHEMA_FILE = Path(__file__).with_name("schema.json")
#: The format's documentation in a source checkout (``--docs`` rewrites its field tables).
DOC_FILE = Path(__file__).resolve().parents[3] / "docs" / "release-format.md"

#: How every record of a manifest reads: hostile input.
UNTRUSTED = Reading(closed=True, entries=MAX_ENTRIES, chars=MAX_CHARS, floats=True)


def _relative(node: Node, text: str) -> None:
    check_relative(node.name, text)


def _value_column(node: Node, name: str) -> None:
    if name in KEY_COLUMNS:
        raise node.fail(f"{name!r} is a key column, not a value column")


def _format(node: Node, text: str) -> None:
    if text != FORMAT:
        raise node.fail(f"expected {FORMAT}, got {text[:40]!r}")


def _threshold(node: Node, text: str) -> None:
    try:
        parse_threshold(text)
    except ValueError:
        raise node.fail(f"{text!r} is not a threshold (a decimal number or inf, optionally signed; "
                        "docs/release-format.md gives the grammar)") from None


# A relative POSIX path: non-empty components, none of them "." or "..", without backslash or NUL.
_COMPONENT = r"(?![.][.]?(?:/|(?![\s\S])))[^/\\\x00]+"
_PATH = f"{_COMPONENT}(?:/{_COMPONENT})*"

Name = Annotated[str, Pattern(NAME.pattern, "name")]
Sha256 = Annotated[str, Pattern(SHA256.pattern, "SHA-256")]
Column = Annotated[str, Pattern(NAME.pattern), Valid(_value_column, {"not": {"enum": list(KEY_COLUMNS)}}, "column name")]
RelativePath = Annotated[str, Valid(_relative, {"minLength": 1, "pattern": whole(_PATH)}, "relative path")]
Threshold = Annotated[str, Size(64), Valid(_threshold, {"pattern": whole(THRESHOLD.pattern)}, "threshold string")]
Thresholds = Annotated[tuple[Threshold, ...], NONEMPTY, Size(1024)]
Seed = Annotated[int, Range(0, 2**128 - 1)]
Replicates = Annotated[int, Range(0, 10_000_000)]
PRICES = Keys(r"[0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?", "is not a price (a non-negative decimal number)")
ROUTER = When("rule", ("threshold",))
SEED = "the checkpoint pair's seed (one of `design.checkpoint_seeds`, in their order)"


class _Untrusted(Record):
    reading = UNTRUSTED


class _UntrustedObject(MappingRecord):
    reading = UNTRUSTED


@dataclass(frozen=True, kw_only=True)
class CreatedBy(_UntrustedObject):
    """What wrote the release."""

    package: Annotated[str | None, NO_NULL, Size(256), "`\"wmaudit\"`"] = None
    version: Annotated[str | None, NO_NULL, Size(256), "its version"] = None


@dataclass(frozen=True, kw_only=True)
class FileEntry(_Untrusted):
    """A file of the release, by path, size and hash."""

    path: Annotated[RelativePath, "a relative POSIX path inside the release directory: no absolute path, no `.` or "
                                  "`..` components, no backslash (and no symbolic link on the way, which verify "
                                  "checks)"]
    bytes: Annotated[int, Range(0, MAX_FILE_BYTES), "its size"]
    sha256: Annotated[Sha256, "SHA-256 of its bytes, lowercase hex"]


@dataclass(frozen=True, kw_only=True)
class Bank(_Untrusted):
    """One bank of physical states."""

    name: Annotated[Name, "bank name, as the rows' `bank` column holds it"]
    states: Annotated[int, Range(1, 2**31), "its physical states"]


@dataclass(frozen=True, kw_only=True)
class Design(_Untrusted):
    """The design the rows table follows: checkpoints × Σ states × tasks rows (at most 2²⁵). Bank names and
    checkpoint seeds are unique, and there is one profile per task and one seed per checkpoint pair (checked by
    verify)."""

    checkpoints: Annotated[int, Range(1, 1024), "checkpoint pairs `R`"]
    tasks: Annotated[int, Range(1, 100_000), "tasks `T` per state"]
    banks: Annotated[tuple[Bank, ...], NONEMPTY, Size(1024), "the banks `{name, states}`, in row order"]
    profiles: Annotated[tuple[Name, ...] | None, NO_NULL, Size(100_000),
                        "each task's weight profile, in task order (per-profile rows and gates need them)"] = None
    checkpoint_seeds: Annotated[tuple[Annotated[int, Range(0, 2**63)], ...], Size(1024),
                                "the seed of each checkpoint pair, in row order: rows, thresholds and the seal name "
                                "checkpoint pairs by seed"]

    def check(self, node: Node) -> None:
        if len({b.name for b in self.banks}) != len(self.banks):
            raise node["banks"].fail("names a bank twice")
        rows = self.checkpoints * sum(b.states for b in self.banks) * self.tasks
        if rows > MAX_ROWS:
            raise node.fail(f"needs a rows table of {rows} rows (checkpoints × states × tasks), more than the limit of "
                            f"{MAX_ROWS}")
        if self.profiles is not None and len(self.profiles) != self.tasks:
            raise node["profiles"].fail(f"lists {len(self.profiles)} profiles for {self.tasks} tasks")
        if len(self.checkpoint_seeds) != self.checkpoints:
            raise node["checkpoint_seeds"].fail(f"lists {len(self.checkpoint_seeds)} seeds for {self.checkpoints} "
                                                "checkpoints")
        if len(set(self.checkpoint_seeds)) != len(self.checkpoint_seeds):
            raise node["checkpoint_seeds"].fail("names a seed twice")


@dataclass(frozen=True, kw_only=True)
class Policy(_Untrusted):
    """A released policy, priced from the release's own columns: both capacities' regrets, its two paths' latencies
    and, by its rule, its mask (threshold: its float32 score column against one threshold string per checkpoint pair)
    or rate (matched: that of the threshold policy rate_of names). Its regret, latency and cost columns are its
    released pricing at the primary price."""

    name: Annotated[Name, "identifier, unique among the policies"]
    rule: Annotated[str, OneOf(RULES), f"how its mask is made: {', '.join(f'`{r}`' for r in RULES)} (below)"]
    regret: Annotated[Column, "the column of its regret per row"]
    latency: Annotated[Column, "the column of its latency per row, ms"]
    cost: Annotated[Column, "the column of its decision cost `regret + price · latency` per row"]
    default_ms: Annotated[Column, "the column of its default path's latency per row, ms (constant within a checkpoint "
                                  "pair)"]
    escalated_ms: Annotated[Column, "the column of its escalated (Full) path's latency per row, ms"]
    score: Annotated[Column | None, NO_NULL, ROUTER, "the float32 column of its router score"] = None
    threshold: Annotated[Thresholds | None, NO_NULL, ROUTER,
                         "one threshold string (at most 64 characters) per checkpoint pair, at the primary price"] = None
    mask_sha256: Annotated[Sha256 | None, NO_NULL, ROUTER,
                           "`sha256(mask.astype(np.uint8).tobytes())` over all rows in table order, at the primary "
                           "price"] = None
    escalations: Annotated[int | None, Range(0, 2**63), NO_NULL, ROUTER, "`mask.sum()`"] = None
    thresholds_by_price: Annotated[dict[float, Thresholds], PRICES, Size(64), When("rule", ("threshold",), False),
                                   "price (a non-negative decimal number, each price once) → the thresholds the study "
                                   "selected on validation at that declared price, one per checkpoint pair"] = field(
        default_factory=dict)
    rate_of: Annotated[Name | None, NO_NULL, When("rule", ("matched",)),
                       "the threshold policy whose per-checkpoint escalation rate it takes"] = None

    @property
    def thresholded(self) -> bool:
        return self.threshold is not None


@dataclass(frozen=True, kw_only=True)
class Recorded(_UntrustedObject):
    """A comparison's recorded statistics."""

    point: Annotated[float, "the mean difference"]
    low: Annotated[float, "`np.quantile(replicates, interval[0])`"]
    high: Annotated[float, "`np.quantile(replicates, interval[1])`"]
    upper: Annotated[float, "`np.quantile(replicates, 1 - alpha / family_size)`, the one-sided upper bound (under "
                            "`romano-wolf`, at the stepdown's level)"]


@dataclass(frozen=True, kw_only=True)
class CheckpointRow(_UntrustedObject):
    """A comparison within one checkpoint pair."""

    checkpoint: Annotated[int, Range(0, 2**63), SEED]
    point: Annotated[float, "mean over banks of `D_b[r].mean(axis=1).mean()`"]
    low: Annotated[float, "the unadjusted interval of the comparison's scheme on that checkpoint pair alone"]
    high: Annotated[float, "the unadjusted interval of the comparison's scheme on that checkpoint pair alone"]


@dataclass(frozen=True, kw_only=True)
class BankRow(_UntrustedObject):
    """A comparison within one bank."""

    bank: Annotated[Name, "bank name, in `design.banks` order"]
    point: Annotated[float, "`D_b.mean(axis=2).mean(axis=1).mean()`"]
    low: Annotated[float, "the state-clustered interval within the bank"]
    high: Annotated[float, "the state-clustered interval within the bank"]


@dataclass(frozen=True, kw_only=True)
class ProfileRow(_UntrustedObject):
    """A comparison over the tasks of one task profile."""

    profile: Annotated[Name, "profile name, in first-seen task order"]
    point: Annotated[float, "mean over banks of `D_b[:, :, profile].mean()`"]
    low: Annotated[float, "the comparison's scheme on the profile's tasks"]
    high: Annotated[float, "the comparison's scheme on the profile's tasks"]


@dataclass(frozen=True, kw_only=True)
class RecordedRows(_UntrustedObject):
    """Robustness rows of a comparison, with its seed, replicates and interval levels."""

    per_checkpoint: Annotated[tuple[CheckpointRow, ...], Size(100_000),
                              "`{checkpoint, point, low, high}` per checkpoint pair, in seed order"] = ()
    per_bank: Annotated[tuple[BankRow, ...], Size(100_000), "`{bank, point, low, high}` per bank, in order"] = ()
    per_profile: Annotated[tuple[ProfileRow, ...], Size(100_000),
                           "`{profile, point, low, high}` per task profile (the design needs `profiles`)"] = ()


@dataclass(frozen=True, kw_only=True)
class BreakEven(_UntrustedObject):
    """The break-even price of a comparison with its thresholds frozen at the primary price, `D(λ) = ΔR + λ·ΔL`."""

    regret_difference: Annotated[float, "`ΔR`, candidate minus reference mean regret"]
    latency_difference_ms: Annotated[float, "`ΔL`, candidate minus reference mean latency, ms"]
    status: Annotated[str, Size(128), "`crossing` when `ΔL > 0` and `ΔR < 0`; otherwise which condition fails"]
    price: Annotated[float | None, "`λ* = −ΔR/ΔL` on a crossing; null otherwise"]
    root: Annotated[float | None, "`−ΔR/ΔL` whenever `ΔL > 0`; null otherwise"]
    low: Annotated[float | None, "percentile interval of the replicate roots `−ΔR_b/ΔL_b`; null unless every "
                                 "replicate has `ΔL_b > 0`"]
    high: Annotated[float | None, "percentile interval of the replicate roots `−ΔR_b/ΔL_b`; null unless every "
                                  "replicate has `ΔL_b > 0`"]
    replicates_slower: Annotated[Replicates, "replicates with `ΔL_b > 0`"]
    replicates_crossing: Annotated[Replicates, "replicates that cross zero at a positive price"]
    reps: Annotated[Replicates, "bootstrap replicates (the comparison's)"]
    seed: Annotated[Seed, "bootstrap seed (the comparison's)"]
    scheme: Annotated[str, Size(64), "the comparison's scheme"]


@dataclass(frozen=True, kw_only=True)
class Comparison(_Untrusted):
    """A paired comparison of two released policies, `D = cost[candidate] − cost[reference]` per row. Its candidate and
    reference are listed policies and its name is unique among the comparisons (checked by verify)."""

    name: Annotated[Name, "identifier, unique among the comparisons"]
    candidate: Annotated[str, "a listed policy"]
    reference: Annotated[str, "a listed policy"]
    scheme: Annotated[str, OneOf(SCHEMES), f"resampling scheme: {', '.join(f'`{s}`' for s in SCHEMES)} (below)"]
    seed: Annotated[Seed, "bootstrap seed: `rng = np.random.default_rng(seed)`"]
    reps: Annotated[int, Range(1, 10_000_000), "bootstrap replicates"]
    interval: Annotated[tuple[Annotated[float, Range(0.0, 1.0)], Annotated[float, Range(0.0, 1.0)]],
                        "quantile levels `[low, high]` of the interval, `low ≤ high`"]
    alpha: Annotated[float, Range(0.0, 1.0, open=True), "the family's level"]
    family_size: Annotated[int, Range(1, 100_000), "size of the family its upper bound is corrected for"]
    rng: Annotated[Name, "the RNG identity, `numpy-pcg64`"]
    correction: Annotated[str, OneOf(CORRECTIONS),
                          "`bonferroni`: `upper` at `1 − alpha / family_size`; `romano-wolf`: `upper` from the "
                          "stepdown over the joint replicates of every `romano-wolf` comparison of the same scheme "
                          "(`family_size` of them, `wmaudit.stats.reference.romano_wolf_stepdown`)"] = "bonferroni"
    hypothesis_bound: Annotated[float | None, NO_NULL,
                                "under `romano-wolf`, the bound its hypothesis `theta >= bound` is tested against "
                                "(absent: never rejected, only bounded)"] = None
    recorded: Annotated[Recorded, "`{point, low, high, upper}` (below)"]
    rows: Annotated[RecordedRows, "robustness rows (below)"] = field(default_factory=RecordedRows.of)
    break_even: Annotated[BreakEven | None, "the frozen-threshold break-even price (below)"] = None

    def check(self, node: Node) -> None:
        if not self.interval[0] <= self.interval[1]:
            raise node["interval"].fail(f"must be quantile levels 0 <= low <= high <= 1, got {list(self.interval)}")


@dataclass(frozen=True, kw_only=True)
class Gate(_Untrusted):
    """A declared gate and its verdict; its comparison is a listed one (checked by verify)."""

    name: Annotated[Name, "identifier"]
    comparison: Annotated[str, "a listed comparison"]
    kind: Annotated[str, OneOf(GATE_KINDS), "one of the kinds below (`wmaudit.gates.GATE_KINDS`)"]
    bound: Annotated[float, "the bound the statistic is held below"]
    verdict: Annotated[str, OneOf(VERDICTS), "`pass` or `fail`"]


@dataclass(frozen=True, kw_only=True)
class Regrets(_UntrustedObject):
    """The columns of both capacities' decision regret per row."""

    medium: Annotated[Column, "Medium's"]
    full: Annotated[Column, "Full's"]


@dataclass(frozen=True, kw_only=True)
class Difference(_UntrustedObject):
    """A comparison's point and unadjusted interval (family size 1)."""

    point: Annotated[float, "the mean difference"]
    low: Annotated[float, "the unadjusted interval"]
    high: Annotated[float, "the unadjusted interval"]


@dataclass(frozen=True, kw_only=True)
class Sensitivity(_Untrusted):
    """Every priced policy and non-crossed comparison re-priced at another declared price; the keys of costs and
    differences are listed policies and comparisons (checked by verify)."""

    price: Annotated[float, Range(0.0), "the price λ, per ms"]
    thresholds: Annotated[str, OneOf(SENSITIVITY_THRESHOLDS),
                          "`frozen` (masks at the primary thresholds) or `reselected` (at `thresholds_by_price`)"]
    costs: Annotated[dict[str, float], "policy name → its mean cost at `price`"]
    differences: Annotated[dict[str, Difference], "comparison name → `{point, low, high}` at `price` (below)"]


@dataclass(frozen=True, kw_only=True)
class MatchedCount(_Untrusted):
    """The matched-count random-routing benchmark; candidate and policy are listed policies (checked by verify)."""

    candidate: Annotated[str, "the router whose escalation counts the draws match"]
    policy: Annotated[str, "the policy whose two paths' costs the draws price"]
    draws: Annotated[int, Range(1, 10_000_000), "random routings"]
    seed: Annotated[Seed, "`rng = np.random.default_rng(seed)`, one for every checkpoint and draw"]
    counts: Annotated[tuple[Annotated[int, Range(0, 2**40)], ...], Size(1024),
                      "the candidate's escalations per checkpoint pair"]
    candidate_cost: Annotated[float, "the candidate's mean cost"]
    random_mean: Annotated[float, "the mean draw cost"]
    p_bench: Annotated[float, "`(1 + #{draw cost ≤ candidate_cost}) / (draws + 1)`"]


@dataclass(frozen=True, kw_only=True)
class GainShare(_UntrustedObject):
    """A share of a cost gap the candidate recovers."""

    point: Annotated[float | None, "`numerator / denominator`; null when `denominator` ≤ 0"]
    low: Annotated[float | None, "`np.quantile(num_b / den_b, interval[0])` over the replicates; null unless every "
                                 "replicate's denominator is positive"]
    high: Annotated[float | None, "the same at `interval[1]`; null with `low`"]
    numerator: Annotated[float, "`cost_M − cost_cand`, the scheme's point of the per-row difference"]
    denominator: Annotated[float, "`cost_M − cost_clair` or `cost_M − cost_F`, the scheme's point"]
    replicates_defined: Annotated[Replicates, "replicates whose denominator is positive"]


@dataclass(frozen=True, kw_only=True)
class ImprovementRow(_UntrustedObject):
    """A primary comparison's paired probability of improvement."""

    comparison: Annotated[Name, "a listed comparison (its scheme, seed, reps and interval resample)"]
    point: Annotated[float, "the scheme's point of `(e < 0) + ½ (e = 0)`, `e` each state's task- and "
                            "checkpoint-averaged difference"]
    low: Annotated[float, "`np.quantile(replicates, interval[0])`"]
    high: Annotated[float, "`np.quantile(replicates, interval[1])`"]
    tie_rate: Annotated[float, "share of states with `e = 0`"]


@dataclass(frozen=True, kw_only=True)
class ProfileCurve(_UntrustedObject):
    """A primary comparison's per-state effect profile: the empirical CDF of its per-state effects at their own
    quantiles, with a pointwise percentile band."""

    comparison: Annotated[Name, "a listed comparison (its scheme, seed, reps and interval resample)"]
    levels: Annotated[tuple[Annotated[float, Range(0.0, 1.0)], ...], Size(101),
                      "quantile levels: `x = np.quantile(e, levels)`, `e` every state's task- and checkpoint-averaged "
                      "difference (banks pooled)"]
    x: Annotated[tuple[float, ...], Size(101), "those quantiles"]
    cdf: Annotated[tuple[float, ...], Size(101), "per `x`, the scheme's point of `e <= x`"]
    low: Annotated[tuple[float, ...], Size(101), "`np.quantile(replicates, interval[0])` of `e <= x`"]
    high: Annotated[tuple[float, ...], Size(101), "the same at `interval[1]`"]

    def check(self, node: Node) -> None:
        sizes = {len(self.levels), len(self.x), len(self.cdf), len(self.low), len(self.high)}
        if len(sizes) != 1:
            raise node.fail("levels, x, cdf, low and high must have one entry per level")


@dataclass(frozen=True, kw_only=True)
class SweepSetting(_UntrustedObject):
    """One threshold setting of a sweep."""

    label: Annotated[str, Size(64), "`never`, `always`, `candidate k`, `price λ` or `quantile k` (what chose it)"]
    thresholds: Annotated[Thresholds, "one threshold string per checkpoint pair: the candidate's float32 score above "
                                      "it escalates (`inf`: never, `-inf`: always)"]


@dataclass(frozen=True, kw_only=True)
class SweepCurvePoint(_UntrustedObject):
    """One setting replayed on the rows (the scheme's points)."""

    label: Annotated[str, Size(64), "the setting's label"]
    escalation_rate: Annotated[float, "the scheme's point of the escalation mask"]
    cost: Annotated[float, "the scheme's point of the decision cost at the primary price"]
    regret: Annotated[float, "the scheme's point of the regret"]
    latency_ms: Annotated[float, "the scheme's point of the latency"]


@dataclass(frozen=True, kw_only=True)
class SweepMetric(_UntrustedObject):
    """A sweep metric and its percentile interval."""

    point: Annotated[float | None, "the metric of the curve; null when undefined (APGR's denominator not positive, "
                                   "or no latency for AIQ)"]
    low: Annotated[float | None, "`np.quantile` of the per-replicate metric at `interval[0]`; null without an interval"]
    high: Annotated[float | None, "the same at `interval[1]`"]


@dataclass(frozen=True, kw_only=True)
class GainSweep(_UntrustedObject):
    """The candidate's thresholds swept on the rows: every setting replayed and priced, the curve summarized as
    RouteLLM (APGR, CPT) and RouterBench (AIQ) do, beside the random line at the same shares."""

    grid: Annotated[str, OneOf(SWEEP_GRIDS), "what chose the settings: `validation-candidates` (every candidate of "
                                             "the validation grid, as development recorded it: not checkable from "
                                             "the release), `validation-selected` (the policy's thresholds at each "
                                             "price it lists) or `audit-score-quantiles` (`quantiles` float32 "
                                             "quantiles of the rows' scores per checkpoint pair)"]
    quantiles: Annotated[int | None, NO_NULL, Range(2, MAX_SWEEP_SETTINGS - 2), When("grid", ("audit-score-quantiles",)),
                         "the quantile count of `audit-score-quantiles`"] = None
    intervals: Annotated[bool, "whether APGR and CPT (and AIQ, when its hull work is small enough) have intervals "
                               "and the curve's points are recorded"]
    settings: Annotated[tuple[SweepSetting, ...], NONEMPTY, Size(MAX_SWEEP_SETTINGS),
                        "the settings, `never` and `always` first, no two with the same thresholds"]
    points: Annotated[tuple[SweepCurvePoint, ...], Size(MAX_SWEEP_SETTINGS),
                      "one per setting when `intervals`, else none"] = ()
    weak_cost: Annotated[float, "Fixed Medium's decision cost (the `gain.medium` policy's default path)"]
    strong_cost: Annotated[float, "Fixed Full's (its escalated path)"]
    apgr: Annotated[SweepMetric, "RouteLLM's average performance gap recovered, quality = −cost"]
    random_apgr: Annotated[float | None, "APGR of the random line `(1 − s) cost_M + s cost_F` at the same shares"]
    cpt50: Annotated[SweepMetric, "RouteLLM's CPT(50%), a strong-call share"]
    cpt80: Annotated[SweepMetric, "CPT(80%)"]
    aiq: Annotated[SweepMetric, "RouterBench's AIQ in the (latency, −regret) plane"]
    replicates_defined: Annotated[Replicates | None, "replicates in which APGR is defined (null without intervals)"]


@dataclass(frozen=True, kw_only=True)
class Gain(_Untrusted):
    """What the candidate recovers (descriptive): its gap shares and each primary comparison's probability of
    improvement; the policies and comparisons it names are listed."""

    candidate: Annotated[Name, "a listed policy (the candidate)"]
    medium: Annotated[Name, "a listed policy whose default and escalated paths are Fixed Medium's and Fixed Full's "
                            "(`fixed-medium`)"]
    clairvoyant: Annotated[Name, "a listed policy, the clairvoyant bound"]
    scheme: Annotated[str, OneOf(SCHEMES), "resampling scheme of the gap shares"]
    seed: Annotated[Seed, "bootstrap seed"]
    reps: Annotated[int, Range(1, 10_000_000), "bootstrap replicates"]
    interval: Annotated[tuple[Annotated[float, Range(0.0, 1.0)], Annotated[float, Range(0.0, 1.0)]],
                        "the interval's two quantile levels"]
    gap_recovered: Annotated[GainShare, "`(cost_M − cost_cand) / (cost_M − cost_clair)` (below)"]
    full_gap_recovered: Annotated[GainShare, "`(cost_M − cost_cand) / (cost_M − cost_F)`"]
    improvement: Annotated[tuple[ImprovementRow, ...], Size(MAX_COMPARISONS),
                           "per primary comparison, its paired probability of improvement (below)"] = ()
    profiles: Annotated[tuple[ProfileCurve, ...], Size(MAX_COMPARISONS),
                        "per primary comparison, its per-state effect profile (below)"] = ()
    sweeps: Annotated[tuple[GainSweep, ...], Size(2), "the candidate's sweeps (below): on its validation grid and on "
                                                      "audit-score quantiles (the optimism gap)"] = ()


@dataclass(frozen=True, kw_only=True)
class Manifest(_Untrusted):
    """The manifest of a release (format wmaudit-release/3): how every recorded statistic follows from the release's
    arrays. Unknown keys are errors. What a schema cannot say is checked by wmaudit verify: paths stay inside the
    release and the listed files exist with these sizes and hashes; rows, seal and protocol are listed files; names of
    files, banks, policies and comparisons and checkpoint seeds are unique; per-checkpoint lists have one entry per
    checkpoint pair; profiles one per task; the design has at most 2^25 rows; policies, comparisons and gates named by
    others are listed (rate_of a threshold policy); thresholds follow the grammar of
    wmaudit.stats.reference.parse_threshold; and the work asked of verify is within its budget."""

    format: Annotated[str, Valid(_format, {"const": FORMAT}), f"exactly `\"{FORMAT}\"`"]
    created_by: Annotated[CreatedBy, "`{package, version}`: what wrote the release"] = field(
        default_factory=CreatedBy.of)
    study: Annotated[dict[str, str], Keys(NAME.pattern, "is not a name (keys are names)"), Size(256),
                     "name → string: `protocol`, `protocol_sha256`, `seal_sha256` (checked against the released "
                     "protocol and seal), `price`, `results_sha256`"] = field(default_factory=dict)
    files: Annotated[tuple[FileEntry, ...], Size(MAX_FILES),
                     "every file of the release but `manifest.json` and `SHA256SUMS`, each path once (below)"]
    rows: Annotated[RelativePath, "the listed file that is the rows table"]
    design: Annotated[Design, "the rows table's design (below)"]
    policies: Annotated[tuple[Policy, ...], Size(MAX_POLICIES), "every released policy (below)"]
    comparisons: Annotated[tuple[Comparison, ...], Size(MAX_COMPARISONS), "paired comparisons (below)"]
    gates: Annotated[tuple[Gate, ...], Size(MAX_GATES), "declared gates and their verdicts (below)"]
    price: Annotated[float, Range(0.0), "the primary compute price λ, per ms"]
    regrets: Annotated[Regrets, "the columns of Medium's and Full's decision regret per row"]
    sensitivity: Annotated[tuple[Sensitivity, ...], Size(MAX_SENSITIVITY), "price sensitivity points (below)"] = ()
    matched_count: Annotated[MatchedCount | None, "the matched-count benchmark (below); null when not run"] = None
    gain: Annotated[Gain | None, NO_NULL, "gap recovered, probability of improvement, state profiles and sweeps "
                                          "(below); absent when not released"] = None
    seal: Annotated[RelativePath | None, NO_NULL,
                    "the listed file that is the study's `wmaudit-seal/1` record"] = None
    protocol: Annotated[RelativePath | None, NO_NULL,
                        "the listed file that is the declared protocol the seal hashes"] = None
    _root: Path = field(default=Path("."), repr=False, compare=False)

    @property
    def root(self) -> Path:
        """The release directory the manifest describes."""
        return self._root

    @property
    def checkpoints(self) -> int:
        return self.design.checkpoints

    @property
    def tasks(self) -> int:
        return self.design.tasks

    @cached_property
    def banks(self) -> tuple[tuple[str, int], ...]:
        """``(name, states)`` of each bank, in row order."""
        return tuple((b.name, b.states) for b in self.design.banks)

    @property
    def profiles(self) -> tuple[str, ...] | None:
        return self.design.profiles

    @property
    def checkpoint_seeds(self) -> tuple[int, ...]:
        return self.design.checkpoint_seeds

    @property
    def states(self) -> int:
        return sum(n for _, n in self.banks)

    def check(self, node: Node) -> None:
        listed = [f.path for f in self.files]
        if len(set(listed)) != len(listed):
            raise fail("files", "lists a path twice")
        for key, path in (("rows", self.rows), ("seal", self.seal), ("protocol", self.protocol)):
            if path is not None and path not in listed:
                raise fail(key, f"{path[:80]!r} is not one of the listed files")
        policies = [p.name for p in self.policies]
        if len(set(policies)) != len(policies):
            raise fail("policies", "names a policy twice")
        self._check_policy_links()
        for k, c in enumerate(self.comparisons):
            for role, name in (("candidate", c.candidate), ("reference", c.reference)):
                if name not in policies:
                    raise fail(f"comparisons[{k}].{role}", f"{name[:80]!r} is not a listed policy")
        compared = [c.name for c in self.comparisons]
        if len(set(compared)) != len(compared):
            raise fail("comparisons", "names a comparison twice")
        for k, g in enumerate(self.gates):
            if g.comparison not in compared:
                raise fail(f"gates[{k}].comparison", f"{g.comparison[:80]!r} is not a listed comparison")
        for k, pt in enumerate(self.sensitivity):
            for key, names, known in (("costs", pt.costs, policies), ("differences", pt.differences, compared)):
                unknown = sorted(set(names) - set(known))
                if unknown:
                    raise fail(f"sensitivity[{k}].{key}", f"unknown key {unknown[0][:80]!r}")
        if self.matched_count is not None:
            for role, name in (("candidate", self.matched_count.candidate), ("policy", self.matched_count.policy)):
                if name not in policies:
                    raise fail(f"matched_count.{role}", f"{name[:80]!r} is not a listed policy")
        if self.gain is not None:
            gain = self.gain
            for role, name in (("candidate", gain.candidate), ("medium", gain.medium), ("clairvoyant", gain.clairvoyant)):
                if name not in policies:
                    raise fail(f"gain.{role}", f"{name[:80]!r} is not a listed policy")
            rows = [row.comparison for row in gain.improvement]
            for k, name in enumerate(rows):
                if name not in compared or name in rows[:k]:
                    raise fail(f"gain.improvement[{k}].comparison", f"{name[:80]!r} is not a listed comparison, once")
            self._check_sweeps(gain)

    def _check_sweeps(self, gain: Gain) -> None:
        candidate = next(p for p in self.policies if p.name == gain.candidate)
        if gain.sweeps and candidate.rule != "threshold":
            raise fail("gain.sweeps", f"the candidate {gain.candidate[:80]!r} is not a threshold policy: nothing to sweep")
        for k, sweep in enumerate(gain.sweeps):
            seen: set[tuple[str, ...]] = set()
            for j, setting in enumerate(sweep.settings):
                if len(setting.thresholds) != self.checkpoints:
                    raise fail(f"gain.sweeps[{k}].settings[{j}].thresholds",
                               f"lists {len(setting.thresholds)} thresholds for {self.checkpoints} checkpoints")
                if setting.thresholds in seen:
                    raise fail(f"gain.sweeps[{k}].settings[{j}]", "repeats an earlier setting's thresholds")
                seen.add(setting.thresholds)
            if sweep.points and [p.label for p in sweep.points] != [s.label for s in sweep.settings]:
                raise fail(f"gain.sweeps[{k}].points", "must list one point per setting, with its label, in order")

    def _check_policy_links(self) -> None:
        by_name = {p.name: p for p in self.policies}
        for k, p in enumerate(self.policies):
            for where, value in ((f"policies[{k}].threshold", p.threshold),
                                 *((f"policies[{k}].thresholds_by_price", v) for v in p.thresholds_by_price.values())):
                if value is not None and len(value) != self.checkpoints:
                    raise fail(where, f"lists {len(value)} thresholds for {self.checkpoints} checkpoints")
            if p.rule == "matched":
                target = by_name.get(p.rate_of or "")
                if target is None or target.rule != "threshold":
                    raise fail(f"policies[{k}].rate_of", f"{str(p.rate_of)[:80]!r} is not a released threshold policy")


#: Every record of the format by name, as the ``<!-- fields: NAME -->`` markers of the doc name them.
RECORDS: dict[str, type[Record]] = {cls.__name__: cls for cls in (
    Manifest, CreatedBy, FileEntry, Design, Bank, Regrets, Policy, Comparison, Recorded, RecordedRows, CheckpointRow,
    BankRow, ProfileRow, BreakEven, Gate, Sensitivity, Difference, MatchedCount, Gain, GainShare, ImprovementRow,
    ProfileCurve, GainSweep, SweepSetting, SweepCurvePoint, SweepMetric)}


def read_manifest(directory: ReleaseDirectory, name: str = "manifest.json") -> tuple[Manifest, ReleaseFile]:
    """Read, parse and validate the manifest ``name`` of the release ``directory``: the manifest
    and the bytes it was parsed from. Raises :class:`ManifestError` on anything unusable."""
    where = str(directory.root / name)
    data = directory.read(where, name, MAX_MANIFEST_BYTES)
    raw = parse_json(data.data, where)
    try:
        return validate_manifest(raw, directory.root), data
    except ManifestError as err:
        raise ManifestError(f"{where}: {err}") from None


def validate_manifest(raw: Any, root: Path = Path(".")) -> Manifest:
    """A manifest from its parsed JSON (``root``: the release directory it describes)."""
    manifest = Manifest.from_node(Node(raw, label="manifest", error=ManifestError))
    return manifest.replace(_root=root.resolve())


def load_manifest(path: str | Path) -> Manifest:
    """The validated manifest at ``path`` (the file, or the release directory holding
    ``manifest.json``)."""
    path = Path(path)
    root, name = (path, "manifest.json") if path.is_dir() else (path.parent, path.name)
    with ReleaseDirectory(root) as directory:
        return read_manifest(directory, name)[0]


def schema() -> dict[str, Any]:
    """The JSON Schema of ``wmaudit-release/3``, generated from the records."""
    return json_schema(Manifest, title=f"wmaudit-release manifest (format {FORMAT})",
                       schema_id="https://wmaudit.invalid/schemas/wmaudit-release.json")


def schema_text() -> str:
    """:func:`schema` as ``release/schema.json`` holds it."""
    return json.dumps(schema(), indent=2, ensure_ascii=False) + "\n"


def render_docs(text: str) -> str:
    """``docs/release-format.md``'s text with every field table regenerated from the records."""
    return render_tables(text, RECORDS)


def main(argv: Sequence[str] | None = None) -> int:
    return regenerate("python -m wmaudit.release.manifest", FORMAT, schema_text, render_docs, SCHEMA_FILE, DOC_FILE, argv)


__all__ = ["FORMAT", "KEY_COLUMNS", "MAX_COMPARISONS", "MAX_FILES", "MAX_FILE_BYTES", "MAX_GATES", "MAX_MANIFEST_BYTES",
           "MAX_POLICIES", "MAX_ROWS", "MAX_SENSITIVITY", "RECORDS", "BankRow", "BreakEven", "CheckpointRow", "Comparison",
           "CreatedBy", "Design", "Difference", "FileEntry", "Gain", "GainShare", "Gate",
           "GainSweep", "ImprovementRow", "Manifest", "ManifestError", "MatchedCount", "Policy", "ProfileCurve",
           "ProfileRow", "Recorded", "RecordedRows", "Regrets", "Sensitivity", "SweepCurvePoint", "SweepMetric",
           "SweepSetting", "load_manifest", "read_manifest",
           "render_docs", "schema", "schema_text", "validate_manifest"]

if __name__ == "__main__":
    sys.exit(main())
