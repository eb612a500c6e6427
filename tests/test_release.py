"""Releases: write, verify from the arrays alone, catch tampering, refuse hostile manifests."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import wmaudit
from wmaudit.release import ComparisonSpec, GateSpec, ManifestError, PricedPolicy, write_release

R, T = 3, 4
SEEDS = [11, 22, 33]


def make_release(root: Path, banks=(("pusht", 40),), scheme="state-clustered") -> Path:
    rng = np.random.default_rng(11)
    n = sum(R * s * T for _, s in banks)
    medium = rng.gamma(2.0, 0.05, n)
    full = medium * rng.uniform(0.6, 1.1, n) + 0.002
    score = (medium - full + rng.normal(0, 0.01, n)).astype(np.float32)
    paths = {"default_ms": "no.latency", "escalated_ms": "no.latency"}
    return write_release(
        root / "release",
        banks=list(banks), checkpoints=SEEDS, tasks=T, price=0.0,
        columns={"regret_medium": medium, "regret_full": full, "no.latency": np.zeros(n), "router.score": score},
        policies=[
            PricedPolicy("fixed-medium", "medium", **paths),
            PricedPolicy("fixed-full", "full", **paths),
            PricedPolicy("router", "threshold", score="router.score", threshold=[wmaudit.serialize_threshold(0.0)] * R,
                         **paths),
        ],
        comparisons=[
            ComparisonSpec("router-vs-full", "router", "fixed-full", scheme, seed=7, reps=800, family_size=2),
            ComparisonSpec("router-vs-medium", "router", "fixed-medium", "crossed-seed-state", seed=8, reps=300),
        ],
        gates=[GateSpec("upper", "router-vs-full", "upper_below"), GateSpec("every-checkpoint", "router-vs-full", "every_checkpoint_point_below")],
        study={"protocol": "synthetic-test"},
    )


def cli(*args):
    return subprocess.run([sys.executable, "-m", "wmaudit.cli", *map(str, args)], capture_output=True, text=True)


def edit_manifest(path: Path, change) -> None:
    manifest = json.loads(path.read_text())
    change(manifest)
    path.write_text(json.dumps(manifest))


def test_round_trip_verifies(tmp_path):
    manifest = make_release(tmp_path)
    report = wmaudit.verify(manifest)
    assert report.ok and len(report.checks) > 15
    assert wmaudit.verify(manifest.parent).ok
    run = cli("verify", manifest)
    assert run.returncode == 0, run.stdout
    assert run.stdout.splitlines()[-1].endswith(" passed, 0 failed")
    assert json.loads(cli("verify", manifest, "--json").stdout)["ok"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["release"]


def test_stratified_release_with_several_banks(tmp_path):
    manifest = make_release(tmp_path, banks=(("b0", 30), ("b1", 25), ("b2", 20)), scheme="bank-stratified")
    assert wmaudit.verify(manifest).ok


def failing(manifest: Path) -> list[str]:
    run = cli("verify", manifest)
    assert run.returncode == 1, run.stdout + run.stderr
    return [line for line in run.stdout.splitlines() if line.startswith("FAIL")]


def test_changed_threshold_string_is_caught(tmp_path):
    manifest = make_release(tmp_path)
    edit_manifest(manifest, lambda m: m["policies"][2].update(threshold=["0.001"] * R))
    lines = failing(manifest)
    assert any("policy router mask sha256" in line for line in lines)
    assert any("policy router cost" in line for line in lines)


def test_changed_recorded_statistic_and_verdict_are_caught(tmp_path):
    manifest = make_release(tmp_path)

    def change(m):
        m["comparisons"][0]["recorded"]["upper"] = np.nextafter(m["comparisons"][0]["recorded"]["upper"], 1.0)
        m["gates"][0]["verdict"] = "fail" if m["gates"][0]["verdict"] == "pass" else "pass"

    edit_manifest(manifest, change)
    lines = failing(manifest)
    assert any("comparison router-vs-full upper" in line for line in lines)
    assert any(line.startswith("FAIL  gate upper") for line in lines)


def test_flipped_array_byte_is_caught(tmp_path):
    manifest = make_release(tmp_path)
    rows = manifest.parent / "arrays" / "rows.parquet"
    data = bytearray(rows.read_bytes())
    data[len(data) // 2] ^= 0x01
    rows.write_bytes(bytes(data))
    run = cli("verify", manifest)
    assert run.returncode in (1, 2)
    if run.returncode == 1:
        assert "FAIL  file arrays/rows.parquet sha256" in run.stdout


def test_rewritten_costs_with_fresh_hash_are_caught(tmp_path):
    """An edit that also updates the file hash still changes the recomputed statistics."""
    manifest = make_release(tmp_path)
    rows_path = manifest.parent / "arrays" / "rows.parquet"
    rows = pl.read_parquet(rows_path)
    rows = rows.with_columns((pl.col("regret_full") * 1.0001).alias("regret_full"))
    rows.write_parquet(rows_path)
    from wmaudit._files import sha256_file

    edit_manifest(manifest, lambda m: m["files"][0].update(bytes=rows_path.stat().st_size, sha256=sha256_file(rows_path)))
    lines = failing(manifest)
    assert any("policy router cost" in line for line in lines)
    assert any("comparison router-vs-full point" in line for line in lines)


def test_writer_refuses_existing_directory_and_leaves_no_staging(tmp_path):
    make_release(tmp_path)
    with pytest.raises(FileExistsError):
        make_release(tmp_path)
    with pytest.raises(ValueError, match=r"columns\['x'\]: needs one value per row"):
        write_release(tmp_path / "other", banks=[("b", 2)], checkpoints=[1], tasks=1, columns={"x": [1.0]}, policies=[],
                      comparisons=[], price=0.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["release"]


def hostile_cases(release: Path):
    """(name, how to damage the release) pairs; every one must be refused with exit 2."""
    outside = release.parent / "outside.parquet"

    def manifest_edit(change):
        return lambda m: edit_manifest(m, change)

    def write_text(text):
        return lambda m: m.write_text(text)

    def symlink_escape(m):
        outside.write_bytes((release / "arrays" / "rows.parquet").read_bytes())
        (release / "arrays" / "link.parquet").symlink_to(outside)
        edit_manifest(m, lambda d: (d["files"][0].update(path="arrays/link.parquet"), d.update(rows="arrays/link.parquet")))

    return [
        ("not json", write_text("{not json")),
        ("json array", write_text("[1, 2, 3]")),
        ("nan constant", write_text('{"format": NaN}')),
        ("deeply nested", write_text("[" * 100_000 + "]" * 100_000)),
        ("not utf-8", lambda m: m.write_bytes(b"\xff\xfe{}")),
        ("too large", lambda m: m.write_bytes(b" " * (16 * 2**20 + 1))),
        ("wrong format", manifest_edit(lambda d: d.update(format="wmaudit-release/999"))),
        ("unknown key", manifest_edit(lambda d: d.update(extra=1))),
        ("missing key", manifest_edit(lambda d: d.pop("comparisons"))),
        ("absolute path", manifest_edit(lambda d: d["files"][0].update(path="/etc/passwd"))),
        ("parent path", manifest_edit(lambda d: d["files"][0].update(path="../outside.parquet"))),
        ("dot path", manifest_edit(lambda d: d["files"][0].update(path="./arrays/rows.parquet"))),
        ("backslash path", manifest_edit(lambda d: d["files"][0].update(path="arrays\\rows.parquet"))),
        ("symlink escape", symlink_escape),
        ("rows not listed", manifest_edit(lambda d: d.update(rows="arrays/other.parquet"))),
        ("missing file", lambda m: (release / "arrays" / "rows.parquet").unlink()),
        ("directory as file", lambda m: ((release / "arrays" / "rows.parquet").unlink(), (release / "arrays" / "rows.parquet").mkdir())),
        ("unreadable parquet", lambda m: ((release / "arrays" / "rows.parquet").write_bytes(b"PAR1garbage"),
                                          edit_manifest(m, lambda d: d["files"][0].update(
                                              bytes=11, sha256=hashlib.sha256(b"PAR1garbage").hexdigest())))),
        ("bytes not int", manifest_edit(lambda d: d["files"][0].update(bytes="19")),),
        ("bytes too large", manifest_edit(lambda d: d["files"][0].update(bytes=2**62))),
        ("bad sha", manifest_edit(lambda d: d["files"][0].update(sha256="abc"))),
        ("duplicate file", manifest_edit(lambda d: d["files"].append(dict(d["files"][0])))),
        ("too many files", manifest_edit(lambda d: d.update(files=[dict(d["files"][0], path=f"f{k}") for k in range(100)]))),
        ("unknown scheme", manifest_edit(lambda d: d["comparisons"][0].update(scheme="bayesian"))),
        ("negative seed", manifest_edit(lambda d: d["comparisons"][0].update(seed=-1))),
        ("bool reps", manifest_edit(lambda d: d["comparisons"][0].update(reps=True))),
        ("huge reps", manifest_edit(lambda d: d["comparisons"][0].update(reps=10**12))),
        ("work budget", manifest_edit(lambda d: (d["comparisons"][0].update(reps=10**7), d["design"]["banks"][0].update(states=10**4)))),
        ("long threshold", manifest_edit(lambda d: d["policies"][2].update(threshold=["0" * 100] * 3))),
        ("one threshold string", manifest_edit(lambda d: d["policies"][2].update(threshold="0.0"))),
        ("threshold list too long", manifest_edit(lambda d: d["policies"][2].update(threshold=["0.0"] * (d["design"]["checkpoints"] + 1)))),
        ("threshold list of numbers", manifest_edit(lambda d: d["policies"][2].update(threshold=[0.0] * d["design"]["checkpoints"]))),
        ("empty threshold list", manifest_edit(lambda d: d["policies"][2].update(threshold=[]))),
        ("infinite bound", lambda m: m.write_text(m.read_text().replace('"bound": 0.0', '"bound": 1e999', 1))),
        ("unknown policy", manifest_edit(lambda d: d["comparisons"][0].update(candidate="nobody"))),
        ("half a router", manifest_edit(lambda d: d["policies"][2].pop("threshold"))),
        ("key column as cost", manifest_edit(lambda d: d["policies"][0].update(cost="state"))),
        ("odd name", manifest_edit(lambda d: d["policies"][0].update(name="../../x"))),
        ("unknown gate kind", manifest_edit(lambda d: d["gates"][0].update(kind="vibes"))),
        ("bad verdict", manifest_edit(lambda d: d["gates"][0].update(verdict="maybe"))),
        ("no banks", manifest_edit(lambda d: d["design"].update(banks=[]))),
        ("study not strings", manifest_edit(lambda d: d.update(study={"a": [1]}))),
        ("no manifest", lambda m: m.unlink()),
    ]


@pytest.mark.parametrize("case", [name for name, _ in hostile_cases(Path("x"))])
def test_hostile_or_malformed_input_exits_2_with_one_line(tmp_path, case):
    manifest = make_release(tmp_path)
    damage = dict(hostile_cases(manifest.parent))[case]
    damage(manifest)
    run = cli("verify", manifest)
    assert run.returncode == 2, (case, run.stdout, run.stderr)
    assert run.stdout == "" and run.stderr.count("\n") == 1 and run.stderr.startswith("wmaudit: error: ")
    assert "Traceback" not in run.stderr
    with pytest.raises(ManifestError):
        wmaudit.verify(manifest)


def test_a_design_the_rows_do_not_have_is_unusable_input(tmp_path):
    manifest = make_release(tmp_path)
    edit_manifest(manifest, lambda d: d["design"]["banks"][0].update(states=39))
    run = cli("verify", manifest)
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert "arrays/rows.parquet: has 480 rows, design (banks, checkpoints, tasks) needs 468" in run.stderr




def test_random_manifest_mutations_never_raise_anything_but_manifest_error(tmp_path):
    """Fuzz: replace any field of a valid manifest with arbitrary JSON; verify either runs or
    raises ManifestError (exit 2) — never another exception."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    manifest = make_release(tmp_path)
    original = json.loads(manifest.read_text())

    def paths(node, prefix=()):
        yield prefix
        if isinstance(node, dict):
            for k, v in node.items():
                yield from paths(v, (*prefix, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                yield from paths(v, (*prefix, i))

    all_paths = [p for p in paths(original) if p]
    leaves = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=False, allow_infinity=False),
                       st.text(max_size=20), st.sampled_from(["../x", "/etc/passwd", "arrays/rows.parquet", "0" * 64]))
    values = st.recursive(leaves, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=8)

    @settings(max_examples=150, deadline=None, derandomize=True)
    @given(where=st.sampled_from(all_paths), value=values)
    def mutate(where, value):
        doc = json.loads(json.dumps(original))
        node = doc
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = value
        manifest.write_text(json.dumps(doc))
        try:
            wmaudit.verify(manifest)
        except ManifestError:
            pass

    mutate()


