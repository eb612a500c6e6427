"""The inference results format ``wmaudit-results/1`` (``infer/results.json``): what the infer
stage writes and the report reads, defined once, as typed records (:mod:`wmaudit._records`).

:func:`check_results` reads a results mapping into :class:`Results`, raising
:class:`ResultsError` naming the first field that does not follow the format
(``results.policies[1].cost: must be finite, got nan``); :func:`read_results` reads and checks a
file. ``Results.to_dict()`` gives back the mapping it was read from, so that
``json.dumps(results.to_dict(), indent=2, sort_keys=True)`` is the file ``infer`` writes. Unknown
keys are ignored. The same records generate ``results.schema.json`` beside this module and the
field tables of ``docs/results-format.md``: ``python -m wmaudit.results --schema --docs``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from wmaudit._records import (NO_NULL, NONEMPTY, UNIQUE, Keys, OneOf, Range, Record, json_schema, regenerate,
                              render_tables)
from wmaudit._schema import Node
from wmaudit.errors import WmauditError
from wmaudit.gates import GATE_KINDS, GateStatistics
from wmaudit.routing.policies import KINDS
from wmaudit.stats.bootstrap import PRIMARY_SCHEMES
from wmaudit.stats.break_even import CROSSING, NOT_BETTER, NOT_SLOWER

FORMAT = "wmaudit-results/1"
POLICY_KINDS = tuple(dict.fromkeys(KINDS.values()))
VERDICTS = ("pass", "fail")
CAPACITIES = ("medium", "full")
LATENCY_FIELDS = ("medium", "full", "sequential", "escalation", "kappa")
RATE_TOL = 1e-9  # rates such as ``1 - full - medium`` may miss [0, 1] by a rounding

#: ``python -m wmaudit.results --schema`` writes it; a test checks it is up to date.
SCHEMA_FILE = Path(__file__).with_name("results.schema.json")
#: The format's documentation in a source checkout (``--docs`` rewrites its field tables).
DOC_FILE = Path(__file__).resolve().parents[2] / "docs" / "results-format.md"


class ResultsError(WmauditError, ValueError):
    """Unusable results: the message starts with the offending field (``results.policies[1].cost: ...``)."""


NonNegative = Annotated[float, Range(0.0)]
Fraction = Annotated[float, Range(0.0, 1.0)]
Rate = Annotated[float, Range(0.0, 1.0, tol=RATE_TOL)]
Count = Annotated[int, Range(0)]
Positive = Annotated[int, Range(1)]
SEED_KEYS = Keys(r"-?[0-9]+", "keys must be checkpoint seeds (decimal strings, as JSON writes them)")
SEED = "checkpoint seed"


@dataclass(frozen=True, kw_only=True)
class CreatedBy(Record):
    """What wrote the results."""

    package: Annotated[str, "`\"wmaudit\"`"]
    version: Annotated[str, "its version"]
    rng: Annotated[str, "the RNG identity of every bootstrap and draw (`\"numpy-pcg64\"`)"]


@dataclass(frozen=True, kw_only=True)
class ProtocolSummary(Record):
    """The declared protocol the audit ran."""

    id: Annotated[str, "protocol id (`[protocol] id` of the TOML file)"]
    description: Annotated[str, "its one-line description"]
    environment: Annotated[str, "environment name: `pusht`, `pybullet`, or a user's `module:object` adapter "
                                "(e.g. `wmaudit.examples.byo:ADAPTER`)"]
    backend: Annotated[str, "simulator backend: `rapier` or `pymunk` (PushT), `pybullet`; a user's environment's "
                            "`[environment] backend`, `default` when not stated"]
    sha256: Annotated[str, "SHA-256 (hex) of the protocol file the run was sealed on"]
    candidates: Annotated[int | None, Range(1), NO_NULL,
                          "candidate actions per state (`[environment] candidates`)"] = None
    task_family: Annotated[str | None, NO_NULL,
                           "the task family (`pusht-39`, `pybullet-81` or a user's `module:object`)"] = None
    units: Annotated[str | None, NO_NULL,
                     "the family's loss units in words (`TaskFamily.units`, e.g. `positions in units of 512 px, "
                     "angles in units of 6.28319 rad`)"] = None


@dataclass(frozen=True, kw_only=True)
class Bank(Record):
    """One audit bank."""

    name: Annotated[str, "bank name (e.g. `pusht`, or a PyBullet regime)"]
    states: Annotated[Count, "its audit states"]


@dataclass(frozen=True, kw_only=True)
class Design(Record):
    """The audit design."""

    states: Annotated[Positive, "audit physical states in total (all banks)"]
    tasks: Annotated[Positive, "downstream tasks per state"]
    checkpoints: Annotated[tuple[int, ...], NONEMPTY,
                           "the frozen Medium/Full checkpoint-pair seeds, in declared order (at least one)"]
    banks: Annotated[tuple[Bank, ...], "the audit banks, `{name, states}`, in row order (one for PushT and for a "
                                       "user's environment, one per regime for PyBullet)"]
    task_profiles: Annotated[tuple[str, ...], "the task-weight profiles (loss families) the tasks group into, in "
                                              "first-seen task order"]


@dataclass(frozen=True, kw_only=True)
class LatencyTotals(Record):
    """The latency ledger of one checkpoint pair, ms per decision unit."""

    medium: Annotated[float, "`c_M`: standalone Fixed Medium: Medium forward (with calibration and decoding) plus "
                             "task evaluation"]
    full: Annotated[float, "`c_F`: standalone Fixed Full: Full forward plus task evaluation"]
    sequential: Annotated[float, "`s_G`: always-paid latency of the sequential interface: `c_M` plus the "
                                 "prediction-interface router (`router:prediction`)"]
    escalation: Annotated[float, "`d_F`: additional latency of an escalation to Full after Medium; an escalation "
                                 "runs a complete Full pass, so `d_F = c_F`"]
    kappa: Annotated[float, "`κ`: signed sequential-to-standalone Full latency gap, `s_G + d_F − c_F`"]


@dataclass(frozen=True, kw_only=True)
class LatencyFlag(Record):
    """A per-checkpoint-pair component whose medians differ across pairs by more than the threshold."""

    component: Annotated[str, "`medium`, `full` or `router:<interface>` (e.g. `router:prediction`)"]
    medians_ms: Annotated[dict[str, NonNegative],
                          "checkpoint seed (decimal string) → the component's median, ms per decision unit (the raw "
                          "component, before the task evaluation is added)"]
    ratio: Annotated[float, Range(1.0), "largest over smallest median (≥ 1)"]


@dataclass(frozen=True, kw_only=True)
class LatencyMeasurement(Record):
    """How the latency ledger was measured."""

    torch_threads: Annotated[int, "`1`"]
    blas_threads: Annotated[int, "`1` (`threadpoolctl` limit)"]
    cpu_affinity: Annotated[tuple[int, ...] | None, "the one CPU core the measurement was pinned to; null where the "
                                                    "OS has no `sched_getaffinity`"]
    rounds: Annotated[str, "`\"interleaved round-robin across components\"`"]


@dataclass(frozen=True, kw_only=True)
class LatencyCheck(Record):
    """Drift flags and measurement settings of the latency ledger."""

    threshold: Annotated[NonNegative, "the flagged relative difference, `0.1` (`DRIFT_FLAG`)"]
    flags: Annotated[tuple[LatencyFlag, ...],
                     "`{component, medians_ms, ratio}` for every per-checkpoint-pair component (same architecture in "
                     "every pair) whose medians differ across pairs by more than `threshold` (below); empty when none "
                     "does"]
    round_spread: Annotated[dict[str, NonNegative],
                            "ledger component name → its round spread `(max − min) / median` of its round medians, a "
                            "fraction; names are `medium/<seed>`, `full/<seed>`, `router:<interface>/<seed>`, `task` "
                            "and `margin`; `{}` when the development record has none"]
    measurement: Annotated[LatencyMeasurement | None,
                           "how the ledger was measured (below); null when the development record has none"] = None


@dataclass(frozen=True, kw_only=True)
class PolicyCheckpoint(Record):
    """A policy's operating point in one checkpoint pair."""

    checkpoint: Annotated[int, SEED]
    regret: Annotated[float, "mean regret over the pair's states and tasks"]
    latency_ms: Annotated[float, "mean latency, ms per decision unit"]
    cost: Annotated[float, "mean decision cost at `primary_price`"]
    escalation_rate: Annotated[Rate | None, "fraction of the pair's rows routed to Full; null as for the policy"]


