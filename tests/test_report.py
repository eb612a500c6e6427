"""The audit report: tables, figures, reproducible bytes, atomic replacement, guardrail wording."""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from wmaudit import report  # noqa: E402
from wmaudit.report import wording  # noqa: E402
from wmaudit.results import Results, check_results  # noqa: E402

PRICE_GRID = [0.0, 0.002, 0.005, 0.01, 0.025, 0.05]
CHECKPOINTS = [92002, 2026, 314159]


def synthetic_results(
    *,
    router_slower: bool = True,
    router_dearer_than_full: bool = False,
    gate_pass: bool = True,
    full_better_rate: float = 0.549,
    medium_better_rate: float = 0.451,
    checkpoint_medium_better: float | None = None,
    clairvoyant_gap: float | None = None,
    crossed: bool = True,
    matched_count: bool = True,
    states: int = 240,
    seed: int = 0,
    router_label: str = "Prediction router",
) -> dict[str, Any]:
    """A ``wmaudit-results/1`` dict shaped like the PushT V106 audit (synthetic numbers).

    Knobs: ``router_slower`` (router latency above both fixed policies, else below both);
    ``router_dearer_than_full`` (router cost above Fixed Full's); ``gate_pass`` (if false the
    router-vs-full comparison has a positive upper bound and its gates are recorded as failed,
    while every secondary and price-sensitivity point still favours the router); the capacity
    reversal rates; ``clairvoyant_gap`` (default: candidate cost minus 0.02031).
    """
    rng = np.random.default_rng(seed)
    lam = 0.002
    tie = max(0.0, 1.0 - full_better_rate - medium_better_rate)

    def pol(name: str, label: str, kind: str, regret: float, latency: float, esc: float | None) -> dict[str, Any]:
        per = []
        for i, ck in enumerate(CHECKPOINTS):
            r = regret + (i - 1) * 0.0004
            lat = latency + (i - 1) * 0.003
            per.append({"checkpoint": ck, "regret": r, "latency_ms": lat, "cost": r + lam * lat,
                        "escalation_rate": None if esc is None else min(1.0, max(0.0, esc + (i - 1) * 0.01))})
        return {"name": name, "label": label, "kind": kind, "regret": regret, "latency_ms": latency,
                "cost": regret + lam * latency, "escalation_rate": esc, "per_checkpoint": per}

    router_latency = 0.651 if router_slower else 0.25
    router_regret = 0.02907 if not router_dearer_than_full else 0.03300
    policies = [
        pol("prediction-router", router_label, "sequential-router", router_regret, router_latency, 0.42),
        pol("fixed-medium", "Fixed Medium", "fixed", 0.03411, 0.281, 0.0),
        pol("fixed-full", "Fixed Full", "fixed", 0.03222, 0.364, 1.0),
        pol("task-only", "Task-only input router", "input-router", 0.03225, 0.36, 0.991),
        pol("margin", "Medium-margin router", "sequential-router", 0.0355, 0.52, 0.42),
        pol("random", "Matched random input", "random", 0.0360, 0.33, 0.42),
        pol("clairvoyant", "Clairvoyant (realized outcomes)", "bound", 0.01967, 0.32, None),
    ]
    cost = {p["name"]: p["cost"] for p in policies}

    def comp(name: str, reference: str, primary: bool, *, upper_shift: float = 0.0) -> dict[str, Any]:
        point = cost["prediction-router"] - cost[reference]
        half = 0.00042
        effects = rng.normal(point, 0.012, size=states)
        effects += point - effects.mean()
        c: dict[str, Any] = {
            "name": name, "candidate": "prediction-router", "reference": reference, "primary": primary,
            "scheme": "state-clustered", "reps": 20000, "seed": 106031, "family_size": 5 if primary else 1,
            "upper_quantile": 0.99 if primary else 0.95,
            "point": point, "low": point - half, "high": point + half + upper_shift,
            "upper": point + 0.8 * half + upper_shift,
            "crossed": ({"point": point, "low": point - 2 * half, "high": point + 2 * half,
                         "upper": point + 1.7 * half} if crossed and primary else None),
            "per_checkpoint": [{"checkpoint": ck, "point": point + (i - 1) * 0.0001,
                                "low": point + (i - 1) * 0.0001 - 0.0006, "high": point + (i - 1) * 0.0001 + 0.0006}
                               for i, ck in enumerate(CHECKPOINTS)],
            "per_bank": [{"bank": "audit-8", "point": point - 0.0001}, {"bank": "audit-9", "point": point + 0.0001}],
            "per_profile": [{"profile": prof, "point": point + d}
                            for prof, d in (("balanced", 0.0), ("position", -0.0002), ("orientation", 0.0002))],
            "state_effects": [float(x) for x in effects],
        }
        return c

    comparisons = [
        comp("router-vs-medium", "fixed-medium", True),
        comp("router-vs-full", "fixed-full", True, upper_shift=0.0 if gate_pass else 0.0025),
        comp("router-vs-task-only", "task-only", True),
        comp("router-vs-margin", "margin", True),
        comp("router-vs-random", "random", True),
        comp("router-vs-full-p90", "fixed-full", False),
    ]
    if not gate_pass:
        # keep the point favourable but push the upper bound (and the checkpoint points) above zero
        c = comparisons[1]
        c["point"] = -0.0004
        c["low"], c["high"], c["upper"] = -0.0012, 0.0006, 0.0004
        c["crossed"] = {"point": -0.0004, "low": -0.0020, "high": 0.0012, "upper": 0.0010} if crossed else None
        for row, point in zip(c["per_checkpoint"], (-0.0010, -0.0004, 0.0002)):
            row.update(point=point, low=point - 0.0006, high=point + 0.0006)
    gates = [
        {"name": "global-upper", "kind": "upper_below", "comparisons": [c["name"] for c in comparisons if c["primary"]],
         "bound": 0.0, "verdict": "pass" if gate_pass else "fail",
         "detail": "all five upper bounds below zero" if gate_pass else "router-vs-full upper bound is above zero"},
        {"name": "full-checkpoints", "kind": "every_checkpoint_point_below", "comparisons": ["router-vs-full"], "bound": 0.0,
         "verdict": "pass" if gate_pass else "fail", "detail": ""},
        {"name": "medium-point", "kind": "point_below", "comparisons": ["router-vs-medium"], "bound": 0.0,
         "verdict": "pass", "detail": "aggregate point below zero"},
    ]
    sens = []
    for p in PRICE_GRID:
        diffs = {}
        for c in comparisons:
            point = float(c["point"]) - 0.15 * (0.002 - p) if gate_pass else -0.003 + 0.01 * p
            diffs[c["name"]] = {"point": point, "low": point - 0.0004, "high": point + 0.0004}
        sens.append({"price": p, "thresholds_reselected": True,
                     "costs": {q["name"]: q["regret"] + p * q["latency_ms"] for q in policies},
                     "differences": diffs})
    cand_cost = cost["prediction-router"]
    gap = cand_cost - 0.02031 if clairvoyant_gap is None else clairvoyant_gap
    cmb = medium_better_rate if checkpoint_medium_better is None else checkpoint_medium_better
    return {
        "format": "wmaudit-results/1",
        "protocol": {"id": "pusht-v106-synthetic", "description": "Synthetic PushT-shaped audit for report tests",
                     "environment": "pusht", "backend": "rapier", "sha256": "ab" * 32},
        "design": {"states": states, "tasks": 39, "checkpoints": CHECKPOINTS,
                   "banks": [{"name": "audit-8", "states": states // 2}, {"name": "audit-9", "states": states - states // 2}],
                   "task_profiles": ["balanced", "position", "orientation"]},
        "primary_price": lam,
        "price_grid": PRICE_GRID,
        "latency": {str(ck): {"medium": 0.281, "full": 0.364, "sequential": 0.40 + 0.001 * i, "escalation": 0.46,
                              "kappa": 0.40 + 0.001 * i + 0.46 - 0.364}
                    for i, ck in enumerate(CHECKPOINTS)},
        "policies": policies,
        "candidate": "prediction-router",
        "comparisons": comparisons,
        "gates": gates,
        "price_sensitivity": sens,
        "matched_count": ({"draws": 5000, "candidate_cost": cand_cost, "random_mean": cost["random"],
                           "p_bench": 1 / 5001} if matched_count else None),
        "capacity": {"full_better_rate": full_better_rate, "medium_better_rate": medium_better_rate, "tie_rate": tie,
                     "per_checkpoint": [{"checkpoint": ck, "full_better_rate": full_better_rate,
                                         "medium_better_rate": cmb} for ck in CHECKPOINTS]},
        "clairvoyant": {"cost": cand_cost - gap, "gap": gap},
        "serialization_audit": [
            {"policy": "task-only", "checkpoint": ck, "price": p, "threshold": "0.0123" if p < 0.02 else "inf",
             "rows": 62400, "equalities": 800 if p >= 0.025 else 0, "float64_flips": 0 if p < 0.05 else 200}
            for ck in CHECKPOINTS for p in PRICE_GRID
        ],
        "models": [
            {"capacity": "medium", "architecture": "MLP 256x2", "parameters": 99392, "macs_per_candidate": 98816,
             "checkpoints": CHECKPOINTS},
            {"capacity": "full", "architecture": "MLP 512x3", "parameters": 592448, "macs_per_candidate": 590848,
             "checkpoints": CHECKPOINTS},
        ],
    }


def typed(**knobs: Any) -> Results:
    """:func:`synthetic_results` read into its records, as the report's functions take them."""
    return check_results(synthetic_results(**knobs))


def _text(sentences: list[str]) -> str:
    return " ".join(sentences)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# -- the report ------------------------------------------------------------------------------------


def test_report_has_every_section_table_and_figure(tmp_path):
    results = synthetic_results()
    paths = report.write_report(results, tmp_path / "report")
    assert paths.markdown == tmp_path / "report" / "report.md"
    md = paths.markdown.read_text()
    for heading in ("# Audit report: pusht-v106-synthetic", "## Design", "## Policy operating points",
                    "### Per checkpoint pair", "## Primary comparisons", "### Gate verdicts",
                    "## Secondary comparisons", "## Crossed sensitivity (empirical sensitivity quantiles)",
                    "## Robustness rows", "### Per bank", "### Per task profile", "### Per-state heterogeneity",
                    "## Compute-price sensitivity", "## Matched-count random routing benchmark",
                    "## Capacity reversals", "## Latency ledger and κ", "## Clairvoyant gap",
                    "## Threshold serialization audit", "## Frozen models", "## Figures", "## Conclusions"):
        assert heading + "\n" in md, heading
    assert "ab" * 32 in md
    # table headers and a few cells
    assert "| Policy | Name | Kind | Regret | Latency (ms) | Decision cost at λ = 0.002 | Escalation |" in md
    assert "| Prediction router (candidate) | `prediction-router` | sequential-router | 0.029070 | 0.651 | 0.030372 | 42.0% |" in md
    assert "| Fixed Medium | `fixed-medium` | fixed | 0.034110 | 0.281 | 0.034672 | 0.0% |" in md
    assert "One-sided upper" in md and "global-upper: pass" in md
    router_vs_medium = 0.029070 + 0.002 * 0.651 - (0.03411 + 0.002 * 0.281)
    assert f"{router_vs_medium:+.6f}" in md
    assert "2.5%–97.5% empirical sensitivity quantiles" in md
    assert "| Checkpoint | c_M Medium | c_F Full | s_G sequential | d_F escalation | κ (recorded) |" in md
    assert "| Policy | Checkpoint | λ (per ms) | Threshold | Rows | Equalities | Float64 flips |" in md
    assert "| task-only | 92002 | 0.05 | `inf` | 62,400 | 800 | 200 |" in md
    assert "| Medium | MLP 256x2 | 99,392 | 98,816 | 92002, 2026, 314159 |" in md
    assert "0.00020 = (1 + 0) / (5000 + 1)" in md
    assert "not a design-based p-value" in md
    assert "| all rows | 54.9% | 45.1% | 0.0% |" in md
    for stem, _, _ in report.FIGURES:
        assert f"![" in md and f"(figures/{stem}.png)" in md and f"(figures/{stem}.svg)" in md
    assert md.endswith("\n") and "\n\n\n" not in md


def test_figures_exist_as_png_and_svg(tmp_path):
    paths = report.write_report(synthetic_results(), tmp_path / "out")
    names = [p.name for p in paths.figures]
    assert names == [f"{stem}.{ext}" for stem, _, _ in report.FIGURES for ext in ("png", "svg")]
    for p in paths.figures:
        data = p.read_bytes()
        assert p.is_file() and len(data) > 1000, p
        if p.suffix == ".png":
            assert data.startswith(b"\x89PNG\r\n\x1a\n")
        else:
            assert data.lstrip().startswith(b"<?xml") and b"<svg" in data
            assert b"<dc:date>" not in data


def test_same_input_gives_identical_bytes(tmp_path):
    a = report.write_report(synthetic_results(seed=3), tmp_path / "a")
    b = report.write_report(synthetic_results(seed=3), tmp_path / "b")
    fa, fb = _files(a.markdown.parent), _files(b.markdown.parent)
    assert sorted(fa) == sorted(fb) and len(fa) == 1 + 2 * len(report.FIGURES)
    for name in fa:
        assert fa[name] == fb[name], name
    # and rewriting in place gives the same bytes again
    report.write_report(synthetic_results(seed=3), tmp_path / "a")
    assert _files(tmp_path / "a") == fb


def test_report_does_not_depend_on_the_users_rc_params(tmp_path):
    import matplotlib

    a = report.write_report(synthetic_results(), tmp_path / "a")
    with matplotlib.rc_context({"font.size": 20, "svg.hashsalt": None, "axes.prop_cycle": matplotlib.cycler(color=["k"])}):
        b = report.write_report(synthetic_results(), tmp_path / "b")
    assert _files(a.markdown.parent) == _files(b.markdown.parent)
    assert matplotlib.rcParams["svg.hashsalt"] is None or matplotlib.rcParams["svg.hashsalt"] != "wmaudit-report/1"


def test_results_round_trip_through_json(tmp_path):
    results = synthetic_results()
    (tmp_path / "results.json").write_text(json.dumps(results))
    loaded = report.load_results(tmp_path / "results.json")
    assert isinstance(loaded, Results)
    assert json.dumps(loaded.to_dict(), indent=2, sort_keys=True) == json.dumps(results, indent=2, sort_keys=True)
    a = report.write_report(loaded, tmp_path / "a")
    b = report.write_report(results, tmp_path / "b")
    assert a.markdown.read_bytes() == b.markdown.read_bytes()


# -- atomic replacement ---------------------------------------------------------------------------


def test_failing_render_leaves_existing_report_untouched(tmp_path, monkeypatch):
    out = tmp_path / "report"
    report.write_report(synthetic_results(), out)
    before = _files(out)

    def broken(results, fig_dir):
        fig_dir.mkdir(parents=True)
        (fig_dir / "forest.png").write_bytes(b"partial")
        raise RuntimeError("renderer crashed")

    monkeypatch.setattr(report, "render_figures", broken)
    with pytest.raises(RuntimeError, match="renderer crashed"):
        report.write_report(synthetic_results(gate_pass=False), out)
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no staging or aside directory left


def test_forbidden_label_fails_without_touching_the_report(tmp_path):
    out = tmp_path / "report"
    report.write_report(synthetic_results(), out)
    before = _files(out)
    with pytest.raises(report.ReportError, match="near oracle"):
        report.write_report(synthetic_results(router_label="Near oracle router"), out)
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_successful_rewrite_replaces_the_old_report(tmp_path):
    out = tmp_path / "report"
    report.write_report(synthetic_results(), out)
    (out / "stale.txt").write_text("from an earlier run")
    report.write_report(synthetic_results(gate_pass=False), out)
    assert not (out / "stale.txt").exists()
    assert "recorded verdict fail" in (out / "report.md").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_refuses_to_replace_a_directory_that_is_not_a_report(tmp_path):
    out = tmp_path / "data"
    out.mkdir()
    (out / "results.json").write_text("{}")
    with pytest.raises(report.ReportError, match="not a report directory"):
        report.write_report(synthetic_results(), out)
    assert (out / "results.json").read_text() == "{}"
    empty = tmp_path / "empty"
    empty.mkdir()
    report.write_report(synthetic_results(), empty)
    assert (empty / "report.md").is_file()


# -- input checking ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r.update(format="wmaudit-results/2"), r"^results\.format: "),
        (lambda r: r.pop("policies"), r"^results\.policies: missing"),
        (lambda r: r.update(candidate="nobody"), r"^results\.candidate: 'nobody' is not a listed policy"),
        (lambda r: r["policies"][1].update(cost=float("nan")), r"^results\.policies\[1\]\.cost: must be finite"),
        (lambda r: r["policies"][0].update(escalation_rate=1.5), r"^results\.policies\[0\]\.escalation_rate: "),
        (lambda r: r["gates"][0]["comparisons"].append("ghost"), r"^results\.gates\[0\]\.comparisons\[5\]: 'ghost'"),
        (lambda r: r["gates"][1].update(verdict="PASS"), r"^results\.gates\[1\]\.verdict: 'PASS' is not one of"),
        (lambda r: r["comparisons"][0].update(scheme="crossed"), r"^results\.comparisons\[0\]\.scheme: "),
        (lambda r: r["comparisons"][2]["state_effects"].append("x"), r"^results\.comparisons\[2\]\.state_effects\[240\]"),
        (lambda r: r["latency"].update(abc={}), r"^results\.latency\['abc'\]: keys must be"),
        (lambda r: r["models"][0].update(parameters=1.5), r"^results\.models\[0\]\.parameters: must be an integer"),
    ],
)
def test_bad_results_name_the_field(tmp_path, mutate, message):
    results = synthetic_results(states=240)
    mutate(results)
    with pytest.raises(report.ResultsError, match=message):
        report.write_report(results, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []


def test_in_memory_results_with_int_latency_keys_and_rounded_rates(tmp_path):
    results = synthetic_results()
    results["latency"] = {int(k): v for k, v in results["latency"].items()}
    results["capacity"]["tie_rate"] = 1.0 - 0.549 - 0.451 - 1e-17  # a rounding below zero
    md = report.write_report(results, tmp_path / "out").markdown.read_text()
    assert "| 92002 | 0.281 | 0.364 | 0.400 | 0.460 | 0.496 | 0.496 | 0.000992 |" in md
    assert "| all rows | 54.9% | 45.1% | 0.0% |" in md and "-0.0%" not in md


def test_results_format_doc_lists_every_field():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "results-format.md").read_text()
    results = synthetic_results()
    keys = set(results)
    for section in ("protocol", "design", "matched_count", "capacity", "clairvoyant"):
        keys |= set(results[section])
    keys |= set(results["policies"][0]) | set(results["comparisons"][0]) | set(results["gates"][0])
    keys |= set(results["price_sensitivity"][0]) | set(results["serialization_audit"][0]) | set(results["models"][0])
    keys |= set(next(iter(results["latency"].values())))
    for key in sorted(keys):
        assert f"`{key}`" in doc, key


