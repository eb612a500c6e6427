"""``wmaudit plan`` on a simulator protocol (``[shards] planning_states``): the planning split,
the planning rows develop scores, the plan drawn from them and what the seal records of it.

One development of ``tests/protocols/pusht-tiny-plan.toml`` (pusht-tiny with a fourth
development shard held out for planning) serves every test of the module.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from wmaudit.errors import ArgumentError
from wmaudit.protocol import ProtocolError, load_protocol, parse_protocol

PROTOCOLS = Path(__file__).parent / "protocols"
PLANNED = PROTOCOLS / "pusht-tiny-plan.toml"
ROOT = PROTOCOLS.parents[1]


def wmaudit_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wmaudit.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def developed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("simplan") / "run"
    done = wmaudit_cli("develop", PLANNED, "--out", run_dir)
    assert done.returncode == 0, done.stderr
    return run_dir


def _ids(protocol, rows: slice) -> set[int]:  # type: ignore[no-untyped-def]
    """The state ids of the development states at positions ``rows`` (shard order; one bank)."""
    ids = [shard * protocol.states_per_shard + i for shard in protocol.development_shards
           for i in range(protocol.states_per_shard)]
    return set(ids[rows])


def test_the_planning_rows_are_disjoint_from_every_other_split(developed: Path) -> None:
    protocol = load_protocol(PLANNED)
    assert protocol.planning == slice(72, 96)
    record = json.loads((developed / "develop" / "develop.json").read_text())
    assert record["planning"]["states"] == [72, 96]
    assert "planning/rows.parquet" in record["artifacts"]
    rows = pl.read_parquet(developed / "develop" / "planning" / "rows.parquet")
    planned = set(rows["state_id"].to_list())
    assert planned == _ids(protocol, protocol.planning) == set(range(120, 144))  # shard 5's states
    for name, split in vars(protocol.splits).items():
        assert split.stop <= protocol.planning.start, name
        assert not planned & _ids(protocol, split), name
    audit = {shard * protocol.states_per_shard + i for shard in protocol.audit_shards for i in range(protocol.states_per_shard)}
    assert not planned & audit
    # the audit stage's rows table: every bank, checkpoint pair, state and task, every router's float32 score
    assert rows.height == 24 * 2 * 39
    assert rows["score.prediction-router"].dtype == pl.Float32
    assert {"regret_medium", "regret_full", "score.medium-margin-router", "profile"} <= set(rows.columns)
    assert np.isfinite(rows["regret_medium"].to_numpy()).all()


def test_a_plan_is_deterministic_in_its_seed_and_its_grid_holds_the_declared_size(developed: Path) -> None:
    from wmaudit.pipeline.plan import plan_simulator

    protocol = load_protocol(PLANNED)
    first = plan_simulator(protocol, developed, sizes=[12, 48], pseudo_audits=4, seed=5)
    assert first == plan_simulator(protocol, developed, sizes=[12, 48], pseudo_audits=4, seed=5)
    assert first != plan_simulator(protocol, developed, sizes=[12, 48], pseudo_audits=4, seed=6)
    assert first["pool_states"] == {"pusht": 24}
    assert first["declared_states_per_bank"] == 48 == len(protocol.audit_shards) * protocol.states_per_shard
    lines: list[str] = []
    default = plan_simulator(protocol, developed, pseudo_audits=2, seed=5, progress=lines.append)
    grid = [s["states_per_bank"] for s in default["sizes"]]
    assert 48 in grid and grid == sorted(grid) and sum("drawn" in line for line in lines) == len(grid)
    assert any("1/2 pseudo-audits" in line for line in lines)  # progress within a size
    for s in default["sizes"]:
        assert set(s["comparisons"]) == {c.name for c in protocol.comparisons}
        assert set(s["gates"]) == {g.name for g in protocol.gates}
    assert "72-95" in default["split"]
    # beyond the grid: extrapolated from the declared size, one entry per comparison and upper_below gate
    needed = default["needed_80"]
    assert needed["from_states_per_bank"] == 48
    assert set(needed["sizes"]) - {"decision"} == ({f"comparison {c.name}" for c in protocol.comparisons}
                                                   | {f"gate {g.name}" for g in protocol.gates if g.kind == "upper_below"})
    if "decision" in needed["sizes"]:
        assert needed["sizes"]["decision"] in [needed["sizes"].get(f"gate {g.name}") for g in protocol.gates if g.required]
    fewer = plan_simulator(protocol, developed, sizes=[12], pseudo_audits=2, seed=5, reps=100)
    assert fewer["reps"] == 100 and default["reps"] == protocol.reps
    with pytest.raises(ArgumentError, match="reps"):
        plan_simulator(protocol, developed, sizes=[12], pseudo_audits=2, reps=5)


def test_the_size_beyond_the_grid_scales_the_mde_as_one_over_root_n() -> None:
    from types import SimpleNamespace

    from wmaudit.pipeline.plan import extrapolated_size, needed_sizes, needed_text

    # an MDE of 0.02 at N = 100 against a mean effect of -0.01: (0.02 / 0.01)² × 100 = 400
    assert extrapolated_size(100, -0.01, 0.02) == 400
    assert extrapolated_size(100, -0.04, 0.02) == 25  # a large effect needs fewer than planned
    assert extrapolated_size(100, 0.001, 0.02) is None and extrapolated_size(100, 0.0, 0.02) is None
    assert extrapolated_size(100, -0.01, None) is None
    assert extrapolated_size(100, -0.01, 0.02, bound=0.01) == 100  # the bound moves the margin
    gate = SimpleNamespace(name="both", kind="upper_below", bound=0.0, comparisons=["a", "b"], required=False)
    other = SimpleNamespace(name="points", kind="every_checkpoint_point_below", bound=0.0, comparisons=["a"],
                            required=False)
    at = {"states_per_bank": 100, "comparisons": {"a": {"point_mean": -0.01, "mde_80": 0.02, "n_80": 400},
                                                  "b": {"point_mean": -0.02, "mde_80": 0.02, "n_80": 100}}}
    needed = needed_sizes(SimpleNamespace(gates=[gate, other]), at)
    assert needed["gate both"] == {"n_80": 400, "point_mean": -0.01, "limited_by": "a"}
    assert "gate points" not in needed
    at["comparisons"]["b"] |= {"point_mean": 0.003, "n_80": None}
    needed = needed_sizes(SimpleNamespace(gates=[gate]), at)
    assert needed["gate both"] == {"n_80": None, "point_mean": 0.003, "limited_by": "b"}
    assert needed_text("gate both", needed["gate both"]).startswith("no N: the mean effect of b")
    assert needed_text("comparison a", needed["comparison a"]) == "about N = 400 states per bank"


def test_the_decisions_size_beyond_the_grid_is_its_required_gates_largest_or_none() -> None:
    from types import SimpleNamespace

    from wmaudit.pipeline.plan import needed_decision, needed_sizes, needed_text

    def gate(name: str, members: list[str], required: bool = True, kind: str = "upper_below") -> SimpleNamespace:
        return SimpleNamespace(name=name, kind=kind, bound=0.0, comparisons=members, required=required)

    at = {"states_per_bank": 100, "comparisons": {"a": {"point_mean": -0.01, "mde_80": 0.02, "n_80": 400},
                                                  "b": {"point_mean": -0.02, "mde_80": 0.02, "n_80": 100},
                                                  "c": {"point_mean": 0.001, "mde_80": 0.02, "n_80": None}}}
    both = needed_sizes(SimpleNamespace(gates=[gate("ga", ["a"]), gate("gb", ["b"])]), at)
    assert both["decision"] == {"n_80": 400, "point_mean": -0.01, "limited_by": "a"}
    assert needed_text("decision", both["decision"]) == "at least about N = 400 states per bank (set by a)"
    # a gate that is not required does not move the decision
    assert needed_sizes(SimpleNamespace(gates=[gate("ga", ["a"], required=False), gate("gb", ["b"])]),
                        at)["decision"]["n_80"] == 100
    # one required gate no N reaches: no N, whatever the other gates' kinds
    none = needed_sizes(SimpleNamespace(gates=[gate("ga", ["a"]), gate("gc", ["c"]),
                                               gate("seeds", ["a"], kind="seed_replication")]), at)
    assert none["decision"] == {"n_80": None, "point_mean": 0.001, "limited_by": "c"}
    # a required gate of another kind is not extrapolated, so neither is the decision
    assert "decision" not in needed_sizes(SimpleNamespace(gates=[gate("ga", ["a"]),
                                                                 gate("seeds", ["a"], kind="seed_replication")]), at)
    assert needed_decision([]) is None


def test_plan_refuses_in_one_line_what_it_cannot_plan(developed: Path, tmp_path: Path) -> None:
    refused = wmaudit_cli("plan", PROTOCOLS / "pusht-tiny.toml", "--development-from", developed)
    assert refused.returncode == 2
    assert len(refused.stderr.strip().splitlines()) == 1 and "shards.planning_states is 0" in refused.stderr
    other = tmp_path / "pusht-tiny-plan.toml"
    other.write_text(PLANNED.read_text().replace("reps = 200", "reps = 199"))
    refused = wmaudit_cli("plan", other, "--development-from", developed)
    assert refused.returncode == 2 and "was developed under another text" in refused.stderr
    text = (PROTOCOLS / "pusht-tiny.toml").read_text().replace("predictor_validation_states = 12",
                                                             "predictor_validation_states = 12\nplanning_states = 24")
    with pytest.raises(ProtocolError, match=r"shards\.planning_states: .*\(96\) exceed the 72 development states"):
        parse_protocol(text.encode(), "too-small.toml")


def test_the_seal_records_a_recorded_plan(developed: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(developed, run_dir)
    done = wmaudit_cli("plan", PLANNED, "--development-from", run_dir, "--sizes", "12,48", "--pseudo-audits", "3",
                       "--record", "--json")
    assert done.returncode == 0, done.stderr
    plan = json.loads(done.stdout)
    assert json.loads((run_dir / "plan.json").read_text()) == plan
    sealed = wmaudit_cli("run", PLANNED, "--out", run_dir, "--until", "seal")
    assert sealed.returncode == 0, sealed.stderr
    seal = json.loads((run_dir / "seal.json").read_text())
    import hashlib

    assert seal["plan"]["sha256"] == hashlib.sha256((run_dir / "plan.json").read_bytes()).hexdigest()
    assert seal["plan"]["states_per_bank"] == 48 and seal["plan"]["planned_sizes"] == [12, 48]
    assert seal["plan"]["inputs"] == plan["inputs"]
    late = wmaudit_cli("plan", PLANNED, "--development-from", run_dir, "--sizes", "12", "--pseudo-audits", "2", "--record")
    assert late.returncode == 2 and "already sealed" in late.stderr
    from wmaudit.seal import SealError, check_seal

    (run_dir / "plan.json").write_text("{}")
    with pytest.raises(SealError, match="plan"):
        check_seal(run_dir / "seal.json")


def test_a_seal_refuses_a_plan_of_another_development(developed: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(developed, run_dir)
    done = wmaudit_cli("plan", PLANNED, "--development-from", run_dir, "--sizes", "12", "--pseudo-audits", "2", "--record")
    assert done.returncode == 0, done.stderr
    plan = json.loads((run_dir / "plan.json").read_text())
    plan["inputs"]["develop_sha256"] = "0" * 64
    (run_dir / "plan.json").write_text(json.dumps(plan))
    refused = wmaudit_cli("run", PLANNED, "--out", run_dir, "--until", "seal")
    assert refused.returncode == 2 and "inputs.develop_sha256" in refused.stderr.strip().splitlines()[-1]
    assert not (run_dir / "seal.json").exists()


def test_planning_rows_are_what_the_audit_stage_computes(tmp_path: Path) -> None:
    """On a cheap frozen-model protocol with planning states: develop's planning rows come from
    the audit stage's own scoring, so the same function applied to the sealed audit banks gives
    ``audit/rows.parquet`` exactly, and the frozen models' weights are checked as the audit checks them."""
    from wmaudit.examples import byo
    from wmaudit.pipeline.audit import scored_rows, sealed_hashes
    from wmaudit.pipeline.log import Log
    from wmaudit.pipeline.run import Run

    examples = Path(byo.__file__).parent
    shutil.copytree(examples / "byo-frozen-weights", tmp_path / "byo-frozen-weights")
    text = (examples / "byo-frozen.toml").read_text()
    planned = tmp_path / "byo-frozen-plan.toml"
    planned.write_text(text.replace("development = [0, 1, 2]", "development = [0, 1, 2, 5]")
                       .replace("predictor_validation_states = 12", "predictor_validation_states = 12\nplanning_states = 24"))
    run_dir = tmp_path / "run"
    done = wmaudit_cli("run", planned, "--out", run_dir, "--until", "audit")
    assert done.returncode == 0, done.stderr
    protocol = load_protocol(run_dir / "protocol.toml")
    develop = json.loads((run_dir / "develop" / "develop.json").read_text())
    seal = json.loads((run_dir / "seal.json").read_text())
    assert "develop/planning/rows.parquet" in sealed_hashes(seal)
    run = Run(protocol, run_dir, Log(quiet=True))
    again = scored_rows(protocol, run.adapter, run_dir / "develop", sealed_hashes(seal), develop, run.banks("audit"),
                        weights_root=run.weights_root)
    assert again.equals(pl.read_parquet(run_dir / "audit" / "rows.parquet"))
    rows = pl.read_parquet(run_dir / "develop" / "planning" / "rows.parquet")
    assert rows.columns == again.columns and rows.height == again.height // 2  # 24 planning states, 48 audit states
    done = wmaudit_cli("plan", planned, "--development-from", run_dir, "--sizes", "12,48", "--pseudo-audits", "2", "--json")
    assert done.returncode == 0, done.stderr
    assert [s["states_per_bank"] for s in json.loads(done.stdout)["sizes"]] == [12, 48]


