"""wmaudit.load_results: a finished run's results as polars frames."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import wmaudit
from wmaudit.frames import FROZEN, RESELECTED, RunFrames, load_results
from wmaudit.results import Results, ResultsError, check_results

CHECKPOINTS = [92002, 2026]
PRICES = [0.0, 0.002]
LAM = 0.002


def policy(name, kind, regret, latency, escalation):
    per = [{"checkpoint": ck, "regret": regret + 0.001 * i, "latency_ms": latency + 0.01 * i,
            "cost": regret + 0.001 * i + LAM * (latency + 0.01 * i), "escalation_rate": escalation}
           for i, ck in enumerate(CHECKPOINTS)]
    return {"name": name, "label": name.replace("-", " ").title(), "kind": kind, "regret": regret, "latency_ms": latency,
            "cost": regret + LAM * latency, "escalation_rate": escalation, "per_checkpoint": per}


def comparison(name, reference, point, *, primary, crossed, break_even, bank_intervals):
    return {
        "name": name, "candidate": "router", "reference": reference, "primary": primary, "scheme": "state-clustered",
        "reps": 2000, "seed": 7, "family_size": 2 if primary else 1, "upper_quantile": 0.975 if primary else 0.95,
        "point": point, "low": point - 0.01, "high": point + 0.01, "upper": point + 0.012,
        "crossed": {"point": point, "low": point - 0.02, "high": point + 0.02, "upper": point + 0.025} if crossed else None,
        "per_checkpoint": [{"checkpoint": ck, "point": point + 0.001 * i, "low": point - 0.02, "high": point + 0.02}
                           for i, ck in enumerate(CHECKPOINTS)],
        "per_bank": [{"bank": "pusht", "point": point, **({"low": point - 0.01, "high": point + 0.01} if bank_intervals else {})}],
        "per_profile": [{"profile": p, "point": point + d} for p, d in (("balanced", 0.0), ("position", 0.001))],
        "state_effects": [point - 0.1, point + 0.1],
        "break_even": ({"regret_difference": -0.04, "latency_difference_ms": 0.5, "status": "crossing", "price": 0.08,
                        "root": 0.08, "low": -0.2, "high": 0.4, "replicates_slower": 2000, "replicates_crossing": 1400,
                        "reps": 2000, "seed": 7, "scheme": "state-clustered"} if break_even else None),
    }


def sensitivity(points, reselected):
    return [{"price": p, "thresholds_reselected": reselected,
             "costs": {"router": 0.03 + p, "fixed-medium": 0.034 + p, "fixed-full": 0.032 + p},
             "differences": {name: {"point": v, "low": v - 0.01, "high": v + 0.01} for name, v in by_name.items()}}
            for p, by_name in zip(PRICES, points)]


def tiny_results(model_quality=True):
    """A small ``wmaudit-results/1`` mapping shaped like tests/test_report.py's ``synthetic_results``,
    with the fields the infer stage adds since (frozen sensitivity, break-even, model quality)."""
    policies = [policy("router", "sequential-router", 0.030, 0.60, 0.4), policy("fixed-medium", "fixed", 0.034, 0.28, None),
                policy("fixed-full", "fixed", 0.032, 0.36, None)]
    comparisons = [
        comparison("router-vs-medium", "fixed-medium", -0.005, primary=True, crossed=True, break_even=True, bank_intervals=True),
        comparison("router-vs-full", "fixed-full", 0.002, primary=False, crossed=False, break_even=False, bank_intervals=False),
    ]
    results = {
        "format": "wmaudit-results/1",
        "protocol": {"id": "frames-test", "description": "tiny synthetic results", "environment": "pusht",
                     "backend": "rapier", "sha256": "cd" * 32},
        "design": {"states": 2, "tasks": 2, "checkpoints": CHECKPOINTS, "banks": [{"name": "pusht", "states": 2}],
                   "task_profiles": ["balanced", "position"]},
        "primary_price": LAM, "price_grid": PRICES,
        "latency": {str(ck): {"medium": 0.28, "full": 0.36, "sequential": 0.4, "escalation": 0.46, "kappa": 0.5}
                    for ck in CHECKPOINTS},
        "policies": policies, "candidate": "router", "comparisons": comparisons,
        "gates": [{"name": "upper", "kind": "upper_below", "comparisons": ["router-vs-medium"], "bound": 0.0,
                   "verdict": "fail", "detail": "router-vs-medium upper +0.007"}],
        "price_sensitivity": sensitivity([{"router-vs-medium": -0.006, "router-vs-full": 0.001},
                                          {"router-vs-medium": -0.005, "router-vs-full": 0.002}], True),
        "frozen_price_sensitivity": sensitivity([{"router-vs-medium": -0.007, "router-vs-full": -0.001},
                                                 {"router-vs-medium": -0.005, "router-vs-full": 0.002}], False),
        "matched_count": None, "capacity": None, "clairvoyant": None, "serialization_audit": [],
        "models": [{"capacity": "medium", "architecture": "MLP 256x2", "parameters": 10, "macs_per_candidate": 10,
                    "checkpoints": CHECKPOINTS}],
    }
    if model_quality:
        results["model_quality"] = {
            "fields": ["block_dx", "coverage"], "random_candidate_regret": 2.5,
            "per_checkpoint": [{"checkpoint": ck, "clairvoyant_regret": 1.4 + i,
                                "medium": {"regret": 2.0 + i, "oracle_agreement": 0.3, "r2": {"block_dx": 0.1, "coverage": None}},
                                "full": {"regret": 2.2 + i, "oracle_agreement": 0.25, "r2": {"block_dx": 0.2, "coverage": 0.05}}}
                               for i, ck in enumerate(CHECKPOINTS)]}
    check_results(results)
    return results


def audit_rows():
    rng = np.random.default_rng(0)
    n = 2 * 2 * 2
    return pl.DataFrame({
        "bank": ["pusht"] * n, "checkpoint": np.repeat(CHECKPOINTS, 4), "state": np.tile(np.repeat([0, 1], 2), 2),
        "task": np.tile([0, 1], 4), "profile": np.tile(["balanced", "position"], 4),
        "regret_medium": rng.gamma(2, 1, n), "regret_full": rng.gamma(2, 1, n),
        "score.router": rng.standard_normal(n).astype(np.float32),
    })


def write_run(root, results=None, rows=None):
    (root / "infer").mkdir(parents=True)
    (root / "audit").mkdir()
    (root / "infer" / "results.json").write_text(json.dumps(results if results is not None else tiny_results()))
    (rows if rows is not None else audit_rows()).write_parquet(root / "audit" / "rows.parquet")
    return root


def test_frames_of_a_run(tmp_path):
    results = tiny_results()
    frames = wmaudit.load_results(write_run(tmp_path / "run", results))
    assert isinstance(frames, RunFrames) and isinstance(frames.results, Results)
    assert frames.results.to_dict() == results
    assert frames.policies.shape == (6, 8)
    router = frames.policies.filter(pl.col("policy") == "router").sort("checkpoint")
    assert router["checkpoint"].to_list() == sorted(CHECKPOINTS)
    assert router.filter(pl.col("checkpoint") == 2026)["cost"].item() == results["policies"][0]["per_checkpoint"][1]["cost"]
    assert frames.policies.schema["escalation_rate"] == pl.Float64
    assert frames.policies.filter(pl.col("kind") == "fixed")["escalation_rate"].null_count() == 4

    c = frames.comparisons
    assert c["comparison"].to_list() == ["router-vs-medium", "router-vs-full"]
    assert c["primary"].to_list() == [True, False] and c["scheme"].to_list() == ["state-clustered"] * 2
    assert c["upper"].to_list() == [-0.005 + 0.012, 0.002 + 0.012]
    assert c["crossed_upper"].to_list() == [-0.005 + 0.025, None]
    assert c["break_even_price"].to_list() == [0.08, None] and c["break_even_status"].to_list() == ["crossing", None]
    assert c["break_even_replicates_crossing"].to_list() == [1400, None]

    r = frames.robustness
    assert r.group_by("kind").len().sort("kind").rows() == [("per_bank", 2), ("per_checkpoint", 4), ("per_profile", 4)]
    assert r.filter(pl.col("kind") == "per_checkpoint")["unit"].to_list()[:2] == ["92002", "2026"]
    bank = r.filter(pl.col("kind") == "per_bank").sort("comparison")
    assert bank["low"].to_list() == [None, -0.015]  # router-vs-full has no bank interval

    s = frames.price_sensitivity
    assert s.group_by("thresholds").len().sort("thresholds").rows() == [(FROZEN, 4), (RESELECTED, 4)]
    frozen = s.filter((pl.col("thresholds") == FROZEN) & (pl.col("price") == 0.0) & (pl.col("comparison") == "router-vs-full"))
    assert frozen["point"].item() == -0.001
    assert frames.price_costs.shape == (12, 4) and set(frames.price_costs["policy"]) == {"router", "fixed-medium", "fixed-full"}

    assert frames.gates.rows() == [("upper", "upper_below", ["router-vs-medium"], 0.0, "fail", True, "router-vs-medium upper +0.007")]

    q = frames.model_quality
    assert q is not None and q.shape == (4, 8)
    assert q.columns[-2:] == ["r2_block_dx", "r2_coverage"]
    assert q.filter((pl.col("checkpoint") == 92002) & (pl.col("capacity") == "medium"))["r2_coverage"].item() is None

    assert isinstance(frames.rows, pl.LazyFrame)
    assert frames.rows.collect().equals(audit_rows())
    with pytest.raises(dataclasses.FrozenInstanceError):
        frames.policies = pl.DataFrame()  # type: ignore[misc]


def readme_block(heading):
    """The first python code block after ``heading`` in the README."""
    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    return text.split(heading, 1)[1].split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_analyses(tmp_path):
    names = {"run_dir": write_run(tmp_path / "run")}
    exec(compile(readme_block("### Results as frames"), "README.md", "exec"), names)
    cost, negative, reversals = names["cost"], names["negative"], names["reversals"]
    assert cost.columns == ["policy", "92002", "2026"] and cost.height == 3
    assert negative["comparison"].to_list() == ["router-vs-medium"] and negative["interval_negative"].to_list() == [False]
    assert reversals["profile"].to_list() == ["balanced", "position"]


def test_model_quality_is_optional(tmp_path):
    frames = load_results(write_run(tmp_path / "run", tiny_results(model_quality=False)))
    assert frames.model_quality is None


def test_missing_or_bad_files_are_named(tmp_path):
    with pytest.raises(ResultsError, match="nowhere: no such run directory"):
        load_results(tmp_path / "nowhere")
    run = write_run(tmp_path / "run")
    (run / "audit" / "rows.parquet").unlink()
    with pytest.raises(ResultsError, match=r"run/audit/rows\.parquet: missing; is .* a run whose audit stage finished"):
        load_results(run)
    (run / "infer" / "results.json").unlink()
    with pytest.raises(ResultsError, match=r"run/infer/results\.json: missing; is .* infer stage"):
        load_results(run)
    bad = copy.deepcopy(tiny_results())
    bad["policies"][1]["cost"] = "cheap"
    other = write_run(tmp_path / "bad", bad)
    with pytest.raises(ResultsError, match=r"bad/infer/results\.json: results\.policies\[1\]\.cost"):
        load_results(other)
