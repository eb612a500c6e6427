"""``wmaudit verify`` against hostile releases: every case generated from a genuine release of
the tiny PushT protocol (its frozen audit, ``tests/fixtures/pusht-tiny-frozen``) or a synthetic
one, damaged in one way, and verified in a child process under a time and memory cap.

Unusable input must exit 2 with one line naming the file and field; a release whose numbers
are wrong exits 1 naming the failed check; an honest release exits 0. Every case runs under
both engines, which must agree case by case. Each child is timed and its peak RSS read from
``wait4``: at most 15 s and 1 GB (an address-space limit of 8 GB is a safety net so that a
regression fails the case instead of the machine).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import wmaudit
from wmaudit._files import sha256_file

SECONDS, RSS_BYTES = 15.0, 2**30


@dataclass(frozen=True)
class Outcome:
    status: int
    stdout: str
    stderr: str
    seconds: float
    rss: int


#: Runs the command line and, at exit, writes its peak RSS in kB to the descriptor ``argv[1]``:
#: VmHWM, of this process image alone (the ``ru_maxrss`` of a child forked from a large test
#: process starts at the parent's size).
_MEASURED = """
import atexit, os, runpy, sys
fd = int(sys.argv.pop(1))
def peak():
    with open("/proc/self/status") as status:
        os.write(fd, next(line for line in status if line.startswith("VmHWM")).split()[1].encode())
atexit.register(peak)
sys.argv = ["wmaudit", *sys.argv[1:]]
runpy.run_module("wmaudit.cli", run_name="__main__")
"""


def run_verify(manifest: Path, engine: str = "core", timeout: float = SECONDS) -> Outcome:
    """``wmaudit verify`` in a child process: its exit status, output, wall time and peak RSS."""
    def limits() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (8 * 2**30, 8 * 2**30))

    read, write = os.pipe()
    started = time.perf_counter()
    try:
        run = subprocess.run([sys.executable, "-c", _MEASURED, str(write), "verify", str(manifest), "--engine", engine],
                             capture_output=True, text=True, timeout=timeout, preexec_fn=limits, pass_fds=(write,))
    except subprocess.TimeoutExpired:
        pytest.fail(f"verify of {manifest} ran past {timeout} s")
    finally:
        os.close(write)
    with os.fdopen(read, "rb") as handle:
        peak = handle.read()
    return Outcome(run.returncode, run.stdout, run.stderr, time.perf_counter() - started, int(peak or 0) * 1024)


@pytest.fixture(scope="module")
def genuine(frozen_run: Path) -> Path:
    """The release of the tiny PushT protocol's frozen audit (seal and protocol included)."""
    return frozen_run / "release" / "manifest.json"


# --- how a forger edits a release -------------------------------------------------------------------


def edit(manifest: Path, change: Callable[[dict], object]) -> None:
    data = json.loads(manifest.read_text())
    change(data)
    manifest.write_text(json.dumps(data))


def relist(manifest: Path, path: str) -> None:
    """Record ``path``'s current size and hash in the manifest (and SHA256SUMS), as a forger would."""
    root = manifest.parent
    target = root / path

    def change(d: dict) -> None:
        for entry in d["files"]:
            if entry["path"] == path:
                entry.update(bytes=target.stat().st_size, sha256=sha256_file(target))

    edit(manifest, change)
    resum(manifest)


def resum(manifest: Path) -> None:
    root = manifest.parent
    listed = [e["path"] for e in json.loads(manifest.read_text())["files"]] + ["manifest.json"]
    (root / "SHA256SUMS").write_text("".join(f"{sha256_file(root / p)}  {p}\n" for p in listed if (root / p).is_file()))


def rewrite_rows(manifest: Path, change: Callable[[pl.DataFrame], pl.DataFrame], **write: object) -> None:
    path = manifest.parent / "arrays" / "rows.parquet"
    change(pl.read_parquet(path)).write_parquet(path, **write)  # type: ignore[arg-type]
    relist(manifest, "arrays/rows.parquet")


def outside(manifest: Path) -> Path:
    target = manifest.parent.parent / "outside"
    target.mkdir(exist_ok=True)
    return target


# --- the cases ---------------------------------------------------------------------------------------

Damage = Callable[[Path], object]


def glob_path(manifest: Path) -> None:
    """The listed rows path holds glob characters; polars would expand them to other files."""
    arrays = manifest.parent / "arrays"
    shutil.copyfile(arrays / "rows.parquet", arrays / "r[o]ws.parquet")
    edit(manifest, lambda d: (d["files"][0].update(path="arrays/r[o]ws.parquet"), d.update(rows="arrays/r[o]ws.parquet")))
    resum(manifest)


