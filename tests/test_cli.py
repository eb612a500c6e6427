"""The command line: the demo's self-checks, re-auditing arrays, and clear one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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
    assert report["clustered"]["rng_algorithm"] == "numpy-pcg64" and report["synthetic"] is True
    assert sorted(p.name for p in out.parent.iterdir()) == ["demo.json"]


def test_demo_keeps_a_verifiable_release(tmp_path, capsys):
    release = tmp_path / "release"
    assert main(["selfcheck", "--states", "40", "--reps", "200", "--draws", "20", "--release", str(release)]) == 0
    assert "verified: 34 checks passed, 0 failed" in capsys.readouterr().out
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


# --- writes that fail name the file ---------------------------------------------------------------

#: Runs the CLI with files limited to a few bytes (SIGXFSZ ignored, so a write past the limit fails
#: with EFBIG instead of killing the process).
SMALL_FILES = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (64, 64))
from wmaudit.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_write_past_the_file_size_limit_names_the_file_and_leaves_nothing(tmp_path):
    effects = tmp_path / "effects.npy"
    np.save(effects, np.random.default_rng(1).normal(size=(3, 30, 4)))
    out = tmp_path / "results" / "result.json"
    run = subprocess.run([sys.executable, "-c", SMALL_FILES, "bootstrap", str(effects), "--seed", "1", "--reps", "50",
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr == f"wmaudit: error: {out}: cannot write (File too large)\n"
    assert not out.exists() and _leftovers(out.parent) == []


def test_a_permission_error_without_a_filename_still_names_the_file(tmp_path, monkeypatch, capsys):
    import wmaudit._files

    def refuse(*args, **kwargs):
        raise PermissionError("Permission denied")  # as some file systems and wrappers raise it: no errno, no name

    effects = tmp_path / "effects.npy"
    np.save(effects, np.arange(12.0))
    out = tmp_path / "result.json"
    monkeypatch.setattr(wmaudit._files.os, "replace", refuse)
    assert main(["bootstrap", str(effects), "--seed", "1", "--reps", "50", "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"wmaudit: error: {out}: cannot write (Permission denied)\n"
    assert not out.exists() and _leftovers(tmp_path) == []


def test_a_failed_write_inside_a_staged_directory_names_its_final_path(tmp_path):
    """What the body of a stage writes lies under the staging name; the error names it as it would
    have stood (DIR/infer/results.json, not DIR/.infer.x1y2.staging/results.json)."""
    code = SMALL_FILES.replace("from wmaudit.cli import main\nsys.exit(main(sys.argv[1:]))", """
from pathlib import Path
from wmaudit._files import WriteFailed, staged_directory, write_text_atomically
target = Path(sys.argv[1])
try:
    with staged_directory(target) as staging:
        write_text_atomically(staging / "results.json", "{}" * 100)
except WriteFailed as err:
    print(err, err.errno == 27, isinstance(err, OSError))
