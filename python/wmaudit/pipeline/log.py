"""What a run says while it works: one line per step to stderr and to the run's ``run.log``,
and tqdm bars for long loops (hidden when stderr is not a terminal)."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


class Log:
    def __init__(self, path: Path | None = None, quiet: bool = False):
        self.path, self.quiet = path, quiet
        self.started = time.perf_counter()

    def __call__(self, line: str) -> None:
        stamp = f"[{time.perf_counter() - self.started:7.1f}s]"
        if not self.quiet:
            print(f"{stamp} {line}", file=sys.stderr, flush=True)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a", encoding="utf-8") as handle:
                handle.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {stamp} {line}\n")

    def bar(self, items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
        disable = self.quiet or not sys.stderr.isatty()
        yield from tqdm(items, desc=description, total=total, disable=disable, leave=False, file=sys.stderr)