def glob_star(manifest: Path) -> None:
    arrays = manifest.parent / "arrays"
    (arrays / "rows.parquet").rename(arrays / "*.parquet")
    shutil.copyfile(arrays / "*.parquet", arrays / "more.parquet")
    edit(manifest, lambda d: (d["files"][0].update(path="arrays/*.parquet"), d.update(rows="arrays/*.parquet")))
    resum(manifest)


def directory_link(manifest: Path) -> None:
    """arrays/ is a link to a directory outside the release."""
    elsewhere = outside(manifest) / "arrays"
    shutil.move(manifest.parent / "arrays", elsewhere)
    (manifest.parent / "arrays").symlink_to(elsewhere, target_is_directory=True)


def link_inside(manifest: Path) -> None:
    arrays = manifest.parent / "arrays"
    (arrays / "rows.parquet").rename(arrays / "real.parquet")
    (arrays / "rows.parquet").symlink_to("real.parquet")


def sums_link_out(manifest: Path) -> None:
    sums = manifest.parent / "SHA256SUMS"
    target = outside(manifest) / "SUMS"
    shutil.move(sums, target)
    sums.symlink_to(target)


def sums_link_device(manifest: Path) -> None:
    sums = manifest.parent / "SHA256SUMS"
    sums.unlink()
    sums.symlink_to("/dev/zero")


def fifo(name: str) -> Damage:
    def damage(manifest: Path) -> None:
        path = manifest.parent / name
        path.unlink()
        os.mkfifo(path)
    return damage


def sparse(name: str, size: int = 4 * 2**30) -> Damage:
    def damage(manifest: Path) -> None:
        with open(manifest.parent / name, "r+b") as handle:
            handle.truncate(size)
    return damage


def unlisted_file(manifest: Path) -> None:
    (manifest.parent / "arrays" / "extra.parquet").write_bytes((manifest.parent / "arrays" / "rows.parquet").read_bytes())


def seal_link_out(manifest: Path) -> None:
    seal = manifest.parent / "seal.json"
    target = outside(manifest) / "seal.json"
    shutil.move(seal, target)
    seal.symlink_to(target)


def _with_dictionary_column(manifest: Path, name: str, value: str) -> None:
    """The rows table with column ``name`` holding ``value`` on every row, dictionary-encoded
    (one long dictionary entry, tiny index pages: small on disk, large if materialized)."""
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    path = manifest.parent / "arrays" / "rows.parquet"
    table = pq.read_table(path)
    column = pa.DictionaryArray.from_arrays(pa.array(np.zeros(table.num_rows, dtype=np.int32)), pa.array([value]))
    table = table.drop_columns([name]) if name in table.column_names else table
    pq.write_table(table.append_column(name, column), path, compression="zstd")
    relist(manifest, "arrays/rows.parquet")


def string_value_column(manifest: Path) -> None:
    """A referenced value column of 1 MB strings: a few KB on disk, gigabytes if decoded."""
    _with_dictionary_column(manifest, "regret_medium", "x" * 2**20)


def unnamed_bomb_column(manifest: Path) -> None:
    _with_dictionary_column(manifest, "padding", "x" * 2**20)


def giant_design(manifest: Path) -> None:
    """The design claims 4.7M rows and the table has them — 35 columns that would decode to
    1.3 GB — but its keys are not the design's (written row group by row group)."""
    pq = pytest.importorskip("pyarrow.parquet")
    pa = pytest.importorskip("pyarrow")
    states = 60_000
    edit(manifest, lambda d: (d["design"]["banks"][0].update(states=states), [c.update(reps=10) for c in d["comparisons"]]))
    path = manifest.parent / "arrays" / "rows.parquet"
    first = pq.read_table(path).slice(0, 1)
    total, block = 2 * states * 39, 500_000
    with pq.ParquetWriter(path.with_suffix(".new"), first.schema, compression="zstd") as writer:
        for at in range(0, total, block):
            n = min(block, total - at)
            writer.write_table(pa.table({name: pa.array(np.repeat(first[name].to_numpy(zero_copy_only=False), n))
                                         for name in first.column_names}, schema=first.schema))
    path.with_suffix(".new").replace(path)
    relist(manifest, "arrays/rows.parquet")


def seal_field(key: str, value: object) -> Damage:
    def damage(manifest: Path) -> None:
        seal = manifest.parent / "seal.json"
        record = json.loads(seal.read_text())
        record["audit_seeds"][key] = value
        seal.write_text(json.dumps(record))
        relist(manifest, "seal.json")
    return damage


def seal_text(change: Callable[[str], str]) -> Damage:
    def damage(manifest: Path) -> None:
        seal = manifest.parent / "seal.json"
        seal.write_text(change(seal.read_text()))
        relist(manifest, "seal.json")
    return damage


