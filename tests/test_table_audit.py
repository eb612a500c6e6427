"""Audits of logged outcomes (``[data]`` protocols): the example end to end through ``verify``,
the audit table delivered after the seal, and every refusal one line naming the file and field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wmaudit.examples.llm_cascade import write_study
from wmaudit.protocol import ProtocolError
from wmaudit.release.verify import verify
from wmaudit.table.data import read_table
from wmaudit.table_protocol import TableProtocol, load_any, parse_any


def wmaudit_cli(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wmaudit.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    study = tmp_path_factory.mktemp("llm")
    protocol = write_study(study)
    done = wmaudit_cli("run", protocol, "--out", study / "run")
    assert done.returncode in (0, 1), done.stderr
    return study / "run"


def test_the_example_runs_every_stage_and_its_release_verifies(finished: Path) -> None:
    results = json.loads((finished / "infer" / "results.json").read_text())
    assert results["protocol"]["environment"] == "table"
    assert results["design"]["banks"] == [{"name": "qa", "states": 600}, {"name": "code", "states": 600}]
    assert {p["name"] for p in results["policies"]} == {"fixed-medium", "fixed-full", "difficulty", "self-check",
                                                        "matched-random", "clairvoyant"}
    kinds = {p["name"]: p["kind"] for p in results["policies"]}
    assert kinds["difficulty"] == "input-router" and kinds["self-check"] == "sequential-router"
    assert all(c["scheme"] == "bank-stratified" for c in results["comparisons"])
    fits = json.loads((finished / "develop" / "develop.json").read_text())["router_fits"]
    assert fits and all(f["early_stopping"] == "rows" and f["held_out_states"] is None for f in fits)  # the example's `true`
    report = verify(finished / "release" / "manifest.json")
    assert report.checks and all(c.ok for c in report.checks), [c for c in report.checks if not c.ok][:3]
    reference = verify(finished / "release" / "manifest.json", engine="reference")
    assert all(c.ok for c in reference.checks)
    assert (finished / "report" / "report.md").read_text().startswith("# Audit report: llm-cascade")


def test_policy_costs_are_the_rows_own_losses_and_latencies(finished: Path) -> None:
    """Fixed Full's cost is recomputed here from the user's audit table, without wmaudit's analysis."""
    results = json.loads((finished / "infer" / "results.json").read_text())
    audit = pl.read_parquet(finished.parent / "audit.parquet")
    price = results["primary_price"]
    full = next(p for p in results["policies"] if p["name"] == "fixed-full")
    # equal banks: the pooled mean is the mean of every row
    assert full["cost"] == pytest.approx(float((audit["loss_full"] + price * audit["full_ms"]).mean()), rel=1e-12)
    self_check = next(p for p in results["policies"] if p["name"] == "self-check")
    assert self_check["latency_ms"] >= float((audit["medium_ms"] + audit["self_check_ms"]).mean())


def test_the_run_stops_after_the_seal_until_the_audit_table_is_delivered(tmp_path: Path) -> None:
    protocol = write_study(tmp_path, only="development")
    first = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "run" / "seal.json").is_file() and not (tmp_path / "run" / "audit").exists()
    assert "not there yet" in (tmp_path / "run" / "run.log").read_text()
    write_study(tmp_path, only="audit")
    second = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert second.returncode in (0, 1), second.stderr
    log = (tmp_path / "run" / "run.log").read_text()
    assert "seal: " in log and "holds" in log
    assert verify(tmp_path / "run" / "release" / "manifest.json").checks


def _rewrite(path: Path, change) -> None:  # type: ignore[no-untyped-def]
    frame = pl.read_parquet(path)
    change(frame).write_parquet(path)


def test_an_audit_table_holding_development_states_is_refused_and_the_run_stays_usable(tmp_path: Path) -> None:
    protocol = write_study(tmp_path)
    development = pl.read_parquet(tmp_path / "development.parquet")
    leaked = development.filter(pl.col("bank") == "qa").head(3)["state"].to_list()
    _rewrite(tmp_path / "audit.parquet", lambda f: f.with_columns(
        pl.when(pl.col("state").is_in([f"aud-qa-{i:05d}" for i in range(3)]))
        .then(pl.col("state").str.replace("aud-", "dev-")).otherwise(pl.col("state")).alias("state")))
    refused = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert refused.returncode == 2
    line = refused.stderr.strip().splitlines()[-1]
    assert line.startswith("wmaudit: error: ") and "audit.parquet" in line and "development states" in line and "'qa'" in line, line
    assert leaked[0] in line or "3 of its states" in line
    assert (tmp_path / "run" / "seal.json").is_file() and not (tmp_path / "run" / "audit").exists()
    write_study(tmp_path, only="audit")  # the fixed delivery
    fixed = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert fixed.returncode in (0, 1), fixed.stderr