def test_nullable_sections_say_not_recorded(tmp_path):
    results = synthetic_results(crossed=False, matched_count=False)
    results["capacity"] = None
    results["clairvoyant"] = None
    results["price_sensitivity"] = []
    results["serialization_audit"] = []
    results["models"] = []
    md = report.write_report(results, tmp_path / "out").markdown.read_text()
    for text in ("No crossed sensitivity is recorded.", "No matched-count benchmark is recorded.",
                 "No capacity comparison is recorded.", "No clairvoyant bound is recorded.",
                 "No price-sensitivity points are recorded.", "No serialization audit is recorded.",
                 "No model table is recorded."):
        assert text in md
    assert wording.find_forbidden(md) == []


# -- guardrail wording -------------------------------------------------------------------------------


def test_slower_router_lowers_the_objective_but_is_slower():
    text = _text(wording.latency_sentences(typed(router_slower=True)))
    assert "lowers the priced decision objective but is slower than both fixed policies" in text
    assert "0.651 ms against Fixed Medium 0.281 ms, Fixed Full 0.364 ms" in text
    assert "saves compute" not in text.lower() and "lower measured mean latency" not in text


def test_faster_router_is_not_called_slower():
    text = _text(wording.latency_sentences(typed(router_slower=False)))
    assert "is slower than" not in text
    assert "lower measured mean latency" in text and "not synchronized end-to-end deployment timing" in text
    assert wording.find_forbidden(text) == []


