"""A run killed with SIGKILL inside any stage resumes: every stage that finished before the kill
is reused unchanged, the interrupted one is redone from scratch, the run finishes and its release
verifies, and no half-written file ever stands under a final name; the staging directories the
kills left are cleared by the next run (which holds the run directory's lock, released by the
kernel when its holder was killed)."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

from wmaudit._files import STAGING_NAME, sha256_file  # noqa: E402
from wmaudit.banks import check_shard  # noqa: E402
from wmaudit.pipeline.run import run  # noqa: E402
from wmaudit.release.verify import verify  # noqa: E402

TINY = Path(__file__).parent / "protocols" / "pusht-tiny.toml"
STAGES = ("develop", "audit", "infer", "report", "release")


def _records(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "stages").glob("*.json"))} if (out / "stages").is_dir() else {}


def _nothing_half_written(out: Path) -> None:
    """Every stage directory under its final name is exactly what its record says it holds, and
    every bank shard whose manifest exists is complete."""
    for name, data in _records(out).items():
        record = json.loads(data)
        target = out / record["stage"]
        on_disk = {p.relative_to(target).as_posix(): sha256_file(p) for p in sorted(target.rglob("*")) if p.is_file()}
        assert on_disk == record["outputs"], f"{target} differs from its record"
    for root in (out / "banks", out / "audit-banks"):
        for manifest in root.glob("*/shard-*.json"):
            check_shard(manifest.parent, int(manifest.stem.split("-")[1]))


def _kill_inside(stage: str, out: Path) -> None:
    """Start ``wmaudit run`` and SIGKILL it as soon as ``stage`` is being built (its staging
    directory exists)."""
    proc = subprocess.Popen([sys.executable, "-m", "wmaudit.cli", "run", str(TINY), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 900
    try:
        while not list(out.glob(f".{stage}.*.staging")):
            assert proc.poll() is None, f"the run ended before stage {stage} began"
            assert time.monotonic() < deadline, f"stage {stage} never began"
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()


def test_a_killed_run_resumes_from_its_finished_stages(tmp_path: Path) -> None:
    out = tmp_path / "run"
    finished: dict[str, bytes] = {}
    for stage in STAGES:
        _kill_inside(stage, out)
        records = _records(out)
        assert f"{stage}.json" not in records  # the interrupted stage is not recorded as done
        for name, data in finished.items():
            assert records[name] == data  # what finished before stayed as it was
        _nothing_half_written(out)
        finished = records
        seal = (out / "seal.json").read_bytes() if (out / "seal.json").exists() else None
    run(TINY, out, quiet=True)
    records = _records(out)
    assert set(records) == {f"{s}.json" for s in STAGES}
    for name, data in finished.items():
        assert records[name] == data  # reused unchanged by the final rerun
    assert seal is not None and (out / "seal.json").read_bytes() == seal
    log = (out / "run.log").read_text()
    assert log.count("release: done") == 1 and "infer: up to date, skipped" in log
    for stage in STAGES[:-1]:  # each kill left its stage's staging directory; the next run removed it
        assert re.search(rf"run: removed {re.escape(str(out / ('.' + stage)))}\.\w+\.staging ", log), stage
    assert [p for p in out.rglob("*") if STAGING_NAME.match(p.name)] == []
    _nothing_half_written(out)
    assert verify(out / "release").ok