@dataclass(frozen=True, kw_only=True)
class Policy(Record):
    """A policy's operating point at the primary price."""

    name: Annotated[str, "identifier (unique), e.g. `prediction-router`, `fixed-full`"]
    label: Annotated[str, "display name, e.g. `Fixed Full`"]
    kind: Annotated[str, OneOf(POLICY_KINDS),
                    "`fixed` (standalone Medium or Full), `sequential-router` (routes after Medium), `input-router` "
                    "(routes before Medium), `random` (matched random input routing) or `bound` (not deployable, e.g. "
                    "the clairvoyant)"]
    regret: Annotated[float, "mean regret over states, tasks and checkpoint pairs"]
    latency_ms: Annotated[float, "mean latency, ms per decision unit"]
    cost: Annotated[float, "mean decision cost at `primary_price` (`regret + λ × latency_ms`)"]
    escalation_rate: Annotated[Rate | None,
                               "fraction of query–task rows routed to Full (for `matched-random`, the candidate's "
                               "rate it matches); null for fixed policies and the bound"]
    per_checkpoint: Annotated[tuple[PolicyCheckpoint, ...],
                              "`{checkpoint, regret, latency_ms, cost, escalation_rate}` per checkpoint pair, in seed "
                              "order"]


@dataclass(frozen=True, kw_only=True)
class Interval(Record):
    """A point with its percentile interval and one-sided upper bound."""

    point: Annotated[float, "the difference"]
    low: Annotated[float, "lower empirical quantile (2.5%)"]
    high: Annotated[float, "upper empirical quantile (97.5%)"]
    upper: Annotated[float, "the quantile at the comparison's `upper_quantile` (under the stepdown, at `stepdown.crossed.level`)"]


@dataclass(frozen=True, kw_only=True)
class CheckpointInterval(Record):
    """A comparison within one checkpoint pair."""

    checkpoint: Annotated[int, SEED]
    point: Annotated[float, "the mean over banks of that pair's task- then state-averaged difference"]
    low: Annotated[float, "the comparison's `scheme` applied to that checkpoint pair alone: 2.5% quantile"]
    high: Annotated[float, "the same, 97.5% quantile"]


def _interval_together(record: BankPoint | ProfilePoint, node: Node) -> None:
    """``low`` and ``high`` of a bank or profile row are both there or neither."""
    if (record.low is None) != (record.high is None):
        raise ResultsError(f"{node.name}.{'low' if record.low is None else 'high'}: missing")


@dataclass(frozen=True, kw_only=True)
class BankPoint(Record):
    """A comparison within one audit bank."""

    bank: Annotated[str, "bank name"]
    point: Annotated[float, "the bank's task-, state- then checkpoint-averaged difference"]
    low: Annotated[float | None, NO_NULL,
                   "states resampled within that bank alone (`state-clustered`): 2.5% quantile; present with "
                   "`high`"] = None
    high: Annotated[float | None, NO_NULL, "the same, 97.5% quantile; present with `low`"] = None

    def check(self, node: Node) -> None:
        _interval_together(self, node)


@dataclass(frozen=True, kw_only=True)
class ProfilePoint(Record):
    """A comparison over the tasks of one task profile."""

    profile: Annotated[str, "profile name"]
    point: Annotated[float, "the mean over the profile's tasks (banks equally weighted)"]
    low: Annotated[float | None, NO_NULL,
                   "the comparison's `scheme` over that profile's tasks only: 2.5% quantile; present with "
                   "`high`"] = None
    high: Annotated[float | None, NO_NULL, "the same, 97.5% quantile; present with `low`"] = None

    def check(self, node: Node) -> None:
        _interval_together(self, node)


