"""wmaudit-results/1 as typed records: reading checks every field and names it, writing gives back
the bytes that were read, and the JSON Schema and the doc's field tables are generated from the
records."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
from wmaudit._records import Record
from wmaudit.results import (
    RECORDS,
    SCHEMA_FILE,
    Results,
    ResultsError,
    check_results,
    main,
    read_results,
    render_docs,
    schema,
    schema_text,
)

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "results-format.md"
EARLIER = ROOT / "tests" / "fixtures" / "pusht-tiny-frozen" / "expected" / "results.json"


def dumped(data: Any) -> str:
    """As ``infer`` writes ``results.json``."""
    return json.dumps(data, indent=2, sort_keys=True) + "\n"


def records_in(record: Record) -> list[Record]:
    """``record`` and every record it holds."""
    out = [record]
    for f in dataclasses.fields(record):
        values = getattr(record, f.name)
        values = values.values() if isinstance(values, dict) else values if isinstance(values, tuple) else [values]
        for v in values:
            if isinstance(v, Record):
                out += records_in(v)
    return out


@pytest.fixture(scope="module")
def frozen_text(frozen_run: Path) -> str:
    return (frozen_run / "infer" / "results.json").read_text()


@pytest.fixture
def every_field(frozen_text: str) -> dict[str, Any]:
    """The frozen run's results with every optional field present, and integers where the format
    takes numbers (JSON writes ``0`` and ``0.0`` differently)."""
    r = json.loads(frozen_text)
    seeds = [str(s) for s in r["design"]["checkpoints"]]
    r["latency_check"]["measurement"] = {"torch_threads": 1, "blas_threads": 1, "cpu_affinity": [0],
                                         "rounds": "interleaved round-robin across components"}
    r["latency_check"]["round_spread"] = {f"medium/{seeds[0]}": 0.08, "task": 0}
    r["p90_sensitivity"] = {**copy.deepcopy(r["price_sensitivity"][1]), "thresholds_reselected": False,
                            "latency": copy.deepcopy(r["latency"])}
    fit = {"regret": 0.03, "oracle_agreement": 0.25, "r2": {"block_dx": 0.3, "coverage": None, "orientation": -1}}
    r["model_quality"] = {"fields": ["block_dx", "coverage"], "random_candidate_regret": 0.07,
                          "per_checkpoint": [{"checkpoint": int(s), "clairvoyant_regret": 0.02, "medium": fit,
                                              "full": {**fit, "regret": 0}} for s in seeds]}
    for model in r["models"]:
        model["training"] = [{"checkpoint": int(s), "epochs": 400, "epochs_run": 73, "selected_epoch": 33,
                              "validation_mse": 64.43} for s in seeds]
        model["frozen"] = {"loader": "pkg.mod:load_medium", "observation": "state", "calibrate": True,  # a frozen model's record
                           "weights": [{"checkpoint": int(s), "path": "weights/medium.npz", "sha256": "ab" * 32, "bytes": 926}
                                       for s in seeds]}
    for c in r["comparisons"]:  # Romano–Wolf members' records
        c["correction"] = "romano-wolf"
        c["stepdown"] = {"hypothesis_bound": 0, "bonferroni_upper_quantile": 0.99, "level": 0.985, "step": 2,
                         "rejected": False, "crossed": {"level": 0.9875, "step": 1, "rejected": False}}
    rate = {"rate": 0.25, "low": 0.1, "high": 0.5, "passes": 5}
    r["plan"] = {"sha256": "cd" * 32, "states_per_bank": 48, "pseudo_audits": 20, "seed": 2026,
                 "split": "per bank: development states 72-95", "decision": rate, "gates": {r["gates"][0]["name"]: rate},
                 "comparisons": {r["comparisons"][0]["name"]: {"upper_below_zero": rate, "mde_80": 0.004}},
                 "smallest_sizes": {"decision": {"at_80": 96, "at_95": None}}, "reps": 2000, "needed_from": 48, "draws": "predictive",
                 "needed_80": {f"gate {r['gates'][0]['name']}": {"n_80": 5000, "point_mean": -0.001,
                                                                  "limited_by": r["comparisons"][0]["name"]}}}
    r["price_grid"][0] = 0
    r["gates"][0]["bound"] = 0
    r["clairvoyant"]["gap"] = 0
    return r


# -- writing gives back what was read --------------------------------------------------------------


def test_frozen_run_results_round_trip_byte_for_byte(frozen_text):
    results = check_results(json.loads(frozen_text))
    assert isinstance(results, Results)
    assert dumped(results.to_dict()) == frozen_text


def test_every_field_round_trips_byte_for_byte(every_field):
    results = check_results(every_field)
    assert dumped(results.to_dict()) == dumped(every_field)
    assert results.to_dict() == every_field
    held = records_in(results)
    assert {type(r).__name__ for r in held} == set(RECORDS)  # every record of the format is exercised
    assert all(not r._absent for r in held)
    assert results.price_grid[0] == 0 and isinstance(results.price_grid[0], int)


def test_results_without_the_newer_fields_round_trip_with_them_absent():
    text = EARLIER.read_text()
    assert dumped(json.loads(text)) == text  # written by the infer stage of that time
    results = check_results(json.loads(text))
    assert results.decision is None and results.latency_check is None and results.frozen_price_sensitivity == ()
    assert results.gates[0].required and results.comparisons[0].per_bank[0].low is None
    out = results.to_dict()
    assert "decision" not in out and "required" not in out["gates"][0] and "low" not in out["comparisons"][0]["per_bank"][0]
    assert dumped(out) == text


def test_null_stays_null_and_absent_stays_absent(every_field):
    every_field["latency_check"]["measurement"] = None
    del every_field["p90_sensitivity"]
    out = check_results(every_field).to_dict()
    assert out["latency_check"]["measurement"] is None and "p90_sensitivity" not in out
    assert out == every_field


def test_unknown_keys_are_ignored_and_in_memory_seed_keys_read_as_strings(every_field):
    every_field["written_later"] = {"anything": [1, 2]}
    every_field["policies"][0]["note"] = "ignored"
    every_field["latency"] = {int(k): v for k, v in every_field["latency"].items()}
    results = check_results(every_field)
    assert "written_later" not in results.to_dict() and "note" not in results.to_dict()["policies"][0]
    assert list(results.latency) == [str(k) for k in every_field["latency"]]


def test_records_are_frozen_and_answer_lookups(frozen_text):
    results = check_results(json.loads(frozen_text))
    with pytest.raises(dataclasses.FrozenInstanceError):
        results.candidate = "fixed-full"  # type: ignore[misc]
    assert results.candidate_policy.name == results.candidate
    assert results.comparison(results.comparisons[0].name) is results.comparisons[0]
    assert results.policy("nobody") is None and results.comparison("nothing") is None


def test_read_results_names_the_file(tmp_path, frozen_text):
    path = tmp_path / "results.json"
    path.write_text(frozen_text)
    assert read_results(path).to_dict() == json.loads(frozen_text)
    bad = json.loads(frozen_text)
    bad["policies"][1]["cost"] = "cheap"
    path.write_text(json.dumps(bad))
    with pytest.raises(ResultsError, match=rf"^{path}: results\.policies\[1\]\.cost: must be a number, got str$"):
        read_results(path)
    path.write_text("{")
    with pytest.raises(ResultsError, match=rf"^{path}: "):
        read_results(path)


# -- reading checks every field ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r["protocol"].update(candidates=None), r"^results\.protocol\.candidates: must be an integer >= 1, got None$"),
        (lambda r: r.update(created_by=None), r"^results\.created_by: must be an object, got NoneType$"),
        (lambda r: r["comparisons"][0]["per_bank"][0].pop("high"), r"^results\.comparisons\[0\]\.per_bank\[0\]\.high: missing$"),
        (lambda r: r["comparisons"][1]["per_profile"][0].pop("low"), r"^results\.comparisons\[1\]\.per_profile\[0\]\.low: missing$"),
        (lambda r: r["comparisons"][0]["per_bank"][0].update(low=None), r"per_bank\[0\]\.low: must be a number, got NoneType$"),
        (lambda r: r["decision"]["requires"].append(r["decision"]["requires"][0]), r"^results\.decision\.requires: lists a value twice$"),
        (lambda r: r["policies"][2].update(name=r["policies"][0]["name"]), r"^results\.policies\[2\]\.name: duplicate name"),
        (lambda r: r["comparisons"][3].update(name=r["comparisons"][1]["name"]), r"^results\.comparisons\[3\]\.name: duplicate name"),
        (lambda r: r["comparisons"][0]["break_even"].update(status="maybe"), r"break_even\.status: 'maybe' is not one of crossing, "),
        (lambda r: r["comparisons"][0]["break_even"].update(scheme="crossed-seed-state"), r"break_even\.scheme: 'crossed-seed-state' is not one of"),
        (lambda r: r["matched_count"]["counts"].append(-1), r"^results\.matched_count\.counts\[2\]: must be an integer >= 0, got -1$"),
        (lambda r: r["models"][0]["training"][0].update(selected_epoch=0), r"training\[0\]\.selected_epoch: must be an integer >= 1"),
        (lambda r: r["model_quality"]["per_checkpoint"][0]["full"]["r2"].update(block_dx=1.5), r"\['block_dx'\]: must be a number <= 1\.0"),
        (lambda r: r["latency_check"]["measurement"].update(cpu_affinity="0"), r"measurement\.cpu_affinity: must be a list, got str$"),
        (lambda r: r["capacity"].update(tie_rate=1 + 1e-6), r"^results\.capacity\.tie_rate: must be a number in \[0\.0, 1\.0\]"),
        (lambda r: r["latency"].update({"--1": r["latency"]["0"]}), r"^results\.latency\['--1'\]: keys must be checkpoint seeds"),
    ],
)
def test_bad_fields_are_named(every_field, mutate, message):
    mutate(every_field)
    with pytest.raises(ResultsError, match=message):
        check_results(every_field)


def test_rates_may_miss_their_bounds_by_a_rounding(every_field):
    every_field["capacity"]["tie_rate"] = -1e-17
    every_field["policies"][0]["escalation_rate"] = 1 + 1e-12
    assert check_results(every_field).capacity.tie_rate == -1e-17


# -- the schema and the doc are generated from the records -------------------------------------------


def test_the_schema_file_is_generated_from_the_records():
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), "run: python -m wmaudit.results --schema"


def test_results_follow_the_schema(every_field, frozen_text):
    jsonschema = pytest.importorskip("jsonschema")
    validator = jsonschema.Draft202012Validator(schema())
    jsonschema.Draft202012Validator.check_schema(schema())
    for good in (every_field, json.loads(frozen_text), json.loads(EARLIER.read_text())):
        assert not list(validator.iter_errors(good))
    for path, value in ((("policies", 1, "cost"), "cheap"), (("policies", 0, "escalation_rate"), 1.5),
                        (("format",), "wmaudit-results/2"), (("gates", 0, "kind"), "above"),
                        (("latency_check", "measurement", "cpu_affinity"), "0"), (("design", "checkpoints"), [])):
        bad = copy.deepcopy(every_field)
        target = bad
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        assert list(validator.iter_errors(bad)), path
        with pytest.raises(ResultsError):
            check_results(bad)


def test_the_doc_tables_are_generated_from_the_records():
    text = DOC.read_text(encoding="utf-8")
    assert render_docs(text) == text, "run: python -m wmaudit.results --docs"
    for name in RECORDS:
        assert text.count(f"<!-- fields: {name} -->") == 1, name


def test_the_command_regenerates_schema_and_doc(tmp_path):
    doc, schema_file = tmp_path / "results-format.md", tmp_path / "results.schema.json"
    original = DOC.read_text(encoding="utf-8")
    stale = original.replace("| `candidate`, `reference` | string | policy names |", "| `candidate` | string | gone |")
    assert stale != original
    doc.write_text(stale, encoding="utf-8")
    assert main(["--docs", str(doc), "--schema", str(schema_file)]) == 0
    assert doc.read_text(encoding="utf-8") == original
    assert schema_file.read_text(encoding="utf-8") == schema_text()
    with pytest.raises(SystemExit):
        main([])
