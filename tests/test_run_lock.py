"""One run at a time in a run directory: a second ``wmaudit run`` into a directory another process
holds fails at once with one line naming the directory and the holder, and changes nothing; a
lock left by a killed run blocks nobody, and the next run clears what the killed one left."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wmaudit.errors import WmauditError
from wmaudit.pipeline import run as run_module
from wmaudit.pipeline.run import RunDirectoryBusy, run, run_directory_lock

TINY = Path(__file__).parent / "protocols" / "pusht-tiny.toml"

#: Takes the lock through run_directory_lock, runs the given code under it, says so, and waits
#: until its stdin closes (or it is killed).
HOLDER = """
import sys
from pathlib import Path
from wmaudit.pipeline.run import run_directory_lock
out = Path(sys.argv[1])
with run_directory_lock(out):
    exec(sys.argv[2])
    print("locked", flush=True)
    sys.stdin.read()
"""


def _hold(out: Path, code: str = "") -> subprocess.Popen[str]:
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out), code], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    assert holder.stdout is not None and holder.stdout.readline() == "locked\n"
    return holder


def _snapshot(root: Path) -> dict[str, tuple[int, int, bytes | None]]:
    """Every entry below ``root`` (symlinks not followed): mode, mtime and a file's bytes."""
    out = {}
    for path in sorted(root.rglob("*")):
        st = path.lstat()
        data = path.read_bytes() if path.is_file() and not path.is_symlink() else None
        out[path.relative_to(root).as_posix()] = (st.st_mode, st.st_mtime_ns, data)
    return out


def test_a_second_run_into_a_held_directory_fails_at_once_naming_the_holder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    holder = _hold(out, "(out / '.x.123.staging').mkdir(); (out / 'protocol.toml').write_text('mine')")
    try:
        before = _snapshot(out)
        started = time.monotonic()
        second = subprocess.run([sys.executable, "-m", "wmaudit.cli", "run", str(TINY), "--out", str(out)],
                                capture_output=True, text=True, timeout=120)
        elapsed = time.monotonic() - started
        assert second.returncode == 2, second.stderr
        pattern = (rf"wmaudit: error: {re.escape(str(out))}: another wmaudit run \(pid {holder.pid} on "
                   rf"{re.escape(socket.gethostname())}, since \d{{4}}-\d\d-\d\d \d\d:\d\d:\d\d\) is using this run "
                   r"directory; wait for it to finish or choose another --out\n")
        assert re.fullmatch(pattern, second.stderr), second.stderr
        assert second.stdout == ""
        assert elapsed < 30  # interpreter start and imports; no waiting on the lock
        with pytest.raises(RunDirectoryBusy, match=f"pid {holder.pid} ") as caught:
            run(TINY, out, quiet=True)
        assert isinstance(caught.value, WmauditError)
        assert _snapshot(out) == before  # neither the leftover cleared nor the protocol copied, no run.log
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(timeout=60)
    with run_directory_lock(out):  # the holder is done: the lock is free again
        pass


def test_a_killed_runs_lock_blocks_nobody_and_its_leftovers_are_cleared(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "kept.txt").write_text("not ours")
    leftovers = """
(out / '.x.123.staging').mkdir()
(out / '.x.123.staging' / 'half.json').write_text('{"half')
(out / 'banks' / 'b0').mkdir(parents=True)
(out / 'banks' / 'b0' / '.shard-0.parquet.k3j2x9_a.staging').write_bytes(b'PAR')
(out / 'develop').mkdir()
(out / 'develop' / 'model.pt').write_bytes(b'new')
(out / '.develop.abc123.old').mkdir()
(out / '.develop.abc123.old' / 'model.pt').write_bytes(b'old')
(out / '.report.q7w8e9.old').mkdir()
(out / '.report.q7w8e9.old' / 'report.md').write_text('the finished report')
(out / '.y.456.staging').symlink_to(sys.argv[3])
(out / 'keep').mkdir()
(out / 'keep' / '.notes.txt').write_text('a user file')
"""
    writer = subprocess.Popen([sys.executable, "-c", HOLDER, str(out), leftovers, str(outside)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert writer.stdout is not None and writer.stdout.readline() == "locked\n"
    writer.send_signal(signal.SIGKILL)
    writer.wait(timeout=60)
    assert str(writer.pid) in (out / ".wmaudit.lock").read_text()  # the file stays; the lock went with the process

    reached: list[bool] = []

    def stages(r: run_module.Run, steps: tuple[str, ...]) -> None:
        with pytest.raises(RunDirectoryBusy, match=f"pid {os.getpid()} "):
            with run_directory_lock(out):  # held for the whole run
                pass
        reached.append(True)

    monkeypatch.setattr(run_module, "_stages", stages)
    assert run(TINY, out, quiet=True, until="develop") == out
    assert reached == [True]
    assert not (out / ".x.123.staging").exists()
    assert not (out / "banks" / "b0" / ".shard-0.parquet.k3j2x9_a.staging").exists()
    assert not (out / ".develop.abc123.old").exists() and (out / "develop" / "model.pt").read_bytes() == b"new"
    assert (out / "report" / "report.md").read_text() == "the finished report"  # set aside, never replaced: restored
    assert (out / ".y.456.staging").is_symlink() and (outside / "kept.txt").read_text() == "not ours"
    assert (out / "keep" / ".notes.txt").read_text() == "a user file"
    assert str(os.getpid()) in (out / ".wmaudit.lock").read_text()
    log = (out / "run.log").read_text()
    for name in (".x.123.staging", ".shard-0.parquet.k3j2x9_a.staging", ".develop.abc123.old"):
        assert re.search(rf"run: removed \S*{re.escape(name)} ", log), log
    assert f"run: restored {out / 'report'} " in log
    with run_directory_lock(out):  # released when the run returned
        pass


def test_a_refused_protocol_creates_no_run_directory(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[protocol]\n")
    with pytest.raises(WmauditError):
        run(bad, tmp_path / "run")
    assert not (tmp_path / "run").exists()