@dataclass(frozen=True, kw_only=True)
class BreakEvenPrice(Record):
    """The break-even compute price of a comparison with its thresholds frozen at the primary price."""

    status: Annotated[str, OneOf((CROSSING, NOT_SLOWER, NOT_BETTER)),
                      "`\"crossing\"` when `ΔL > 0` and `ΔR < 0` (the candidate is slower and better at `λ = 0`: its "
                      "advantage is used up at a positive price); `\"no crossing: the candidate is not slower\"` when "
                      "`ΔL ≤ 0`; `\"no crossing: the candidate is not better at a zero price\"` when `ΔL > 0` and "
                      "`ΔR ≥ 0`"]
    regret_difference: Annotated[float, "`ΔR`, candidate minus reference mean regret (the point under `scheme`)"]
    latency_difference_ms: Annotated[float, "`ΔL`, candidate minus reference mean latency, ms per decision unit"]
    price: Annotated[float | None, "the break-even price `λ* = −ΔR / ΔL` (> 0), per ms, only when `status` is "
                                   "`\"crossing\"`; null otherwise"]
    root: Annotated[float | None, "`−ΔR / ΔL` whenever `ΔL > 0`, whatever the sign of `ΔR` (equal to `price` on a "
                                  "crossing, ≤ 0 when the candidate is not better at a zero price, `-0.0` when "
                                  "`ΔR = 0`); null when `ΔL ≤ 0`"]
    low: Annotated[float | None, "percentile interval of the replicate roots at the protocol's interval levels; null "
                                 "unless every replicate is slower (`replicates_slower == reps`); may reach below zero "
                                 "(replicates in which the candidate is not better at a zero price)"]
    high: Annotated[float | None, "percentile interval of the replicate roots at the protocol's interval levels; null "
                                  "unless every replicate is slower (`replicates_slower == reps`); may reach below zero "
                                  "(replicates in which the candidate is not better at a zero price)"]
    replicates_slower: Annotated[Count, "replicates with `ΔL_b > 0` (those with a root)"]
    replicates_crossing: Annotated[Count, "replicates with a crossing at a positive price (`ΔL_b > 0` and "
                                          "`ΔR_b < 0`)"]
    reps: Annotated[Count, "bootstrap replicates (the comparison's)"]
    seed: Annotated[int | None, Range(0), NO_NULL, "bootstrap seed (the comparison's)"] = None
    scheme: Annotated[str | None, OneOf(PRIMARY_SCHEMES), NO_NULL, "the primary resampling scheme"] = None


@dataclass(frozen=True, kw_only=True)
class SteppedBound(Record):
    """Where the Romano–Wolf stepdown decided one member under one scheme."""

    level: Annotated[Fraction, "quantile level of the member's upper bound at the step that decided it"]
    step: Annotated[Positive, "that step (1-based): where its hypothesis was rejected, or the last step"]
    rejected: Annotated[bool, "whether `theta >= hypothesis_bound` was rejected (the upper bound below it)"]


@dataclass(frozen=True, kw_only=True)
class Stepdown(Record):
    """A primary comparison's Romano–Wolf stepdown (`[inference] correction = "romano-wolf"`): its
    family is every primary comparison, on the same replicates; each member's replicates are
    balanced by their own upper-tail ranks, the active members' common tail level is the largest
    whose family tail is at most `α` (or `α / active` if larger), members whose upper bound falls
    below their bound leave, and the step repeats. Each level is at most Bonferroni's."""

    hypothesis_bound: Annotated[float | None, "the bound its `upper_below` gate holds it below (the hypothesis "
                                              "tested); null when no such gate names it (bounded, never rejected)"]
    bonferroni_upper_quantile: Annotated[Fraction, "`1 − α / family_size`, the level Bonferroni would use"]
    level: Annotated[Fraction, "quantile level of `upper` (equals `upper_quantile`)"]
    step: Annotated[Positive, "the step that decided it"]
    rejected: Annotated[bool, "whether its hypothesis was rejected"]
    crossed: Annotated[SteppedBound | None, "the same stepdown on the crossed sensitivity's replicates; null when it is "
                                            "off"]


@dataclass(frozen=True, kw_only=True)
class Comparison(Record):
    """A paired candidate-minus-reference comparison at the primary price."""

    name: Annotated[str, "identifier (unique), e.g. `router-vs-full`"]
    candidate: Annotated[str, "policy names"]
    reference: Annotated[str, "policy names"]
    primary: Annotated[bool, "part of the primary (gated, corrected) family, else secondary"]
    scheme: Annotated[str, OneOf(PRIMARY_SCHEMES),
                      "resampling scheme of the interval: `state-clustered` (tasks and checkpoints averaged within "
                      "state, states resampled) or `bank-stratified` (states resampled within each bank, bank means "
                      "averaged)"]
    reps: Annotated[Positive, "bootstrap replicates"]
    seed: Annotated[Count, "bootstrap seed (NumPy `SeedSequence`, PCG64)"]
    family_size: Annotated[Positive, "size of the family: the number of primary comparisons when the protocol's "
                                     "`[inference] correction` is `bonferroni` or `romano-wolf`, 1 when it is `none`; "
                                     "1 for a secondary comparison"]
    upper_quantile: Annotated[Fraction, "quantile of the one-sided upper bound: `1 − α / family_size` (Bonferroni), or "
                                        "the stepdown's level"]
    point: Annotated[float, "the difference in mean decision cost at the primary price (task-, checkpoint- and "
                            "state-averaged; banks equally weighted where there are several)"]
    low: Annotated[float, "the bootstrap quantiles at the protocol's interval levels (2.5% and 97.5%: the 95% "
                          "percentile interval)"]
    high: Annotated[float, "the bootstrap quantiles at the protocol's interval levels (2.5% and 97.5%: the 95% "
                           "percentile interval)"]
    upper: Annotated[float, "the bootstrap quantile at `upper_quantile` (one-sided upper bound)"]
    correction: Annotated[str, OneOf(("bonferroni", "romano-wolf")),
                          "how `upper` is corrected for the family: `bonferroni` (also a family of one) or "
                          "`romano-wolf`; absent means `bonferroni`"] = "bonferroni"
    stepdown: Annotated[Stepdown | None, NO_NULL, "the Romano–Wolf stepdown (below); absent under Bonferroni"] = None
    crossed: Annotated[Interval | None,
                       "crossed sensitivity `{point, low, high, upper}` (scheme `crossed-seed-state`): checkpoint "
                       "positions and one common state-index vector resampled; reported as **empirical sensitivity "
                       "quantiles**, never as a confidence interval; null when the protocol's `crossed_sensitivity` "
                       "is off"]
    per_checkpoint: Annotated[tuple[CheckpointInterval, ...],
                              "`{checkpoint, point, low, high}`: fixed-design diagnostics per checkpoint pair (below)"]
    per_bank: Annotated[tuple[BankPoint, ...], "`{bank, point, low, high}` per audit bank (below)"]
    per_profile: Annotated[tuple[ProfilePoint, ...], "`{profile, point, low, high}` per task profile (below)"]
    state_effects: Annotated[tuple[float, ...],
                             "per physical state, the task- and checkpoint-averaged difference (one value per audit "
                             "state, banks in order); summarized in the per-state table and drawn in the heterogeneity "
                             "figure"]
    break_even: Annotated[BreakEvenPrice | None,
                          "the break-even compute price with thresholds frozen at the primary price (below); null "
                          "for a secondary comparison"] = None

    def gate_statistics(self) -> GateStatistics:
        """What a gate reads of this comparison (as :func:`wmaudit.gates.recorded_statistics`)."""
        return GateStatistics(float(self.point), float(self.upper), [float(r.point) for r in self.per_checkpoint],
                              [float(r.point) for r in self.per_bank],
                              [float(r.low) for r in self.per_bank if r.low is not None],
                              [float(r.point) for r in self.per_profile],
                              [float(r.low) for r in self.per_profile if r.low is not None])


