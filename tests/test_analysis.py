"""One analysis for inference and verify: the design built from a sealed audit's rows (what
``infer`` analyses) and the design built from the release of the same audit (what ``verify``
analyses) give the same numbers, through the same functions, with the same labels."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wmaudit.analysis.compute import Analysis
from wmaudit.analysis.design import Design
from wmaudit.analysis.engines import CORE, ENGINES
from wmaudit.analysis.jobs import FROZEN, RESELECTED
from wmaudit.pipeline.audit_design import audit_design, compared_policies, threshold_keys
from wmaudit.pipeline.infer import comparison_specs
from wmaudit.protocol import load_protocol
from wmaudit.release import load_manifest
from wmaudit.release.recompute import release_design


def designs(run_dir: Path) -> tuple[Any, Design, Design]:
    protocol = load_protocol(run_dir / "protocol.toml")
    develop = json.loads((run_dir / "develop" / "develop.json").read_text())
    thresholds = threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text()))
    from_audit = audit_design(protocol, pl.read_parquet(run_dir / "audit" / "rows.parquet"),
                              json.loads((run_dir / "audit" / "audit.json").read_text()), develop["latency"], thresholds,
                              compared_policies(protocol))
    manifest = load_manifest(run_dir / "release")
    from_release = release_design(manifest, pl.read_parquet(run_dir / "release" / "arrays" / "rows.parquet"))
    return protocol, from_audit, from_release


def everything(protocol: Any, design: Design, engine: str = "core") -> dict[str, Any]:
    """Every statistic the analysis gives for the protocol's comparisons and gates."""
    analysis = Analysis(design, ENGINES[engine], comparison_specs(protocol))
    policies = compared_policies(protocol)
    out: dict[str, Any] = {}
    for c in analysis.comparisons.values():
        s = analysis.primary(c)
        out[c.name] = {"summary": (s.point, s.low, s.high, s.upper), "rows": analysis.rows(c),
                       "break_even": analysis.break_even(c), "state_effects": analysis.state_effects(c)}
    for g in protocol.gates:
        for name in g.comparisons:
            out[f"gate {g.name} {name}"] = analysis.gate_statistics(analysis.comparisons[name], g.kind)
    for mode in (RESELECTED, FROZEN):
        for price in protocol.price_grid:
            out[f"{mode} {price}"] = analysis.sensitivity_point(price, mode, policies, list(analysis.comparisons))
    out["matched"] = analysis.matched_count(protocol.router_candidate, "matched-random", 200, 7)
    out["digests"] = {name: analysis.digest(name) for name in policies if design.policies[name].rule == "threshold"}
    return out


def test_the_audit_and_its_release_are_one_design(frozen_run: Path) -> None:
    _, from_audit, from_release = designs(frozen_run)
    for field in ("banks", "checkpoints", "tasks", "price", "profiles"):
        assert getattr(from_audit, field) == getattr(from_release, field), field
    assert np.array_equal(from_audit.regret_medium, from_release.regret_medium)
    assert np.array_equal(from_audit.regret_full, from_release.regret_full)
    assert from_audit.policies.keys() == from_release.policies.keys()
    for name, a in from_audit.policies.items():
        b = from_release.policies[name]
        assert (a.rule, a.rate_of, dict(a.thresholds)) == (b.rule, b.rate_of, dict(b.thresholds)), name
        assert np.array_equal(a.default_ms, b.default_ms) and np.array_equal(a.escalated_ms, b.escalated_ms), name
        assert (a.score is None) == (b.score is None) and (a.score is None or np.array_equal(a.score, b.score)), name


def test_both_designs_give_the_same_numbers(frozen_run: Path) -> None:
    protocol, from_audit, from_release = designs(frozen_run)
    assert everything(protocol, from_audit) == everything(protocol, from_release)


def test_the_reference_engine_gives_the_same_numbers(frozen_run: Path) -> None:
    protocol, from_audit, _ = designs(frozen_run)
    assert everything(protocol, from_audit) == everything(protocol, from_audit, "reference")


def test_results_and_release_carry_the_same_labels_and_numbers(frozen_run: Path) -> None:
    """Checkpoint pairs by their seed in both; every released row is the recorded result's."""
    results = json.loads((frozen_run / "infer" / "results.json").read_text())
    manifest = json.loads((frozen_run / "release" / "manifest.json").read_text())
    released = {c["name"]: c for c in manifest["comparisons"]}
    for c in results["comparisons"]:
        r = released[c["name"]]
        assert {k: c[k] for k in ("point", "low", "high", "upper")} == r["recorded"]
        for kind in ("per_checkpoint", "per_bank", "per_profile"):
            assert c[kind] == r["rows"][kind], (c["name"], kind)
        assert [row["checkpoint"] for row in c["per_checkpoint"]] == results["design"]["checkpoints"]
        if c["crossed"] is not None:
            assert c["crossed"] == released[f"{c['name']}.crossed"]["recorded"]


def test_an_analysis_refuses_unscheduled_work(frozen_run: Path) -> None:
    import pytest

    protocol, design, _ = designs(frozen_run)
    analysis = Analysis(design, CORE, comparison_specs(protocol), allowed=[])
    with pytest.raises(AssertionError, match="unscheduled work"):
        analysis.primary(next(iter(analysis.comparisons.values())))
