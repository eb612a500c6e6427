"""The ``report.md`` of an audit: tables, embedded figures, guardrailed conclusions.

:func:`render_markdown` turns :class:`wmaudit.results.Results` (``wmaudit-results/1``, read and
checked by :func:`~wmaudit.results.check_results`) into Markdown text, one function per section.
Rendering is a pure function of its input: no dates, no paths outside the report, numbers at
fixed precision, so the same results give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from wmaudit import gates
from wmaudit.report import wording as w
from wmaudit.results import LATENCY_FIELDS, BankPoint, Comparison, PricePoint, ProfilePoint, Results

# -- rendering ------------------------------------------------------------------------------------


def _cell(v: Any) -> str:
    return " ".join(str(v).split()).replace("|", "\\|")


def _code(v: Any) -> str:
    """Inline code; a table cell escapes its pipes afterwards (GFM reads ``\\|`` in code spans too)."""
    text = " ".join(str(v).split()).replace("`", "'")
    return f"`{text}`"


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]], align: str) -> list[str]:
    """A GitHub-flavoured Markdown table; ``align`` holds one of ``l``/``r`` per column."""
    marks = {"l": "---", "r": "---:"}
    out = ["| " + " | ".join(_cell(h) for h in headers) + " |",
           "|" + "|".join(marks[a] for a in align) + "|"]
    out += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return out + [""]


def _thousands(n: int) -> str:
    return f"{n:,}"


def _gates_for(results: Results, name: str) -> str:
    hits = [f"{g.name}: {g.verdict}" for g in results.gates if name in g.comparisons]
    return "; ".join(hits) if hits else "–"


def _comparison_table(results: Results, comps: Sequence[Comparison]) -> list[str]:
    rows = [[c.name, w.comparison_label(results, c), c.scheme, c.reps, c.seed, w.signed(c.point),
             w.interval(c.low, c.high), w.signed(c.upper), f"{c.upper_quantile:g}", c.family_size,
             _gates_for(results, c.name)] for c in comps]
    return _table(["Comparison", "Candidate − reference", "Scheme", "Reps", "Seed", "Point", "95% interval",
                   "One-sided upper", "Upper quantile", "Family", "Gates (recorded)"], rows, "lllrrrlrrrl")


def _policy_rows(results: Results) -> list[list[Any]]:
    rows = []
    for p in results.policies:
        name = p.label + (" (candidate)" if p.name == results.candidate else "")
        rows.append([name, _code(p.name), p.kind, w.num(p.regret), w.ms(p.latency_ms), w.num(p.cost),
                     w.pct(p.escalation_rate)])
    return rows


def _figure_section(figures: Sequence[tuple[str, str, str]]) -> list[str]:
    out = ["## Figures", ""]
    if not figures:
        return out + ["No figures were rendered.", ""]
    for stem, title, caption in figures:
        out += [f"### {title}", "", f"![{title}](figures/{stem}.png)", "",
                f"{caption} Vector version: [figures/{stem}.svg](figures/{stem}.svg).", ""]
    return out


def _header(r: Results) -> list[str]:
    proto = r.protocol
    lam_text = w.price(float(r.primary_price))
    cand = r.candidate_policy
    lines: list[str] = [f"# Audit report: {_cell(proto.id)}", ""]
    if proto.description:
        lines += [_cell(proto.description), ""]
    lines += _table(["Field", "Value"], [
        ["Protocol", _code(proto.id)],
        ["Protocol SHA-256", _code(proto.sha256)],
        ["Environment", proto.environment],
        ["Backend", proto.backend],
        ["Results format", _code(r.format)],
        ["Candidate policy", f"{cand.label} ({_code(cand.name)})"],
    ], "ll")
    units = f" ({proto.units})" if proto.units else ""
    candidates = f"{proto.candidates} candidate actions" if proto.candidates else "its candidate actions"
    unit = "one logged state, one task" if w.is_table(r) else f"one physical state, one task, {candidates}"
    lines += [f"Conventions: regret is in task-loss units{units}; latency is in milliseconds per decision unit ({unit}); "
              f"decision cost is regret + λ × latency at the "
              f"frozen primary price λ = {lam_text} per ms. Every difference is candidate minus reference, so "
              "negative values favour the candidate.", ""]
    return lines


def _design(r: Results) -> list[str]:
    design, lam = r.design, float(r.primary_price)
    lam_text = w.price(lam)
    lines = ["## Design", ""]
    lines += _table(["Item", "Value"], [
        ["Audit states", _thousands(int(design.states))],
        ["Tasks", design.tasks],
        ["Checkpoint pairs (seeds)", f"{len(design.checkpoints)} ({', '.join(str(s) for s in design.checkpoints)})"],
        ["Task profiles", ", ".join(str(p) for p in design.task_profiles) or "–"],
        ["Primary price λ (per ms)", lam_text],
        ["Declared price grid (per ms)", ", ".join(w.price(p) for p in r.price_grid) or "–"],
    ], "ll")
    if design.banks:
        lines += _table(["Bank", "States"], [[b.name, _thousands(int(b.states))] for b in design.banks], "lr")
    return lines


def _operating_points(r: Results) -> list[str]:
    design, lam = r.design, float(r.primary_price)
    lam_text = w.price(lam)
    lines = ["## Policy operating points", "", f"### Aggregate (λ = {lam_text} per ms)", ""]
    lines += _table(["Policy", "Name", "Kind", "Regret", "Latency (ms)", f"Decision cost at λ = {lam_text}",
                     "Escalation"], _policy_rows(r), "lllrrrr")
    per = [[row.checkpoint, p.label, w.num(row.regret), w.ms(row.latency_ms), w.num(row.cost),
            w.pct(row.escalation_rate)]
           for p in r.policies for row in p.per_checkpoint]
    per.sort(key=lambda row: (design.checkpoints.index(row[0]) if row[0] in design.checkpoints
                              else len(design.checkpoints), row[0]))
    if per:
        lines += ["### Per checkpoint pair", ""]
        lines += _table(["Checkpoint", "Policy", "Regret", "Latency (ms)", "Decision cost", "Escalation"], per,
                        "rlrrrr")
    return lines


def _comparisons_and_gates(r: Results) -> list[str]:
    lines: list[str] = []
    primary, secondary = w.primary_comparisons(r), w.secondary_comparisons(r)
    lines += ["## Primary comparisons", ""]
    if primary:
        lines += ["Intervals are 2.5%–97.5% percentile-bootstrap intervals under the recorded resampling scheme; the "
                  f"one-sided upper bound is the bootstrap quantile at the listed level ({w.correction_words(primary)}). "
                  "They are approximate statements conditional on the fixed tasks, banks and checkpoint pairs.", ""]
        lines += _comparison_table(r, primary)
    else:
        lines += ["No primary comparison is recorded.", ""]
    lines += ["### Gate verdicts", ""]
    if r.gates:
        gate_rows = []
        for g in r.gates:
            again = w.recompute_gate(r, g)
            role = "primary" if w.gate_is_primary(r, g) else "secondary"
            gate_rows.append([g.name, role if g.required else f"{role}, not required",
                              f"{gates.KINDS[g.kind]} {w.bound(g.bound)}", ", ".join(g.comparisons),
                              g.verdict.upper(), again or "–", g.detail or "–"])
        lines += _table(["Gate", "Role", "Criterion", "Comparisons", "Recorded verdict",
                         "Recomputed from recorded statistics", "Detail"], gate_rows, "lllllll")
        decision = r.decision
        if decision:
            lines += [f"Decision rule: every required gate jointly ({', '.join(decision.requires)}): "
                      f"**{decision.verdict.upper()}**.", ""]
        lines += ["Verdicts are reported exactly as recorded. Secondary comparisons, robustness rows and "
                  "compute-price sensitivity points below are descriptive and do not change them.", ""]
    else:
        lines += ["No gates are declared.", ""]
    lines += ["## Secondary comparisons", ""]
    lines += _comparison_table(r, secondary) if secondary else ["No secondary comparison is recorded.", ""]
    return lines


def _crossed(r: Results) -> list[str]:
    lines = ["## Crossed sensitivity (empirical sensitivity quantiles)", "",
             f"The crossed sensitivity resamples checkpoint positions and one common {w.state_noun(r)} index vector "
             "shared across the sampled positions. Its 2.5%–97.5% values are empirical sensitivity quantiles for "
             "the observed checkpoint distribution, not coverage statements for a broader checkpoint-generating "
             "population.", ""]
    crossed = [(c, c.crossed) for c in r.comparisons if c.crossed]
    if crossed:
        lines += _table(["Comparison", "Role", "Point", "2.5%–97.5% empirical sensitivity quantiles",
                         "Upper empirical sensitivity quantile"],
                        [[c.name, "primary" if c.primary else "secondary", w.signed(x.point), w.interval(x.low, x.high),
                          f"{w.signed(x.upper)} (at {w.crossed_level(c):g})"] for c, x in crossed],
                        "llrlr")
    else:
        lines += ["No crossed sensitivity is recorded.", ""]
    return lines


def _maybe_interval(row: BankPoint | ProfilePoint) -> str:
    return w.interval(row.low, row.high) if row.low is not None and row.high is not None else "–"


def _break_even(r: Results) -> list[str]:
    lines = ["## Break-even compute price", "",
             "With every threshold frozen at its primary-price value, a candidate-minus-reference difference is "
             "linear in the price: D(λ) = ΔRegret + λ·ΔLatency. Where the candidate is slower and better at λ = 0, "
             "its advantage is used up at λ* = −ΔRegret/ΔLatency. The interval is the 2.5%–97.5% range of the "
             "replicate roots under the primary scheme (numerator and denominator from the same resampled states).",
             ""]
    rows = []
    for c in w.primary_comparisons(r):
        b = c.break_even
        if not b:
            continue
        price = f"{b.price:.4g}" if b.price is not None else "–"
        bounds = f"[{b.low:.4g}, {b.high:.4g}]" if b.low is not None else "–"
        rows.append([c.name, w.signed(b.regret_difference), f"{b.latency_difference_ms:+.4f}", price, bounds,
                     b.status, f"{b.replicates_crossing:,} / {b.reps:,}"])
    lines += (_table(["Comparison", "ΔRegret", "ΔLatency (ms)", "λ* (per ms)", "95% interval of λ*", "Status",
                      "Replicates crossing"], rows, "lrrrrll") if rows else ["No break-even price is recorded.", ""])
    return lines


def weak_models(r: Results) -> list[str]:
    """One line per weak frozen model (capacity and checkpoint pair), saying why: its
    validation-selected epoch is the last of its budget (validation error still falling), a
    calibrated R² below zero on the audit states (worse than predicting the field's mean), or an
    audit regret no better than a uniformly random candidate's. From what develop and infer
    already record (``models[].training``, ``model_quality``)."""
    reasons: dict[tuple[str, int], list[str]] = {}
    for model in r.models:
        for t in model.training:
            if int(t.selected_epoch) >= int(t.epochs):
                reasons.setdefault((model.capacity, int(t.checkpoint)), []).append(
                    f"the selected epoch is {t.selected_epoch} of its {t.epochs}-epoch budget (validation error was "
                    "still falling at the cap: a larger `models.epochs` may help)")
    q = r.model_quality
    if q:
        random = float(q.random_candidate_regret)
        for row in q.per_checkpoint:
            for capacity, m in (("medium", row.medium), ("full", row.full)):
                why = reasons.setdefault((capacity, int(row.checkpoint)), [])
                negative = [f"{f} {float(v):.3f}" for f, v in m.r2.items() if v is not None and float(v) < 0]
                if negative:
                    why.append(f"calibrated R² below zero ({', '.join(negative)}): worse than predicting each "
                               "field's mean")
                if float(m.regret) >= random:
                    why.append(f"its audit regret {w.num(m.regret)} is no better than a uniformly random "
                               f"candidate's ({w.num(random)})")
    order = {c: k for k, c in enumerate(("medium", "full"))}
    return [f"{capacity.capitalize()}, checkpoint {checkpoint}: {'; '.join(why)}."
            for (capacity, checkpoint), why in sorted(reasons.items(), key=lambda kv: (order.get(kv[0][0], 2), kv[0][1]))
            if why]


def _weak_models(r: Results) -> list[str]:
    flagged = weak_models(r)
    lines = ["### Weak models", ""]
    if not flagged:
        return lines + ["No frozen model is flagged (none was selected at its epoch budget, none has a calibrated R² "
                        "below zero, none is no better than a random candidate).", ""]
    return lines + [f"- **Weak model** — {_cell(line)}" for line in flagged] + [""]


def _model_quality(r: Results) -> list[str]:
    lines = ["## Model quality", ""]
    q = r.model_quality
    if not q:
        return lines + ["No model-quality record is recorded.", ""] + _weak_models(r)
    recorded = q.per_checkpoint[0].medium.r2 if q.per_checkpoint else {}
    fields = [f for f in [*q.fields, "orientation"] if f in recorded]
    fields += sorted(set(recorded) - set(fields))
    random = float(q.random_candidate_regret)
    lines += [f"On the audit states a uniformly random candidate has mean regret {w.num(random)} (the exact expectation "
              "over the candidates); the oracle candidate has zero. R² is of the calibrated physical consequence the "
              "decision uses, per field over (state, candidate) rows; agreement is the share of (state, task) rows on "
              "which the model picks the oracle candidate.", ""]
    rows = []
    for row in q.per_checkpoint:
        for capacity, m in (("medium", row.medium), ("full", row.full)):
            rows.append([row.checkpoint, capacity.capitalize(), w.num(m.regret),
                         f"{float(m.regret) / random:.3f}" if random > 0 else "–", w.pct(m.oracle_agreement),
                         *[f"{m.r2[f]:.3f}" if m.r2[f] is not None else "–" for f in fields]])
        rows.append([row.checkpoint, "clairvoyant (Medium or Full)", w.num(row.clairvoyant_regret),
                     f"{float(row.clairvoyant_regret) / random:.3f}" if random > 0 else "–", "–", *["–"] * len(fields)])
    lines += _table(["Checkpoint", "Model", "Regret", "÷ random-candidate regret", "Oracle agreement",
                     *[f"R² {f}" for f in fields]], rows, "ll" + "r" * (3 + len(fields)))
    return lines + _weak_models(r)


def _robustness(r: Results) -> list[str]:
    lines = ["## Robustness rows", "", "### Per checkpoint pair", "",
             "Fixed-design diagnostics: each row is one frozen checkpoint pair, not a draw from a population of "
             "training runs.", ""]
    rows: list[list[Any]] = [[c.name, row.checkpoint, w.signed(row.point), w.interval(row.low, row.high),
             "yes" if row.point < 0 else "no"] for c in r.comparisons for row in c.per_checkpoint]
    lines += (_table(["Comparison", "Checkpoint", "Point", "95% interval", "Point negative"], rows, "lrrll")
              if rows else ["No per-checkpoint rows are recorded.", ""])
    banks = [[c.name, row.bank, w.signed(row.point), _maybe_interval(row)] for c in r.comparisons for row in c.per_bank]
    profiles = [[c.name, row.profile, w.signed(row.point), _maybe_interval(row)] for c in r.comparisons
                for row in c.per_profile]
    for key, what, rows in (("per_bank", "bank", banks), ("per_profile", "profile", profiles)):
        lines += [f"### Per {'bank' if what == 'bank' else 'task profile'}", ""]
        lines += (_table(["Comparison", what.capitalize(), "Point", "95% interval (unadjusted)"], rows, "llrr")
                  if rows else [f"No {key.replace('_', '-')} rows are recorded.", ""])
    lines += ["### Per-state heterogeneity", "",
              f"State effects are task- and checkpoint-averaged candidate-minus-reference differences per "
              f"{w.state_noun(r)}.", ""]
    rows = []
    for c in r.comparisons:
        e = np.asarray(c.state_effects, dtype=np.float64)
        if e.size == 0:
            continue
        rows.append([c.name, _thousands(int(e.size)), w.signed(float(e.mean())), w.pct(float(np.mean(e < 0))),
                     w.pct(float(np.mean(e > 0))), w.signed(float(e.min())), w.signed(float(np.median(e))),
                     w.signed(float(e.max()))])
    lines += (_table(["Comparison", "States", "Mean state effect", "States < 0 (favour candidate)",
                      "States > 0 (favour reference)", "Min", "Median", "Max"], rows, "lrrrrrrr")
              if rows else ["No state effects are recorded.", ""])
    return lines


def _sensitivity_tables(r: Results, points: Sequence[PricePoint], title: str) -> list[str]:
    lam = float(r.primary_price)
    comp_names = [c.name for c in r.comparisons if any(c.name in pt.differences for pt in points)]
    comp_names += sorted({n for pt in points for n in pt.differences} - set(comp_names))
    rows = []
    for pt in points:
        row: list[Any] = [w.price(pt.price) + (" (primary)" if float(pt.price) == lam else ""),
                          "re-selected" if pt.thresholds_reselected else "fixed at primary"]
        for n in comp_names:
            d = pt.differences.get(n)
            row.append(f"{w.signed(d.point)} {w.interval(d.low, d.high)}" if d else "–")
        rows.append(row)
    lines = [f"### Candidate − reference differences, {title}", ""]
    lines += _table(["λ (per ms)", "Thresholds", *comp_names], rows, "ll" + "r" * len(comp_names))
    pol_names = [p.name for p in r.policies if any(p.name in pt.costs for pt in points)]
    pol_names += sorted({n for pt in points for n in pt.costs} - set(pol_names))
    if pol_names:
        rows = [[w.price(pt.price)] + [w.num(pt.costs[n]) if n in pt.costs else "–" for n in pol_names]
                for pt in points]
        lines += [f"### Policy decision costs, {title}", ""]
        lines += _table(["λ (per ms)", *[w.label(r, n) for n in pol_names]], rows, "r" * (1 + len(pol_names)))
    return lines


def _prices(r: Results) -> list[str]:
    lam_text = w.price(float(r.primary_price))
    lines = ["## Compute-price sensitivity", "",
             f"A frozen primary compute price (λ = {lam_text} per ms) and separately declared sensitivity points; "
             "nothing is claimed between or beyond the listed prices. With thresholds re-selected on validation at "
             "each price, each point is a different frozen policy; with thresholds fixed at their primary-price "
             "values (the protocol's V107 table) the policies are the primary ones, priced at another λ.", ""]
    if r.price_sensitivity:
        lines += _sensitivity_tables(r, r.price_sensitivity, "thresholds re-selected per price")
    else:
        lines += ["No price-sensitivity points are recorded.", ""]
    if r.frozen_price_sensitivity:
        lines += _sensitivity_tables(r, r.frozen_price_sensitivity, "thresholds fixed at the primary price")
    p90 = r.p90_sensitivity
    lines += ["### p90 latency sensitivity", ""]
    if p90:
        lines += [f"The protocol's sealed latency sensitivity: every component priced at its p90 (the median of the "
                  f"round 90th percentiles) instead of its median, at λ = {lam_text} per ms with the primary "
                  "thresholds.", ""]
        lines += _sensitivity_tables(r, [p90], "p90 latencies")[2:]
    else:
        lines += ["No p90 latency sensitivity is recorded.", ""]
    return lines


def _matched_count(r: Results) -> list[str]:
    lines = ["## Matched-count random routing benchmark", ""]
    m = r.matched_count
    if m:
        k = float(m.p_bench) * (int(m.draws) + 1) - 1
        frac = (f" = (1 + {int(round(k))}) / ({int(m.draws)} + 1)" if abs(k - round(k)) < 1e-6 and k > -0.5
                else "")
        lines += _table(["Draws", "Candidate cost", "Mean random matched-count cost", "Plus-one tail fraction"],
                        [[m.draws, w.num(m.candidate_cost), w.num(m.random_mean),
                          f"{m.p_bench:.5f}{frac}"]], "rrrr")
        lines += ["Descriptive benchmark relative to the specified random-policy generator: it counts matched-count "
                  "random routings with cost no larger than the candidate's. It is not a design-based p-value and "
                  "is not part of the inferential family.", ""]
    else:
        lines += ["No matched-count benchmark is recorded.", ""]
    return lines


def _capacity(r: Results) -> list[str]:
    lines = ["## Capacity reversals", ""]
    cap = r.capacity
    if cap:
        rows: list[list[Any]] = [["all rows", w.pct(cap.full_better_rate), w.pct(cap.medium_better_rate),
                 w.pct(cap.tie_rate)]]
        rows += [[row.checkpoint, w.pct(row.full_better_rate), w.pct(row.medium_better_rate),
                  w.pct(max(0.0, 1.0 - float(row.full_better_rate) - float(row.medium_better_rate)))]
                 for row in cap.per_checkpoint]
        lines += _table(["Checkpoint pair", "Full better", "Medium better", "Tie"], rows, "lrrr")
        lines += ["Shares of (checkpoint pair, state, task) rows on which each fixed capacity has the lower decision regret. "
                  "Realized reversals show state-level heterogeneity in this finite audit; they do not by themselves "
                  "establish value available to the routing interface.", ""]
        state = cap.state_level
        if state:
            lines += [f"Per unique {w.state_noun(r)}, after averaging the tasks and the checkpoint pairs within the state, "
                      f"on decision cost at the primary price ({_thousands(int(state.states))} states): Full is "
                      f"cheaper on {w.pct(state.full_better_rate)} of states and Medium on "
                      f"{w.pct(state.medium_better_rate)} (ties {w.pct(state.tie_rate)}).", ""]
    else:
        lines += ["No capacity comparison is recorded.", ""]
    return lines


def _latency_ledger(r: Results) -> list[str]:
    design, lam = r.design, float(r.primary_price)
    lam_text = w.price(lam)
    lines = ["## Latency ledger and κ", "",
             "c_M and c_F are the standalone Medium and Full latencies, s_G the always-paid sequential latency "
             "(Medium plus interface and router), d_F the additional latency of an escalation to Full, and "
             "κ = s_G + d_F − c_F the signed sequential-to-standalone Full latency gap (ms per decision unit).", ""]
    ledger = r.latency
    if ledger:
        order = [str(s) for s in design.checkpoints if str(s) in ledger]
        order += sorted(set(ledger) - set(order), key=lambda s: int(s))
        rows = []
        for seed in order:
            e = ledger[seed]
            kappa_again = float(e.sequential) + float(e.escalation) - float(e.full)
            rows.append([seed, w.ms(e.medium), w.ms(e.full), w.ms(e.sequential), w.ms(e.escalation),
                         w.ms(e.kappa), w.ms(kappa_again), w.num(lam * float(e.kappa))])
        means = {k: math.fsum(float(getattr(ledger[s], k)) for s in order) / len(order) for k in LATENCY_FIELDS}
        rows.append(["mean", w.ms(means["medium"]), w.ms(means["full"]), w.ms(means["sequential"]),
                     w.ms(means["escalation"]), w.ms(means["kappa"]),
                     w.ms(means["sequential"] + means["escalation"] - means["full"]), w.num(lam * means["kappa"])])
        lines += _table(["Checkpoint", "c_M Medium", "c_F Full", "s_G sequential", "d_F escalation", "κ (recorded)",
                         "s_G + d_F − c_F", f"λκ at λ = {lam_text}"], rows, "rrrrrrrr")
    else:
        lines += ["No latency ledger is recorded.", ""]
    check = r.latency_check
    if check:
        flagged = [f"{f.component} ({', '.join(f'{v:.3f}' for v in f.medians_ms.values())} ms, "
                   f"max/min {f.ratio:.2f})" for f in check.flags]
        lines += [f"Same-architecture components differing by more than {100 * check.threshold:.0f}% across "
                  f"checkpoint pairs: {'; '.join(flagged) if flagged else 'none'}."]
        spread = check.round_spread or {}
        if spread:
            worst = max(spread, key=lambda k: spread[k])
            lines += [f"Round spread ((max − min) / median of the round medians): largest {worst} "
                      f"{100 * spread[worst]:.1f}%, median {100 * float(np.median(list(spread.values()))):.1f}% over "
                      f"{len(spread)} components."]
        how = check.measurement
        if how:
            affinity = None if how.cpu_affinity is None else list(how.cpu_affinity)
            lines += [f"Measured with {how.torch_threads} torch thread, {how.blas_threads} BLAS thread, "
                      f"CPU affinity {affinity}, rounds {how.rounds}."]
        lines += [""]
    return lines


def _clairvoyant(r: Results) -> list[str]:
    cand = r.candidate_policy
    lines = ["## Clairvoyant gap", ""]
    cv = r.clairvoyant
    if cv:
        lines += _table(["Candidate decision cost", "Realized-loss clairvoyant lower bound", "Gap (candidate − bound)"],
                        [[w.num(cand.cost), w.num(cv.cost), w.signed(cv.gap)]], "rrr")
        lines += ["The clairvoyant lower bound selects per row from realized audit outcomes with zero router overhead; "
                  "those outcomes are unavailable at routing time, and the bound is not the Bayes interface oracle.",
                  ""]
    else:
        lines += ["No clairvoyant bound is recorded.", ""]
    return lines


def _share(x: float | None) -> str:
    """A recovered share (may leave [0, 1]) as a percentage with one decimal."""
    return "–" if x is None else f"{100 * float(x):.1f}%"


def _share_interval(g: Any) -> str:
    if g.low is None:
        return "interval not given (the gap is not positive in every replicate)"
    return f"[{_share(g.low)}, {_share(g.high)}]"


def _summary(r: Results) -> list[str]:
    """Five lines a reader can take in before the tables."""
    lines = ["## Summary", ""]
    d = r.decision
    decision = (f"**{d.verdict}** (required gates jointly: {', '.join(d.requires)})" if d is not None
                else "no gate is required, so there is no decision rule")
    primary = w.primary_comparisons(r)
    c = primary[0] if primary else (r.comparisons[0] if r.comparisons else None)
    items = [f"Decision: {decision}."]
    if c is not None:
        others = f" (first of {len(primary)} primary comparisons)" if len(primary) > 1 else ""
        items.append(f"Primary effect, {w.comparison_label(r, c)}{others}: {w.signed(c.point)}, 95% interval "
                     f"{w.interval(c.low, c.high)}, one-sided upper bound {w.signed(c.upper)}; negative favours the "
                     "candidate.")
        b = c.break_even
        if b is None:
            items.append("Break-even price λ*: not recorded.")
        elif b.price is not None:
            bounds = f", 95% interval [{b.low:.4g}, {b.high:.4g}]" if b.low is not None else ""
            items.append(f"Break-even price λ*: {b.price:.4g} per ms{bounds} (thresholds frozen at the primary price).")
        else:
            items.append(f"Break-even price λ*: none ({b.status}).")
    else:
        items.append("Primary effect: no comparison is recorded.")
    g = r.gain
    if g is not None:
        gr = g.gap_recovered
        items.append(f"Gap recovered: the candidate recovers {_share(gr.point)} of the gap from Fixed Medium to the "
                     f"realized-loss clairvoyant lower bound, {_share_interval(gr)} ({g.scheme}, descriptive).")
    else:
        items.append("Gap recovered: not recorded.")
    p = r.plan
    if p is not None:
        items.append(_planned_power(r, p))
    elif c is not None:
        items.append(f"Power: not planned — the seal records no plan (`wmaudit plan` estimates pass rates at audit sizes "
                     f"before the seal), so there is no planned-versus-realized comparison; the realized 95% interval is "
                     f"{(c.high - c.low) / 2:.3g} wide on each side of the point.")
    else:
        items.append("Power: not planned.")
    return lines + [f"- {_cell(item)}" for item in items] + [""]


def _rate(rate: Any) -> str:
    return f"{_share(rate.rate)} [{_share(rate.low)}, {_share(rate.high)}]"


def _needed(p: Any, what: str) -> str:
    s = p.smallest_sizes.get(what)
    if s is None:
        return "not planned"
    text = (f"80% power at N = {s.at_80 if s.at_80 is not None else 'beyond the planned grid'}, 95% at N = "
            f"{s.at_95 if s.at_95 is not None else 'beyond the planned grid'}")
    needed = (p.needed_80 or {}).get(what)
    if s.at_80 is None and needed is not None:
        text += f"; {_beyond(what, needed)}"
    return text


def _beyond(what: str, needed: Any) -> str:
    """An extrapolated size (results ``plan.needed_80``) in words."""
    if needed.n_80 is None:
        return (f"no N would do: {needed.limited_by}'s mean effect on the planning states is "
                f"{w.signed(needed.point_mean)}, not below the bound")
    by = "" if what == f"comparison {needed.limited_by}" else f", set by {needed.limited_by}"
    if what == "decision":
        return (f"80% needs at least about N = {needed.n_80:,} if the planning states' mean effects hold (the largest "
                f"of its required gates', extrapolated{by}; all must pass together)")
    return f"80% at about N = {needed.n_80:,} if the planning states' mean effect holds (extrapolated{by})"


def _planned_power(r: Results, p: Any) -> str:
    realized = r.decision.verdict if r.decision is not None else "no decision rule"
    if p.decision is None:
        return (f"Power: planned before the seal at N = {p.states_per_bank} states per bank ({p.pseudo_audits} "
                f"pseudo-audits), with no required gate to predict; realized: {realized}.")
    return (f"Power: planned before the seal — the decision passes in {_rate(p.decision)} of {p.pseudo_audits} "
            f"pseudo-audits at the sealed N = {p.states_per_bank} states per bank ({_needed(p, 'decision')}); realized: "
            f"**{realized}**.")


def _plan(r: Results) -> list[str]:
    """The plan the seal recorded beside what the audit realized, gate by gate and comparison by comparison."""
    p = r.plan
    if p is None:
        return []
    lines = ["## Planned before the seal, realized after it", "",
             f"`wmaudit plan --record` drew {p.pseudo_audits} pseudo-audits per size (seed {p.seed}) from development "
             f"states that fitted and selected nothing ({p.split.rstrip('.')}). The seal fixed N = {p.states_per_bank} "
             f"states per bank and recorded the plan (SHA-256 `{p.sha256[:12]}…`). "
             "Each planned rate is the share of pseudo-audits at the sealed N that pass, with its 95% Wilson interval; "
             "one realized audit passes or fails, so a single outcome can fall on either side of any rate but 0% or "
             "100%."
             + (f" Each pseudo-audit's bootstrap used {p.reps:,} replicates." if p.reps is not None else "")
             + (" Each pseudo-audit drew its states from a bootstrap copy of the planning states (predictive power: "
                "the rates also carry the uncertainty of the planning states' own effect)." if p.draws == "predictive"
                else "")
             + ("" if p.needed_from is None else
                f" Where no planned size reaches 80%, the N that would is extrapolated from N = {p.needed_from}: its "
                "80% minimum detectable effect against the planning states' mean effect, the spread shrinking as "
                "1/√N (a normal approximation; a joint gate needs at least its members' largest N)."), ""]
    rows = [["decision", _rate(p.decision) if p.decision is not None else "–",
             r.decision.verdict if r.decision is not None else "–", _needed(p, "decision")]]
    for g in r.gates:
        gate = p.gates.get(g.name)
        rows.append([f"gate {g.name}", _rate(gate) if gate is not None else "not planned", g.verdict,
                     _needed(p, f"gate {g.name}")])
    lines += _table(["", "planned pass rate at the sealed N", "realized", "smallest planned N"], rows, "llll")
    rows = []
    for c in w.primary_comparisons(r):
        planned = p.comparisons.get(c.name)
        if planned is None:
            continue
        mde = "–" if planned.mde_80 is None else w.signed(-planned.mde_80)
        rows.append([c.name, _rate(planned.upper_below_zero), "yes" if c.upper < 0 else "no", mde, w.signed(c.point),
                     _needed(p, f"comparison {c.name}")])
    if rows:
        lines += _table(["Comparison", "planned P(upper < 0)", "realized upper < 0", "planned 80% MDE", "realized point",
                         "smallest planned N"], rows, "llllrl")
    return lines


def _gain(r: Results) -> list[str]:
    lines = ["## Gain recovered and paired probability of improvement", ""]
    g = r.gain
    if g is None:
        return lines + ["No gain record is recorded.", ""]
    lines += [f"Descriptive, never a gate. Intervals: {g.scheme}, {g.reps:,} replicates, seed {g.seed} (the "
              "comparisons' resampling); a ratio's interval is the 2.5%–97.5% range of the per-replicate ratios and is "
              "not given when some replicate has no gap to recover (denominator ≤ 0).", ""]
    rows = []
    for name, share in (("Fixed Medium → clairvoyant lower bound", g.gap_recovered),
                        ("Fixed Medium → Fixed Full", g.full_gap_recovered)):
        rows.append([name, w.num(share.numerator), w.num(share.denominator), _share(share.point),
                     _share_interval(share), f"{share.replicates_defined:,} / {g.reps:,}"])
    lines += _table(["Gap", "Saved (cost_M − cost_cand)", "Gap (cost_M − cost_ref)", "Recovered", "95% interval",
                     "Replicates with a gap"], rows, "lrrrll")
    gr = g.gap_recovered
    if gr.point is not None:
        lines += [f"In plain words: of the {w.num(gr.denominator)} by which the clairvoyant lower bound undercuts Fixed "
                  f"Medium, the candidate realizes {w.num(gr.numerator)}, {_share(gr.point)}; the rest remains to the "
                  "bound, which selects from outcomes unavailable at routing time.", ""]
        medium, candidate, bound = (r.policy(n) for n in ("fixed-medium", g.candidate, "clairvoyant"))
        if medium is not None and candidate is not None and bound is not None and medium.regret > bound.regret:
            lines += [f"These shares are of decision cost at the primary price. Taken on the same policies' recorded "
                      f"regrets instead (latency left out, no interval), the first would be "
                      f"{_share((medium.regret - candidate.regret) / (medium.regret - bound.regret))}.", ""]
    if g.sweep is not None:
        which = ("every candidate threshold of the validation grid development chose from"
                 if g.sweep.grid == "validation-candidates" else
                 "the thresholds validation selected at each declared price, since this run's development did not "
                 "record its whole validation grid")
        lines += [f"Sweep metrics on sealed thresholds only ({g.sweep.grid_points} settings: never, always and {which}, "
                  "replayed on the audit rows); quality is minus the decision cost, the x-axis the share of rows "
                  "escalated to Full:", ""]
        def cell(m: Any, percent: bool = False, digits: int = 4) -> str:
            def text(v: float) -> str:
                return _share(v) if percent else f"{v:.{digits}f}"

            if m.point is None:
                return "–"
            return text(m.point) if m.low is None else f"{text(m.point)} [{text(m.low)}, {text(m.high)}]"

        rows = []
        for label, sweep in ((f"{g.sweep.grid} (sealed)", g.sweep), ("audit-score quantiles", g.optimism)):
            if sweep is None:
                continue
            rows.append([label, str(sweep.grid_points), cell(sweep.apgr), "–" if sweep.random_apgr is None else
                         f"{sweep.random_apgr:.4f}", cell(sweep.cpt50, True), cell(sweep.cpt80, True),
                         cell(sweep.aiq, digits=6)])
        if g.optimism is not None and g.sweep.apgr.point is not None and g.optimism.apgr.point is not None:
            a, b = g.optimism.aiq.point, g.sweep.aiq.point
            rows.append(["optimism gap (audit − sealed)", "", f"{g.optimism.apgr.point - g.sweep.apgr.point:+.4f}", "",
                         "", "", "–" if a is None or b is None else f"{a - b:+.6f}"])
        lines += _table(["Threshold grid", "Settings", "APGR [95%]", "Random APGR", "CPT(50%) [95%]",
                         "CPT(80%) [95%]", "AIQ [95%]"], rows, "lrrrrrr")
        lines += ["APGR and CPT as RouteLLM computes them (area between the curve and Fixed Medium over the area "
                  "between Fixed Full and Fixed Medium; the strong-call share at which the curve reaches 50% / 80% "
                  "of that gap, clamped to the curve's range when it never does); AIQ as RouterBench computes it, in "
                  "the (latency, −regret) plane (its interval only on grids small enough for RouterBench's hull loop per replicate). The audit-score grid draws its "
                  "thresholds from the very scores it evaluates, as those projects do; its row shows what that "
                  "practice, and its finer grid, would report instead. The random line escalates a uniformly random "
                  "share of rows.", ""]
        ordered = sorted(g.sweep.points, key=lambda p: p.escalation_rate)
        if any(b.cost > a.cost for a, b in zip(ordered, ordered[1:])):
            lines += ["The sealed curve's cost does not fall monotonically as the share escalated grows, so CPT — "
                      "`np.interp` on the curve as RouteLLM computes it, which assumes quality increasing along the "
                      "share — need not be the first share at which the curve reaches the level; read the curve's "
                      "points instead.", ""]
        if len(g.sweep.points) > 12:
            lines += [f"The curve's {len(g.sweep.points)} points are in the results (`gain.sweep.points`; "
                      "`load_results(run).sweep`).", ""]
        elif g.sweep.points:
            lines += _table(["Setting", "Escalation", "Regret", "Latency (ms)", "Decision cost"],
                            [[p.label, w.pct(p.escalation_rate), w.num(p.regret), w.ms(p.latency_ms), w.num(p.cost)]
                             for p in g.sweep.points], "lrrrr")
    if g.improvement:
        lines += ["Paired probability of improvement: the share of audit states on which the candidate's decision "
                  "cost (tasks and checkpoint pairs averaged) is below the reference's, ties counted half, with its "
                  "interval under the same scheme (paired over states, unlike rliable's unpaired probability of "
                  "improvement):", ""]
        lines += _table(["Comparison", "Candidate − reference", "P(candidate cheaper)", "95% interval", "Ties"],
                        [[i.comparison, w.comparison_label(r, c) if (c := r.comparison(i.comparison)) else "–",
                          w.pct(i.point), f"[{w.pct(i.low)}, {w.pct(i.high)}]", w.pct(i.tie_rate)]
                         for i in g.improvement], "llrll")
        lines += ["A share above 50% says the candidate is cheaper on more states than not; it says nothing about by "
                  "how much (the mean effect above does), and the state-profile figure shows the whole per-state "
                  "distribution with a pointwise band.", ""]
    return lines


def _serialization_audit(r: Results) -> list[str]:
    lines = ["## Threshold serialization audit", "",
             "Scientific replay reads each serialized threshold string as float32 and escalates only when "
             "score > threshold. Equalities count rows whose score equals the threshold; float64 flips count "
             "decisions a float64 read of the threshold would change.", ""]
    audit = r.serialization_audit
    if audit:
        rows = [[a.policy, a.checkpoint, w.price(a.price), _code(a.threshold), _thousands(int(a.rows)),
                 _thousands(int(a.equalities)), _thousands(int(a.float64_flips))] for a in audit]
        rows.append(["total", "", "", "", _thousands(sum(int(a.rows) for a in audit)),
                     _thousands(sum(int(a.equalities) for a in audit)),
                     _thousands(sum(int(a.float64_flips) for a in audit))])
        lines += _table(["Policy", "Checkpoint", "λ (per ms)", "Threshold", "Rows", "Equalities", "Float64 flips"],
                        rows, "lrrlrrr")
    else:
        lines += ["No serialization audit is recorded.", ""]
    return lines


def _models(r: Results) -> list[str]:
    lines = ["## Frozen models", ""]
    if r.models:
        rows = [[mo.capacity.capitalize(), mo.architecture if mo.frozen is None else f"frozen: {mo.architecture}",
                 "not reported" if mo.parameters is None else _thousands(int(mo.parameters)),
                 "not reported" if mo.macs_per_candidate is None else _thousands(int(mo.macs_per_candidate)),
                 ", ".join(str(s) for s in mo.checkpoints) or "–"]
                for mo in r.models]
        lines += _table(["Capacity", "Architecture", "Parameters", "MACs per candidate", "Checkpoints"], rows, "llrrl")
    else:
        lines += ["No model table is recorded.", ""]
    frozen = [(mo.capacity, mo.frozen, w) for mo in r.models if mo.frozen is not None for w in mo.frozen.weights]
    if frozen:
        lines += ["Frozen models, audited as they are (nothing trained; weights files sealed):", ""]
        lines += _table(["Capacity", "Checkpoint", "Observes", "Calibrated", "Weights file", "SHA-256"],
                        [[c.capitalize(), w.checkpoint, f.observation, "yes" if f.calibrate else "no", f"`{w.path}`",
                          f"`{w.sha256[:16]}…`"] for c, f, w in frozen], "lrllll")
    trained = [(mo.capacity, t) for mo in r.models for t in mo.training]
    if trained:
        lines += ["Training (validation-selected epoch, epochs run within the budget):", ""]
        lines += _table(["Capacity", "Checkpoint", "Selected epoch", "Epochs run", "Budget", "Validation MSE"],
                        [[c.capitalize(), t.checkpoint, t.selected_epoch, t.epochs_run, t.epochs,
                          f"{t.validation_mse:.4g}"] for c, t in trained], "lrrrrr")
    return lines


SECTIONS = (_header, _summary, _design, _operating_points, _comparisons_and_gates, _plan, _crossed, _robustness, _break_even, _prices,
            _matched_count, _capacity, _model_quality, _latency_ledger, _clairvoyant, _gain, _serialization_audit, _models)


def render_markdown(results: Results, figures: Sequence[tuple[str, str, str]] = ()) -> str:
    """The report text. ``figures`` lists ``(stem, title, caption)`` for files written as
    ``figures/<stem>.png`` and ``.svg`` beside the report."""
    r = results
    lines: list[str] = []
    for section in SECTIONS:
        lines += section(r)
    lines += _figure_section(figures)
    lines += ["## Conclusions", "", "Worded from the recorded numbers within the protocol's claim guardrails.", ""]
    lines += [f"- {_cell(s)}" for s in w.conclusions(r)]
    return "\n".join(lines).rstrip("\n") + "\n"


__all__ = ["render_markdown", "weak_models"]