@dataclass(frozen=True, kw_only=True)
class Gate(Record):
    """A declared gate with its verdict."""

    name: Annotated[str, "gate name"]
    kind: Annotated[str, OneOf(GATE_KINDS), "one of the kinds below (`wmaudit.gates.GATE_KINDS`)"]
    comparisons: Annotated[tuple[str, ...], NONEMPTY,
                           "comparison names the gate tests (at least one, each a listed comparison)"]
    bound: Annotated[float, "the bound"]
    required: Annotated[bool, "true when absent: part of the protocol's decision rule (`decision`); false for a "
                              "separately reported criterion"] = True
    verdict: Annotated[str, OneOf(VERDICTS), "`pass` or `fail`, as decided by `infer` (`wmaudit.gates.verdict`)"]
    detail: Annotated[str, "a short human-readable reason: the statistic the kind reads for every listed comparison "
                           "(and every checkpoint pair, bank or profile), then `(bound …)`"]


@dataclass(frozen=True, kw_only=True)
class Decision(Record):
    """The protocol's decision rule: every required gate, jointly."""

    requires: Annotated[tuple[str, ...], UNIQUE, "names of the gates with `required: true`, in gate order"]
    verdict: Annotated[str, OneOf(VERDICTS),
                       "`pass` when every required gate's recorded verdict is `pass`, else `fail`"]


@dataclass(frozen=True, kw_only=True)
class Difference(Record):
    """A comparison's point and unadjusted interval at one price."""

    point: Annotated[float, "candidate minus reference at this price"]
    low: Annotated[float, "its percentile interval at the protocol's interval levels, unadjusted"]
    high: Annotated[float, "its percentile interval at the protocol's interval levels, unadjusted"]


@dataclass(frozen=True, kw_only=True)
class PricePoint(Record):
    """The comparisons and policy costs at one declared price."""

    price: Annotated[NonNegative, "λ, per ms"]
    thresholds_reselected: Annotated[bool, "true in `price_sensitivity` (thresholds re-selected on validation at this "
                                           "price); false in `frozen_price_sensitivity` and `p90_sensitivity` (held "
                                           "at their primary-price values)"]
    costs: Annotated[dict[str, float], "policy name → mean decision cost at this price (every entry of `policies`)"]
    differences: Annotated[dict[str, Difference],
                           "comparison name → `{point, low, high}` at this price, under the comparison's scheme, "
                           "unadjusted (family size 1)"]


@dataclass(frozen=True, kw_only=True)
class P90Sensitivity(PricePoint):
    """The comparisons and policy costs with every latency component at its p90."""

    latency: Annotated[dict[str, LatencyTotals], "the ledger totals from the p90 components, keyed and laid out as "
                                                 "`latency`"]


@dataclass(frozen=True, kw_only=True)
class MatchedCount(Record):
    """The matched-count random routing benchmark."""

    draws: Annotated[Positive, "matched-count random routing draws (each preserving every checkpoint's realized "
                               "escalation count)"]
    candidate_cost: Annotated[float, "the candidate's decision cost"]
    random_mean: Annotated[float, "mean decision cost over the draws"]
    p_bench: Annotated[Fraction, "plus-one benchmark tail fraction `(1 + #{draw cost ≤ candidate cost}) / "
                                 "(draws + 1)`"]
    counts: Annotated[tuple[Count, ...], "per checkpoint pair (seed order), the candidate's realized escalation count "
                                         "that every draw preserves"] = ()


@dataclass(frozen=True, kw_only=True)
class CapacityCheckpoint(Record):
    """Capacity reversals within one checkpoint pair."""

    checkpoint: Annotated[int, SEED]
    full_better_rate: Annotated[Rate, "fraction of the pair's rows on which Full's decision regret is lower"]
    medium_better_rate: Annotated[Rate, "fraction on which Medium's is lower"]


@dataclass(frozen=True, kw_only=True)
class StateCapacity(Record):
    """Capacity reversals per unique physical state, on decision cost."""

    states: Annotated[Positive, "unique audit states (`design.states`)"]
    full_better_rate: Annotated[Rate, "fraction of states on which that average is negative (Full cheaper)"]
    medium_better_rate: Annotated[Rate, "fraction on which it is positive (Medium cheaper)"]
    tie_rate: Annotated[Rate, "fraction on which it is exactly zero (the three sum to 1)"]


@dataclass(frozen=True, kw_only=True)
class Capacity(Record):
    """Medium-versus-Full capacity reversals."""

    full_better_rate: Annotated[Rate, "fraction of (checkpoint pair, state, task) rows on which Full's decision "
                                      "regret is lower than Medium's"]
    medium_better_rate: Annotated[Rate, "fraction on which Medium's is lower"]
    tie_rate: Annotated[Rate, "fraction with equal regret (the three sum to 1)"]
    per_checkpoint: Annotated[tuple[CapacityCheckpoint, ...],
                              "`{checkpoint, full_better_rate, medium_better_rate}` within each checkpoint pair (the "
                              "report derives the tie rate)"]
    state_level: Annotated[StateCapacity | None,
                           "the same per unique physical state on decision cost (below)"] = None


