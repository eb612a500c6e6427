"""The Romano–Wolf stepdown (``[inference] correction = "romano-wolf"``): the core equals the
NumPy definition bit for bit, never bounds above Bonferroni, controls the family-wise error on
null families, and runs through infer, release and verify like Bonferroni does."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wmaudit
from wmaudit.examples.llm_cascade import write_study
from wmaudit.protocol import ProtocolError
from wmaudit.release.verify import verify
from wmaudit.stats import reference as ref
from wmaudit.table_protocol import parse_any


@st.composite
def families(draw: st.DrawFn) -> tuple[np.ndarray, list[float | None], float]:
    members = draw(st.integers(1, 6))
    reps = draw(st.integers(1, 400))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    common = draw(st.floats(0.0, 1.0))
    y = np.sqrt(common) * rng.normal(size=reps) + np.sqrt(1 - common) * rng.normal(size=(members, reps))
    if draw(st.booleans()):
        y = np.round(y, 1)  # ties
    bounds: list[float | None] = [None if draw(st.booleans()) and j == 0 else float(rng.normal(1.0, 1.0))
                                  for j in range(members)]
    return y, bounds, draw(st.sampled_from([0.01, 0.05, 0.1, 0.2]))


@settings(max_examples=150, deadline=None)
@given(families())
def test_the_core_is_the_numpy_definition_bit_for_bit(family) -> None:  # type: ignore[no-untyped-def]
    y, bounds, alpha = family
    core = wmaudit.romano_wolf_stepdown(y, bounds, alpha)
    numpy = ref.romano_wolf_stepdown(y, [-math.inf if b is None else b for b in bounds], alpha)
    assert [v.hex() for v in core.upper] == [v.hex() for v in numpy["upper"]]
    assert list(core.level) == numpy["level"] and list(core.step) == numpy["step"]
    assert list(core.rejected) == numpy["rejected"]


@settings(max_examples=150, deadline=None)
@given(families())
def test_every_bound_is_at_most_bonferronis_so_it_rejects_all_bonferroni_does(family) -> None:  # type: ignore[no-untyped-def]
    y, bounds, alpha = family
    s = wmaudit.romano_wolf_stepdown(y, bounds, alpha)
    bonferroni = [float(np.quantile(row, 1 - alpha / len(y))) for row in y]
    assert all(u <= b for u, b in zip(s.upper, bonferroni))
    assert all(s.rejected[j] for j, b in enumerate(bounds) if b is not None and bonferroni[j] < b)
    assert all(1 - alpha / len(y) >= level >= 1 - alpha - 1e-12 for level in s.level)


def test_a_family_of_one_is_the_unadjusted_bootstrap_bound() -> None:
    effects = np.random.default_rng(3).normal(0.01, 0.2, size=(2, 300, 4))
    r = wmaudit.bootstrap_clustered(effects, reps=2000, seed=11, keep_replicates=True)
    s = wmaudit.romano_wolf_stepdown(np.asarray(r.bootstrap_distribution)[None, :], [0.0], 0.05)
    assert s.upper[0] == r.upper and s.level == (0.95,)


def test_identical_comparisons_need_no_correction() -> None:
    row = np.random.default_rng(5).normal(size=4000)
    s = wmaudit.romano_wolf_stepdown(np.stack([row] * 4), [None] * 4, 0.05)
    assert s.level == (0.95,) * 4 and s.upper == (float(np.quantile(row, 0.95)),) * 4


def test_null_families_keep_the_family_wise_error() -> None:
    """Four correlated comparisons at their bounds, each bootstrapped state-clustered with one
    seed: the share of studies rejecting any true hypothesis stays near α or below (the full
    study is ``studies/stepdown_null.py``)."""
    rng = np.random.default_rng(2026)
    studies, states, alpha, any_rejected = 200, 120, 0.1, 0
    for k in range(studies):
        shared = rng.normal(size=states)
        effects = [0.6 * shared + 0.8 * rng.normal(size=states) for _ in range(4)]
        runs = [wmaudit.bootstrap_clustered(e, reps=400, seed=k, keep_replicates=True) for e in effects]
        bounds = [0.0] * 4  # every hypothesis theta >= 0 is true (theta = 0)
        s = wmaudit.romano_wolf_stepdown(np.stack([np.asarray(r.bootstrap_distribution) for r in runs]), bounds, alpha)
        any_rejected += any(s.rejected)
    assert any_rejected / studies <= alpha + 3 * math.sqrt(alpha * (1 - alpha) / studies)


@pytest.mark.parametrize("call, message", [
    (lambda: wmaudit.romano_wolf_stepdown(np.zeros(5), [0.0]), "replicates: must be (comparisons, reps)"),
    (lambda: wmaudit.romano_wolf_stepdown(np.zeros((2, 5)), [0.0]), "bounds: needs one bound per comparison (2), got 1"),
    (lambda: wmaudit.romano_wolf_stepdown(np.zeros((1, 5)), [math.nan]), "bounds: is NaN at index 0"),
    (lambda: wmaudit.romano_wolf_stepdown(np.zeros((1, 5)), [0.0], 1.5), "alpha: must be in (0, 1)"),
    (lambda: wmaudit.romano_wolf_stepdown(np.array([[0.0, math.inf]]), [0.0]), "replicates: contains a non-finite"),
])
def test_bad_input_is_one_line_naming_the_argument(call, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError) as err:
        call()
    assert message in str(err.value) and "\n" not in str(err.value)


# --- through a protocol ----------------------------------------------------------------------------


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wmaudit.cli", *map(str, args)], capture_output=True, text=True, timeout=600)


def _study(root: Path, correction: str) -> Path:
    protocol = write_study(root)
    text = protocol.read_text()
    assert 'correction = "bonferroni"' in text
    assert "crossed_sensitivity = false" in text  # on, so the release holds a crossed family too
    protocol.write_text(text.replace('correction = "bonferroni"', f'correction = "{correction}"')
                        .replace("crossed_sensitivity = false", "crossed_sensitivity = true"))
    return protocol


def test_two_upper_bounds_for_one_comparison_are_refused_under_the_stepdown(tmp_path: Path) -> None:
    protocol = _study(tmp_path, "romano-wolf")
    text = protocol.read_text() + ('\n[[gates]]\nname = "within-a-cent"\nkind = "upper_below"\n'
                                   'comparisons = ["difficulty-vs-fixed-full"]\nbound = 0.01\n')
    with pytest.raises(ProtocolError, match="held below 0 and 0.01 by upper_below gates"):
        parse_any(text.encode(), protocol)
    parse_any(text.replace('correction = "romano-wolf"', 'correction = "bonferroni"').encode(), protocol)  # Bonferroni has no such rule


@pytest.fixture(scope="module")
def audits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for correction in ("bonferroni", "romano-wolf"):
        root = tmp_path_factory.mktemp(correction)
        done = _cli("run", _study(root, correction), "--out", root / "run")
        assert done.returncode in (0, 1), done.stderr
        out[correction] = root / "run"
    return out


def _comparisons(run: Path) -> dict[str, dict]:  # type: ignore[type-arg]
    return {c["name"]: c for c in json.loads((run / "infer" / "results.json").read_text())["comparisons"]}


def test_the_stepdown_audit_bounds_no_higher_than_bonferroni_and_verifies(audits: dict[str, Path]) -> None:
    bonferroni, stepdown = _comparisons(audits["bonferroni"]), _comparisons(audits["romano-wolf"])
    primary = [name for name, c in bonferroni.items() if c["primary"]]
    for name in primary:
        b, s = bonferroni[name], stepdown[name]
        assert s["correction"] == "romano-wolf" and "correction" not in b
        assert (s["point"], s["low"], s["high"]) == (b["point"], b["low"], b["high"])
        assert s["upper"] <= b["upper"] and s["upper_quantile"] <= b["upper_quantile"]
        assert s["stepdown"]["bonferroni_upper_quantile"] == b["upper_quantile"]
        assert s["stepdown"]["rejected"] == (s["upper"] < s["stepdown"]["hypothesis_bound"])
        assert s["crossed"]["upper"] <= b["crossed"]["upper"] and s["stepdown"]["crossed"]["level"] <= b["upper_quantile"]
    for name, c in stepdown.items():
        if not c["primary"]:
            assert c == bonferroni[name]  # a secondary comparison is unchanged
    for engine in ("core", "reference"):
        report = verify(audits["romano-wolf"] / "release" / "manifest.json", engine=engine)
        assert report.checks and all(c.ok for c in report.checks), [c for c in report.checks if not c.ok][:3]
    report = (audits["romano-wolf"] / "report" / "report.md").read_text()
    assert "Romano–Wolf stepdown over the family of 3" in report


def test_a_release_that_claims_bonferroni_for_a_stepdown_protocol_fails_verify(audits: dict[str, Path],
                                                                               tmp_path: Path) -> None:
    import shutil

    release = tmp_path / "release"
    shutil.copytree(audits["romano-wolf"] / "release", release)
    manifest = json.loads((release / "manifest.json").read_text())
    for c in manifest["comparisons"]:
        c.pop("correction", None)
        c.pop("hypothesis_bound", None)
    (release / "manifest.json").write_text(json.dumps(manifest, indent=2))
    failed = [c.name for c in verify(release / "manifest.json").checks if not c.ok]
    assert any("is the declared one" in name and "correction" in name for name in failed), failed


def test_a_release_whose_stepdown_family_mixes_seeds_fails_verify(audits: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    release = tmp_path / "release"
    shutil.copytree(audits["romano-wolf"] / "release", release)
    manifest = json.loads((release / "manifest.json").read_text())
    member = next(c for c in manifest["comparisons"] if c.get("correction") == "romano-wolf")
    member["seed"] += 1
    (release / "manifest.json").write_text(json.dumps(manifest, indent=2))
    failed = [c for c in verify(release / "manifest.json").checks if not c.ok]
    assert any("mixes seeds" in c.recomputed for c in failed), [c.name for c in failed]

