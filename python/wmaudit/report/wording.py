"""Conclusions worded from the recorded numbers, within the protocol's claim guardrails.

Every sentence here is derived from :class:`wmaudit.results.Results` (``wmaudit-results/1``,
read and checked by :func:`wmaudit.results.check_results`): which policies the candidate is slower than,
which capacity wins where, whether a gap remains to the clairvoyant bound, which gates passed.
The protocol's "Claim guardrails" table lists wording that the evidence does not support;
:data:`FORBIDDEN_PHRASES` holds it (and a few neighbours), and :func:`find_forbidden` is what
:func:`wmaudit.report.write_report` runs over every report before it is put in place.

Rules the sentences follow:

* The router is never said to save compute. Against each fixed policy it is said to lower the
  priced decision objective only where its recorded cost is lower, and to be slower wherever its
  recorded latency is higher.
* Full is never called the better expert. When both capacities win on some states, the value of
  Full is state- and task-dependent; when one never loses, that is stated as a finite-audit
  observation.
* A positive clairvoyant gap is a gap that remains to the realized-loss clairvoyant lower bound
  (unavailable audit outcomes, zero router overhead); nothing is ever "near" an oracle.
* Gate verdicts are stated exactly as recorded. A failed gate is never offset by secondary
  comparisons, robustness rows or price-sensitivity points; those are labelled descriptive.
* Prices are a frozen primary compute price and separately declared sensitivity points.
* The scope sentence names the environment, backend, tasks and checkpoints the results hold for.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

from wmaudit.gates import KINDS as GATE_CRITERIA
from wmaudit.gates import rows_read
from wmaudit.gates import verdict as gate_verdict
from wmaudit.results import Comparison, Gate, Policy, Results

FORBIDDEN_PHRASES: tuple[str, ...] = (
    # "The router saves compute."
    "saves compute",
    "saving compute",
    "compute saving",
    "compute-saving",
    "reduces compute",
    "latency dominance",
    "dominates in latency",
    # "Full is the better expert."
    "better expert",
    # "The models are Blackwell-incomparable."
    "blackwell-incomparable",
    "blackwell incomparable",
    # "The router is near oracle."
    "near oracle",
    "near-oracle",
    "close to the oracle",
    "oracle-level",
    # "Prediction is universally superior to current state."
    "universally superior",
    # "The method generalizes to arbitrary world models."
    "generalizes to arbitrary",
    "generalises to arbitrary",
    # "We establish a continuous frontier."
    "continuous frontier",
    "pareto",
    # crossed sensitivity and benchmark tail fractions are not inferential statements
    "confidence interval",
    "statistically significant",
    "causally sufficient",
    "causal sufficiency",
    # a failed gate is never rescued
    "rescue",
    "nevertheless supports",
    "still supports",
)

_SPACE = re.compile(r"\s+")
_HYPHENS = str.maketrans({"\u2010": "-", "\u2011": "-", "\u2012": "-", "\u2013": "-", "\u00ad": ""})


def find_forbidden(text: str) -> list[str]:
    """The :data:`FORBIDDEN_PHRASES` occurring in ``text`` (case-insensitive, any whitespace
    between words, typographic hyphens read as ``-``), in the order of the tuple."""
    normal = _SPACE.sub(" ", text.translate(_HYPHENS)).lower()
    return [phrase for phrase in FORBIDDEN_PHRASES if phrase in normal]


# -- number formatting shared with the Markdown tables ------------------------------------------


def _clean(x: float) -> float:
    return float(x) + 0.0  # -0.0 -> 0.0


def num(x: float) -> str:
    """A cost, regret or difference: six decimals (the protocol's precision), or three
    significant digits in exponent form for non-zero values that would print as zero."""
    x = _clean(x)
    if x != 0.0 and abs(x) < 5e-7:
        return f"{x:.3e}"
    return f"{x:.6f}"


def signed(x: float) -> str:
    """A candidate-minus-reference difference with an explicit sign."""
    x = _clean(x)
    if x != 0.0 and abs(x) < 5e-7:
        return f"{x:+.3e}"
    return f"{x:+.6f}"


def ms(x: float) -> str:
    return f"{_clean(x):.3f}"


def pct(x: float | None) -> str:
    """A rate in [0, 1] as a percentage with one decimal; ``None`` as an en dash."""
    if x is None:
        return "–"
    x = _clean(x)
    return f"{100.0 * (0.0 if abs(x) < 1e-12 else x):.1f}%"


def price(x: float) -> str:
    return f"{_clean(x):g}"


def bound(x: float) -> str:
    """A gate bound as declared (``0``, ``-0.001``)."""
    return f"{_clean(x):g}"


def interval(low: float, high: float) -> str:
    return f"[{signed(low)}, {signed(high)}]"


def price_set(prices: Sequence[float]) -> str:
    return "{" + ", ".join(price(p) for p in prices) + "}"


def join(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    if len(items) == 2:
        return f"{items[0]} and {items[1]}"
    return ", ".join(items[:-1]) + f" and {items[-1]}"


# -- lookups --------------------------------------------------------------------------------------


def label(results: Results, name: str) -> str:
    """A policy's label, or its name where the results list no such policy."""
    p = results.policy(name)
    return p.label if p is not None and p.label else name


def comparison_label(results: Results, c: Comparison) -> str:
    return f"{label(results, c.candidate)} − {label(results, c.reference)}"


def _comparison_text(results: Results, name: str) -> str:
    c = results.comparison(name)
    return comparison_label(results, c) if c is not None else name


def primary_comparisons(results: Results) -> list[Comparison]:
    return [c for c in results.comparisons if c.primary]


def secondary_comparisons(results: Results) -> list[Comparison]:
    return [c for c in results.comparisons if not c.primary]


def gate_is_primary(results: Results, gate: Gate) -> bool:
    """A gate is primary when any comparison it tests is a primary comparison."""
    for name in gate.comparisons:
        c = results.comparison(name)
        if c is not None and c.primary:
            return True
    return False


def recompute_gate(results: Results, gate: Gate) -> str | None:
    """The verdict the recorded statistics imply (:func:`wmaudit.gates.verdict`, as inference and
    the release verifier decide it), or ``None`` when they do not determine one (a listed
    comparison is missing, or it has no rows of the kind the gate reads)."""
    needs = rows_read(gate.kind)
    statistics = []
    for name in gate.comparisons:
        c = results.comparison(name)
        if c is None:
            return None
        if needs is not None:
            rows = getattr(c, needs)
            if not rows or any(row.low is None for row in rows):
                return None
        statistics.append(c.gate_statistics())
    return gate_verdict(gate.kind, float(gate.bound), statistics)


def failed_gates(results: Results) -> list[Gate]:
    return [g for g in results.gates if g.verdict != "pass"]


def _other_prices(results: Results) -> list[float]:
    primary = float(results.primary_price)
    return [float(p) for p in results.price_grid if float(p) != primary]


# -- sentences ------------------------------------------------------------------------------------


def gate_sentences(results: Results) -> list[str]:
    """One sentence per declared gate with its recorded verdict, then the summary; a failed
    gate is stated as failed and never offset by anything else in the report."""
    gates = list(results.gates)
    if not gates:
        return ["No gates are declared in these results; every comparison below is descriptive."]
    out: list[str] = []
    for g in gates:
        names = join([_comparison_text(results, str(n)) for n in g.comparisons])
        role = "Primary gate" if gate_is_primary(results, g) else "Gate"
        if not g.required:
            role = "Separately reported criterion"
        detail = str(g.detail or "").strip().rstrip(".")
        sentence = (f"{role} {g.name} ({GATE_CRITERIA[g.kind]} {bound(g.bound)} for {names}): "
                    f"recorded verdict {g.verdict}")
        out.append(sentence + (f" ({detail})." if detail else "."))
        again = recompute_gate(results, g)
        if again is not None and again != g.verdict:
            out.append(f"Recomputing gate {g.name} from the recorded statistics gives {again}, which differs "
                       f"from the recorded verdict {g.verdict}; the recorded verdict is reported unchanged and "
                       f"the discrepancy should be investigated.")
    decision = results.decision
    if decision:
        out.append(f"The protocol's decision rule jointly requires {join([str(n) for n in decision.requires])}: "
                   f"recorded verdict {decision.verdict}.")
    failed = failed_gates(results)
    if not failed:
        out.append(f"All {len(gates)} declared gates pass as recorded." if len(gates) > 1
                   else "The single declared gate passes as recorded.")
    else:
        primary_failed = [g for g in failed if gate_is_primary(results, g) and g.required]
        out.append(f"{len(failed)} of {len(gates)} declared gates fail as recorded: "
                   f"{join([str(g.name) for g in failed])}.")
        if primary_failed:
            out.append("The primary gate result is a fail; secondary comparisons, per-checkpoint, per-bank and "
                       "per-profile rows, crossed sensitivity quantiles and compute-price sensitivity points are "
                       "descriptive and do not change that verdict.")
    return out


def comparison_sentences(results: Results) -> list[str]:
    """The primary comparisons with their intervals, bounds and checkpoint signs, then the
    secondary comparisons marked descriptive."""
    out: list[str] = []
    for c in primary_comparisons(results):
        direction = ("the candidate has the lower priced decision cost" if c.point < 0
                     else "the candidate does not have the lower priced decision cost")
        out.append(
            f"{comparison_label(results, c)} ({c.name}, primary): point estimate {signed(c.point)} "
            f"({direction}), 95% interval {interval(c.low, c.high)} ({c.scheme} percentile bootstrap, "
            f"{c.reps} replicates, seed {c.seed}), one-sided upper bound {signed(c.upper)} at quantile "
            f"{c.upper_quantile:g} ({family_words(c)})."
        )
        rows = c.per_checkpoint
        if rows:
            negative = [r for r in rows if r.point < 0]
            listed = ", ".join(f"{r.checkpoint}: {signed(r.point)}" for r in rows)
            lead = (f"All {len(rows)} fixed checkpoint-pair points are negative" if len(negative) == len(rows)
                    else f"{len(negative)} of {len(rows)} fixed checkpoint-pair points are negative")
            out.append(f"{lead} ({listed}); these are fixed-design diagnostics, not an interval over "
                       f"training randomness.")
        crossed = c.crossed
        if crossed:
            out.append(f"Its crossed sensitivity gives 2.5%–97.5% empirical sensitivity quantiles "
                       f"{interval(crossed.low, crossed.high)} (upper quantile {signed(crossed.upper)}) for "
                       f"the observed checkpoint distribution; they are not coverage statements for a broader "
                       f"checkpoint-generating population.")
    secondary = secondary_comparisons(results)
    if secondary:
        qualifier = ("descriptive; they do not change the recorded gate verdicts" if failed_gates(results)
                     else "descriptive")
        listed = "; ".join(f"{comparison_label(results, c)} ({c.name}) {signed(c.point)} "
                           f"{interval(c.low, c.high)}" for c in secondary)
        out.append(f"Secondary comparisons ({qualifier}): {listed}.")
    return out


def _fixed_policies(results: Results) -> list[Policy]:
    return [p for p in results.policies if p.kind == "fixed" and p.name != results.candidate]


def _group(results: Results, members: Sequence[Policy], fixed_count: int) -> str:
    if len(members) == fixed_count == 2:
        return "both fixed policies"
    if len(members) == fixed_count > 2:
        return f"all {fixed_count} fixed policies"
    return join([str(p.label) for p in members])


def latency_sentences(results: Results) -> list[str]:
    """Priced objective against raw latency, policy by policy: the candidate "lowers the priced
    decision objective but is slower than" exactly the fixed policies for which both hold."""
    cand = results.candidate_policy
    c_label = str(cand.label)
    lam = price(results.primary_price)
    fixed = _fixed_policies(results)
    if not fixed:
        return [f"No fixed policy is recorded, so {c_label}'s latency is not compared with a fixed policy."]
    x, cost = float(cand.latency_ms), float(cand.cost)
    cheaper = [p for p in fixed if cost < float(p.cost)]
    slower = [p for p in fixed if x > float(p.latency_ms)]
    cheaper_slower = [p for p in fixed if p in cheaper and p in slower]
    cheaper_faster = [p for p in fixed if p in cheaper and p not in slower]
    dearer_slower = [p for p in fixed if p not in cheaper and p in slower]
    dearer_faster = [p for p in fixed if p not in cheaper and p not in slower]

    def costs(ps: Sequence[Policy]) -> str:
        return ", ".join(f"{p.label} {num(p.cost)}" for p in ps)

    def lats(ps: Sequence[Policy]) -> str:
        return ", ".join(f"{p.label} {ms(p.latency_ms)} ms" for p in ps)

    out: list[str] = []
    if cheaper_slower:
        out.append(
            f"At the frozen primary price λ = {lam} per ms, {c_label} lowers the priced decision objective but is "
            f"slower than {_group(results, cheaper_slower, len(fixed))}: its decision cost is {num(cost)} against "
            f"{costs(cheaper_slower)}, while its mean latency is {ms(x)} ms against {lats(cheaper_slower)}; the "
            f"lower cost comes from lower decision regret, not from lower latency."
        )
    if cheaper_faster:
        out.append(
            f"{c_label} also has a lower priced decision cost ({num(cost)}) than {costs(cheaper_faster)} at "
            f"λ = {lam} per ms, with a lower measured mean latency ({ms(x)} ms against {lats(cheaper_faster)}); "
            f"that is a comparison of measured latency components on the recorded stack, not synchronized "
            f"end-to-end deployment timing."
        )
    if dearer_slower:
        out.append(
            f"{c_label} does not lower the priced decision objective relative to "
            f"{_group(results, dearer_slower, len(fixed))} at λ = {lam} per ms ({num(cost)} against "
            f"{costs(dearer_slower)}) and is slower than it ({ms(x)} ms against {lats(dearer_slower)})."
            if len(dearer_slower) == 1 else
            f"{c_label} does not lower the priced decision objective relative to "
            f"{_group(results, dearer_slower, len(fixed))} at λ = {lam} per ms ({num(cost)} against "
            f"{costs(dearer_slower)}) and is slower than them ({ms(x)} ms against {lats(dearer_slower)})."
        )
    if dearer_faster:
        out.append(
            f"{c_label} has lower measured mean latency than {join([str(p.label) for p in dearer_faster])} "
            f"({ms(x)} ms against {lats(dearer_faster)}) but does not lower the priced decision objective "
            f"relative to it at λ = {lam} per ms ({num(cost)} against {costs(dearer_faster)})."
        )
    others = [p for p in results.policies
              if p.kind not in ("fixed", "bound") and p.name != results.candidate
              and x > float(p.latency_ms)]
    if others:
        out.append(f"{c_label} is also slower than the {join([str(p.label) for p in others])} reference "
                   f"polic{'y' if len(others) == 1 else 'ies'} ({lats(others)}).")
    return out


def kappa_sentences(results: Results) -> list[str]:
    ledger = results.latency
    if not ledger:
        return []
    kappas = [float(v.kappa) for v in ledger.values()]
    mean = math.fsum(kappas) / len(kappas)
    lam = float(results.primary_price)
    role = ("a duplication penalty that a sequential router must overcome against standalone Full"
            if mean > 0 else "not a duplication penalty in these measurements")
    return [f"The signed sequential-to-standalone Full latency gap κ = s_G + d_F − c_F averages {ms(mean)} ms "
            f"over the {len(kappas)} checkpoint pairs (priced λκ = {num(lam * mean)} at λ = {price(lam)} per ms); "
            f"it is {role}."]


def capacity_sentences(results: Results) -> list[str]:
    """Capacity reversals: "the value of Full is state- and task-dependent" when both win on
    some states; a one-sided ordering is stated as a finite-audit observation only."""
    cap = results.capacity
    if not cap:
        return []
    fb, mb, tie = float(cap.full_better_rate), float(cap.medium_better_rate), float(cap.tie_rate)
    rows = cap.per_checkpoint
    per = "; ".join(f"{r.checkpoint}: Full {pct(r.full_better_rate)}, Medium {pct(r.medium_better_rate)}"
                    for r in rows)
    per_text = f" Per checkpoint pair: {per}." if per else ""
    out: list[str] = []
    if fb > 0 and mb > 0:
        out.append(
            f"The value of Full is state- and task-dependent: over (checkpoint pair, state, task) rows, Full has "
            f"the lower decision regret on {pct(fb)} of rows and Medium on {pct(mb)} (ties {pct(tie)}), so both "
            f"fixed capacities win on substantial subsets.{per_text}"
        )
        out.append("Capacity ordering reverses empirically for the evaluated decision families; these realized "
                   "reversals do not by themselves establish value available to the deployed routing interface.")
        return out
    within = [r for r in rows if float(r.medium_better_rate) > 0 and float(r.full_better_rate) > 0]
    if fb > 0 and mb == 0:
        out.append(f"In this finite audit Medium never has the lower decision regret (Full lower on "
                   f"{pct(fb)} of rows, ties {pct(tie)}); this is an observation for these tasks, states and "
                   f"checkpoint pairs only.{per_text}")
    elif mb > 0 and fb == 0:
        out.append(f"In this finite audit Full never has the lower decision regret (Medium lower on "
                   f"{pct(mb)} of rows, ties {pct(tie)}); this is an observation for these tasks, states and "
                   f"checkpoint pairs only.{per_text}")
    else:
        out.append(f"Medium and Full have equal decision regret on every row of this audit "
                   f"(ties {pct(tie)}).{per_text}")
    if within:
        out.append(f"Within checkpoint pairs {join([str(r.checkpoint) for r in within])} both capacities win on "
                   f"some states, so the value of Full is state- and task-dependent there.")
    return out


def clairvoyant_sentences(results: Results) -> list[str]:
    cv = results.clairvoyant
    if not cv:
        return []
    cand = results.candidate_policy
    gap, bound = float(cv.gap), float(cv.cost)
    what = "which uses unavailable audit outcomes and zero router overhead"
    if gap > 0:
        share = f" ({pct(gap / float(cand.cost))} of the candidate's cost)" if float(cand.cost) > 0 else ""
        return [f"A gap of {num(gap)}{share} remains to the realized-loss clairvoyant lower bound ({num(bound)}, "
                f"against {num(cand.cost)} for {cand.label}), {what}; the bound is not the Bayes interface "
                f"oracle, and the gap mixes unavailable realized information, policy estimation error and "
                f"protocol-overhead differences."]
    return [f"The recorded gap to the realized-loss clairvoyant reference ({num(bound)}), {what}, is "
            f"{signed(gap)}, not positive; a reference built from realized outcomes with zero router overhead "
            f"should not lie above a deployable policy's cost, so this should be checked against the latency "
            f"ledger rather than read as oracle performance."]


def matched_count_sentences(results: Results) -> list[str]:
    m = results.matched_count
    if not m:
        return []
    return [f"Against {m.draws} matched-count random routing draws (mean cost {num(m.random_mean)}, "
            f"candidate {num(m.candidate_cost)}), the plus-one benchmark tail fraction is {m.p_bench:.5f}; "
            f"it is descriptive relative to the specified random-policy generator, not a design-based p-value, "
            f"and it is not part of the inferential family."]


def price_sentences(results: Results) -> list[str]:
    """Sign of every recorded difference at each declared price, with the frozen primary price
    named; no statement is made between or beyond the declared points."""
    lam = float(results.primary_price)
    others = _other_prices(results)
    out = [f"Prices: the results use a frozen primary compute price and separately declared sensitivity points "
           f"(primary λ = {price(lam)} per ms; sensitivity λ ∈ {price_set(others)}); nothing is claimed between or "
           f"beyond these points."]
    points = list(results.price_sensitivity or [])
    if not points:
        return out
    names: list[str] = []
    for c in results.comparisons:
        if any(c.name in pt.differences for pt in points):
            names.append(c.name)
    for pt in points:
        for name in pt.differences:
            if name not in names:
                names.append(name)
    for name in names:
        rows = [(float(pt.price), pt.differences[name]) for pt in points if name in pt.differences]
        neg = [p for p, d in rows if d.point < 0]
        nonneg = [p for p, d in rows if d.point >= 0]
        found = results.comparison(name)
        what = f"{comparison_label(results, found)} ({name})" if found is not None else name
        if neg and nonneg:
            sign = (f"is negative (favours the candidate) at λ ∈ {price_set(neg)} and zero or positive at "
                    f"λ ∈ {price_set(nonneg)}")
        elif neg:
            sign = f"is negative (favours the candidate) at every declared point λ ∈ {price_set(neg)}"
        else:
            sign = f"is zero or positive (does not favour the candidate) at every declared point λ ∈ {price_set(nonneg)}"
        out.append(f"{what} {sign}.")
    flags = {bool(pt.thresholds_reselected) for pt in points}
    if flags == {True}:
        out.append("Thresholds were re-selected on validation data separately at each declared price.")
    elif flags == {False}:
        out.append("Thresholds were held at their primary-price values at every declared price; a favourable "
                   "router-versus-router difference there does not assert dominance over fixed policies.")
    else:
        fixed_at = [float(pt.price) for pt in points if not pt.thresholds_reselected]
        out.append(f"Thresholds were re-selected at some declared prices and held at their primary-price values at "
                   f"λ ∈ {price_set(fixed_at)}.")
    if failed_gates(results):
        out.append("These sensitivity points do not change the gate verdicts recorded at the primary price.")
    return out


def is_table(results: Results) -> bool:
    """Whether the audit started from a user's table of logged outcomes (no simulator)."""
    return results.protocol.environment == "table"


def state_noun(results: Results) -> str:
    """What one resampled unit is called: a simulator's physical state, a table's state (a
    logged query or episode)."""
    return "state" if is_table(results) else "physical state"


def scope_sentence(results: Results) -> str:
    proto, design = results.protocol, results.design
    seeds = ", ".join(str(s) for s in design.checkpoints)
    banks = design.banks
    bank_text = (" in " + join([f"{b.name} ({b.states})" for b in banks]) if len(banks) > 1 else "")
    profiles = design.task_profiles
    profile_text = f" (profiles: {', '.join(str(p) for p in profiles)})" if profiles else ""
    return (f"Scope: these results hold for the {proto.environment} environment on the {proto.backend} "
            f"backend, these {design.tasks} tasks{profile_text}, these {len(design.checkpoints)} frozen "
            f"checkpoint pairs (seeds {seeds}) and these {design.states} audit states{bank_text}, with the "
            + ("logged outcomes and latencies recorded here; they are not evidence about other models, other query "
               "distributions, other tasks or checkpoints, or a deployment whose latencies differ."
               if is_table(results) else
               "candidate action sets and latency ledger recorded here; they are not evidence about arbitrary world "
               "models, other environments or backends, other tasks or checkpoints, or closed-loop deployment."))


def latency_check_sentences(results: Results) -> list[str]:
    check = results.latency_check
    if not check or not check.flags:
        return []
    listed = "; ".join(f"{f.component} {', '.join(ms(v) for v in f.medians_ms.values())} ms"
                       for f in check.flags)
    return [f"The latency ledger flags components of one architecture whose medians differ by more than "
            f"{100 * float(check.threshold):.0f}% across checkpoint pairs ({listed}); the priced costs carry that "
            f"measurement difference."]


def state_capacity_sentences(results: Results) -> list[str]:
    state = results.capacity.state_level if results.capacity else None
    if not state:
        return []
    noun = state_noun(results)
    return [f"Per unique {noun} (tasks and checkpoint pairs averaged within the state, decision cost at the "
            f"primary price), Full is cheaper on {pct(state.full_better_rate)} of the {state.states:,} states and "
            f"Medium on {pct(state.medium_better_rate)}; neither fixed capacity is a statewise oracle in this audit."
            if state.full_better_rate > 0 and state.medium_better_rate > 0 else
            f"Per unique {noun} (tasks and checkpoint pairs averaged, decision cost at the primary price), Full "
            f"is cheaper on {pct(state.full_better_rate)} and Medium on {pct(state.medium_better_rate)} of the "
            f"{state.states:,} states; this is an observation for these states only."]


def break_even_sentences(results: Results) -> list[str]:
    """λ* of each primary comparison with frozen thresholds; what a crossing means and what it
    does not (it is a property of the frozen policies, not of re-selected thresholds)."""
    out = []
    for c in primary_comparisons(results):
        b = c.break_even
        if not b:
            continue
        what = f"{comparison_label(results, c)} ({c.name})"
        if b.price is not None:
            bounds = f" (95% interval of the replicate roots [{b.low:.4g}, {b.high:.4g}])" if b.low is not None else ""
            out.append(f"With thresholds frozen at their primary-price values, {what} changes sign at the break-even "
                       f"price λ* = {b.price:.4g} per ms{bounds}: the candidate's regret advantage "
                       f"{signed(b.regret_difference)} is used up by its extra latency {b.latency_difference_ms:+.4f} ms.")
        else:
            out.append(f"With thresholds frozen at their primary-price values, {what} has no break-even price: "
                       f"{b.status.removeprefix('no crossing: ')} (regret difference {signed(b.regret_difference)}, "
                       f"latency difference {b.latency_difference_ms:+.4f} ms).")
    return out


def model_quality_sentences(results: Results) -> list[str]:
    """How much the frozen models inform decisions: their regret against a uniformly random
    candidate's, per checkpoint pair."""
    q = results.model_quality
    if not q or not q.per_checkpoint or q.random_candidate_regret <= 0:
        return []
    random = float(q.random_candidate_regret)
    parts = "; ".join(f"{row.checkpoint}: Medium {float(row.medium.regret) / random:.2f}, "
                      f"Full {float(row.full.regret) / random:.2f}" for row in q.per_checkpoint)
    return [f"Model quality: as fractions of a uniformly random candidate's regret ({num(random)}), the frozen models' "
            f"audit regrets are {parts} (per checkpoint pair); lower means the predictions inform decisions more."]


def conclusions(results: Results) -> list[str]:
    """Every conclusion sentence of the report, in order: gates, primary and secondary
    comparisons, priced objective against latency, κ, break-even prices, capacity reversals,
    model quality, clairvoyant gap, matched-count benchmark, prices, scope."""
    return [
        *gate_sentences(results),
        *comparison_sentences(results),
        *latency_sentences(results),
        *kappa_sentences(results),
        *latency_check_sentences(results),
        *break_even_sentences(results),
        *capacity_sentences(results),
        *state_capacity_sentences(results),
        *model_quality_sentences(results),
        *clairvoyant_sentences(results),
        *matched_count_sentences(results),
        *price_sentences(results),
        scope_sentence(results),
    ]


__all__ = [
    "FORBIDDEN_PHRASES",
    "break_even_sentences",
    "latency_check_sentences",
    "model_quality_sentences",
    "state_capacity_sentences",
    "capacity_sentences",
    "clairvoyant_sentences",
    "comparison_sentences",
    "conclusions",
    "correction_words",
    "crossed_level",
    "family_words",
    "find_forbidden",
    "gate_sentences",
    "kappa_sentences",
    "latency_sentences",
    "matched_count_sentences",
    "price_sentences",
    "scope_sentence",
]


def family_words(c: Comparison) -> str:
    """How a comparison's upper bound is corrected, in words."""
    d = c.stepdown
    if c.correction != "romano-wolf" or d is None:
        return f"family of {c.family_size}"
    tested = "no upper-bound gate, never rejected" if d.hypothesis_bound is None else (
        f"{'rejected' if d.rejected else 'not rejected'} against {d.hypothesis_bound:g}")
    return (f"Romano–Wolf stepdown over the family of {c.family_size}, decided at step {d.step}, {tested}; "
            f"Bonferroni's level would be {d.bonferroni_upper_quantile:g}")


def correction_words(comparisons: Sequence[Comparison]) -> str:
    """The family correction of ``comparisons``' upper bounds, for the table's caption."""
    if any(c.correction == "romano-wolf" for c in comparisons):
        return ("Romano–Wolf stepdown over the family, on the same replicates: each level is at most Bonferroni's "
                "1 − α/m and steps down as hypotheses are rejected")
    return "Bonferroni over the family"


def crossed_level(c: Comparison) -> float:
    """The quantile level of ``c``'s crossed upper sensitivity quantile."""
    d = c.stepdown
    return d.crossed.level if d is not None and d.crossed is not None else c.upper_quantile