def test_an_audit_of_another_size_than_the_sealed_one_is_refused(tmp_path: Path) -> None:
    protocol = write_study(tmp_path)
    _rewrite(tmp_path / "audit.parquet", lambda f: f.filter(pl.col("state") != "aud-code-00000"))
    refused = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert refused.returncode == 2
    assert "bank 'code' has 599 states; the seal fixed 600" in refused.stderr


def test_an_audit_table_changed_after_its_audit_is_refused(tmp_path: Path) -> None:
    protocol = write_study(tmp_path)
    assert wmaudit_cli("run", protocol, "--out", tmp_path / "run").returncode in (0, 1)
    _rewrite(tmp_path / "audit.parquet", lambda f: f.with_columns(pl.col("loss_full") * 0.5))
    again = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert again.returncode == 2
    assert "were not produced under this seal and table" in again.stderr


def test_a_sealed_run_refuses_another_protocol_text(tmp_path: Path) -> None:
    protocol = write_study(tmp_path, only="development")
    assert wmaudit_cli("run", protocol, "--out", tmp_path / "run").returncode == 0
    protocol.write_text(protocol.read_text().replace("primary = 0.0002", "primary = 0.0005"))
    again = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert again.returncode == 2 and "different protocol text" in again.stderr


def test_a_refused_development_table_leaves_the_run_directory_reusable(tmp_path: Path) -> None:
    protocol = write_study(tmp_path, only="development")
    good = pl.read_parquet(tmp_path / "development.parquet")
    good.drop("full_ms").write_parquet(tmp_path / "development.parquet")
    refused = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines()[-1].endswith("column 'full_ms' is missing (data.columns.full_ms names it)")
    good.write_parquet(tmp_path / "development.parquet")
    assert wmaudit_cli("run", protocol, "--out", tmp_path / "run").returncode == 0


@pytest.fixture()
def study(tmp_path: Path) -> tuple[TableProtocol, pl.DataFrame, Path]:
    protocol = load_any(write_study(tmp_path, only="development"))
    assert isinstance(protocol, TableProtocol)
    return protocol, pl.read_parquet(protocol.development), tmp_path / "bad.parquet"


@pytest.mark.parametrize(("change", "message"), [
    (lambda f: f.drop("loss_medium"), "column 'loss_medium' is missing"),
    (lambda f: f.with_columns(pl.when(pl.col("state") == "dev-qa-00004").then(None).otherwise(pl.col("full_ms"))
                              .alias("full_ms")), "column 'full_ms' has 1 null value(s)"),
    (lambda f: f.with_columns(pl.when(pl.col("state") == "dev-qa-00004").then(float("nan"))
                              .otherwise(pl.col("loss_full")).alias("loss_full")), "column 'loss_full': row 4 is nan"),
    (lambda f: f.with_columns(pl.col("medium_ms").cast(pl.String)), "column 'medium_ms' must hold numbers, got String"),
    (lambda f: pl.concat([f, f.head(1)]), "appears 2 times"),
    (lambda f: f.filter(pl.col("state") != "dev-qa-00007").with_columns(pl.col("task")), None),
    (lambda f: f.with_columns(pl.when(pl.col("state") == "dev-qa-00001").then(pl.lit("chat")).otherwise(pl.col("bank"))
                              .alias("bank")), "bank 'chat' is not declared (data.banks)"),
    (lambda f: f.with_columns(pl.lit(3, dtype=pl.Int64).alias("checkpoint")), "checkpoint pair 3 is not declared"),
    (lambda f: f.with_columns(pl.lit(1, dtype=pl.Int64).alias("task")), "task 1 is outside 0 .. 0 (data.tasks)"),
    (lambda f: f.with_columns(pl.col("medium_ms") * -1), "a latency must be >= 0"),
])
def test_a_bad_table_gets_one_line_naming_the_file_and_column(study, change, message) -> None:  # type: ignore[no-untyped-def]
    from wmaudit.table.data import TableError

    protocol, frame, bad = study
    change(frame).write_parquet(bad)
    if message is None:  # a removed state leaves a smaller, still complete, design
        assert read_table(bad, protocol).banks[0] == ("qa", 899)
        return
    with pytest.raises(TableError) as err:
        read_table(bad, protocol)
    text = str(err.value)
    assert text.startswith(f"{bad}: ") and message in text and "\n" not in text