@dataclass(frozen=True, kw_only=True)
class ModelFit(Record):
    """How one frozen model informs decisions."""

    regret: Annotated[NonNegative, "mean decision regret over the (state, task) rows of every bank (rows pooled)"]
    oracle_agreement: Annotated[Fraction,
                                "fraction of (state, task) rows on which the model picks the oracle candidate (the "
                                "first candidate with the smallest realized loss; a different tied candidate counts "
                                "as disagreement)"]
    r2: Annotated[dict[str, Annotated[float, Range(high=1.0)] | None],
                  "consequence field → R² `1 − SS_res / SS_tot` of the calibrated consequence the decision uses "
                  "(decoded to outcome fields and encoded again) against the realized one, over every (state, "
                  "candidate) row; one key per entry of `fields`, plus `orientation` (the `sin_*` and `cos_*` columns "
                  "pooled; the prediction's pair is the unit-norm sin/cos of the predicted turn) where the fields "
                  "include both; at most 1, possibly negative; null where the field does not vary"]


@dataclass(frozen=True, kw_only=True)
class CheckpointQuality(Record):
    """Model quality in one checkpoint pair."""

    checkpoint: Annotated[int, SEED]
    clairvoyant_regret: Annotated[NonNegative,
                                  "mean over (state, task) rows of the smaller of Medium's and Full's regret: the "
                                  "realized-loss choice between the two models, without latency"]
    medium: Annotated[ModelFit, "that capacity's frozen model (below)"]
    full: Annotated[ModelFit, "that capacity's frozen model (below)"]


@dataclass(frozen=True, kw_only=True)
class ModelQuality(Record):
    """How well the frozen models inform decisions on the audit states."""

    fields: Annotated[tuple[str, ...],
                      "the environment's consequence fields, in order (PushT: `block_dx, block_dy, sin_turn, "
                      "cos_turn, agent_dx, agent_dy, coverage`; PyBullet: `box_x, box_y, sin_yaw, cos_yaw, pusher_x, "
                      "pusher_y, clearance, travel`)"] = ()
    random_candidate_regret: Annotated[NonNegative,
                                       "mean regret of picking a candidate uniformly at random (the exact expectation "
                                       "over the candidates) over every (state, task) row; the same for every "
                                       "checkpoint pair"]
    per_checkpoint: Annotated[tuple[CheckpointQuality, ...], "one entry per checkpoint pair (below)"]


@dataclass(frozen=True, kw_only=True)
class Clairvoyant(Record):
    """The realized-loss clairvoyant lower bound."""

    cost: Annotated[float, "mean per-row `min(L_M + λ c_M, L_F + λ c_F)`: selects from realized audit outcomes "
                           "(unavailable at routing time) with zero router overhead"]
    gap: Annotated[float, "candidate `cost` minus this `cost`"]


@dataclass(frozen=True, kw_only=True)
class GapShare(Record):
    """A share of a cost gap the candidate recovers, with its percentile interval."""

    point: Annotated[float | None, "`numerator / denominator`; null when `denominator` ≤ 0 (no gap to recover)"]
    low: Annotated[float | None, "2.5% quantile of the per-replicate ratios (replicate `b` of numerator and "
                                 "denominator from the same resampled states); null unless every replicate's "
                                 "denominator is positive (`replicates_defined == reps`)"]
    high: Annotated[float | None, "the same, 97.5% quantile; null with `low`"]
    numerator: Annotated[float, "`cost_M − cost_cand`: Fixed Medium's minus the candidate's mean decision cost at "
                                "the primary price (the scheme's point)"]
    denominator: Annotated[float, "`cost_M − cost_clair` (`gap_recovered`) or `cost_M − cost_F` "
                                  "(`full_gap_recovered`)"]
    replicates_defined: Annotated[Count, "replicates whose denominator is positive"]


@dataclass(frozen=True, kw_only=True)
class SweepInterval(Record):
    """A sweep metric with its percentile interval."""

    point: Annotated[float | None, "the metric on the audit rows; null when APGR's denominator is not positive "
                                   "(Full not cheaper than Medium, or a curve of one share)"]
    low: Annotated[float | None, "2.5% quantile of the per-replicate metric; null unless the metric is defined in "
                                 "every replicate, and always null on the audit-quantile grid (`optimism`)"]
    high: Annotated[float | None, "the same, 97.5% quantile; null with `low`"]


@dataclass(frozen=True, kw_only=True)
class SweepPoint(Record):
    """One threshold setting of the candidate replayed on the audit rows."""

    label: Annotated[str, "`never` (`inf` on every pair), `always` (`-inf`), `candidate k` (the `k`-th candidate "
                          "of every pair's validation grid) or `price λ` (the thresholds validation selected at that "
                          "declared price)"]
    escalation_rate: Annotated[Rate, "strong-call share: fraction of rows escalated to Full (the scheme's point: "
                                     "banks equally weighted under `bank-stratified`, as below)"]
    cost: Annotated[float, "mean decision cost at the primary price (the scheme's point)"]
    regret: Annotated[float, "mean regret (the scheme's point)"]
    latency_ms: Annotated[float, "mean latency, ms per decision unit (the scheme's point)"]


@dataclass(frozen=True, kw_only=True)
class Sweep(Record):
    """The candidate's thresholds swept on the audit rows, summarized as RouteLLM and RouterBench do."""

    grid: Annotated[str, OneOf(("validation-candidates", "validation-selected", "audit-score-quantiles")),
                    "`validation-candidates` (the constant endpoints and every candidate threshold of the validation "
                    "grid development chose from, as it recorded them), `validation-selected` (the endpoints and the "
                    "thresholds validation selected at each declared price: runs whose development did not record "
                    "its grid) or `audit-score-quantiles` (the endpoints and the float32 quantiles of the audit scores "
                    "per checkpoint pair, RouteLLM's practice)"]
    points: Annotated[tuple[SweepPoint, ...], "the curve's points (validation grid only; empty on the audit "
                                              "grid)"]
    grid_points: Annotated[Positive, "number of distinct threshold settings the curve has"]
    weak_cost: Annotated[float, "Fixed Medium's mean decision cost (`cost_M`)"]
    strong_cost: Annotated[float, "Fixed Full's mean decision cost (`cost_F`)"]
    apgr: Annotated[SweepInterval, "RouteLLM's average performance gap recovered, quality = −cost, x = strong-call "
                                   "share: `(AUC − AUC_M) / (AUC_F − AUC_M)` by the trapezoid rule over the curve's "
                                   "shares"]
    cpt50: Annotated[SweepInterval, "RouteLLM's CPT(50%): `np.interp` of the quality `q_M + 0.5 (q_F − q_M)` on the "
                                    "curve sorted by share, as a fraction (clamped to the curve's share range, as "
                                    "`np.interp` clamps)"]
    cpt80: Annotated[SweepInterval, "the same at 80% of the gap"]
    random_apgr: Annotated[float | None, "APGR of the random line at the same shares, `(1 − s) cost_M + s cost_F` "
                                         "(0.5 when the shares span [0, 1])"]
    aiq: Annotated[SweepInterval, "RouterBench's AIQ in the (latency ms, −regret) plane: area under the "
                                  "non-decreasing convex hull, extended flat to the largest latency on the hull, over "
                                  "that latency; its interval only where the hull's work (C(n, 3) chords per replicate) "
                                  "times the replicates is at most 2 × 10⁷ (`wmaudit.analysis.gain.AIQ_WORK`), else "
                                  "null"]
    replicates_defined: Annotated[int | None, Range(0), "replicates in which APGR is defined (validation grid); "
                                                        "null on the audit grid (no interval)"]


