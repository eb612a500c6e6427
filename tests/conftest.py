import json
import os
import shutil
from pathlib import Path

import polars as pl
import pytest
from hypothesis import HealthCheck, settings

FROZEN = Path(__file__).parent / "fixtures" / "pusht-tiny-frozen"

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("dev", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("WMAUDIT_HYPOTHESIS") or ("ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def frozen_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run directory of the tiny PushT protocol built from its frozen audit
    (``tests/fixtures/pusht-tiny-frozen``): inference and the release recomputed by the code under
    test, without torch. Tests read it; one that changes it works on a copy."""
    from wmaudit._files import sha256_file
    from wmaudit.pipeline.infer import infer
    from wmaudit.pipeline.publish import write_run_release
    from wmaudit.protocol import load_protocol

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
    write_run_release(protocol, run_dir, run_dir / "release", sha256_file(run_dir / "seal.json"))
    return run_dir