def test_an_incomplete_design_is_refused(study) -> None:  # type: ignore[no-untyped-def]
    from wmaudit.table.data import TableError

    protocol, frame, bad = study
    frame.with_columns(pl.lit(0, dtype=pl.Int64).alias("checkpoint")).vstack(
        frame.head(1).with_columns(pl.lit(0, dtype=pl.Int64).alias("checkpoint"), pl.lit("dev-qa-new").alias("state"))
    ).write_parquet(bad)
    text = protocol.path.read_text().replace("checkpoints = [0]", "checkpoints = [0, 1]")
    two = parse_any(text.encode(), protocol.path)
    with pytest.raises(TableError, match=r"is incomplete: .* \(every state needs every checkpoint pair and task\)"):
        read_table(bad, two)  # type: ignore[arg-type]


def test_rows_come_back_in_canonical_order_whatever_the_files_order(study) -> None:  # type: ignore[no-untyped-def]
    protocol, frame, bad = study
    table = read_table(protocol.development, protocol)
    frame.sample(fraction=1.0, shuffle=True, seed=3).sort("bank", descending=True).write_parquet(bad)
    shuffled = read_table(bad, protocol)
    assert [n for n, _ in shuffled.banks] == ["qa", "code"]
    for name in ("regret_medium", "full_ms", "difficulty_hint"):
        a = dict(zip([s for b, _ in table.banks for s in table.states[b]], table.values[name]))
        b = dict(zip([s for b, _ in shuffled.banks for s in shuffled.states[b]], shuffled.values[name]))
        assert a == b


@pytest.mark.parametrize(("edit", "message"), [
    (('score = "self_check"', 'score = "self_check"\nfeatures = ["prompt_tokens"]'), "give either features"),
    (('reference = "self-check"', 'reference = "prediction-router"'), "comparisons[3].reference"),
    (('audit = "audit.parquet"', 'audit = "development.parquet"'), "data.audit: is the development table"),
    (('banks = ["qa", "code"]', 'banks = ["qa", "Code"]'), "data.banks: 'Code' must be lower-case"),
    (('[routers.self-check]', '[routers.fixed-full]'), "routers.fixed-full"),
    (('features = ["prompt_tokens", "difficulty_hint"]', 'features = ["prompt_tokens", "loss_full"]'),
     "'loss_full' is a data column, not a router input"),
    (('scheme = "bank-stratified"', 'scheme = "crossed-seed-state"'), "inference.scheme"),
    (('validation_states = 300', 'validation_states = 0'), "data.validation_states"),
    (('scheme = "bank-stratified"', 'scheme = "state-clustered"'), "state-clustered resamples the states of one bank"),
    (('banks = ["qa", "code"]', 'banks = ["qa"]'), "bank-stratified needs several banks"),
])
def test_a_bad_table_protocol_gets_one_line_naming_the_field(tmp_path: Path, edit, message) -> None:  # type: ignore[no-untyped-def]
    path = write_study(tmp_path, only="development")
    text = path.read_text()
    assert edit[0] in text
    with pytest.raises(ProtocolError) as err:
        parse_any(text.replace(edit[0], edit[1], 1).encode(), path)
    assert message in str(err.value) and str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_simulator_flags_are_refused_for_a_table_audit(tmp_path: Path) -> None:
    protocol = write_study(tmp_path, only="development")
    refused = wmaudit_cli("run", protocol, "--out", tmp_path / "run", "--workers", "2")
    assert refused.returncode == 2 and "--workers" in refused.stderr and "logged outcomes" in refused.stderr
    assert not (tmp_path / "run").exists()