@dataclass(frozen=True, kw_only=True)
class Improvement(Record):
    """The paired probability of improvement of one primary comparison."""

    comparison: Annotated[str, "comparison name (a primary comparison)"]
    point: Annotated[Fraction, "share of states whose task- and checkpoint-averaged difference is negative, ties "
                               "counted half (banks equally weighted under `bank-stratified`)"]
    low: Annotated[Fraction, "2.5% quantile under the scheme"]
    high: Annotated[Fraction, "97.5% quantile"]
    tie_rate: Annotated[Fraction, "share of states whose difference is exactly zero"]


@dataclass(frozen=True, kw_only=True)
class StateProfile(Record):
    """The empirical CDF of a primary comparison's per-state effects with a pointwise band."""

    comparison: Annotated[str, "comparison name (a primary comparison)"]
    levels: Annotated[tuple[Fraction, ...], "quantile levels of the per-state effects at which the CDF is evaluated"]
    x: Annotated[tuple[float, ...], "the per-state effects' quantiles at `levels` (the evaluation points)"]
    cdf: Annotated[tuple[Fraction, ...], "share of states with an effect ≤ `x` (the scheme's point)"]
    low: Annotated[tuple[Fraction, ...], "pointwise 2.5% quantile under the scheme"]
    high: Annotated[tuple[Fraction, ...], "pointwise 97.5% quantile"]


@dataclass(frozen=True, kw_only=True)
class Gain(Record):
    """What the candidate recovers of the available gain: descriptive, never a gate."""

    candidate: Annotated[str, "the candidate policy"]
    scheme: Annotated[str, OneOf(PRIMARY_SCHEMES), "the primary resampling scheme of every interval below"]
    reps: Annotated[Positive, "bootstrap replicates (the comparisons')"]
    seed: Annotated[Count, "bootstrap seed (the comparisons')"]
    gap_recovered: Annotated[GapShare, "share of the Fixed Medium to clairvoyant gap recovered, "
                                       "`(cost_M − cost_cand) / (cost_M − cost_clair)`"]
    full_gap_recovered: Annotated[GapShare, "share of the Fixed Medium to Fixed Full gap, "
                                            "`(cost_M − cost_cand) / (cost_M − cost_F)`"]
    sweep: Annotated[Sweep | None, "sweep metrics on a validation grid (sealed thresholds only); null when the "
                                   "candidate has no thresholds"]
    optimism: Annotated[Sweep | None, "the same metrics on audit-score quantiles (points only): minus `sweep`, the "
                                      "optimism gap of choosing sweep thresholds from the evaluated scores"]
    improvement: Annotated[tuple[Improvement, ...], "paired probability of improvement per primary comparison"]
    profiles: Annotated[tuple[StateProfile, ...], "per-state effect CDF per primary comparison"]


@dataclass(frozen=True, kw_only=True)
class ThresholdAudit(Record):
    """The replay audit of one router threshold."""

    policy: Annotated[str, "policy name"]
    checkpoint: Annotated[int, SEED]
    price: Annotated[NonNegative, "λ the threshold was selected for"]
    threshold: Annotated[str, "the serialized threshold exactly as replayed (`np.float32(threshold)`, strict "
                              "`score > threshold`); may be `inf`/`-inf`"]
    rows: Annotated[Count, "audit rows scored"]
    equalities: Annotated[Count, "rows whose float32 score equals the threshold"]
    float64_flips: Annotated[Count, "decisions that change when the threshold is read as float64 and scores promoted "
                                    "to float64"]


@dataclass(frozen=True, kw_only=True)
class Training(Record):
    """How one checkpoint of a model was trained."""

    checkpoint: Annotated[int, SEED]
    epochs: Annotated[Positive, "the declared epoch budget"]
    epochs_run: Annotated[Positive, "the epochs run (fewer when the protocol's `patience` stops training early)"]
    selected_epoch: Annotated[Positive, "the kept epoch (1-based)"]
    validation_mse: Annotated[NonNegative, "its validation MSE"]


@dataclass(frozen=True, kw_only=True)
class WeightsFile(Record):
    """The weights file one checkpoint of a user's frozen model was loaded from."""

    checkpoint: Annotated[int, SEED]
    path: Annotated[str, "the file as the protocol declares it, relative to the protocol file's directory"]
    sha256: Annotated[str, "SHA-256 (hex) of the file (sealed; re-checked before the audit loads it)"]
    bytes: Annotated[Count, "its size"]


@dataclass(frozen=True, kw_only=True)
class FrozenFit(Record):
    """How a user's frozen model (`frozen = "module:loader"`) was taken as it is: nothing trained."""

    loader: Annotated[str, "the protocol's `module:loader`"]
    observation: Annotated[str, OneOf(("state", "frames")), "what its `predict` observes: `state` or `frames`"]
    calibrate: Annotated[bool, "whether a ridge calibrator maps its prediction to the physical consequence"]
    weights: Annotated[tuple[WeightsFile, ...], "`{checkpoint, path, sha256, bytes}` per checkpoint seed (below)"]