def test_router_dearer_than_full_does_not_claim_the_objective_against_it():
    results = typed(router_dearer_than_full=True)
    text = _text(wording.latency_sentences(results))
    assert "lowers the priced decision objective but is slower than Fixed Medium:" in text
    assert "does not lower the priced decision objective relative to Fixed Full" in text
    assert "both fixed policies" not in text


def test_capacity_reversal_is_state_and_task_dependent():
    text = _text(wording.capacity_sentences(typed(full_better_rate=0.549, medium_better_rate=0.451)))
    assert "The value of Full is state- and task-dependent" in text
    assert "Full has the lower decision regret on 54.9% of rows and Medium on 45.1%" in text
    assert "both fixed capacities win on substantial subsets" in text
    assert "better expert" not in text.lower()


def test_no_reversal_is_a_finite_audit_observation_only():
    results = typed(full_better_rate=0.8, medium_better_rate=0.0)
    text = _text(wording.capacity_sentences(results))
    assert "Medium never has the lower decision regret" in text
    assert "state- and task-dependent" not in text and "better expert" not in text.lower()
    # a reversal inside checkpoint pairs is still reported
    text = _text(wording.capacity_sentences(typed(full_better_rate=0.8, medium_better_rate=0.0,
                                                              checkpoint_medium_better=0.1)))
    assert "Within checkpoint pairs 92002, 2026 and 314159 both capacities win" in text


