"""The one way wmaudit writes anything it keeps, and the hash it identifies files by.

Every artifact — bank shards, feature caches, seals and their markers, stage outputs, reports
and releases — is written under a hidden staging name beside its final name, flushed and
fsynced, renamed into place, and the directory holding it fsynced, so a crash (even SIGKILL or
a power cut) leaves either the old file, the new file or a hidden staging leftover — never a
half-written file under its final name. Directories (a stage, a release) are assembled in a
staging directory the same way and renamed in one step. Files get the usual permissions
(``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.

A write that fails (disk full, file too large, no permission, read-only file system) is a
:class:`WriteFailed` naming the file's final path — never the hidden staging name — and why.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, NoReturn

from wmaudit.errors import WmauditError

#: A hidden staging name made here: ``.<name>.<random>.staging`` (a file or directory being
#: written) or ``.<name>.<random>.old`` (a directory moved aside while its replacement goes in).
STAGING_NAME = re.compile(r"^\.(?P<name>.+)\.[a-z0-9_]+\.(?P<kind>staging|old)$")

#: Errors that say the disk, not the program, refused a write: named as the failure of the
#: directory being built even when they do not say which file inside it was being written.
_WRITE_REFUSALS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM})


class WriteFailed(WmauditError, OSError):
    """A file or directory wmaudit could not write; the message names its final path and the
    reason the system gave (``errno`` is the system's)."""

    def __init__(self, path: str | os.PathLike[str], reason: str, code: int | None = None):
        super().__init__(f"{path}: cannot write ({reason})")
        self.path, self.reason = Path(path), reason
        self.errno = code

    def __reduce__(self) -> tuple[type[WriteFailed], tuple[Path, str, int | None]]:
        return type(self), (self.path, self.reason, self.errno)


def _reason(err: OSError) -> str:
    if err.strerror:
        return err.strerror
    if err.errno:
        return os.strerror(err.errno)
    return " ".join(str(err).split()) or type(err).__name__


def _within(path: str | os.PathLike[str] | None, root: Path) -> Path | None:
    """``path`` relative to ``root`` when it lies at or under it, else None."""
    if path is None or isinstance(path, int):
        return None
    try:
        return Path(os.path.abspath(os.fsdecode(path))).relative_to(os.path.abspath(root))
    except ValueError:
        return None


def _as_write_failure(err: OSError, staging: Path, target: Path, *, unnamed: bool) -> WriteFailed | None:
    """The failure of writing ``target`` (built under ``staging``) that ``err`` reports, with
    staging names turned into their final names; None when ``err`` is about some other file.
    ``unnamed``: whether an error naming no file counts as this write's failure."""
    if isinstance(err, WriteFailed):
        inside = _within(err.path, staging)
        return err if inside is None else WriteFailed(target / inside, err.reason, err.errno)
    for name in (err.filename2, err.filename):  # shutil.copyfile puts the destination second
        inside = _within(name, staging)
        if inside is not None:
            return WriteFailed(target / inside, _reason(err), err.errno)
        if name is not None and _within(target, Path(os.fsdecode(name))) is not None:  # target or a folder above
            return WriteFailed(target, _reason(err), err.errno)
    if err.filename is None and err.filename2 is None and (
            unnamed or err.errno in _WRITE_REFUSALS or isinstance(err, PermissionError)):
        return WriteFailed(target, _reason(err), err.errno)
    return None


def _raise_as_write_failure(err: OSError, staging: Path, target: Path, *, unnamed: bool) -> NoReturn:
    failure = _as_write_failure(err, staging, target, unnamed=unnamed)
    if failure is None or failure is err:
        raise err
    raise failure from err


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 hex of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def fsync_directory(path: str | os.PathLike[str]) -> None:
    """Make a rename or creation inside ``path`` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: str | os.PathLike[str]) -> None:
    """fsync every file and directory below ``root`` (before renaming a staging tree into place)."""
    for folder, _, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(folder, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_directory(folder)


def write_atomically(path: str | os.PathLike[str], write: Callable[[Path], object]) -> Path:
    """Let ``write(staging_path)`` produce the file under a hidden staging name beside ``path``,
    then fsync it, rename it into place and fsync the directory."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".staging", dir=path.parent)
    except OSError as err:
        raise WriteFailed(path, _reason(err), err.errno) from err
    os.close(fd)
    staging = Path(name)
    try:
        write(staging)
        os.chmod(staging, 0o666 & ~_umask())
        with open(staging, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(staging, path)
        fsync_directory(path.parent)
    except OSError as err:
        with contextlib.suppress(OSError):
            staging.unlink(missing_ok=True)
        _raise_as_write_failure(err, staging, path, unnamed=True)
    except BaseException:
        with contextlib.suppress(OSError):
            staging.unlink(missing_ok=True)
        raise
    return path


def write_bytes_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably (see the module docstring)."""
    return write_atomically(path, lambda staging: staging.write_bytes(data))


def write_text_atomically(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and durably."""
    return write_bytes_atomically(path, text.encode("utf-8"))


@contextmanager
def staged_directory(target: str | os.PathLike[str]) -> Iterator[Path]:
    """A fresh hidden staging directory beside ``target``; on a clean exit its tree is fsynced
    and it is renamed to ``target`` (an existing ``target`` is moved aside first and removed
    once the new one is in place); on an error it is removed and ``target`` is left as it was."""
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
        os.chmod(staging, 0o777 & ~_umask())
    except OSError as err:
        raise WriteFailed(target, _reason(err), err.errno) from err
    try:
        yield staging
    except OSError as err:
        # Whatever the body wrote lies under the staging name; name it as it would have stood.
        # An error naming no file is this write's only when the disk or permissions refused it.
        shutil.rmtree(staging, ignore_errors=True)
        _raise_as_write_failure(err, staging, target, unnamed=False)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        fsync_tree(staging)
        replace_directory(staging, target)
    except OSError as err:
        shutil.rmtree(staging, ignore_errors=True)
        if _as_write_failure(err, staging, target, unnamed=True) is None:  # the set-aside copy beside it
            raise WriteFailed(target, _reason(err), err.errno) from err
        _raise_as_write_failure(err, staging, target, unnamed=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def replace_directory(staging: Path, target: Path) -> None:
    """Rename ``staging`` to ``target`` durably; an existing ``target`` is renamed aside first,
    restored if the second rename fails, and removed afterwards."""
    if not target.exists():
        os.replace(staging, target)
        fsync_directory(target.parent)
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
    os.replace(target, aside)  # onto an empty directory: allowed by rename(2)
    try:
        os.replace(staging, target)
    except BaseException:
        os.replace(aside, target)
        raise
    fsync_directory(target.parent)
    shutil.rmtree(aside, ignore_errors=True)


def clear_staging_leftovers(root: str | os.PathLike[str]) -> list[str]:
    """Tidy what interrupted writes left anywhere below ``root``; only for a directory no other
    process is writing (a run holds its lock). A staging file or directory is removed; a
    directory moved aside whose replacement never arrived (killed between the two renames of
    :func:`replace_directory`) is renamed back, so the previous complete version stands again;
    one whose replacement is in place is removed. Symbolic links are neither followed nor
    touched. Returns one line per action, for the log."""
    done: list[str] = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        for name in [*dirs, *files]:
            match = STAGING_NAME.match(name)
            path = Path(folder) / name
            if match is None or path.is_symlink():
                continue
            if name in dirs:
                dirs.remove(name)  # never descend into what is removed or restored
            original = path.parent / match["name"]
            if match["kind"] == "old" and path.is_dir() and not original.exists() and not original.is_symlink():
                os.replace(path, original)
                fsync_directory(path.parent)
                done.append(f"restored {original} (set aside by an interrupted replacement)")
            else:
                if path.is_dir():
                    shutil.rmtree(path)
                else:
                    path.unlink()
                done.append(f"removed {path} (left by an interrupted write)")
    return done


class NotARegularFile(WmauditError, OSError):
    """A path to read that is a FIFO, device, socket or directory (``strerror`` says which)."""


def open_regular_file(path: str | os.PathLike[str]) -> BinaryIO:
    """Open ``path`` for binary reading only if it is a regular file. The open never blocks: a
    FIFO opened plainly would wait for a writer forever, so it is opened non-blocking, checked
    and refused."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
                    else "a socket" if stat.S_ISSOCK(mode) else "a device")
            raise NotARegularFile(errno.EINVAL, f"{kind}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
