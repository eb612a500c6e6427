"""Releases whose policies are priced from their own columns (``wmaudit-release/3``): every
reported number recomputed, by two independent engines, within a release-wide budget; schema,
SHA256SUMS, and a release written by hand with pyarrow."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import wmaudit
from wmaudit.release import (
    ComparisonSpec,
    GateSpec,
    ManifestError,
    MatchedCountSpec,
    PricedPolicy,
    SensitivitySpec,
    write_release,
)

R, T, BANKS = 3, 6, (("b0", 30), ("b1", 24))
PROFILES = ["balanced", "balanced", "position", "position", "orientation", "orientation"]
PRICES = (0.0, 0.002, 0.01)


def columns(seed: int = 4) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = sum(R * s * T for _, s in BANKS)
    checkpoint = np.concatenate([np.repeat(np.arange(R), s * T) for _, s in BANKS])
    medium = rng.gamma(2.0, 0.05, n)
    full = medium * rng.uniform(0.5, 1.1, n)
    c_m, c_f, r = np.array([0.30, 0.31, 0.29])[checkpoint], np.array([0.60, 0.58, 0.61])[checkpoint], 0.05
    return {"regret_medium": medium, "regret_full": full, "score.router": (medium - full + rng.normal(0, 0.02, n)).astype(np.float32),
            "m.default_ms": c_m, "m.escalated_ms": c_f, "router.default_ms": c_m + r, "router.escalated_ms": c_m + r + c_f}


def make_release(root: Path, name: str = "release") -> Path:
    thresholds = {p: [wmaudit.serialize_threshold(np.float32(0.01 * k + p)) for k in range(R)] for p in PRICES}
    fixed = dict(default_ms="m.default_ms", escalated_ms="m.escalated_ms")
    return write_release(
        root / name, banks=list(BANKS), checkpoints=[92002, 2026, 314159], tasks=T, columns=columns(), price=0.002,
        profiles=PROFILES,
        policies=[PricedPolicy("fixed-medium", "medium", **fixed), PricedPolicy("fixed-full", "full", **fixed),
                  PricedPolicy("router", "threshold", "router.default_ms", "router.escalated_ms", score="score.router",
                               threshold=thresholds[0.002], thresholds_by_price={p: thresholds[p] for p in PRICES if p != 0.002}),
                  PricedPolicy("random", "matched", rate_of="router", **fixed),
                  PricedPolicy("bound", "cheaper", **fixed)],
        comparisons=[ComparisonSpec("router-vs-medium", "router", "fixed-medium", "bank-stratified", seed=7, reps=300,
                                    family_size=2, rows=True, break_even=True),
                     ComparisonSpec("router-vs-random", "router", "random", "bank-stratified", seed=7, reps=300,
                                    family_size=2, rows=True, break_even=True),
                     ComparisonSpec("router-vs-bound", "router", "bound", "bank-stratified", seed=7, reps=300, rows=True),
                     ComparisonSpec("router-vs-medium.crossed", "router", "fixed-medium", "crossed-seed-state", seed=7, reps=300)],
        gates=[GateSpec("upper.router-vs-medium", "router-vs-medium", "upper_below"),
               GateSpec("banks.router-vs-medium", "router-vs-medium", "every_bank_point_below"),
               GateSpec("bank-intervals.router-vs-random", "router-vs-random", "no_bank_interval_above"),
               GateSpec("profiles.router-vs-medium", "router-vs-medium", "no_profile_interval_above")],
        sensitivity=[SensitivitySpec(p, mode) for mode in ("frozen", "reselected") for p in PRICES],
        matched_count=MatchedCountSpec("router", "random", draws=200, seed=9),
    )


def cli(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wmaudit.cli", *map(str, args)], capture_output=True, text=True)


def rewrite(manifest: Path, change) -> None:  # type: ignore[no-untyped-def]
    data = json.loads(manifest.read_text())
    change(data)
    manifest.write_text(json.dumps(data))


def rehash_rows(manifest: Path, change) -> None:  # type: ignore[no-untyped-def]
    """Change the rows table and record its new size and hash (what a forger would do)."""
    path = manifest.parent / "arrays" / "rows.parquet"
    change(pl.read_parquet(path)).write_parquet(path)
    rewrite(manifest, lambda d: d["files"][0].update(bytes=path.stat().st_size, sha256=hashlib.sha256(path.read_bytes()).hexdigest()))


@pytest.fixture(scope="module")
def release(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_release(tmp_path_factory.mktemp("v2"))


def test_every_recorded_number_is_recomputed(release: Path) -> None:
    report = wmaudit.verify(release)
    assert report.ok, [c.line() for c in report.checks if not c.ok]
    names = [c.name for c in report.checks]
    for policy in ("fixed-medium", "fixed-full", "router", "random", "bound"):
        assert f"policy {policy} cost = regret + λ·latency" in names
    assert any("break-even price" in n for n in names) and any("per_profile orientation low" in n for n in names)
    assert sum(n.startswith("sensitivity λ=") for n in names) > 20
    assert "matched count p_bench" in names
    assert any(n.startswith("gate profiles.router-vs-medium") for n in names)
    manifest = json.loads(release.read_text())
    assert manifest["format"] == "wmaudit-release/3"
    assert [s["thresholds"] for s in manifest["sensitivity"]] == ["frozen"] * 3 + ["reselected"] * 3


def test_both_engines_agree_bit_for_bit(release: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    core = wmaudit.verify(release)
    # The reference engine never calls the compiled core: make every core entry point fail.
    from wmaudit import _core

    for name in ("bootstrap_clustered", "bootstrap_banks", "replay_thresholds", "mask_digest", "matched_count_benchmark",
                 "break_even", "quantiles"):
        monkeypatch.setattr(_core, name, lambda *a, **k: (_ for _ in ()).throw(AssertionError("core called")))
    reference = wmaudit.verify(release, engine="reference")
    assert reference.ok and reference.engine == "reference"
    assert [(c.name, c.recomputed) for c in core.checks] == [(c.name, c.recomputed) for c in reference.checks]


def test_a_fixed_policys_cost_check_can_fail(release: Path, tmp_path: Path) -> None:
    copy = tmp_path / "r"
    shutil.copytree(release.parent, copy)
    rehash_rows(copy / "manifest.json", lambda rows: rows.with_columns(pl.col("fixed-medium.cost") * 0.99))
    failed = [c.name for c in wmaudit.verify(copy).checks if not c.ok]
    assert "policy fixed-medium cost" in failed and "policy fixed-medium cost = regret + λ·latency" in failed
    assert "SHA256SUMS arrays/rows.parquet" in failed  # the sums file was not forged along


def test_sha256sums_checks_without_wmaudit(release: Path) -> None:
    if shutil.which("sha256sum") is None:
        pytest.skip("no sha256sum on this machine")
    run = subprocess.run(["sha256sum", "-c", "SHA256SUMS"], cwd=release.parent, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "manifest.json: OK" in run.stdout and "arrays/rows.parquet: OK" in run.stdout


def test_the_json_schema_accepts_what_the_writer_writes(release: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((Path(wmaudit.__file__).parent / "release" / "schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(json.loads(release.read_text()), schema)


@pytest.mark.parametrize("case,change", [
    ("wrong format", lambda d: d.update(format="wmaudit-release/9")),
    ("unknown key", lambda d: d.update(extra=1)),
    ("bool reps", lambda d: d["comparisons"][0].update(reps=True)),
    ("bad rule", lambda d: d["policies"][0].update(rule="sometimes")),
    ("threshold on a fixed policy", lambda d: d["policies"][0].update(threshold="0.5")),
    ("matched without rate", lambda d: d["policies"][3].pop("rate_of")),
    ("key column", lambda d: d["policies"][0].update(regret="task")),
    ("bad sensitivity mode", lambda d: d["sensitivity"][0].update(thresholds="sometimes")),
    ("unknown gate kind", lambda d: d["gates"][0].update(kind="vibes")),
    ("extra row field", lambda d: d["comparisons"][0]["rows"]["per_bank"][0].update(extra=1.0)),
])
def test_schema_and_reader_both_refuse(release: Path, tmp_path: Path, case: str, change) -> None:  # type: ignore[no-untyped-def]
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((Path(wmaudit.__file__).parent / "release" / "schema.json").read_text())
    copy = tmp_path / "r"
    shutil.copytree(release.parent, copy)
    rewrite(copy / "manifest.json", change)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(json.loads((copy / "manifest.json").read_text()), schema)
    with pytest.raises(ManifestError):
        wmaudit.verify(copy)


def test_a_claimed_giant_design_is_refused_before_any_work(tmp_path: Path) -> None:
    paths = {"default_ms": "c", "escalated_ms": "c"}
    manifest = write_release(tmp_path / "r", banks=[("b", 2)], checkpoints=[7], tasks=2, price=0.0,
                             columns={"c": np.zeros(4), "regret_medium": np.zeros(4), "regret_full": np.zeros(4)},
                             policies=[PricedPolicy("p", "medium", **paths), PricedPolicy("q", "full", **paths)],
                             comparisons=[ComparisonSpec("p-vs-q", "p", "q", "state-clustered", seed=1, reps=10)])
    rewrite(manifest, lambda d: d["design"].update(checkpoints=1000, tasks=100000, banks=[{"name": "b", "states": 2**31}]))
    started = time.perf_counter()
    run = cli("verify", manifest)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert time.perf_counter() - started < 30
    rewrite(manifest, lambda d: d["design"].update(checkpoints=1, tasks=2, banks=[{"name": "b", "states": 2}]))
    comparison = json.loads(manifest.read_text())["comparisons"][0]
    rewrite(manifest, lambda d: (d.update(comparisons=[dict(comparison, name=f"c{k}", reps=10**7) for k in range(200)]),
                                 d["design"].update(banks=[{"name": "b", "states": 100}])))
    run = cli("verify", manifest)
    assert run.returncode == 2 and "verification budget" in run.stderr


def test_key_columns_of_the_wrong_type_are_unusable(release: Path, tmp_path: Path) -> None:
    copy = tmp_path / "r"
    shutil.copytree(release.parent, copy)
    rehash_rows(copy / "manifest.json", lambda rows: rows.with_columns(pl.col("checkpoint").cast(pl.String)))
    run = cli("verify", copy / "manifest.json")
    assert run.returncode == 2 and "key column 'checkpoint' is String, the format needs Int64" in run.stderr


def test_a_release_written_by_hand_with_pyarrow(tmp_path: Path) -> None:
    """Not wmaudit's writer: the arrays through pyarrow and a manifest typed by hand, recorded
    numbers left at zero. Both engines recompute the same numbers from it (and fail alike)."""
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    root = tmp_path / "by-hand"
    (root / "arrays").mkdir(parents=True)
    data = columns(seed=8)
    states = sum(n for _, n in BANKS)
    keys = {"bank": [b for b, n in BANKS for _ in range(R * n * T)],
            "checkpoint": np.concatenate([np.repeat(np.arange(R), n * T) for _, n in BANKS]).astype(np.int64),
            "state": np.concatenate([np.tile(np.repeat(np.arange(n), T), R) for _, n in BANKS]).astype(np.int64),
            "task": np.tile(np.arange(T), R * states).astype(np.int64)}
    lm, lf, d, e = data["regret_medium"], data["regret_full"], data["m.default_ms"], data["m.escalated_ms"]
    data = {"regret_medium": lm, "regret_full": lf, "m.default_ms": d, "m.escalated_ms": e,  # the columns it names
            "fixed-medium.regret": lm, "fixed-medium.latency": d, "fixed-medium.cost": lm + 0.002 * d,
            "fixed-full.regret": lf, "fixed-full.latency": e, "fixed-full.cost": lf + 0.002 * e}
    table = pa.table({**keys, **{k: pa.array(v) for k, v in data.items()}})
    pq.write_table(table, root / "arrays" / "rows.parquet")
    rows_file = root / "arrays" / "rows.parquet"
    fixed = lambda name, rule: {"name": name, "rule": rule, "regret": f"{name}.regret", "latency": f"{name}.latency",  # noqa: E731
                                "cost": f"{name}.cost", "default_ms": "m.default_ms", "escalated_ms": "m.escalated_ms"}
    zero = {"point": 0.0, "low": 0.0, "high": 0.0}
    manifest = {
        "format": "wmaudit-release/3", "rows": "arrays/rows.parquet", "price": 0.002,
        "files": [{"path": "arrays/rows.parquet", "bytes": rows_file.stat().st_size,
                   "sha256": hashlib.sha256(rows_file.read_bytes()).hexdigest()}],
        "regrets": {"medium": "regret_medium", "full": "regret_full"},
        "design": {"checkpoints": R, "tasks": T, "banks": [{"name": b, "states": n} for b, n in BANKS], "profiles": PROFILES,
                   "checkpoint_seeds": [5, 6, 7]},
        "policies": [fixed("fixed-medium", "medium"), fixed("fixed-full", "full")],
        "comparisons": [{"name": "full-vs-medium", "candidate": "fixed-full", "reference": "fixed-medium", "scheme": "bank-stratified",
                         "seed": 3, "reps": 200, "interval": [0.025, 0.975], "alpha": 0.05, "family_size": 1, "rng": "numpy-pcg64",
                         "recorded": {**zero, "upper": 0.0},
                         "rows": {"per_checkpoint": [{"checkpoint": seed, **zero} for seed in (5, 6, 7)],
                                  "per_bank": [{"bank": b, **zero} for b, _ in BANKS]}}],
        "gates": [{"name": "g", "comparison": "full-vs-medium", "kind": "no_bank_interval_above", "bound": 0.0, "verdict": "pass"}],
        "sensitivity": [{"price": 0.01, "thresholds": "frozen", "costs": {}, "differences": {"full-vs-medium": zero}}],
    }
    (root / "manifest.json").write_text(json.dumps(manifest))
    core, reference = wmaudit.verify(root), wmaudit.verify(root, engine="reference")
    assert [(c.name, c.recomputed) for c in core.checks] == [(c.name, c.recomputed) for c in reference.checks]
    assert all(c.ok for c in core.checks if c.name.startswith("policy "))  # the hand-made columns price correctly
    assert not core.ok  # the zeros typed by hand are not the statistics