def test_clairvoyant_gap_remains_and_is_never_near_oracle():
    results = typed()
    text = _text(wording.clairvoyant_sentences(results))
    assert "remains to the realized-loss clairvoyant lower bound" in text
    assert "uses unavailable audit outcomes and zero router overhead" in text
    assert "oracle" in text and wording.find_forbidden(text) == []
    text = _text(wording.clairvoyant_sentences(typed(clairvoyant_gap=0.0)))
    assert "remains" not in text and "not positive" in text and wording.find_forbidden(text) == []


def test_passing_gates_are_stated_as_recorded():
    text = _text(wording.gate_sentences(typed(gate_pass=True)))
    assert "Primary gate global-upper (one-sided upper bound below 0" in text
    assert "recorded verdict pass" in text and "All 3 declared gates pass as recorded." in text
    assert "fail" not in text


def test_failed_primary_gate_is_never_rescued():
    results = typed(gate_pass=False)
    gates = wording.gate_sentences(results)
    text = _text(gates)
    assert "Primary gate global-upper" in text and "recorded verdict fail" in text
    assert "2 of 3 declared gates fail as recorded: global-upper and full-checkpoints." in text
    assert "do not change that verdict" in text
    assert "pass as recorded" not in text and "Recomputing" not in text  # the fixture is consistent
    assert "2 of 3 fixed checkpoint-pair points are negative" in _text(wording.comparison_sentences(results))
    # everything else is favourable, and is labelled descriptive
    secondary = [s for s in wording.comparison_sentences(results) if s.startswith("Secondary")]
    assert secondary and "do not change the recorded gate verdicts" in secondary[0]
    prices = _text(wording.price_sentences(results))
    assert "do not change the gate verdicts recorded at the primary price" in prices
    allc = _text(wording.conclusions(results)).lower()
    for rescue in ("support", "overall", "nevertheless", "despite", "confirm"):
        assert rescue not in allc, rescue


