"""The command line: the demo's self-checks, re-auditing arrays, and clear one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import wmaudit
from wmaudit.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_demo_checks_itself_and_writes_json(tmp_path, capsys):
    out = tmp_path / "nested" / "demo.json"
    assert main(["selfcheck", "--states", "60", "--reps", "400", "--draws", "50", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "not real study data" in printed and "identical to the NumPy reference" in printed
    report = json.loads(out.read_text())
    assert all(report["identical_to_numpy_reference"].values())
    assert report["clustered"]["rng"] == "numpy-pcg64" and report["synthetic"] is True
    assert sorted(p.name for p in out.parent.iterdir()) == ["demo.json"]


def test_demo_keeps_a_verifiable_release(tmp_path, capsys):
    release = tmp_path / "release"
    assert main(["selfcheck", "--states", "40", "--reps", "200", "--draws", "20", "--release", str(release)]) == 0
    assert "verified: 22 checks passed, 0 failed" in capsys.readouterr().out
    assert main(["verify", str(release / "manifest.json")]) == 0
    assert main(["selfcheck", "--states", "40", "--reps", "200", "--draws", "20", "--release", str(release)]) == 2


def test_bootstrap_npz_banks_matches_api(tmp_path, capsys):
    rng = np.random.default_rng(4)
    banks = {f"bank{b}": rng.standard_normal((3, 40, 5)) for b in range(3)}
    path = tmp_path / "banks.npz"
    np.savez(path, **banks)
    assert main(["bootstrap", str(path), "--scheme", "crossed", "--seed", "9", "--reps", "300"]) == 0
    printed = json.loads(capsys.readouterr().out)
    want = wmaudit.bootstrap_crossed([banks[k] for k in sorted(banks)], reps=300, seed=9)
    assert printed["upper"] == want.upper and printed["scheme"] == "crossed-seed-state"


def test_bad_files_give_one_line_errors_and_exit_2(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.array([1.0, np.nan]))
    text = tmp_path / "text.npy"
    text.write_text("not an array")
    for path, words in [(tmp_path / "missing.npy", "no such file"), (bad, "effects: contains a non-finite"),
                        (text, "not a readable .npy/.npz")]:
        out = tmp_path / "result.json"
        run = subprocess.run([sys.executable, "-m", "wmaudit.cli", "bootstrap", str(path), "--seed", "1", "--out", str(out)],
                             capture_output=True, text=True)
        assert run.returncode == 2
        assert run.stderr.count("\n") == 1 and str(path) in run.stderr and words in run.stderr
        assert not out.exists()


def test_benchmark_script_quick_run():
    run = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bootstrap.py"), "--quick", "--repeat", "1", "--only", "clustered", "--only", "matched"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.count("| yes | identical |") == 2
