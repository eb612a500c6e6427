"""The one way wmaudit writes anything it keeps, and the hash it identifies files by.

Every artifact — bank shards, feature caches, seals and their markers, stage outputs, reports
and releases — is written under a hidden staging name beside its final name, flushed and
fsynced, renamed into place, and the directory holding it fsynced, so a crash (even SIGKILL or
a power cut) leaves either the old file, the new file or a hidden staging leftover — never a
half-written file under its final name. Directories (a stage, a release) are assembled in a
staging directory the same way and renamed in one step. Files get the usual permissions
(``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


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
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".staging", dir=path.parent)
    os.close(fd)
    staging = Path(name)
    try:
        write(staging)
        os.chmod(staging, 0o666 & ~_umask())
        with open(staging, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(staging, path)
        fsync_directory(path.parent)
    except BaseException:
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
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
    os.chmod(staging, 0o777 & ~_umask())
    try:
        yield staging
        fsync_tree(staging)
        replace_directory(staging, target)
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