def test_recorded_verdict_is_kept_even_when_the_statistics_disagree():
    results = synthetic_results(gate_pass=True)
    results["gates"][2]["verdict"] = "fail"  # medium-point: point is negative, so recomputation says pass
    text = _text(wording.gate_sentences(check_results(results)))
    assert "Primary gate medium-point (point estimate below 0 for Prediction router − Fixed Medium): recorded verdict fail" in text
    assert "Recomputing gate medium-point from the recorded statistics gives pass" in text
    assert "1 of 3 declared gates fail as recorded" in text


def test_price_claims_are_declared_points_not_a_frontier():
    results = typed(gate_pass=False)
    text = _text(wording.price_sentences(results))
    assert "a frozen primary compute price and separately declared sensitivity points" in text
    assert "primary λ = 0.002 per ms; sensitivity λ ∈ {0, 0.005, 0.01, 0.025, 0.05}" in text
    # -0.003 + 0.01 λ is negative below 0.3 for every declared price
    assert "Prediction router − Fixed Full (router-vs-full) is negative (favours the candidate) at every declared point" in text
    results = typed()
    text = _text(wording.price_sentences(results))
    assert ("Prediction router − Fixed Full (router-vs-full) is negative (favours the candidate) at λ ∈ {0, 0.002, 0.005, 0.01} and "
            "zero or positive at λ ∈ {0.025, 0.05}.") in text
    assert "Thresholds were re-selected on validation data separately at each declared price." in text
    assert "frontier" not in text