def test_the_release_refuses_an_edited_score(finished: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "release"
    shutil.copytree(finished / "release", copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    assert manifest["design"]["checkpoint_seeds"] == [0]
    rows = next(p for p in copy.rglob("*.parquet"))
    frame = pl.read_parquet(rows)
    column = next(c for c in frame.columns if c.startswith("score."))
    frame.with_columns((pl.col(column) + np.float32(1.0)).alias(column)).write_parquet(rows)
    report = verify(copy / "manifest.json")
    assert not all(c.ok for c in report.checks)


# --- wmaudit plan ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def developed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    study = tmp_path_factory.mktemp("plan")
    protocol = write_study(study, only="development")
    done = wmaudit_cli("develop", protocol, "--out", study / "run")
    assert done.returncode == 0, done.stderr
    return protocol, study / "run"


def test_a_plan_is_deterministic_in_its_seed_and_gains_power_with_size(developed) -> None:  # type: ignore[no-untyped-def]
    from wmaudit.table.plan import plan_table

    path, run_dir = developed
    protocol = load_any(path)
    assert isinstance(protocol, TableProtocol)
    first = plan_table(protocol, run_dir, sizes=[20, 600], pseudo_audits=12, seed=5)
    assert first == plan_table(protocol, run_dir, sizes=[20, 600], pseudo_audits=12, seed=5)
    assert first != plan_table(protocol, run_dir, sizes=[20, 600], pseudo_audits=12, seed=6)
    small, large = first["sizes"]
    assert first["pool_states"] == {"qa": 200, "code": 200}
    name = "difficulty-vs-fixed-medium"  # a large effect: certain at N = 600, not at N = 20
    assert large["comparisons"][name]["upper_below_zero"]["rate"] == 1.0
    assert small["comparisons"][name]["point_sd"] > large["comparisons"][name]["point_sd"]
    assert first["smallest_sizes"][f"comparison {name}"]["95%"] in (20, 600)


def test_a_pseudo_audit_keeps_every_task_and_checkpoint_of_the_states_it_draws(developed) -> None:  # type: ignore[no-untyped-def]
    from wmaudit.table.plan import planning_pool, pseudo_audit_rows

    path, run_dir = developed
    protocol = load_any(path)
    pool = planning_pool(protocol, run_dir)  # type: ignore[arg-type]
    rows = pseudo_audit_rows(pool, 50, np.random.default_rng(0))
    assert rows.size == 2 * 50 * pool.checkpoints * pool.tasks
    banks = pool.columns["bank"][rows]
    assert list(banks[:50]) == ["qa"] * 50 and list(banks[50:]) == ["code"] * 50
    assert pool.columns["state"].min() == 400  # the planning states follow the 400 that fit the routers


def test_the_wilson_interval_is_scipys() -> None:
    from scipy.stats import binomtest

    from wmaudit.table.plan import wilson

    for k, n in ((0, 20), (7, 20), (199, 200), (200, 200)):
        ci = binomtest(k, n).proportion_ci(method="wilson")
        assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_plan_refuses_what_it_cannot_plan_in_one_line(developed, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, run_dir = developed
    simulator = Path(__file__).parent / "protocols" / "pusht-tiny.toml"
    refused = wmaudit_cli("plan", simulator, "--development-from", run_dir)
    assert refused.returncode == 2 and "shards.planning_states is 0" in refused.stderr.strip().splitlines()[-1]
    other = tmp_path / "llm-cascade.toml"
    other.write_text(path.read_text().replace("planning_states = 200", "planning_states = 0"))
    refused = wmaudit_cli("plan", other, "--development-from", run_dir)
    assert refused.returncode == 2 and "data.planning_states is 0" in refused.stderr
    other.write_text(path.read_text().replace("reps = 1000", "reps = 999"))
    refused = wmaudit_cli("plan", other, "--development-from", run_dir)
    assert refused.returncode == 2 and "was developed under another text" in refused.stderr
    done = wmaudit_cli("plan", path, "--development-from", run_dir, "--sizes", "30", "--pseudo-audits", "3", "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["sizes"][0]["states_per_bank"] == 30


def test_protocol_check_reads_the_tables_that_are_there(tmp_path: Path) -> None:
    protocol = write_study(tmp_path, only="development")
    ok = wmaudit_cli("protocol", "check", protocol)
    assert ok.returncode == 0, ok.stderr
    assert "data.development development.parquet: 1,800 rows, qa 900 states, code 900 states" in ok.stdout
    assert "data.audit audit.parquet: not there yet" in ok.stdout
    pl.read_parquet(tmp_path / "development.parquet").drop("self_check").write_parquet(tmp_path / "development.parquet")
    bad = wmaudit_cli("protocol", "check", protocol)
    assert bad.returncode == 2 and "column 'self_check' is missing (a router names it)" in bad.stderr


def test_a_table_audit_with_state_grouped_early_stopping_runs_and_verifies(tmp_path: Path) -> None:
    """``[router] early_stopping = "states"``: every fitted router holds out whole states (its
    record in develop.json says so), and the run goes through the release's verify."""
    protocol = write_study(tmp_path)
    text = protocol.read_text()
    assert "early_stopping = true" in text
    protocol.write_text(text.replace("early_stopping = true", 'early_stopping = "states"', 1))
    done = wmaudit_cli("run", protocol, "--out", tmp_path / "run")
    assert done.returncode in (0, 1), done.stderr
    record = json.loads((tmp_path / "run" / "develop" / "develop.json").read_text())
    fits = record["router_fits"]
    assert {(f["policy"], f["checkpoint"]) for f in fits} == {
        (r.name, seed) for r in load_any(protocol).routers if r.fitted for seed in load_any(protocol).checkpoint_seeds}
    for fit in fits:
        assert fit["early_stopping"] == "states" and 1 <= fit["chosen_epoch"] <= fit["epochs_run"]
        assert len(fit["held_out_r2_curve"]) == fit["epochs_run"] and fit["held_out_states"] >= 2
        assert fit["held_out_r2"] == max(v for v in fit["held_out_r2_curve"] if v is not None)
    report = verify(tmp_path / "run" / "release" / "manifest.json")
    assert report.checks and all(c.ok for c in report.checks), [c for c in report.checks if not c.ok][:3]


def test_a_table_path_is_a_file_never_a_pattern_or_a_fifo(study, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import os

    from wmaudit.table.data import TableError

    protocol, frame, bad = study
    frame.write_parquet(tmp_path / "dev-a.parquet")
    with pytest.raises(TableError, match=r"dev-\*\.parquet: no such table"):
        read_table(tmp_path / "dev-*.parquet", protocol)  # polars would have expanded the glob
    os.mkfifo(tmp_path / "fifo.parquet")
    with pytest.raises(TableError, match="a FIFO, not a regular file"):
        read_table(tmp_path / "fifo.parquet", protocol)
    bad.write_text("state,task\n1,0\n")
    with pytest.raises(TableError, match="not a readable Parquet table"):
        read_table(bad, protocol)


def test_a_recorded_plan_is_printed_beside_the_realized_result(tmp_path: Path) -> None:
    protocol = write_study(tmp_path)
    run_dir = tmp_path / "run"
    assert wmaudit_cli("develop", protocol, "--out", run_dir).returncode == 0
    done = wmaudit_cli("plan", protocol, "--development-from", run_dir, "--sizes", "150,600", "--pseudo-audits", "5",
                       "--record")
    assert done.returncode == 0, done.stderr
    finished = wmaudit_cli("run", protocol, "--out", run_dir)
    assert finished.returncode in (0, 1), finished.stderr
    plan = json.loads((run_dir / "plan.json").read_text())
    results = json.loads((run_dir / "infer" / "results.json").read_text())
    at = next(s for s in plan["sizes"] if s["states_per_bank"] == 600)
    assert results["plan"]["states_per_bank"] == 600 and results["plan"]["decision"] == at["decision"]
    assert results["plan"]["gates"] == at["gates"]
    assert results["plan"]["needed_80"] == plan["needed_80"]["sizes"] and results["plan"]["needed_from"] == 600
    assert results["plan"]["reps"] == plan["reps"]
    report = (run_dir / "report" / "report.md").read_text()
    assert "## Planned before the seal, realized after it" in report
    assert "extrapolated from N = 600" in report
    assert f"of 5 pseudo-audits at the sealed N = 600 states per bank" in report
    assert f"realized: **{results['decision']['verdict']}**" in report
    assert all(c.ok for c in verify(run_dir / "release" / "manifest.json").checks)