@dataclass(frozen=True, kw_only=True)
class Model(Record):
    """A frozen predictor."""

    capacity: Annotated[str, OneOf(CAPACITIES), "`medium` or `full`"]
    architecture: Annotated[str, "`residual-mlp`, `residual-transformer` (a protocol's `token-transformer`), a "
                                 "user's `module:object` (e.g. `wmaudit.examples.byo:predictor`), or a frozen model's "
                                 "loader"]
    parameters: Annotated[Count | None, NO_NULL, "trainable parameters; absent for a frozen model that does not "
                                                  "report them"] = None
    macs_per_candidate: Annotated[Count | None, NO_NULL, "multiply–accumulates per candidate action; absent for a "
                                                          "frozen model that does not report them"] = None
    checkpoints: Annotated[tuple[int, ...], "checkpoint seeds of this capacity"]
    training: Annotated[tuple[Training, ...],
                        "`{checkpoint, epochs, epochs_run, selected_epoch, validation_mse}` per checkpoint seed "
                        "(below)"] = ()
    frozen: Annotated[FrozenFit | None, NO_NULL, "present for a user's frozen model: its loader and weights files "
                                                  "(below)"] = None


@dataclass(frozen=True, kw_only=True)
class PlannedRate(Record):
    """A pass rate the plan predicted over its pseudo-audits, with its 95% Wilson interval."""

    rate: Annotated[Fraction, "share of pseudo-audits that pass"]
    low: Annotated[Fraction, "95% Wilson interval"]
    high: Annotated[Fraction, "95% Wilson interval"]
    passes: Annotated[Count, "pseudo-audits that pass"]


@dataclass(frozen=True, kw_only=True)
class PlannedComparison(Record):
    """What the plan predicted of one comparison at the sealed size."""

    upper_below_zero: Annotated[PlannedRate, "share of pseudo-audits whose upper bound is below zero"]
    mde_80: Annotated[NonNegative | None, "the effect (its magnitude, below zero) with 80% power at the sealed size, "
                                          "normal approximation at Bonferroni's level; null from one pseudo-audit"]


@dataclass(frozen=True, kw_only=True)
class SmallestSize(Record):
    """The smallest size of the plan's grid reaching a target power (null: none of the grid does)."""

    at_80: Annotated[Positive | None, "states per bank for 80%"]
    at_95: Annotated[Positive | None, "states per bank for 95%"]


@dataclass(frozen=True, kw_only=True)
class NeededSize(Record):
    """Beyond the plan's grid: the N per bank at which a comparison's upper bound, or a gate, would
    reach 80% power if the planning states' mean effects held."""

    n_80: Annotated[Positive | None, "states per bank, from the basis size's 80% MDE with the spread shrinking as "
                                     "1/sqrt(N) (normal approximation); null: the mean effect is not below the bound, "
                                     "so no N is"]
    point_mean: Annotated[float, "the pseudo-audits' mean point of `limited_by` at the basis size"]
    limited_by: Annotated[str, "the comparison that sets it: the comparison itself, or the gate's member needing the "
                               "largest N (or one whose mean effect is not below the gate's bound)"]


@dataclass(frozen=True, kw_only=True)
class Plan(Record):
    """The plan the seal recorded (`wmaudit plan --record`), read back at the sealed size, so
    the realized result can be read beside what was predicted before the audit."""

    sha256: Annotated[str, "SHA-256 (hex) of `plan.json` as the seal recorded it"]
    states_per_bank: Annotated[Positive, "the sealed audit size N per bank"]
    pseudo_audits: Annotated[Positive, "pseudo-audits per size"]
    seed: Annotated[Count, "the plan's seed"]
    split: Annotated[str, "which development states the pseudo-audits were drawn from"]
    decision: Annotated[PlannedRate | None, "the decision's predicted pass rate at the sealed N; null when no gate is "
                                            "required or the grid has no such size"]
    gates: Annotated[dict[str, PlannedRate], "gate name → predicted pass rate at the sealed N"]
    comparisons: Annotated[dict[str, PlannedComparison], "comparison name → what was predicted of it at the sealed N"]
    smallest_sizes: Annotated[dict[str, SmallestSize], "`decision`, `gate NAME` or `comparison NAME` → the smallest "
                                                      "planned N for 80% and 95% power"]
    reps: Annotated[Positive | None, NO_NULL, "the bootstrap replicates of each pseudo-audit (absent in plans "
                                              "before they were recorded here)"] = None
    needed_from: Annotated[Positive | None, NO_NULL, "the grid size `needed_80` is extrapolated from (the sealed N "
                                                     "when planned)"] = None
    draws: Annotated[str | None, NO_NULL, OneOf(("predictive",)),
                     "`\"predictive\"` when each pseudo-audit drew its states from a bootstrap copy of the planning "
                     "states (power averaged over the uncertainty of their effect); absent for draws from the "
                     "planning states as they are"] = None
    needed_80: Annotated[dict[str, NeededSize] | None, NO_NULL,
                         "`comparison NAME`, `gate NAME` (gates of kind `upper_below`) or `decision` (when every "
                         "required gate is such a gate, or one of them has no N; the largest of theirs, a lower "
                         "bound) → the N for 80% power beyond the grid (below)"] = None