def test_scope_sentence_names_environment_backend_tasks_and_checkpoints():
    s = wording.scope_sentence(typed())
    assert s.startswith("Scope: these results hold for the pusht environment on the rapier backend, these 39 tasks")
    assert "3 frozen checkpoint pairs (seeds 92002, 2026, 314159)" in s
    assert "not evidence about arbitrary world models" in s


def test_matched_count_and_crossed_wording():
    results = typed()
    text = _text(wording.matched_count_sentences(results))
    assert "not a design-based p-value" in text and "0.00020" in text
    text = _text(wording.comparison_sentences(results))
    assert "empirical sensitivity quantiles" in text and "confidence interval" not in text


@pytest.mark.parametrize(
    ("slower", "dearer", "gate", "rates", "gap"),
    list(itertools.product([True, False], [False, True], [True, False], [(0.549, 0.451), (1.0, 0.0), (0.0, 0.3)],
                           [None, 0.0])),
)
def test_no_generated_report_contains_a_forbidden_phrase(tmp_path, slower, dearer, gate, rates, gap):
    results = typed(router_slower=slower, router_dearer_than_full=dearer, gate_pass=gate,
                                full_better_rate=rates[0], medium_better_rate=rates[1], clairvoyant_gap=gap,
                                states=40)
    sentences = report.conclusions(results)
    assert sentences and all(s.endswith(".") for s in sentences)
    assert wording.find_forbidden(_text(sentences)) == []
    md = report.render_markdown(results, report.FIGURES)
    assert wording.find_forbidden(md) == []
    assert "confidence interval" not in md.lower()


