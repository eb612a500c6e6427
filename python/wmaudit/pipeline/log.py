"""What a run says while it works: one line per step to the ``wmaudit`` logger (stderr at INFO
unless the command line says ``-q`` or ``-v``) and, always, to the run's ``run.log``; tqdm bars
for long loops (hidden when stderr is not a terminal or the logger is quieter than INFO)."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from tqdm import tqdm

from wmaudit._files import WriteFailed

T = TypeVar("T")
LOGGER = logging.getLogger("wmaudit")


class Log:
    def __init__(self, path: Path | None = None, quiet: bool = False):
        self.path, self.quiet = path, quiet
        self.started = time.perf_counter()

    def __call__(self, line: str) -> None:
        stamp = f"[{time.perf_counter() - self.started:7.1f}s]"
        if not self.quiet:
            LOGGER.info("%s %s", stamp, line)
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                with self.path.open("a", encoding="utf-8") as handle:
                    handle.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {stamp} {line}\n")
            except OSError as err:
                raise WriteFailed(self.path, err.strerror or str(err), err.errno) from None

    def bar(self, items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
        disable = self.quiet or not sys.stderr.isatty() or not LOGGER.isEnabledFor(logging.INFO)
        yield from tqdm(items, desc=description, total=total, disable=disable, leave=False, file=sys.stderr)


def configure(verbosity: int = 0) -> None:
    """Send the ``wmaudit`` logger to stderr: WARNING for ``-q``, INFO by default, DEBUG for
    ``-v`` (the library itself adds no handler, as a library should not)."""
    level = logging.WARNING if verbosity < 0 else logging.DEBUG if verbosity > 0 else logging.INFO
    LOGGER.setLevel(level)
    if not any(getattr(h, "_wmaudit", False) for h in LOGGER.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler._wmaudit = True  # type: ignore[attr-defined]
        LOGGER.addHandler(handler)
    LOGGER.propagate = False