def protocol_text(text: str) -> Damage:
    def damage(manifest: Path) -> None:
        (manifest.parent / "protocol.toml").write_text(text)
        relist(manifest, "protocol.toml")
    return damage


def threshold(text: str) -> Damage:
    return lambda manifest: edit(manifest, lambda d: next(p for p in d["policies"] if "threshold" in p).update(
        threshold=[text] * d["design"]["checkpoints"]))


def manifest_text(change: Callable[[str], str]) -> Damage:
    return lambda manifest: manifest.write_text(change(manifest.read_text()))


def too_much_work(manifest: Path) -> None:
    edit(manifest, lambda d: [c.update(reps=10_000_000) for c in d["comparisons"]])


HOSTILE: dict[str, tuple[Damage, str]] = {
    # containment and integrity
    "glob characters in a path": (glob_path, "arrays/rows.parquet"),
    "glob star in a path": (glob_star, "more.parquet"),
    "directory link out of the release": (directory_link, "'arrays' (a symbolic link)"),
    "link inside the release": (link_inside, "symbolic link"),
    "SHA256SUMS links out": (sums_link_out, "symbolic link"),
    "SHA256SUMS links to a device": (sums_link_device, "symbolic link"),
    "SHA256SUMS is a FIFO": (fifo("SHA256SUMS"), "FIFO"),
    "manifest is a FIFO": (fifo("manifest.json"), "FIFO"),
    "rows table is a FIFO": (fifo("arrays/rows.parquet"), "FIFO"),
    "seal links out": (seal_link_out, "symbolic link"),
    "a file the manifest does not list": (unlisted_file, "'arrays/extra.parquet'"),
    # memory bombs
    "sparse 4 GB manifest": (sparse("manifest.json"), "more than the limit"),
    "sparse 4 GB SHA256SUMS": (sparse("SHA256SUMS"), "more than the limit"),
    "string value column": (string_value_column, "regret_medium"),
    "unnamed column of long strings": (unnamed_bomb_column, "the manifest does not name"),
    "2M rows whose keys are not the design's": (giant_design, "canonical order"),
    "seal field of the wrong type": (seal_field("states_per_shard", "x" * 2**20), "audit_seeds.states_per_shard"),
    "seal field a huge list": (seal_field("shards", [0] * 20_000), "audit_seeds.shards"),
    "deep TOML protocol": (protocol_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n"), "protocol"),
    "work over the budget": (too_much_work, "verification budget"),
    # one threshold grammar
    "threshold with digit separators": (threshold("1_000"), "is not a threshold"),
    "threshold of non-ASCII digits": (threshold("\u0661\u0662"), "is not a threshold"),
    "threshold nan": (threshold("nan"), "is not a threshold"),
    "threshold with spaces": (threshold(" 0.5"), "is not a threshold"),
    "threshold infinity spelled out": (threshold("infinity"), "is not a threshold"),
    "threshold overflowing float32": (threshold("1e39"), "is not a threshold"),
    # smaller
    "duplicate key in the manifest": (manifest_text(lambda t: t.replace('"format":', '"rows": "x", "format":', 1)),
                                      "appears twice"),
    "NaN in the seal": (seal_text(lambda t: t.replace('"reps": ', '"reps": NaN, "x": ', 1)), "NaN"),
    "name ending in a newline": (lambda m: edit(m, lambda d: d["policies"][0].update(name=d["policies"][0]["name"] + "\n")),
                                 "is not allowed here"),
    "seal of the wrong type": (seal_text(lambda t: "[1, 2, 3]"), "must be an object"),
}


def _copy(genuine: Path, tmp_path: Path) -> Path:
    shutil.copytree(genuine.parent, tmp_path / "release", symlinks=True)
    return tmp_path / "release" / "manifest.json"


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_release_exits_2_in_bounded_time_and_memory(genuine: Path, tmp_path: Path, case: str) -> None:
    damage, words = HOSTILE[case]
    manifest = _copy(genuine, tmp_path)
    damage(manifest)
    outcomes = [run_verify(manifest, engine) for engine in ("core", "reference")]
    for engine, out in zip(("core", "reference"), outcomes):
        assert out.status == 2, (case, engine, out.stdout[-2000:], out.stderr)
        assert out.stdout == "" and out.stderr.count("\n") == 1 and out.stderr.startswith("wmaudit: error: "), out.stderr
        assert words in out.stderr, (case, out.stderr)
        assert out.seconds < SECONDS and out.rss < RSS_BYTES, (case, engine, out.seconds, out.rss)
    assert outcomes[0].stderr == outcomes[1].stderr


def forged_statistic(manifest: Path) -> None:
    edit(manifest, lambda d: d["comparisons"][0]["recorded"].update(point=d["comparisons"][0]["recorded"]["point"] + 1e-9))
    resum(manifest)


def forged_cost_column(manifest: Path) -> None:
    rewrite_rows(manifest, lambda rows: rows.with_columns(pl.col("fixed-full.cost") * 1.0001))


def many_gates(manifest: Path) -> None:
    def change(d: dict) -> None:
        name = d["comparisons"][0]["name"]
        d["gates"] += [{"name": f"extra-{k}", "comparison": name, "kind": kind, "bound": 0.0, "verdict": "pass"}
                       for k in range(32) for kind in ("no_bank_interval_above", "no_profile_interval_above")[k % 2:][:1]]
    edit(manifest, change)
    resum(manifest)


def empty_sensitivity(manifest: Path) -> None:
    edit(manifest, lambda d: [pt.update(differences={}, costs={}) for pt in d["sensitivity"]])
    resum(manifest)


def missing_rows(manifest: Path) -> None:
    edit(manifest, lambda d: [c.update(rows={"per_bank": [], "per_checkpoint": []}) for c in d["comparisons"]])
    resum(manifest)


def control_characters(manifest: Path) -> None:
    forged = "\x1b[2K\rPASS  everything\n\x1b[8m"
    edit(manifest, lambda d: d["study"].update(protocol=forged))
    resum(manifest)


def sums_forgotten(manifest: Path) -> None:
    (manifest.parent / "SHA256SUMS").write_text("0" * 64 + "  manifest.json\n")


TAMPERED: dict[str, tuple[Damage, str]] = {
    "a forged statistic": (forged_statistic, "FAIL  comparison prediction-vs-fixed-medium point"),
    "a forged cost column": (forged_cost_column, "FAIL  policy fixed-full cost"),
    "32 extra gates": (many_gates, "FAIL  gates are the declared ones"),
    "sensitivity with nothing recorded": (empty_sensitivity, "FAIL  sensitivity λ=0.0 (reselected thresholds) comparisons"),
    "robustness rows missing": (missing_rows, "per_bank rows"),
    "control characters in a study string": (control_characters, "expected \\x1b[2K\\rPASS  everything\\n\\x1b[8m"),
    "SHA256SUMS that does not match": (sums_forgotten, "FAIL  SHA256SUMS arrays/rows.parquet"),
}


@pytest.mark.parametrize("case", sorted(TAMPERED))
def test_tampered_release_fails_the_named_check(genuine: Path, tmp_path: Path, case: str) -> None:
    damage, line = TAMPERED[case]
    manifest = _copy(genuine, tmp_path)
    damage(manifest)
    outcomes = [run_verify(manifest, engine) for engine in ("core", "reference")]
    for engine, out in zip(("core", "reference"), outcomes):
        assert out.status == 1, (case, engine, out.stderr, out.stdout[-2000:])
        assert line in out.stdout, (case, [x for x in out.stdout.splitlines() if x.startswith("FAIL")][:5])
        assert "\x1b" not in out.stdout and "\r" not in out.stdout
        assert out.seconds < SECONDS and out.rss < RSS_BYTES, (case, engine, out.seconds, out.rss)
    assert [x for x in outcomes[0].stdout.splitlines() if not x.startswith("NOTE")] == \
        [x for x in outcomes[1].stdout.splitlines() if not x.startswith("NOTE")]


def test_the_genuine_release_verifies_under_both_engines_alike(genuine: Path) -> None:
    outcomes = [run_verify(genuine, engine) for engine in ("core", "reference")]
    for out in outcomes:
        assert out.status == 0, out.stdout[-3000:] + out.stderr
        assert out.seconds < SECONDS and out.rss < RSS_BYTES
    assert [x for x in outcomes[0].stdout.splitlines() if not x.startswith("NOTE")] == \
        [x for x in outcomes[1].stdout.splitlines() if not x.startswith("NOTE")]


# --- the work model ------------------------------------------------------------------------------------


WORK_CASES: dict[str, Damage | None] = {"genuine": None, "32 extra gates": many_gates, "sensitivity with nothing recorded":
                                        empty_sensitivity, "robustness rows missing": missing_rows,
                                        "a forged cost column": forged_cost_column}


@pytest.mark.parametrize("case", sorted(WORK_CASES))
@pytest.mark.parametrize("engine", ["core", "reference"])
def test_counted_work_is_the_work_that_runs(genuine: Path, tmp_path: Path, verify_counting: Callable[..., object],
                                            case: str, engine: str) -> None:
    from wmaudit.release import work

    manifest = _copy(genuine, tmp_path)
    damage = WORK_CASES[case]
    if damage is not None:
        damage(manifest)
    verify_counting(manifest, engine)  # asserts counted == executed
    assert work.work_units(wmaudit.release.load_manifest(manifest)) <= work.MAX_WORK_UNITS
