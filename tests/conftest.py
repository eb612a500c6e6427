import json
import os
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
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
    from wmaudit.results import results_text

    run_dir = tmp_path_factory.mktemp("frozen") / "run"
    shutil.copytree(FROZEN, run_dir, ignore=shutil.ignore_patterns("expected"))
    protocol = load_protocol(run_dir / "protocol.toml")
    results = infer(protocol, pl.read_parquet(run_dir / "audit" / "rows.parquet"),
                    json.loads((run_dir / "audit" / "audit.json").read_text()),
                    json.loads((run_dir / "develop" / "develop.json").read_text()),
                    json.loads((run_dir / "develop" / "thresholds.json").read_text()),
                    sha256_file(run_dir / "protocol.toml"), lambda line: None)
    (run_dir / "infer").mkdir()
    (run_dir / "infer" / "results.json").write_text(results_text(results))
    write_run_release(protocol, run_dir, run_dir / "release", sha256_file(run_dir / "seal.json"))
    return run_dir


class CountingEngine:
    """An engine that counts the work it is handed: resampled indices and values reduced, as
    :func:`wmaudit.release.work.engine_units` counts them."""

    def __init__(self, inner: object):
        self.inner, self.units = inner, 0
        self.name = getattr(inner, "name")

    @staticmethod
    def _bootstrap_units(scheme: str, banks: list[np.ndarray], reps: int) -> int:
        states = sum(b.shape[1] for b in banks)
        per_replicate = banks[0].shape[0] * (states + 1) if scheme == "crossed-seed-state" else states
        return reps * per_replicate + sum(b.size for b in banks)

    def bootstrap(self, scheme: str, banks: list[np.ndarray], *, reps: int, **kw: object) -> object:
        self.units += self._bootstrap_units(scheme, banks, reps)
        return self.inner.bootstrap(scheme, banks, reps=reps, **kw)  # type: ignore[attr-defined]

    def break_even(self, scheme: str, regret: list[np.ndarray], latency: list[np.ndarray], *, reps: int, **kw: object) -> object:
        self.units += self._bootstrap_units(scheme, regret, reps) + self._bootstrap_units(scheme, latency, reps)
        return self.inner.break_even(scheme, regret, latency, reps=reps, **kw)  # type: ignore[attr-defined]

    def replicates(self, scheme: str, banks: list[np.ndarray], *, reps: int, **kw: object) -> object:
        self.units += self._bootstrap_units(scheme, banks, reps)
        return self.inner.replicates(scheme, banks, reps=reps, **kw)  # type: ignore[attr-defined]

    def matched_count(self, medium: list[np.ndarray], full: list[np.ndarray], counts: list[int], cost: float, draws: int,
                      seed: int) -> object:
        self.units += draws * sum(m.size for m in medium)
        return self.inner.matched_count(medium, full, counts, cost, draws, seed)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


@pytest.fixture
def verify_counting(monkeypatch: pytest.MonkeyPatch) -> Callable[..., Any]:
    """``verify`` of a release through an engine that counts the work it is handed, asserting
    that verify ran exactly its work schedule, each job once, and that the engine was handed
    exactly the units :func:`wmaudit.release.work.engine_units` counts; returns the report."""
    import wmaudit
    from wmaudit.analysis import engines
    from wmaudit.release import work

    def run(manifest: Path, engine: str = "core") -> Any:
        counting = CountingEngine(engines.engine(engine))
        monkeypatch.setitem(engines.ENGINES, engine, counting)
        report = wmaudit.verify(manifest, engine=engine)
        m = wmaudit.release.load_manifest(manifest)
        assert report.scheduled == work.schedule(m)
        assert Counter(report.executed) == Counter(report.scheduled) and len(set(report.executed)) == len(report.executed)
        assert counting.units == sum(work.engine_units(m, job) for job in report.scheduled)
        monkeypatch.setitem(engines.ENGINES, engine, counting.inner)
        return report

    return run