@dataclass(frozen=True, kw_only=True)
class Results(Record):
    """The inference results of one audit (format wmaudit-results/1): every number a report shows, already computed.
    Policy and comparison names are unique, `candidate` names a policy, and every gate's comparisons are listed
    comparisons (checked by wmaudit.results.check_results)."""

    format: Annotated[str, OneOf((FORMAT,)), "exactly `\"wmaudit-results/1\"`"]
    created_by: Annotated[CreatedBy | None, NO_NULL, "`{package, version, rng}`: what wrote the results"] = None
    protocol: Annotated[ProtocolSummary, "the declared protocol the audit ran (below)"]
    design: Annotated[Design, "the audit design (below)"]
    primary_price: Annotated[NonNegative, "the frozen primary compute price λ, per ms (e.g. `0.002`)"]
    price_grid: Annotated[tuple[NonNegative, ...],
                          "every declared price, per ms, increasing, including the primary one"]
    latency: Annotated[dict[str, LatencyTotals], SEED_KEYS,
                       "the latency ledger per checkpoint pair, keyed by checkpoint seed as a decimal string (below)"]
    latency_check: Annotated[LatencyCheck | None,
                             "drift flags and measurement settings of the ledger (below)"] = None
    policies: Annotated[tuple[Policy, ...], NONEMPTY,
                        "operating points at the primary price of every policy a comparison names (below)"]
    candidate: Annotated[str, "`name` of the candidate policy (the protocol's `[router] candidate`); must be one of "
                              "`policies`"]
    comparisons: Annotated[tuple[Comparison, ...], "paired candidate-minus-reference comparisons (below)"]
    gates: Annotated[tuple[Gate, ...], "declared gates with their verdicts (below)"]
    decision: Annotated[Decision | None, "the protocol's decision rule over the required gates (below); null when no "
                                         "gate is required"] = None
    price_sensitivity: Annotated[tuple[PricePoint, ...],
                                 "the comparisons and policy costs at each declared price, thresholds re-selected per "
                                 "price (below)"]
    frozen_price_sensitivity: Annotated[tuple[PricePoint, ...],
                                        "the same at each declared price with every threshold frozen at its "
                                        "primary-price value (below)"] = ()
    p90_sensitivity: Annotated[P90Sensitivity | None,
                               "the same at the primary price with every latency component at its p90 (below)"] = None
    matched_count: Annotated[MatchedCount | None, "matched-count random routing benchmark; null when not run"]
    capacity: Annotated[Capacity | None, "Medium-versus-Full capacity reversals (below)"]
    model_quality: Annotated[ModelQuality | None,
                             "how well the frozen models inform decisions on the audit states (below)"] = None
    clairvoyant: Annotated[Clairvoyant | None, "the realized-loss clairvoyant lower bound (below)"]
    gain: Annotated[Gain | None, "gap recovered, sweep metrics and probability of improvement, with intervals "
                                 "(below); null when the design has no Fixed Medium or clairvoyant"] = None
    serialization_audit: Annotated[tuple[ThresholdAudit, ...], "threshold replay audit rows (below)"]
    models: Annotated[tuple[Model, ...], "the frozen predictors (below)"]
    plan: Annotated[Plan | None, NO_NULL, "the plan the seal recorded, at the sealed size (below); absent when the seal "
                                          "records none"] = None

    def check(self, node: Node) -> None:
        policies = _unique(node["policies"], [p.name for p in self.policies])
        if self.candidate not in policies:
            raise node["candidate"].fail(f"{self.candidate!r} is not a listed policy")
        comparisons = _unique(node["comparisons"], [c.name for c in self.comparisons])
        for gate, entry in zip(self.gates, node["gates"].items()):
            for name, where in zip(gate.comparisons, entry["comparisons"].items()):
                if name not in comparisons:
                    raise where.fail(f"{name!r} is not a listed comparison")

    def policy(self, name: str) -> Policy | None:
        return next((p for p in self.policies if p.name == name), None)

    def comparison(self, name: str) -> Comparison | None:
        return next((c for c in self.comparisons if c.name == name), None)

    @property
    def candidate_policy(self) -> Policy:
        policy = self.policy(self.candidate)
        assert policy is not None  # checked on reading
        return policy


def _unique(entries: Node, names: list[str]) -> list[str]:
    for i, (name, entry) in enumerate(zip(names, entries.items())):
        if name in names[:i]:
            raise entry["name"].fail(f"duplicate name {name!r}")
    return names


#: Every record of the format by name, as the ``<!-- fields: NAME -->`` markers of the doc name them.
RECORDS: dict[str, type[Record]] = {cls.__name__: cls for cls in (
    Results, CreatedBy, ProtocolSummary, Design, Bank, LatencyTotals, LatencyCheck, LatencyFlag, LatencyMeasurement,
    Policy, PolicyCheckpoint, Comparison, Stepdown, SteppedBound, Interval, CheckpointInterval, BankPoint, ProfilePoint, BreakEvenPrice, Gate,
    Decision, PricePoint, Difference, P90Sensitivity, MatchedCount, Capacity, CapacityCheckpoint, StateCapacity,
    ModelQuality, CheckpointQuality, ModelFit, Clairvoyant, Gain, GapShare, Sweep, SweepPoint, SweepInterval, Improvement,
    StateProfile, ThresholdAudit, Model, Training, FrozenFit, WeightsFile, Plan, PlannedRate, PlannedComparison,
    SmallestSize, NeededSize)}


def check_results(results: Any) -> Results:
    """``results`` (a mapping as ``json.loads`` gives it) as :class:`Results`; raises
    :class:`ResultsError` naming the first field that does not follow ``wmaudit-results/1``."""
    return Results.from_node(Node(results, "results", error=ResultsError))


def results_text(results: Mapping[str, Any]) -> str:
    """The text of ``results.json`` for what inference computed: written from the records, and
    refused when the records do not describe every field of it (a field infer writes must be a
    field of the format)."""
    record = check_results(results)
    written = record.to_dict()
    if written != results:
        extra = sorted(set(results) ^ set(written)) or sorted(k for k in results if results[k] != written.get(k))
        raise ResultsError(f"results: {extra[0] if extra else 'a field'} is not described by the {FORMAT} records")
    return json.dumps(written, indent=2, sort_keys=True) + "\n"


def read_results(path: str | os.PathLike[str]) -> Results:
    """Read ``results.json`` and check it; raises :class:`ResultsError` naming the file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path}: {exc}") from None
    try:
        return check_results(data)
    except ResultsError as exc:
        raise ResultsError(f"{path}: {exc}") from None


def schema() -> dict[str, Any]:
    """The JSON Schema of ``wmaudit-results/1``, generated from the records."""
    return json_schema(Results, title=f"{FORMAT} inference results",
                       schema_id="https://wmaudit.invalid/schemas/wmaudit-results.json")


def schema_text() -> str:
    """:func:`schema` as ``results.schema.json`` holds it."""
    return json.dumps(schema(), indent=2, ensure_ascii=False) + "\n"


def render_docs(text: str) -> str:
    """``docs/results-format.md``'s text with every field table regenerated from the records."""
    return render_tables(text, RECORDS)


def main(argv: Sequence[str] | None = None) -> int:
    return regenerate("python -m wmaudit.results", FORMAT, schema_text, render_docs, SCHEMA_FILE, DOC_FILE, argv)


__all__ = [
    "FORMAT",
    "RECORDS",
    "Results",
    "ResultsError",
    "check_results",
    "read_results",
    "render_docs",
    "schema",
    "schema_text",
]

if __name__ == "__main__":
    sys.exit(main())