def test_per_checkpoint_thresholds_replay_on_their_own_rows(tmp_path):
    rng = np.random.default_rng(5)
    n = R * 30 * T
    medium, full = rng.gamma(2.0, 0.05, n), rng.gamma(2.0, 0.05, n)
    score = rng.normal(0, 1, n).astype(np.float32)
    thresholds = [wmaudit.serialize_threshold(np.float32(v)) for v in np.linspace(-0.5, 0.5, R)]
    paths = {"default_ms": "no.latency", "escalated_ms": "no.latency"}
    manifest = write_release(
        tmp_path / "release", banks=[("pusht", 30)], checkpoints=SEEDS, tasks=T, price=0.0,
        columns={"regret_medium": medium, "regret_full": full, "no.latency": np.zeros(n), "router.score": score},
        policies=[PricedPolicy("fixed-full", "full", **paths),
                  PricedPolicy("router", "threshold", score="router.score", threshold=thresholds, **paths)],
        comparisons=[ComparisonSpec("router-vs-full", "router", "fixed-full", "state-clustered", seed=1, reps=100)],
    )
    recorded = json.loads(manifest.read_text())["policies"][1]
    checkpoint = np.repeat(np.arange(R), 30 * T)
    mask = np.concatenate([wmaudit.replay_thresholds(score[checkpoint == r], thresholds[r]) for r in range(R)])
    assert recorded["threshold"] == thresholds and recorded["mask_sha256"] == wmaudit.mask_digest(mask)
    assert wmaudit.verify(manifest).ok
    edit_manifest(manifest, lambda d: d["policies"][1]["threshold"].__setitem__(0, "0.75"))
    report = wmaudit.verify(manifest)
    assert not report.ok and any("mask sha256" in c.name and not c.ok for c in report.checks)
