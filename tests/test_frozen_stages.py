"""From one frozen audit of the tiny PushT protocol (``tests/fixtures/pusht-tiny-frozen``: the audit
stage's rows and masks, the development record and thresholds), inference, the report and the
release reproduce the numbers recorded when the fixture was made, bit for bit.

The recorded outputs (``expected/``) were written by the code as it stood before the rules were
given one home each (scheme dispatch, gates, mask replay, the decision ledger); this test is
what shows that the restructuring changed no number. Fields added to the formats later are
ignored: every recorded field must still be there with the same value.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import polars as pl
import pytest

from wmaudit._files import sha256_file
from wmaudit.pipeline.infer import infer
from wmaudit.pipeline.publish import write_run_release
from wmaudit.protocol import load_protocol
from wmaudit.release.verify import verify

FROZEN = Path(__file__).parent / "fixtures" / "pusht-tiny-frozen"


def contains(expected: Any, actual: Any, where: str = "") -> list[str]:
    """Where ``actual`` lacks or differs from a field of ``expected`` (floats compared exactly)."""
    if isinstance(expected, dict):
        if not isinstance(actual, dict):
            return [f"{where}: expected an object"]
        return [d for key, value in expected.items()
                for d in (contains(value, actual[key], f"{where}.{key}") if key in actual else [f"{where}.{key}: missing"])]
    if isinstance(expected, list):
        if not isinstance(actual, list) or len(actual) != len(expected):
            return [f"{where}: expected a list of {len(expected)}"]
        return [d for k, (e, a) in enumerate(zip(expected, actual)) for d in contains(e, a, f"{where}[{k}]")]
    return [] if expected == actual and type(expected) is type(actual) else [f"{where}: {expected!r} != {actual!r}"]


def rows_digest(rows: pl.DataFrame) -> str:
    digest = hashlib.sha256()
    for name in rows.columns:
        column = rows[name]
        digest.update(name.encode() + b"\0")
        digest.update("\0".join(column.to_list()).encode() if column.dtype == pl.String else column.to_numpy().tobytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def frozen_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("frozen") / "run"
    shutil.copytree(FROZEN, run_dir, ignore=shutil.ignore_patterns("expected"))
    protocol = load_protocol(run_dir / "protocol.toml")
    results = infer(protocol, pl.read_parquet(run_dir / "audit" / "rows.parquet"),
                    json.loads((run_dir / "audit" / "audit.json").read_text()),
                    json.loads((run_dir / "develop" / "develop.json").read_text()),
                    json.loads((run_dir / "develop" / "thresholds.json").read_text()),
                    sha256_file(run_dir / "protocol.toml"), lambda line: None)
    (run_dir / "infer").mkdir()
    (run_dir / "infer" / "results.json").write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    write_run_release(protocol, run_dir, run_dir / "release", "0" * 64)
    return run_dir


def test_inference_reproduces_the_recorded_results(frozen_run: Path) -> None:
    expected = json.loads((FROZEN / "expected" / "results.json").read_text())
    actual = json.loads((frozen_run / "infer" / "results.json").read_text())
    assert contains(expected, actual) == []


def test_the_release_reproduces_the_recorded_manifest_and_rows(frozen_run: Path) -> None:
    expected = json.loads((FROZEN / "expected" / "release.json").read_text())
    manifest = json.loads((frozen_run / "release" / "manifest.json").read_text())
    manifest["files"] = []
    assert contains(expected["manifest"], manifest) == []
    assert rows_digest(pl.read_parquet(frozen_run / "release" / "arrays" / "rows.parquet")) == expected["rows_sha256"]
    assert verify(frozen_run / "release").ok


def test_the_report_renders_from_the_reproduced_results(frozen_run: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from wmaudit.report import write_report

    paths = write_report(json.loads((frozen_run / "infer" / "results.json").read_text()), tmp_path / "report")
    assert "## Conclusions" in paths.markdown.read_text()
