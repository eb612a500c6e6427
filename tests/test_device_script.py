"""The V104E device script, run on the CPU on the tiny PyBullet protocol: two runs, one verdict."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("pybullet")
pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "v104e_device.sh"
PROTOCOL = ROOT / "tests" / "protocols" / "pybullet-tiny.toml"


def test_device_script_repeats_the_frozen_development(tmp_path: Path) -> None:
    env = {**os.environ, "OUT": str(tmp_path)}
    done = subprocess.run(
        ["bash", str(SCRIPT), str(PROTOCOL), "cpu", "2"],
        env=env, check=False, capture_output=True, text=True, timeout=1200,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    for k in (1, 2):
        assert any(line.startswith(f"run {k}: ") for line in lines), done.stdout
    for stage in ("develop", "seal", "audit", "infer", "report", "release"):
        assert sum(f"  {stage} finished at " in line for line in lines) == 2, done.stdout
    assert any(line.startswith("frozen artifacts equal: ") and "differ" not in line for line in lines)
    assert "thresholds at λ = 0 equal: True" in done.stdout