def test_a_table_audits_seal_records_a_recorded_plan(tmp_path: Path) -> None:
    from wmaudit.examples.llm_cascade import write_study

    protocol = write_study(tmp_path, only="development")
    run_dir = tmp_path / "run"
    done = wmaudit_cli("develop", protocol, "--out", run_dir)
    assert done.returncode == 0, done.stderr
    done = wmaudit_cli("plan", protocol, "--development-from", run_dir, "--sizes", "30", "--pseudo-audits", "2", "--record")
    assert done.returncode == 0, done.stderr
    sealed = wmaudit_cli("run", protocol, "--out", run_dir)  # stops after the seal: the audit table is not there yet
    assert sealed.returncode == 0, sealed.stderr
    seal = json.loads((run_dir / "seal.json").read_text())
    import hashlib

    assert seal["plan"]["sha256"] == hashlib.sha256((run_dir / "plan.json").read_bytes()).hexdigest()
    assert seal["plan"]["planned_sizes"] == [30] and seal["plan"]["states_per_bank"] == 600
    assert set(seal["plan"]["inputs"]) == {"protocol_sha256", "develop_sha256"}


def test_the_calibration_study_runs_on_a_simulator_development(developed: Path, tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("plan_calibration_study", ROOT / "studies" / "plan_calibration.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main([str(tmp_path), "--protocol", str(PLANNED), "--development-from", str(developed), "--sizes", "2,6",
                        "--audits", "4"]) == 0
    record = json.loads((tmp_path / "calibration.json").read_text())
    assert record["protocol"] == "pusht-tiny-plan" and record["half_states_per_bank"] == 12
    by_size = {r["states_per_bank"]: r["realized_from"] for r in record["rows"]}
    assert by_size[2] == "disjoint audits" and "overlapping" in by_size[6]
    assert all(r["realized"]["passes"] <= 4 for r in record["rows"])


