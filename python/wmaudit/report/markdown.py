"""The ``report.md`` of an audit: checked input, tables, embedded figures, guardrailed conclusions.

:func:`check_results` validates a ``wmaudit-results/1`` mapping (the format is documented in
``docs/results-format.md``) and :func:`render_markdown` turns it into Markdown text. Rendering is
a pure function of its input: no dates, no paths outside the report, numbers at fixed
precision, so the same results give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from wmaudit.report import wording as w

FORMAT = "wmaudit-results/1"

POLICY_KINDS = ("fixed", "sequential-router", "input-router", "random", "bound")
SCHEMES = ("state-clustered", "bank-stratified")
GATE_KINDS = tuple(w.GATE_KINDS)
VERDICTS = ("pass", "fail")
CAPACITIES = ("medium", "full")
LATENCY_FIELDS = ("medium", "full", "sequential", "escalation", "kappa")
RATE_TOL = 1e-9  # rates such as ``1 - full - medium`` may miss [0, 1] by a rounding


class ResultsError(ValueError):
    """Unusable results: the message starts with the offending field (``results.policies[1].cost: ...``)."""


# -- checking -------------------------------------------------------------------------------------


def _fail(where: str, message: str) -> ResultsError:
    return ResultsError(f"{where}: {message}")


def _obj(v: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise _fail(where, f"expected an object, got {type(v).__name__}")
    return v


def _field(obj: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in obj:
        raise _fail(f"{where}.{key}", "missing")
    return obj[key]


def _list(v: Any, where: str, *, nonempty: bool = False) -> list[Any]:
    if not isinstance(v, (list, tuple)):
        raise _fail(where, f"expected a list, got {type(v).__name__}")
    if nonempty and not v:
        raise _fail(where, "must not be empty")
    return list(v)


def _str(v: Any, where: str, *, choices: Sequence[str] | None = None) -> str:
    if not isinstance(v, str):
        raise _fail(where, f"expected a string, got {type(v).__name__}")
    if choices is not None and v not in choices:
        raise _fail(where, f"{v!r} is not one of {', '.join(choices)}")
    return v


def _bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise _fail(where, f"expected true or false, got {type(v).__name__}")
    return v


def _int(v: Any, where: str, *, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise _fail(where, f"expected an integer, got {type(v).__name__}")
    if minimum is not None and v < minimum:
        raise _fail(where, f"{v} is below {minimum}")
    return int(v)


def _num(v: Any, where: str, *, null: bool = False, lo: float | None = None, hi: float | None = None,
         tol: float = 0.0) -> float | None:
    if v is None and null:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise _fail(where, f"expected a number{' or null' if null else ''}, got {type(v).__name__}")
    x = float(v)
    if not math.isfinite(x):
        raise _fail(where, f"must be finite, got {x!r}")
    if (lo is not None and x < lo - tol) or (hi is not None and x > hi + tol):
        raise _fail(where, f"{x!r} is outside [{lo}, {hi}]")
    return x


def _nums(obj: Mapping[str, Any], keys: Sequence[str], where: str) -> None:
    for key in keys:
        _num(_field(obj, key, where), f"{where}.{key}")


def _unique(names: Sequence[str], where: str) -> None:
    seen: set[str] = set()
    for i, name in enumerate(names):
        if name in seen:
            raise _fail(f"{where}[{i}].name", f"duplicate name {name!r}")
        seen.add(name)


def check_results(results: Any) -> None:
    """Raise :class:`ResultsError` naming the first field of ``results`` that does not follow
    ``wmaudit-results/1``. Unknown keys are ignored; ``matched_count``, ``capacity``,
    ``clairvoyant``, ``crossed`` and escalation rates may be null."""
    r = _obj(results, "results")
    _str(_field(r, "format", "results"), "results.format", choices=(FORMAT,))

    proto = _obj(_field(r, "protocol", "results"), "results.protocol")
    for key in ("id", "description", "environment", "backend", "sha256"):
        _str(_field(proto, key, "results.protocol"), f"results.protocol.{key}")

    design = _obj(_field(r, "design", "results"), "results.design")
    _int(_field(design, "states", "results.design"), "results.design.states", minimum=1)
    _int(_field(design, "tasks", "results.design"), "results.design.tasks", minimum=1)
    for i, seed in enumerate(_list(_field(design, "checkpoints", "results.design"), "results.design.checkpoints",
                                   nonempty=True)):
        _int(seed, f"results.design.checkpoints[{i}]")
    for i, bank in enumerate(_list(_field(design, "banks", "results.design"), "results.design.banks")):
        where = f"results.design.banks[{i}]"
        _str(_field(_obj(bank, where), "name", where), f"{where}.name")
        _int(_field(bank, "states", where), f"{where}.states", minimum=0)
    for i, prof in enumerate(_list(_field(design, "task_profiles", "results.design"), "results.design.task_profiles")):
        _str(prof, f"results.design.task_profiles[{i}]")

    _num(_field(r, "primary_price", "results"), "results.primary_price", lo=0.0)
    for i, p in enumerate(_list(_field(r, "price_grid", "results"), "results.price_grid")):
        _num(p, f"results.price_grid[{i}]", lo=0.0)

    latency = _obj(_field(r, "latency", "results"), "results.latency")
    for seed, entry in latency.items():
        where = f"results.latency[{seed!r}]"
        if not (isinstance(seed, int) or (isinstance(seed, str) and seed.lstrip("-").isdigit())):
            raise _fail(where, "keys must be checkpoint seeds (decimal strings, as JSON writes them)")
        _nums(_obj(entry, where), LATENCY_FIELDS, where)

    policies = _list(_field(r, "policies", "results"), "results.policies", nonempty=True)
    for i, p in enumerate(policies):
        where = f"results.policies[{i}]"
        _obj(p, where)
        _str(_field(p, "name", where), f"{where}.name")
        _str(_field(p, "label", where), f"{where}.label")
        _str(_field(p, "kind", where), f"{where}.kind", choices=POLICY_KINDS)
        _nums(p, ("regret", "latency_ms", "cost"), where)
        _num(_field(p, "escalation_rate", where), f"{where}.escalation_rate", null=True, lo=0.0, hi=1.0, tol=RATE_TOL)
        for j, row in enumerate(_list(_field(p, "per_checkpoint", where), f"{where}.per_checkpoint")):
            rw = f"{where}.per_checkpoint[{j}]"
            _int(_field(_obj(row, rw), "checkpoint", rw), f"{rw}.checkpoint")
            _nums(row, ("regret", "latency_ms", "cost"), rw)
            _num(_field(row, "escalation_rate", rw), f"{rw}.escalation_rate", null=True, lo=0.0, hi=1.0,
                 tol=RATE_TOL)
    _unique([p["name"] for p in policies], "results.policies")
    names = {p["name"] for p in policies}
    candidate = _str(_field(r, "candidate", "results"), "results.candidate")
    if candidate not in names:
        raise _fail("results.candidate", f"{candidate!r} is not a listed policy")

    comparisons = _list(_field(r, "comparisons", "results"), "results.comparisons")
    for i, c in enumerate(comparisons):
        where = f"results.comparisons[{i}]"
        _obj(c, where)
        for key in ("name", "candidate", "reference"):
            _str(_field(c, key, where), f"{where}.{key}")
        _bool(_field(c, "primary", where), f"{where}.primary")
        _str(_field(c, "scheme", where), f"{where}.scheme", choices=SCHEMES)
        _int(_field(c, "reps", where), f"{where}.reps", minimum=1)
        _int(_field(c, "seed", where), f"{where}.seed", minimum=0)
        _int(_field(c, "family_size", where), f"{where}.family_size", minimum=1)
        _num(_field(c, "upper_quantile", where), f"{where}.upper_quantile", lo=0.0, hi=1.0)
        _nums(c, ("point", "low", "high", "upper"), where)
        crossed = _field(c, "crossed", where)
        if crossed is not None:
            _nums(_obj(crossed, f"{where}.crossed"), ("point", "low", "high", "upper"), f"{where}.crossed")
        for j, row in enumerate(_list(_field(c, "per_checkpoint", where), f"{where}.per_checkpoint")):
            rw = f"{where}.per_checkpoint[{j}]"
            _int(_field(_obj(row, rw), "checkpoint", rw), f"{rw}.checkpoint")
            _nums(row, ("point", "low", "high"), rw)
        for key, sub in (("per_bank", "bank"), ("per_profile", "profile")):
            for j, row in enumerate(_list(_field(c, key, where), f"{where}.{key}")):
                rw = f"{where}.{key}[{j}]"
                _str(_field(_obj(row, rw), sub, rw), f"{rw}.{sub}")
                _num(_field(row, "point", rw), f"{rw}.point")
        for j, x in enumerate(_list(_field(c, "state_effects", where), f"{where}.state_effects")):
            _num(x, f"{where}.state_effects[{j}]")
    _unique([c["name"] for c in comparisons], "results.comparisons")
    comparison_names = {c["name"] for c in comparisons}

    for i, g in enumerate(_list(_field(r, "gates", "results"), "results.gates")):
        where = f"results.gates[{i}]"
        _obj(g, where)
        _str(_field(g, "name", where), f"{where}.name")
        _str(_field(g, "kind", where), f"{where}.kind", choices=GATE_KINDS)
        for j, name in enumerate(_list(_field(g, "comparisons", where), f"{where}.comparisons", nonempty=True)):
            if _str(name, f"{where}.comparisons[{j}]") not in comparison_names:
                raise _fail(f"{where}.comparisons[{j}]", f"{name!r} is not a listed comparison")
        _num(_field(g, "bound", where), f"{where}.bound")
        _str(_field(g, "verdict", where), f"{where}.verdict", choices=VERDICTS)
        _str(_field(g, "detail", where), f"{where}.detail")

    for i, pt in enumerate(_list(_field(r, "price_sensitivity", "results"), "results.price_sensitivity")):
        where = f"results.price_sensitivity[{i}]"
        _obj(pt, where)
        _num(_field(pt, "price", where), f"{where}.price", lo=0.0)
        _bool(_field(pt, "thresholds_reselected", where), f"{where}.thresholds_reselected")
        for name, x in _obj(_field(pt, "costs", where), f"{where}.costs").items():
            _num(x, f"{where}.costs[{name!r}]")
        for name, d in _obj(_field(pt, "differences", where), f"{where}.differences").items():
            _nums(_obj(d, f"{where}.differences[{name!r}]"), ("point", "low", "high"), f"{where}.differences[{name!r}]")

    matched = _field(r, "matched_count", "results")
    if matched is not None:
        _obj(matched, "results.matched_count")
        _int(_field(matched, "draws", "results.matched_count"), "results.matched_count.draws", minimum=1)
        _nums(matched, ("candidate_cost", "random_mean"), "results.matched_count")
        _num(_field(matched, "p_bench", "results.matched_count"), "results.matched_count.p_bench", lo=0.0, hi=1.0)

    cap = _field(r, "capacity", "results")
    if cap is not None:
        _obj(cap, "results.capacity")
        for key in ("full_better_rate", "medium_better_rate", "tie_rate"):
            _num(_field(cap, key, "results.capacity"), f"results.capacity.{key}", lo=0.0, hi=1.0, tol=RATE_TOL)
        for j, row in enumerate(_list(_field(cap, "per_checkpoint", "results.capacity"),
                                      "results.capacity.per_checkpoint")):
            rw = f"results.capacity.per_checkpoint[{j}]"
            _int(_field(_obj(row, rw), "checkpoint", rw), f"{rw}.checkpoint")
            for key in ("full_better_rate", "medium_better_rate"):
                _num(_field(row, key, rw), f"{rw}.{key}", lo=0.0, hi=1.0, tol=RATE_TOL)

    cv = _field(r, "clairvoyant", "results")
    if cv is not None:
        _nums(_obj(cv, "results.clairvoyant"), ("cost", "gap"), "results.clairvoyant")

    for i, row in enumerate(_list(_field(r, "serialization_audit", "results"), "results.serialization_audit")):
        where = f"results.serialization_audit[{i}]"
        _obj(row, where)
        _str(_field(row, "policy", where), f"{where}.policy")
        _int(_field(row, "checkpoint", where), f"{where}.checkpoint")
        _num(_field(row, "price", where), f"{where}.price", lo=0.0)
        _str(_field(row, "threshold", where), f"{where}.threshold")
        for key in ("rows", "equalities", "float64_flips"):
            _int(_field(row, key, where), f"{where}.{key}", minimum=0)

    for i, m in enumerate(_list(_field(r, "models", "results"), "results.models")):
        where = f"results.models[{i}]"
        _obj(m, where)
        _str(_field(m, "capacity", where), f"{where}.capacity", choices=CAPACITIES)
        _str(_field(m, "architecture", where), f"{where}.architecture")
        _int(_field(m, "parameters", where), f"{where}.parameters", minimum=0)
        _int(_field(m, "macs_per_candidate", where), f"{where}.macs_per_candidate", minimum=0)
        for j, seed in enumerate(_list(_field(m, "checkpoints", where), f"{where}.checkpoints")):
            _int(seed, f"{where}.checkpoints[{j}]")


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


def _gates_for(results: Mapping[str, Any], name: str) -> str:
    hits = [f"{g['name']}: {g['verdict']}" for g in results["gates"] if name in g["comparisons"]]
    return "; ".join(hits) if hits else "–"


def _comparison_table(results: Mapping[str, Any], comps: Sequence[Mapping[str, Any]]) -> list[str]:
    rows = [[c["name"], w.comparison_label(results, c), c["scheme"], c["reps"], c["seed"], w.signed(c["point"]),
             w.interval(c["low"], c["high"]), w.signed(c["upper"]), f"{c['upper_quantile']:g}", c["family_size"],
             _gates_for(results, c["name"])] for c in comps]
    return _table(["Comparison", "Candidate − reference", "Scheme", "Reps", "Seed", "Point", "95% interval",
                   "One-sided upper", "Upper quantile", "Family", "Gates (recorded)"], rows, "lllrrrlrrrl")


def _policy_rows(results: Mapping[str, Any]) -> list[list[Any]]:
    rows = []
    for p in results["policies"]:
        name = p["label"] + (" (candidate)" if p["name"] == results["candidate"] else "")
        rows.append([name, _code(p["name"]), p["kind"], w.num(p["regret"]), w.ms(p["latency_ms"]), w.num(p["cost"]),
                     w.pct(p["escalation_rate"])])
    return rows


def _figure_section(figures: Sequence[tuple[str, str, str]]) -> list[str]:
    out = ["## Figures", ""]
    if not figures:
        return out + ["No figures were rendered.", ""]
    for stem, title, caption in figures:
        out += [f"### {title}", "", f"![{title}](figures/{stem}.png)", "",
                f"{caption} Vector version: [figures/{stem}.svg](figures/{stem}.svg).", ""]
    return out


def render_markdown(results: Mapping[str, Any], figures: Sequence[tuple[str, str, str]] = ()) -> str:
    """The report text. ``figures`` lists ``(stem, title, caption)`` for files written as
    ``figures/<stem>.png`` and ``.svg`` beside the report. ``results`` must pass
    :func:`check_results`."""
    r = results
    proto, design = r["protocol"], r["design"]
    lam = float(r["primary_price"])
    lam_text = w.price(lam)
    cand = w.policy(r, r["candidate"])
    assert cand is not None
    lines: list[str] = [f"# Audit report: {_cell(proto['id'])}", ""]
    if proto["description"]:
        lines += [_cell(proto["description"]), ""]
    lines += _table(["Field", "Value"], [
        ["Protocol", _code(proto["id"])],
        ["Protocol SHA-256", _code(proto["sha256"])],
        ["Environment", proto["environment"]],
        ["Backend", proto["backend"]],
        ["Results format", _code(r["format"])],
        ["Candidate policy", f"{cand['label']} ({_code(cand['name'])})"],
    ], "ll")
    lines += ["Conventions: regret is in task-loss units; latency is in milliseconds per decision unit (one "
              "physical state, one task, five candidate actions); decision cost is regret + λ × latency at the "
              f"frozen primary price λ = {lam_text} per ms. Every difference is candidate minus reference, so "
              "negative values favour the candidate.", ""]

    # design
    lines += ["## Design", ""]
    lines += _table(["Item", "Value"], [
        ["Audit states", _thousands(int(design["states"]))],
        ["Tasks", design["tasks"]],
        ["Checkpoint pairs (seeds)", f"{len(design['checkpoints'])} ({', '.join(str(s) for s in design['checkpoints'])})"],
        ["Task profiles", ", ".join(str(p) for p in design["task_profiles"]) or "–"],
        ["Primary price λ (per ms)", lam_text],
        ["Declared price grid (per ms)", ", ".join(w.price(p) for p in r["price_grid"]) or "–"],
    ], "ll")
    if design["banks"]:
        lines += _table(["Bank", "States"], [[b["name"], _thousands(int(b["states"]))] for b in design["banks"]], "lr")

    # operating points
    lines += ["## Policy operating points", "", f"### Aggregate (λ = {lam_text} per ms)", ""]
    lines += _table(["Policy", "Name", "Kind", "Regret", "Latency (ms)", f"Decision cost at λ = {lam_text}",
                     "Escalation"], _policy_rows(r), "lllrrrr")
    per = [[row["checkpoint"], p["label"], w.num(row["regret"]), w.ms(row["latency_ms"]), w.num(row["cost"]),
            w.pct(row["escalation_rate"])]
           for p in r["policies"] for row in p["per_checkpoint"]]
    per.sort(key=lambda row: (design["checkpoints"].index(row[0]) if row[0] in design["checkpoints"]
                              else len(design["checkpoints"]), row[0]))
    if per:
        lines += ["### Per checkpoint pair", ""]
        lines += _table(["Checkpoint", "Policy", "Regret", "Latency (ms)", "Decision cost", "Escalation"], per,
                        "rlrrrr")

    # comparisons and gates
    primary, secondary = w.primary_comparisons(r), w.secondary_comparisons(r)
    lines += ["## Primary comparisons", ""]
    if primary:
        lines += ["Intervals are 2.5%–97.5% percentile-bootstrap intervals under the recorded resampling scheme; the "
                  "one-sided upper bound is the bootstrap quantile at the listed level (Bonferroni over the family). "
                  "They are approximate statements conditional on the fixed tasks, banks and checkpoint pairs.", ""]
        lines += _comparison_table(r, primary)
    else:
        lines += ["No primary comparison is recorded.", ""]
    lines += ["### Gate verdicts", ""]
    if r["gates"]:
        gate_rows = []
        for g in r["gates"]:
            again = w.recompute_gate(r, g)
            gate_rows.append([g["name"], "primary" if w.gate_is_primary(r, g) else "secondary",
                              f"{w.GATE_KINDS[g['kind']]} {w.bound(g['bound'])}", ", ".join(g["comparisons"]),
                              g["verdict"].upper(), again or "–", g["detail"] or "–"])
        lines += _table(["Gate", "Role", "Criterion", "Comparisons", "Recorded verdict",
                         "Recomputed from recorded statistics", "Detail"], gate_rows, "lllllll")
        lines += ["Verdicts are reported exactly as recorded. Secondary comparisons, robustness rows and "
                  "compute-price sensitivity points below are descriptive and do not change them.", ""]
    else:
        lines += ["No gates are declared.", ""]
    lines += ["## Secondary comparisons", ""]
    lines += _comparison_table(r, secondary) if secondary else ["No secondary comparison is recorded.", ""]

    # crossed
    lines += ["## Crossed sensitivity (empirical sensitivity quantiles)", "",
              "The crossed sensitivity resamples checkpoint positions and one common physical-state index vector "
              "shared across the sampled positions. Its 2.5%–97.5% values are empirical sensitivity quantiles for "
              "the observed checkpoint distribution, not coverage statements for a broader checkpoint-generating "
              "population.", ""]
    crossed = [c for c in r["comparisons"] if c["crossed"]]
    if crossed:
        lines += _table(["Comparison", "Role", "Point", "2.5%–97.5% empirical sensitivity quantiles",
                         "Upper empirical sensitivity quantile"],
                        [[c["name"], "primary" if c["primary"] else "secondary", w.signed(c["crossed"]["point"]),
                          w.interval(c["crossed"]["low"], c["crossed"]["high"]),
                          f"{w.signed(c['crossed']['upper'])} (at {c['upper_quantile']:g})"] for c in crossed],
                        "llrlr")
    else:
        lines += ["No crossed sensitivity is recorded.", ""]

    # robustness
    lines += ["## Robustness rows", "", "### Per checkpoint pair", "",
              "Fixed-design diagnostics: each row is one frozen checkpoint pair, not a draw from a population of "
              "training runs.", ""]
    rows = [[c["name"], row["checkpoint"], w.signed(row["point"]), w.interval(row["low"], row["high"]),
             "yes" if row["point"] < 0 else "no"] for c in r["comparisons"] for row in c["per_checkpoint"]]
    lines += (_table(["Comparison", "Checkpoint", "Point", "95% interval", "Point negative"], rows, "lrrll")
              if rows else ["No per-checkpoint rows are recorded.", ""])
    lines += ["### Per bank", ""]
    rows = [[c["name"], row["bank"], w.signed(row["point"])] for c in r["comparisons"] for row in c["per_bank"]]
    lines += _table(["Comparison", "Bank", "Point"], rows, "llr") if rows else ["No per-bank rows are recorded.", ""]
    lines += ["### Per task profile", ""]
    rows = [[c["name"], row["profile"], w.signed(row["point"])] for c in r["comparisons"] for row in c["per_profile"]]
    lines += (_table(["Comparison", "Profile", "Point"], rows, "llr")
              if rows else ["No per-profile rows are recorded.", ""])
    lines += ["### Per-state heterogeneity", "",
              "State effects are task- and checkpoint-averaged candidate-minus-reference differences per physical "
              "state.", ""]
    rows = []
    for c in r["comparisons"]:
        e = np.asarray(c["state_effects"], dtype=np.float64)
        if e.size == 0:
            continue
        rows.append([c["name"], _thousands(int(e.size)), w.signed(float(e.mean())), w.pct(float(np.mean(e < 0))),
                     w.pct(float(np.mean(e > 0))), w.signed(float(e.min())), w.signed(float(np.median(e))),
                     w.signed(float(e.max()))])
    lines += (_table(["Comparison", "States", "Mean state effect", "States < 0 (favour candidate)",
                      "States > 0 (favour reference)", "Min", "Median", "Max"], rows, "lrrrrrrr")
              if rows else ["No state effects are recorded.", ""])

    # prices
    lines += ["## Compute-price sensitivity", "",
              f"A frozen primary compute price (λ = {lam_text} per ms) and separately declared sensitivity points; "
              "nothing is claimed between or beyond the listed prices.", ""]
    points = r["price_sensitivity"]
    if points:
        comp_names = [c["name"] for c in r["comparisons"] if any(c["name"] in pt["differences"] for pt in points)]
        comp_names += sorted({n for pt in points for n in pt["differences"]} - set(comp_names))
        rows = []
        for pt in points:
            row: list[Any] = [w.price(pt["price"]) + (" (primary)" if float(pt["price"]) == lam else ""),
                              "re-selected" if pt["thresholds_reselected"] else "fixed at primary"]
            for n in comp_names:
                d = pt["differences"].get(n)
                row.append(f"{w.signed(d['point'])} {w.interval(d['low'], d['high'])}" if d else "–")
            rows.append(row)
        lines += ["### Candidate − reference differences", ""]
        lines += _table(["λ (per ms)", "Thresholds", *comp_names], rows, "ll" + "r" * len(comp_names))
        pol_names = [p["name"] for p in r["policies"] if any(p["name"] in pt["costs"] for pt in points)]
        pol_names += sorted({n for pt in points for n in pt["costs"]} - set(pol_names))
        if pol_names:
            rows = [[w.price(pt["price"])] + [w.num(pt["costs"][n]) if n in pt["costs"] else "–" for n in pol_names]
                    for pt in points]
            lines += ["### Policy decision costs", ""]
            lines += _table(["λ (per ms)", *[w.label(r, n) for n in pol_names]], rows, "r" * (1 + len(pol_names)))
    else:
        lines += ["No price-sensitivity points are recorded.", ""]

    # matched count
    lines += ["## Matched-count random routing benchmark", ""]
    m = r["matched_count"]
    if m:
        k = float(m["p_bench"]) * (int(m["draws"]) + 1) - 1
        frac = (f" = (1 + {int(round(k))}) / ({int(m['draws'])} + 1)" if abs(k - round(k)) < 1e-6 and k > -0.5
                else "")
        lines += _table(["Draws", "Candidate cost", "Mean random matched-count cost", "Plus-one tail fraction"],
                        [[m["draws"], w.num(m["candidate_cost"]), w.num(m["random_mean"]),
                          f"{m['p_bench']:.5f}{frac}"]], "rrrr")
        lines += ["Descriptive benchmark relative to the specified random-policy generator: it counts matched-count "
                  "random routings with cost no larger than the candidate's. It is not a design-based p-value and "
                  "is not part of the inferential family.", ""]
    else:
        lines += ["No matched-count benchmark is recorded.", ""]

    # capacity
    lines += ["## Capacity reversals", ""]
    cap = r["capacity"]
    if cap:
        rows = [["all rows", w.pct(cap["full_better_rate"]), w.pct(cap["medium_better_rate"]),
                 w.pct(cap["tie_rate"])]]
        rows += [[row["checkpoint"], w.pct(row["full_better_rate"]), w.pct(row["medium_better_rate"]),
                  w.pct(max(0.0, 1.0 - float(row["full_better_rate"]) - float(row["medium_better_rate"])))]
                 for row in cap["per_checkpoint"]]
        lines += _table(["Checkpoint pair", "Full better", "Medium better", "Tie"], rows, "lrrr")
        lines += ["Shares of (checkpoint pair, state, task) rows on which each fixed capacity has the lower decision regret. "
                  "Realized reversals show state-level heterogeneity in this finite audit; they do not by themselves "
                  "establish value available to the routing interface.", ""]
    else:
        lines += ["No capacity comparison is recorded.", ""]

    # latency ledger
    lines += ["## Latency ledger and κ", "",
              "c_M and c_F are the standalone Medium and Full latencies, s_G the always-paid sequential latency "
              "(Medium plus interface and router), d_F the additional latency of an escalation to Full, and "
              "κ = s_G + d_F − c_F the signed sequential-to-standalone Full latency gap (ms per decision unit).", ""]
    ledger = {str(k): v for k, v in r["latency"].items()}
    if ledger:
        order = [str(s) for s in design["checkpoints"] if str(s) in ledger]
        order += sorted(set(ledger) - set(order), key=lambda s: int(s))
        rows = []
        for seed in order:
            e = ledger[seed]
            kappa_again = float(e["sequential"]) + float(e["escalation"]) - float(e["full"])
            rows.append([seed, w.ms(e["medium"]), w.ms(e["full"]), w.ms(e["sequential"]), w.ms(e["escalation"]),
                         w.ms(e["kappa"]), w.ms(kappa_again), w.num(lam * float(e["kappa"]))])
        means = {k: math.fsum(float(ledger[s][k]) for s in order) / len(order) for k in LATENCY_FIELDS}
        rows.append(["mean", w.ms(means["medium"]), w.ms(means["full"]), w.ms(means["sequential"]),
                     w.ms(means["escalation"]), w.ms(means["kappa"]),
                     w.ms(means["sequential"] + means["escalation"] - means["full"]), w.num(lam * means["kappa"])])
        lines += _table(["Checkpoint", "c_M Medium", "c_F Full", "s_G sequential", "d_F escalation", "κ (recorded)",
                         "s_G + d_F − c_F", f"λκ at λ = {lam_text}"], rows, "rrrrrrrr")
    else:
        lines += ["No latency ledger is recorded.", ""]

    # clairvoyant
    lines += ["## Clairvoyant gap", ""]
    cv = r["clairvoyant"]
    if cv:
        lines += _table(["Candidate decision cost", "Realized-loss clairvoyant lower bound", "Gap (candidate − bound)"],
                        [[w.num(cand["cost"]), w.num(cv["cost"]), w.signed(cv["gap"])]], "rrr")
        lines += ["The clairvoyant lower bound selects per row from realized audit outcomes with zero router overhead; "
                  "those outcomes are unavailable at routing time, and the bound is not the Bayes interface oracle.",
                  ""]
    else:
        lines += ["No clairvoyant bound is recorded.", ""]

    # serialization audit
    lines += ["## Threshold serialization audit", "",
              "Scientific replay reads each serialized threshold string as float32 and escalates only when "
              "score > threshold. Equalities count rows whose score equals the threshold; float64 flips count "
              "decisions a float64 read of the threshold would change.", ""]
    audit = r["serialization_audit"]
    if audit:
        rows = [[a["policy"], a["checkpoint"], w.price(a["price"]), _code(a["threshold"]), _thousands(int(a["rows"])),
                 _thousands(int(a["equalities"])), _thousands(int(a["float64_flips"]))] for a in audit]
        rows.append(["total", "", "", "", _thousands(sum(int(a["rows"]) for a in audit)),
                     _thousands(sum(int(a["equalities"]) for a in audit)),
                     _thousands(sum(int(a["float64_flips"]) for a in audit))])
        lines += _table(["Policy", "Checkpoint", "λ (per ms)", "Threshold", "Rows", "Equalities", "Float64 flips"],
                        rows, "lrrlrrr")
    else:
        lines += ["No serialization audit is recorded.", ""]

    # models
    lines += ["## Frozen models", ""]
    if r["models"]:
        rows = [[mo["capacity"].capitalize(), mo["architecture"], _thousands(int(mo["parameters"])),
                 _thousands(int(mo["macs_per_candidate"])), ", ".join(str(s) for s in mo["checkpoints"]) or "–"]
                for mo in r["models"]]
        lines += _table(["Capacity", "Architecture", "Parameters", "MACs per candidate", "Checkpoints"], rows, "llrrl")
    else:
        lines += ["No model table is recorded.", ""]

    lines += _figure_section(figures)
    lines += ["## Conclusions", "", "Worded from the recorded numbers within the protocol's claim guardrails.", ""]
    lines += [f"- {_cell(s)}" for s in w.conclusions(r)]
    return "\n".join(lines).rstrip("\n") + "\n"


__all__ = ["FORMAT", "ResultsError", "check_results", "render_markdown"]
