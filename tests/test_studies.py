"""studies/pusht_ablation.py on a tiny developed run: every row, finite numbers, nothing written
into the run, and the protocol's own setting reproduces the develop stage's validation regret."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

from wmaudit.pipeline.run import run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "protocols" / "pusht-tiny.toml"


def _study():
    name = "pusht_ablation_study"
    spec = importlib.util.spec_from_file_location(name, ROOT / "studies" / "pusht_ablation.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*")) if p.is_file()}


def test_ablation_table_on_a_tiny_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    developed = run(TINY, tmp_path / "run", quiet=True, until="develop")
    before = _snapshot(developed)
    out = tmp_path / "table.md"
    # The tiny protocol trains 4 epochs without patience at alpha 10: rows 3/4 at those settings
    # are its own development, so the study must reproduce develop.json's validation regret.
    assert _study().main([str(developed), "--seeds", "0", "--fixed-epochs", "2", "--epochs-cap", "4", "--patience", "0",
                          "--alphas", "1e4", "1e6", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_text() == text
    assert _snapshot(developed) == before

    table = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| ")]
    rows = [r for r in table if len(r) == 11 and r[0].strip().isdigit()]  # the main table's rows
    assert [(r[0].strip(), r[2].strip()) for r in rows] == [("1", "10"), ("2", "10"), ("3", "10"), ("4", "1e4"), ("4", "1e6"),
                                                            ("5", "10"), ("5", "1e6")]
    for r in rows:
        cells = [r[3], r[4]] if r[0].strip() != "5" else []
        cells += [r[5], r[6], *r[9].split("/"), *r[10].split("/")]
        assert all(math.isfinite(float(c)) for c in cells), r
    assert "protocol text" in rows[0][1] and "ceiling" in rows[-1][1]
    units = [line for line in text.splitlines() if line.startswith(("| 512 px, 2π", "| 100 px, π/4"))]
    assert len(units) == 2
    assert "the largest absolute difference is 0." in text


def test_random_candidate_regret_per_bank(tmp_path: Path) -> None:
    import subprocess

    developed = run(TINY, tmp_path / "run", quiet=True, until="develop")
    done = subprocess.run([sys.executable, str(ROOT / "studies" / "random_regret.py"), str(developed)],
                          check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    first, bank = done.stdout.splitlines()[:2]
    assert first == "pusht-tiny: pusht-39, positions in units of 512 px, angles in units of 6.28319 rad"
    assert bank.split()[:2] == ["pusht", "72"] and 0 < float(bank.split("regret")[1].split()[0]) < 1


def test_the_plan_calibration_study_compares_predicted_and_realized_pass_rates(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("plan_calibration_study", ROOT / "studies" / "plan_calibration.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main([str(tmp_path), "--sizes", "10", "--audits", "20"]) == 0
    import json

    record = json.loads((tmp_path / "calibration.json").read_text())
    rows = record["rows"]
    assert {r["quantity"] for r in rows} >= {"decision", "difficulty-vs-fixed-medium upper < 0"}
    for r in rows:
        assert 0 <= r["predicted"]["low"] <= r["predicted"]["rate"] <= r["predicted"]["high"] <= 1
        assert r["realized"]["passes"] <= 20


def test_the_stepdown_null_study_reports_both_corrections(tmp_path: Path) -> None:
    import json

    spec = importlib.util.spec_from_file_location("stepdown_null_study", ROOT / "studies" / "stepdown_null.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--sims", "8", "--states", "60", "--reps", "200", "--rho", "0.5", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "stepdown_null.json").read_text())
    rows = {r["configuration"]: r for r in record["rows"]}
    assert set(rows) == {"null", "partial", "all false"}
    assert "fwer" in rows["null"]["romano-wolf"] and "power_each" not in rows["null"]["romano-wolf"]
    for r in rows.values():
        for name in ("bonferroni", "romano-wolf"):
            assert all(0 <= v["low"] <= v["rate"] <= v["high"] <= 1 for v in r[name].values())
    # the same replicates: the stepdown never rejects fewer false hypotheses than Bonferroni
    assert rows["all false"]["romano-wolf"]["power_each"]["count"] >= rows["all false"]["bonferroni"]["power_each"]["count"]
