"""The worker processes wmaudit starts itself (bank and render pools)."""

from __future__ import annotations

import signal


def quiet_interrupt() -> None:
    """A pool worker's initializer: Ctrl-C, which reaches the whole process group, ends the worker
    at once and silently (the default action of SIGINT) instead of printing a traceback from each;
    the parent says in one line that the run was interrupted. A shard or frame chunk a worker was
    writing is left as a staging file, which the rerun removes."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


__all__ = ["quiet_interrupt"]
