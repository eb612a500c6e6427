"""wmaudit-release/3 as typed records: they read and check a hostile manifest (every field named
in one line), the writer's manifest is what they write, and the JSON Schema and the doc's field
tables are generated from them."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Annotated, Any

import pytest

from wmaudit._records import MappingRecord, Reading, Record, RecordDefinitionError, When
from wmaudit.release.manifest import (
    RECORDS,
    SCHEMA_FILE,
    CreatedBy,
    Gate,
    Manifest,
    ManifestError,
    Policy,
    load_manifest,
    main,
    render_docs,
    schema,
    schema_text,
    validate_manifest,
)

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "release-format.md"


def written(manifest: Manifest) -> str:
    """As ``write_release`` writes ``manifest.json``."""
    return json.dumps(manifest.to_dict(), indent=2) + "\n"


def records_in(record: Record) -> list[Record]:
    """``record`` and every record it holds."""
    out = [record]
    for f in dataclasses.fields(record):
        values = getattr(record, f.name)
        values = values.values() if isinstance(values, dict) else values if isinstance(values, tuple) else [values]
        for v in values:
            if isinstance(v, tuple):
                out += [r for item in v if isinstance(item, Record) for r in records_in(item)]
            elif isinstance(v, Record):
                out += records_in(v)
    return out


@pytest.fixture(scope="module")
def genuine(frozen_run: Path) -> Path:
    """The release of the tiny PushT protocol's frozen audit (seal, protocol, robustness rows, break-even prices,
    sensitivity and the matched-count benchmark)."""
    return frozen_run / "release" / "manifest.json"


@pytest.fixture
def raw(genuine: Path) -> dict[str, Any]:
    return json.loads(genuine.read_text())


def refused(raw: dict[str, Any]) -> str:
    with pytest.raises(ManifestError) as info:
        validate_manifest(raw)
    return str(info.value)


# -- the writer's manifest is what the records write -----------------------------------------------


def test_the_written_manifest_is_its_records_written_back(genuine: Path) -> None:
    manifest = load_manifest(genuine)
    assert written(manifest) == genuine.read_text()
    assert {type(r).__name__ for r in records_in(manifest)} == set(RECORDS)  # every record of the format is exercised


def test_records_built_in_code_leave_out_what_they_are_not_given() -> None:
    gate = Gate.of(name="g", comparison="c", kind="upper_below", bound=0, verdict="pass")
    assert json.dumps(gate.to_dict()) == '{"name": "g", "comparison": "c", "kind": "upper_below", "bound": 0, "verdict": "pass"}'
    policy = Policy.of(name="p", rule="medium", regret="r", latency="l", cost="c", default_ms="d", escalated_ms="e")
    assert list(policy.to_dict()) == ["name", "rule", "regret", "latency", "cost", "default_ms", "escalated_ms"]
    router = policy.replace(rule="threshold", score="s", threshold=("0.5",), mask_sha256="0" * 64, escalations=0,
                            thresholds_by_price={0.01: ("inf",)})
    assert router.to_dict()["thresholds_by_price"] == {"0.01": ["inf"]}
    assert "rate_of" not in router.to_dict() and router.thresholded
    assert dict(CreatedBy.of(version="1")) == {"version": "1"} and len(CreatedBy.of()) == 0


# -- the API the rest of the release code reads ------------------------------------------------------


def test_the_manifest_reads_as_verify_and_the_writer_use_it(genuine: Path, raw: dict[str, Any]) -> None:
    m = load_manifest(genuine)
    assert m.root == genuine.parent.resolve() and m.format == "wmaudit-release/3"
    assert m.banks == tuple((b["name"], b["states"]) for b in raw["design"]["banks"])
    assert m.states == sum(n for _, n in m.banks) and m.checkpoints == len(m.checkpoint_seeds)
    assert m.regrets["medium"] == raw["regrets"]["medium"] and set(m.regrets.values()) == set(raw["regrets"].values())
    router = next(p for p in m.policies if p.thresholded)
    assert all(isinstance(k, float) for k in router.thresholds_by_price)
    assert router.thresholds_by_price[0.0] == tuple(raw["policies"][2]["thresholds_by_price"]["0.0"])
    c = m.comparisons[0]
    assert list(c.rows) == ["per_checkpoint", "per_bank", "per_profile"]
    assert c.rows["per_checkpoint"][0]["checkpoint"] == m.checkpoint_seeds[0]
    assert c.recorded["point"] == raw["comparisons"][0]["recorded"]["point"]
    assert c.break_even is not None and dict(c.break_even.items()) == raw["comparisons"][0]["break_even"]
    assert m.matched_count is not None and m.matched_count.counts == tuple(raw["matched_count"]["counts"])
    assert m.sensitivity[0].differences[next(iter(m.sensitivity[0].differences))]["low"] is not None


def test_absent_parts_read_as_empty(raw: dict[str, Any]) -> None:
    for key in ("study", "created_by", "sensitivity", "matched_count", "seal", "protocol"):
        raw.pop(key)
    for c in raw["comparisons"]:
        c.pop("rows", None)
        c.pop("break_even", None)
    m = validate_manifest(raw)
    assert m.study == {} and dict(m.created_by) == {} and m.sensitivity == () and m.matched_count is None
    assert m.seal is None and m.protocol is None
    assert not m.comparisons[0].rows and m.comparisons[0].break_even is None
    assert set(m.to_dict()) == set(raw)


def test_numbers_are_read_as_floats(raw: dict[str, Any]) -> None:
    raw["price"], raw["gates"][0]["bound"], raw["comparisons"][0]["interval"] = 0, 0, [0, 1]
    raw["comparisons"][0]["recorded"]["point"] = 1
    m = validate_manifest(raw)
    assert repr(m.price) == "0.0" and repr(m.gates[0].bound) == "0.0" and m.comparisons[0].interval == (0.0, 1.0)
    assert repr(m.comparisons[0].recorded["point"]) == "1.0" and isinstance(m.comparisons[0].seed, int)


# -- a hostile manifest is refused in one line naming the field --------------------------------------


def router(d: dict[str, Any]) -> dict[str, Any]:
    return next(p for p in d["policies"] if p["rule"] == "threshold")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(extra=1), "manifest: unknown key 'extra'"),
        (lambda d: d.pop("price"), "manifest: missing key 'price'"),
        (lambda d: d.update(format="wmaudit-release/2"), "format: expected wmaudit-release/3, got 'wmaudit-release/2'"),
        (lambda d: d.update(comparisons=(d["comparisons"] * 300)[:300]), "comparisons: has 300 entries, more than the limit of 256"),
        (lambda d: d["design"]["banks"][0].update(name="b\n"), "design.banks[0].name: 'b\\n' is not allowed here"),
        (lambda d: router(d)["threshold"].__setitem__(1, "1_000"),
         "policies[2].threshold[1]: '1_000' is not a threshold (a decimal number or inf, optionally signed; "
         "docs/release-format.md gives the grammar)"),
        (lambda d: router(d)["threshold"].__setitem__(0, "1e39"), "policies[2].threshold[0]: '1e39' is not a threshold"),
        (lambda d: router(d)["threshold"].__setitem__(0, "0" * 65),
         "policies[2].threshold[0]: is 65 characters long, more than the limit of 64"),
        (lambda d: router(d)["threshold"].pop(), "policies[2].threshold: lists 1 thresholds for 2 checkpoints"),
        (lambda d: router(d).update(thresholds_by_price={"0.10": ["0", "0"], "0.1": ["0", "0"]}),
         "policies[2].thresholds_by_price['0.1']: is the number 0.1, which an earlier key names already"),
        (lambda d: router(d).update(thresholds_by_price={"-1": ["0", "0"]}),
         "policies[2].thresholds_by_price['-1']: is not a price (a non-negative decimal number)"),
        (lambda d: router(d).update(thresholds_by_price={str(k): ["0", "0"] for k in range(65)}),
         "policies[2].thresholds_by_price: has 65 entries, more than the limit of 64"),
        (lambda d: d["policies"][0].update(threshold=["0.5"]), "policies[0]: unknown key 'threshold'"),
        (lambda d: router(d).pop("mask_sha256"), "policies[2]: missing key 'mask_sha256'"),
        (lambda d: d["policies"][0].update(rule="sometimes"),
         "policies[0].rule: 'sometimes' is not one of medium, full, threshold, matched, cheaper"),
        (lambda d: d["policies"][0].update(cost="state"), "policies[0].cost: 'state' is a key column, not a value column"),
        (lambda d: d["policies"][1].update(name=d["policies"][0]["name"]), "policies: names a policy twice"),
        (lambda d: next(p for p in d["policies"] if p["rule"] == "matched").update(rate_of=d["policies"][0]["name"]),
         "is not a released threshold policy"),
        (lambda d: d["files"][0].update(path="../x"), "files[0].path: '../x' may not contain '.' or '..' components"),
        (lambda d: d["files"][0].update(bytes=2**62), "files[0].bytes: must be an integer in [0, 8589934592], got"),
        (lambda d: d["files"][0].update(sha256="ABC"), "files[0].sha256: 'ABC' is not allowed here"),
        (lambda d: d["files"].append(dict(d["files"][0])), "files: lists a path twice"),
        (lambda d: d.update(seal="other.json"), "seal: 'other.json' is not one of the listed files"),
        (lambda d: d["design"].update(checkpoints=1000, tasks=100_000),
         "design: needs a rows table of"),
        (lambda d: d["design"]["checkpoint_seeds"].pop(), "design.checkpoint_seeds: lists 1 seeds for 2 checkpoints"),
        (lambda d: d["design"]["profiles"].pop(), "design.profiles: lists"),
        (lambda d: d["comparisons"][0].update(interval=[0.9, 0.1]),
         "comparisons[0].interval: must be quantile levels 0 <= low <= high <= 1, got [0.9, 0.1]"),
        (lambda d: d["comparisons"][0].update(alpha=1), "comparisons[0].alpha: must be a number in (0.0, 1.0), got 1.0"),
        (lambda d: d["comparisons"][0].update(reps=True), "comparisons[0].reps: must be an integer in [1, 10000000], got True"),
        (lambda d: d["comparisons"][0].update(candidate="nobody"), "comparisons[0].candidate: 'nobody' is not a listed policy"),
        (lambda d: d["comparisons"][0]["recorded"].update(point=10**400),
         "comparisons[0].recorded.point: must be finite, got 1000"),
        (lambda d: d["comparisons"][0]["rows"]["per_bank"][0].update(extra=1.0),
         "comparisons[0].rows.per_bank[0]: unknown key 'extra'"),
        (lambda d: d["gates"][0].update(comparison="nobody"), "gates[0].comparison: 'nobody' is not a listed comparison"),
        (lambda d: d["sensitivity"][0]["costs"].update(nobody=0.0), "sensitivity[0].costs: unknown key 'nobody'"),
        (lambda d: d["study"].update({"x" * 5000: "y"}), "study: has a key 5000 characters long, more than the limit of 4096"),
        (lambda d: d["study"].update(protocol="x" * 5000), "study['protocol']: is 5000 characters long, more than the limit"),
        (lambda d: d["matched_count"].update(policy="nobody"), "matched_count.policy: 'nobody' is not a listed policy"),
    ],
)
def test_a_hostile_manifest_is_refused_naming_the_field(raw: dict[str, Any], change, message: str) -> None:  # type: ignore[no-untyped-def]
    change(raw)
    text = refused(raw)
    assert message in text and "\n" not in text and len(text) < 400, text


def test_a_value_is_shown_at_most_80_characters_long(raw: dict[str, Any]) -> None:
    raw["policies"][0]["rule"] = "x" * 4000
    assert refused(raw) == f"policies[0].rule: {'x' * 80!r} is not one of medium, full, threshold, matched, cheaper"
    raw["policies"][0]["rule"] = "medium"
    raw["design"]["tasks"] = 10**4000
    assert len(refused(raw)) < 200


# -- the schema and the doc are generated from the records ---------------------------------------------


def test_the_schema_file_is_generated_from_the_records() -> None:
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), "run: python -m wmaudit.release.manifest --schema"


@pytest.mark.parametrize(
    ("where", "value"),
    [(("extra",), 1), (("format",), "wmaudit-release/2"), (("price",), -1), (("files", 0, "path"), "/etc/passwd"),
     (("files", 0, "path"), "a/../b"), (("files", 0, "sha256"), "abc"), (("design", "banks", 0, "name"), "b\n"),
     (("design", "checkpoints"), 0), (("policies", 0, "rule"), "sometimes"), (("policies", 0, "score"), "s"),
     (("policies", 0, "cost"), "task"), (("policies", 2, "threshold", 0), "1_000"),
     (("policies", 2, "thresholds_by_price", "-1"), ["0", "0"]), (("comparisons", 0, "interval"), [0.1, 0.2, 0.3]),
     (("comparisons", 0, "alpha"), 1.0), (("comparisons", 0, "scheme"), "bayesian"), (("comparisons", 0, "reps"), True),
     (("comparisons", 0, "rows", "per_bank", 0, "extra"), 1.0), (("gates", 0, "verdict"), "maybe"),
     (("sensitivity", 0, "thresholds"), "sometimes"), (("matched_count", "counts"), [-1])],
)
def test_the_schema_and_the_reader_both_refuse(raw: dict[str, Any], where: tuple[Any, ...], value: Any) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    validator = jsonschema.Draft202012Validator(schema())
    assert not list(validator.iter_errors(raw))
    bad = copy.deepcopy(raw)
    target = bad
    for key in where[:-1]:
        target = target[key]
    target[where[-1]] = value
    assert list(validator.iter_errors(bad)), where
    refused(bad)


def matched(d: dict[str, Any]) -> dict[str, Any]:
    return next(p for p in d["policies"] if p["rule"] == "matched")


@pytest.mark.parametrize("change", [lambda d: router(d).pop("score"), lambda d: matched(d).pop("rate_of"),
                                    lambda d: d["policies"][0].update(rate_of=matched(d)["rate_of"]),
                                    lambda d: d["policies"][0].update(thresholds_by_price={})])
def test_the_schema_says_which_fields_a_rule_asks_for(raw: dict[str, Any], change) -> None:  # type: ignore[no-untyped-def]
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.Draft202012Validator.check_schema(schema())
    change(raw)
    assert list(jsonschema.Draft202012Validator(schema()).iter_errors(raw)) and refused(raw)


def test_the_doc_tables_are_generated_from_the_records() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert render_docs(text) == text, "run: python -m wmaudit.release.manifest --docs"
    for name in RECORDS:
        assert text.count(f"<!-- fields: {name} -->") == 1, name


def test_the_command_regenerates_schema_and_doc(tmp_path: Path) -> None:
    doc, schema_file = tmp_path / "release-format.md", tmp_path / "schema.json"
    original = DOC.read_text(encoding="utf-8")
    stale = original.replace("| `bytes` | int in [0, 2³³] | its size |", "| `bytes` | int | gone |")
    assert stale != original
    doc.write_text(stale, encoding="utf-8")
    assert main(["--docs", str(doc), "--schema", str(schema_file)]) == 0
    assert doc.read_text(encoding="utf-8") == original
    assert schema_file.read_text(encoding="utf-8") == schema_text()
    with pytest.raises(SystemExit):
        main([])


# -- what the records machinery asks of a hostile format ------------------------------------------------


def test_a_field_that_depends_on_another_needs_a_closed_record() -> None:
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Open(Record):
        kind: str
        extra: Annotated[str | None, When("kind", ("a",))] = None

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Closed(MappingRecord):
        reading = Reading(closed=True)
        kind: str
        extra: Annotated[str | None, When("kind", ("a",))] = None

    with pytest.raises(RecordDefinitionError):
        Open.of(kind="a").to_dict()
    assert dict(Closed.of(kind="a", extra="x")) == {"kind": "a", "extra": "x"}