def test_find_forbidden_is_case_and_whitespace_insensitive():
    assert wording.find_forbidden("The router\nSAVES   compute") == ["saves compute"]
    assert wording.find_forbidden("Full is the better\texpert; near\u2011oracle") == ["better expert", "near-oracle"]
    assert wording.find_forbidden("a frozen primary compute price") == []
    assert all(p == p.lower() for p in wording.FORBIDDEN_PHRASES)


def test_writing_a_report_does_not_mutate_the_results(tmp_path):
    results = synthetic_results()
    before = copy.deepcopy(results)
    report.write_report(results, tmp_path / "out")
    assert results == before and check_results(results).to_dict() == before


def _with_model_quality(weak: bool) -> dict[str, Any]:
    """Synthetic results with training records and model quality: with ``weak``, Medium of the
    first checkpoint pair selected at its epoch cap, Full of the second with a negative R², and
    Medium of the third no better than a random candidate."""
    results = synthetic_results()
    for model in results["models"]:
        model["training"] = [{"checkpoint": ck, "epochs": 50, "epochs_run": 50,
                              "selected_epoch": 50 if weak and (model["capacity"], k) == ("medium", 0) else 31,
                              "validation_mse": 0.5} for k, ck in enumerate(CHECKPOINTS)]

    def fit(regret: float, r2: float) -> dict[str, Any]:
        return {"regret": regret, "oracle_agreement": 0.4, "r2": {"block_dx": r2, "block_dy": 0.7, "coverage": None}}

    results["model_quality"] = {
        "fields": ["block_dx", "block_dy", "coverage"], "random_candidate_regret": 0.0765,
        "per_checkpoint": [{"checkpoint": ck, "clairvoyant_regret": 0.03,
                            "medium": fit(0.0765 if weak and k == 2 else 0.041, 0.6),
                            "full": fit(0.039, -1.25 if weak and k == 1 else 0.8)} for k, ck in enumerate(CHECKPOINTS)]}
    return results


def test_weak_models_are_flagged_one_line_each(tmp_path):
    md = report.write_report(_with_model_quality(weak=True), tmp_path / "report").markdown.read_text()
    section = md.split("### Weak models\n")[1].split("\n## ")[0]
    flagged = [line for line in section.splitlines() if line.startswith("- **Weak model**")]
    assert flagged == [
        "- **Weak model** — Medium, checkpoint 92002: the selected epoch is 50 of its 50-epoch budget (validation error "
        "was still falling at the cap: a larger `models.epochs` may help).",
        "- **Weak model** — Medium, checkpoint 314159: its audit regret 0.076500 is no better than a uniformly random "
        "candidate's (0.076500).",
        "- **Weak model** — Full, checkpoint 2026: calibrated R² below zero (block_dx -1.250): worse than predicting "
        "each field's mean.",
    ], section
    healthy = report.write_report(_with_model_quality(weak=False), tmp_path / "healthy").markdown.read_text()
    assert "**Weak model**" not in healthy and "No frozen model is flagged" in healthy
