"""A release directory read as hostile input: every file by handle, inside the release, regular
files only, and never more bytes than the role of the file allows.

Paths come from the manifest as relative POSIX paths. Each one is opened component by component
from the release directory's own handle (``openat`` with ``O_NOFOLLOW``): a symbolic link
anywhere below the release, a device, a FIFO or a socket is refused before it is opened for
reading, and nothing is looked up again by name afterwards — the bytes that are hashed are the
bytes that are parsed (no glob expansion, no second resolution by another library). Sizes are
checked from ``fstat`` before a byte is read.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from wmaudit.release.untrusted import ManifestError, check_string, fail

_DIRECTORY = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
_FILE = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
#: Entries ``unlisted`` looks at, and how deep, before it stops and says so.
MAX_WALK_ENTRIES = 1_000
MAX_WALK_DEPTH = 8


def check_relative(where: str, text: object) -> str:
    """A plain relative POSIX path: no absolute path, no ``.``, ``..`` or empty components, no
    backslash or NUL."""
    path = check_string(where, text)
    pure = PurePosixPath(path)
    if not path or path != pure.as_posix() or pure.is_absolute() or "\\" in path or "\0" in path:
        raise fail(where, f"{path[:80]!r} must be a plain relative path such as 'arrays/rows.parquet'")
    if any(part in ("..", ".", "") for part in path.split("/")):
        raise fail(where, f"{path[:80]!r} may not contain '.' or '..' components")
    return path


@dataclass(frozen=True)
class ReleaseFile:
    """A file's bytes as read once, with their size and SHA-256."""

    path: str
    data: bytes
    sha256: str

    @property
    def size(self) -> int:
        return len(self.data)


class ReleaseDirectory:
    """The release directory ``root``, opened once; files are reached from its handle only."""

    def __init__(self, root: Path):
        self.root, self._fd = Path(root), -1
        try:
            self._fd = os.open(self.root, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))
        except OSError as err:
            raise ManifestError(f"{self.root}: cannot open the release directory ({err.strerror or err})") from None

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> ReleaseDirectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    # --- opening ---------------------------------------------------------------------------------

    def _open(self, where: str, relative: str) -> int:
        parts = check_relative(where, relative).split("/")
        parent, opened = self._fd, []
        try:
            for k, part in enumerate(parts):
                last = k == len(parts) - 1
                shown = "/".join(parts[: k + 1])
                try:
                    info = os.stat(part, dir_fd=parent, follow_symlinks=False)
                except FileNotFoundError:
                    raise fail(where, f"{shown!r} is not in the release") from None
                except OSError as err:
                    raise fail(where, f"{shown!r} cannot be read ({err.strerror or err})") from None
                if stat.S_ISLNK(info.st_mode):
                    raise fail(where, f"{shown!r} is a symbolic link; a release holds regular files only")
                if not (stat.S_ISREG(info.st_mode) if last else stat.S_ISDIR(info.st_mode)):
                    kind = "regular file" if last else "directory"
                    raise fail(where, f"{shown!r} is not a {kind} ({_kind(info.st_mode)})")
                try:
                    fd = os.open(part, _FILE if last else _DIRECTORY, dir_fd=parent)
                except OSError as err:
                    raise fail(where, f"{shown!r} cannot be opened ({err.strerror or err})") from None
                now = os.fstat(fd)
                if (now.st_dev, now.st_ino) != (info.st_dev, info.st_ino):
                    os.close(fd)
                    raise fail(where, f"{shown!r} changed while it was being opened")
                if last:
                    return fd
                opened.append(fd)
                parent = fd
            raise AssertionError("unreachable")
        finally:
            for fd in opened:
                os.close(fd)

    def read(self, where: str, relative: str, limit: int) -> ReleaseFile:
        """The whole file, refused when it holds more than ``limit`` bytes."""
        fd = self._open(where, relative)
        with os.fdopen(fd, "rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            if size > limit:
                raise fail(where, f"{relative!r} is {size} bytes, more than the limit of {limit}")
            data = handle.read(size + 1)  # one byte more than fstat says: a file that grows is refused
        if len(data) != size:
            raise fail(where, f"{relative!r} changed size while it was read ({size} bytes, then {len(data)})")
        return ReleaseFile(relative, data, hashlib.sha256(data).hexdigest())

    def digest(self, where: str, relative: str) -> tuple[int, str]:
        """Size and SHA-256 of a file, read in 1 MiB blocks."""
        fd = self._open(where, relative)
        digest, size = hashlib.sha256(), 0
        with os.fdopen(fd, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
                size += len(block)
        return size, digest.hexdigest()

    def size(self, where: str, relative: str) -> int:
        fd = self._open(where, relative)
        try:
            return os.fstat(fd).st_size
        finally:
            os.close(fd)

    def has(self, name: str) -> bool:
        """Whether the release directory holds an entry ``name`` (of any kind; nothing is followed)."""
        try:
            os.stat(name, dir_fd=self._fd, follow_symlinks=False)
        except FileNotFoundError:
            return False
        except OSError:
            return True
        return True

    # --- what is there -----------------------------------------------------------------------------

    def irregular(self, expected: set[str]) -> list[str]:
        """Every entry of the release (no link followed) that is not one of the ``expected``
        paths as a regular file, nor a directory on the way to one — each with its kind when it
        is not a regular file (``'arrays' (a symbolic link)``) — in sorted order; capped at
        :data:`MAX_WALK_ENTRIES` entries and :data:`MAX_WALK_DEPTH` levels (the last item then
        says so)."""
        folders = {"/".join(path.split("/")[:k]) for path in expected for k in range(1, path.count("/") + 1)}
        found: list[str] = []
        for seen, (path, mode) in enumerate(self._walk(self._fd, "", 0)):
            if seen >= MAX_WALK_ENTRIES:
                found.append(f"... (more than {MAX_WALK_ENTRIES} entries)")
                break
            regular, folder = stat.S_ISREG(mode), stat.S_ISDIR(mode)
            if (regular and path in expected) or (folder and path in folders):
                continue
            found.append(repr(path) + ("" if regular else f" ({_kind(mode)})"))
        return sorted(found)

    def _walk(self, fd: int, prefix: str, depth: int) -> Iterator[tuple[str, int]]:
        with os.scandir(fd) as entries:
            names = sorted(entry.name for entry in entries)
        for name in names:
            path = f"{prefix}{name}"
            try:
                mode = os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode
            except OSError:
                mode = 0
            yield path, mode
            if stat.S_ISDIR(mode) and depth + 1 < MAX_WALK_DEPTH:
                try:
                    child = os.open(name, _DIRECTORY, dir_fd=fd)
                except OSError:
                    continue
                try:
                    yield from self._walk(child, f"{path}/", depth + 1)
                finally:
                    os.close(child)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISREG, "a regular file")):
        if test(mode):
            return name
    return "an unknown kind of file"


__all__ = ["MAX_WALK_DEPTH", "MAX_WALK_ENTRIES", "ReleaseDirectory", "ReleaseFile", "check_relative"]