def test_bootstraps_run_together_equal_each_run_alone(developed: Path) -> None:
    from wmaudit.analysis.compute import Analysis
    from wmaudit.analysis.engines import CORE
    from wmaudit.analysis.jobs import Bootstrap
    from wmaudit.pipeline.infer import comparison_specs
    from wmaudit.pipeline.plan import pseudo_audit_rows, simulator_planning

    protocol = load_protocol(PLANNED)
    pool, designs, _ = simulator_planning(protocol, developed)
    design = designs(pool)(pseudo_audit_rows(pool, 30, np.random.default_rng(2)), 30)
    together, alone = (Analysis(design, CORE, comparison_specs(protocol)) for _ in range(2))
    jobs = [job for name in together.comparisons for g in protocol.gates
            for job in together.gate_jobs(together.comparisons[name], g.kind)]
    together.bootstrap_together(jobs)

    def bootstraps() -> list[Bootstrap]:
        return [job for job in together.executed if isinstance(job, Bootstrap)]

    assert len(bootstraps()) == len(set(jobs)) > len(protocol.comparisons)
    for job in set(jobs):
        assert together.bootstrap(job) == alone.bootstrap(job), job
    assert len(bootstraps()) == len(set(jobs))  # nothing ran twice


def test_predictive_draws_carry_the_uncertainty_of_the_pools_own_effect() -> None:
    from wmaudit.pipeline.plan import Pool, pseudo_audit_rows

    values = np.random.default_rng(0).standard_normal(50)
    pool = Pool({"value": values}, (("bank", 50),), 1, 1)
    means = {how: np.array([values[pseudo_audit_rows(pool, 50, np.random.default_rng(k), how)].mean()
                            for k in range(2000)]) for how in ("conditional", "predictive")}
    # conditional: var ≈ σ²/N; predictive: ≈ σ²/N + σ²/K = twice that here
    ratio = means["predictive"].var() / means["conditional"].var()
    assert 1.6 < ratio < 2.4, ratio
    rows = pseudo_audit_rows(pool, 80, np.random.default_rng(1), "predictive")
    assert rows.size == 80 and rows.min() >= 0 and rows.max() < 50
    with pytest.raises(ArgumentError, match="draws"):
        pseudo_audit_rows(pool, 5, np.random.default_rng(1), "bayesian")


def test_a_predictive_plan_says_so(developed: Path) -> None:
    from wmaudit.pipeline.plan import plan_simulator, plan_text

    protocol = load_protocol(PLANNED)
    conditional = plan_simulator(protocol, developed, sizes=[12], pseudo_audits=3, seed=5)
    predictive = plan_simulator(protocol, developed, sizes=[12], pseudo_audits=3, seed=5, draws="predictive")
    assert "draws" not in conditional and predictive["draws"] == "predictive"
    assert predictive["sizes"] != conditional["sizes"]
    assert "3 predictive pseudo-audits" in plan_text(predictive)