""")
    target = tmp_path / "run" / "infer"
    run = subprocess.run([sys.executable, "-c", code, str(target)], capture_output=True, text=True, timeout=120)
    assert run.stdout == f"{target / 'results.json'}: cannot write (File too large) True True\n", run.stderr
    assert not target.exists() and _leftovers(target.parent) == []


def test_an_error_about_another_file_passes_through_unchanged(tmp_path):
    from wmaudit._files import write_atomically

    def copy_missing(staging: Path) -> None:
        staging.write_bytes((tmp_path / "missing.bin").read_bytes())

    with pytest.raises(FileNotFoundError) as info:
        write_atomically(tmp_path / "copy.bin", copy_missing)
    assert info.value.filename == str(tmp_path / "missing.bin")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --- array files are read within bounds ------------------------------------------------------------


def _npy_header(shape, descr="<f8") -> bytes:
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def _bootstrap_cli(path: Path, tmp_path: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    out = tmp_path / "result.json"
    run = subprocess.run([sys.executable, "-m", "wmaudit.cli", "bootstrap", str(path), "--seed", "1", "--out", str(out)],
                         capture_output=True, text=True, timeout=timeout)
    assert not out.exists()
    return run


@pytest.fixture(scope="module")
def zip_bomb(tmp_path_factory) -> Path:
    """An .npz whose one member inflates to 2 GiB of float64 zeros (deflated to a few MB)."""
    import zipfile

    path = tmp_path_factory.mktemp("bomb") / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        with archive.open("arr_0.npy", "w", force_zip64=True) as member:
            member.write(_npy_header((2**28,)))
            zeros = bytes(1 << 22)
            for _ in range(2**31 // len(zeros)):
                member.write(zeros)
    assert path.stat().st_size < 20 << 20
    return path


def test_a_zip_bomb_is_refused_from_its_header_within_seconds(zip_bomb, tmp_path, capsys):
    import time

    started = time.perf_counter()
    assert main(["bootstrap", str(zip_bomb), "--seed", "1", "--out", str(tmp_path / "result.json")]) == 2
    assert time.perf_counter() - started < 3
    err = capsys.readouterr().err
    assert err == (f"wmaudit: error: {zip_bomb}: arr_0.npy: shape (268435456,) brings the archive to 268435456 "
                   "elements, more than the limit of 67108864\n")
    run = _bootstrap_cli(zip_bomb, tmp_path, timeout=60)
    assert run.returncode == 2 and run.stderr == err


def test_a_npy_header_that_lies_about_its_shape_is_exit_2(tmp_path):
    short = tmp_path / "short.npy"
    short.write_bytes(_npy_header((1000,)) + np.zeros(10).tobytes())
    run = _bootstrap_cli(short, tmp_path)
    assert run.returncode == 2
    assert run.stderr == (f"wmaudit: error: {short}: the header declares shape (1000,) of float64 (8000 bytes of data) "
                          "but the file holds 80 bytes after it\n")
    huge = tmp_path / "huge.npy"  # np.load would try to allocate 7 TiB: exit 3 (MemoryError) before
    huge.write_bytes(_npy_header((10**12,)) + np.zeros(10).tobytes())
    run = _bootstrap_cli(huge, tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "holds 1000000000000 elements" in run.stderr
    assert str(huge) in run.stderr


def test_a_pickle_is_never_loaded(tmp_path):
    pickled = tmp_path / "objects.npy"
    np.save(pickled, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    archive = tmp_path / "objects.npz"
    np.savez(archive, np.zeros(3), np.array([None], dtype=object))
    for path, where in ((pickled, f"{pickled}"), (archive, f"{archive}: arr_1.npy")):
        run = _bootstrap_cli(path, tmp_path)
        assert run.returncode == 2
        assert run.stderr.startswith(f"wmaudit: error: {where}: holds Python objects (dtype object, stored as a pickle)")
        assert run.stderr.count("\n") == 1


def test_an_archive_member_is_read_no_further_than_its_declared_size(tmp_path):
    """A member whose zip records declare the header's size while its stream holds far more: the
    read stops at the declared size, and the checksum (of the whole stream) refuses it."""
    import struct
    import zipfile

    path = tmp_path / "lying.npz"
    honest = _npy_header((4,)) + np.arange(4.0).tobytes()
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("arr_0.npy", honest + bytes(50 << 20))
    data = bytearray(path.read_bytes())
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):  # uncompressed size fields
        at = data.index(signature)
        data[at + offset:at + offset + 4] = struct.pack("<I", len(honest))
    path.write_bytes(bytes(data))
    run = _bootstrap_cli(path, tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert run.stderr.startswith(f"wmaudit: error: {path}: not a readable .npz archive (Bad CRC-32")


def test_honest_array_files_read_as_np_load_reads_them(tmp_path, capsys):
    from wmaudit.arrays_file import load_arrays

    rng = np.random.default_rng(7)
    arrays = [rng.standard_normal((3, 20, 4)), np.asfortranarray(rng.standard_normal((2, 5, 3))).astype(">f4"),
              np.arange(12, dtype=np.int16).reshape(3, 4), np.array(2.5), np.zeros((0, 3)), np.array([True, False])]
    for save in (np.savez, np.savez_compressed):
        path = tmp_path / f"{save.__name__}.npz"
        save(path, *arrays * 4)  # arr_0 .. arr_23: stored order, not name order
        with np.load(path) as loaded:
            want = [loaded[name] for name in loaded.files]
        for got, expected in zip(load_arrays(path), want, strict=True):
            assert got.dtype == expected.dtype and got.shape == expected.shape and np.array_equal(got, expected)
            assert got.flags.f_contiguous == expected.flags.f_contiguous
    for i, array in enumerate(arrays):
        np.save(tmp_path / f"a{i}.npy", array)
        (got,) = load_arrays(tmp_path / f"a{i}.npy")
        assert got.dtype == array.dtype and got.shape == array.shape and np.array_equal(got, array)
    banks = [rng.standard_normal((3, 40, 5)) for _ in range(3)]
    np.savez(tmp_path / "banks.npz", *banks)
    assert main(["bootstrap", str(tmp_path / "banks.npz"), "--scheme", "stratified", "--seed", "9", "--reps", "300"]) == 0
    printed = json.loads(capsys.readouterr().out)
    want_result = wmaudit.bootstrap_stratified(banks, reps=300, seed=9)
    assert (printed["point"], printed["low"], printed["high"], printed["upper"]) == (
        want_result.point, want_result.low, want_result.high, want_result.upper)


def test_a_small_element_limit_is_kept_across_members(tmp_path):
    from wmaudit.arrays_file import ArrayFileError, load_arrays

    path = tmp_path / "two.npz"
    np.savez(path, first=np.zeros(6), second=np.zeros(6))
    assert [a.size for a in load_arrays(path, max_elements=12)] == [6, 6]
    with pytest.raises(ArrayFileError, match=rf"^{path}: second.npy: shape \(6,\) brings the archive to 12 elements, "
                                             "more than the limit of 11$"):
        load_arrays(path, max_elements=11)
