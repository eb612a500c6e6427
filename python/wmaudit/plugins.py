"""User components named in a protocol as ``"module:object"``: an environment adapter, a task
family, a predictor architecture.

A name is resolved by importing ``module`` and reading ``object`` from it, dotted attributes
allowed (``"mypkg.sim:Factory.ADAPTER"``). ``module`` is looked for in the directories of
:func:`search_path` first — the protocol file's own directory and any ``--plugin-path DIR`` —
then on ``sys.path`` (the current directory is not added). Those directories are on
``sys.path`` only while a plugin module is being imported (its own imports at import time
included), so nothing else wmaudit imports later can be shadowed by a file beside a protocol;
they travel to the worker processes a run starts (bank and render workers, local Ray workers) in
the environment variable :data:`PATH_VARIABLE`.

Resolution happens only where a protocol being run (or checked) names the component; a release's
verification never imports one, a checkpoint naming a plugin architecture is refused unless the
protocol being run declares that same name, and a directory wmaudit wrote (a run directory or a
release, which may come from elsewhere) is never made importable, even when the protocol file
read lies in it.
"""

from __future__ import annotations

import difflib
import importlib
import os
import re
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmaudit.errors import WmauditError

_NAME = re.compile(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*")

#: The directories plugins are imported from beyond ``sys.path`` (``os.pathsep``-separated), as
#: set by :func:`search_path` for the processes started inside it.
PATH_VARIABLE = "WMAUDIT_PLUGIN_PATH"
#: Files that mark a directory wmaudit wrote: a run directory's (its lock or seal, or its stage
#: records beside its protocol copy), a release's.
_RUN_DIRECTORY_MARKS = (".wmaudit.lock", "seal.json")
_RELEASE_MARKS = ("manifest.json", "SHA256SUMS")


@dataclass(frozen=True)
class SearchDirectory:
    """A directory plugins are imported from, and where it came from (for error messages)."""

    path: str
    origin: str


#: The search directories of the innermost :func:`search_path` in this process (None: outside
#: one; then :data:`PATH_VARIABLE` says, as in a worker process).
_active: list[SearchDirectory] | None = None
#: A protocol directory left out because wmaudit wrote it, for the import error to say so.
_refused: str | None = None
_import_lock = threading.RLock()


def written_by_wmaudit(directory: Path) -> bool:
    """Whether ``directory`` is a run directory or a release (which may come from anyone)."""
    return (any((directory / mark).exists() for mark in _RUN_DIRECTORY_MARKS)
            or ((directory / "stages").is_dir() and (directory / "protocol.toml").is_file())
            or all((directory / mark).is_file() for mark in _RELEASE_MARKS))


@contextmanager
def search_path(protocol_file: str | os.PathLike[str] | None, extra: Sequence[str | os.PathLike[str]] = ()) -> Iterator[None]:
    """Inside the block, plugin modules are imported from the directory of ``protocol_file``
    (unless wmaudit wrote that directory: a run directory or a release) and from ``extra`` (the
    ``--plugin-path`` directories, which must exist), before ``sys.path``; processes started
    inside the block inherit the same directories."""
    global _active, _refused
    found: list[SearchDirectory] = []
    refused = None
    for directory in extra:
        path = Path(directory).expanduser()
        if not path.is_dir():
            raise PluginError(f"--plugin-path: {directory} is not a directory")
        found.append(SearchDirectory(str(path.resolve()), "--plugin-path"))
    if protocol_file is not None:
        home = Path(protocol_file).resolve().parent
        if written_by_wmaudit(home):
            refused = str(home)
        else:
            found.insert(0, SearchDirectory(str(home), "the protocol's directory"))
    saved = (_active, _refused, os.environ.get(PATH_VARIABLE))
    _active, _refused = found, refused
    os.environ[PATH_VARIABLE] = os.pathsep.join(d.path for d in found)
    try:
        yield
    finally:
        _active, _refused = saved[0], saved[1]
        if saved[2] is None:
            os.environ.pop(PATH_VARIABLE, None)
        else:
            os.environ[PATH_VARIABLE] = saved[2]


def search_directories() -> list[SearchDirectory]:
    """The directories plugins are imported from here, before ``sys.path``."""
    if _active is not None:
        return list(_active)
    inherited = os.environ.get(PATH_VARIABLE, "")
    return [SearchDirectory(p, PATH_VARIABLE) for p in inherited.split(os.pathsep) if p]


def ray_runtime_env() -> dict[str, Any]:
    """``ray.init`` keywords that give Ray's workers the plugin directories (none when unset)."""
    value = os.environ.get(PATH_VARIABLE)
    return {"runtime_env": {"env_vars": {PATH_VARIABLE: value}}} if value else {}


def _searched() -> str:
    """Where an import looked, in words: ``the protocol's directory /x, --plugin-path /y and sys.path``."""
    places = [f"{d.origin} {d.path}" for d in search_directories()] + ["sys.path"]
    text = ", ".join(places[:-1]) + f" and {places[-1]}" if len(places) > 1 else places[0]
    if _refused is not None:
        text += f"; not the protocol's directory {_refused}, which wmaudit wrote (a run directory or release)"
    return text


def _import(module_name: str) -> Any:
    """``importlib.import_module`` with the search directories at the front of ``sys.path`` for
    the duration of the import (when the module is not imported yet)."""
    with _import_lock:
        if module_name in sys.modules:
            return importlib.import_module(module_name)
        added = [d.path for d in search_directories() if d.path not in sys.path]
        sys.path[0:0] = added
        try:
            return importlib.import_module(module_name)
        finally:
            for path in added:
                if path in sys.path:
                    sys.path.remove(path)


class PluginError(WmauditError, ValueError):
    """A ``module:object`` name that cannot be imported or is not what its field needs."""


def is_plugin(name: str) -> bool:
    """Whether ``name`` is a ``module:object`` reference (built-in names have no colon)."""
    return ":" in name


def check_name(name: str, field: str) -> str:
    """``name`` if it is well formed, else a :class:`PluginError` naming ``field``."""
    if not _NAME.fullmatch(name):
        raise PluginError(f"{field}: {name!r} is not a 'module:object' name (e.g. 'mypkg.sim:ADAPTER')")
    return name


def resolve(name: str, field: str) -> Any:
    """The object ``name`` refers to; import errors become one line naming ``field``."""
    module_name, _, attribute = check_name(name, field).partition(":")
    try:
        module = _import(module_name)
    except ModuleNotFoundError as err:
        missing = err.name or ""
        if missing == module_name or module_name.startswith(missing + "."):
            raise PluginError(f"{field}: cannot import module {missing!r} (searched {_searched()}; put the module "
                              "there or pass --plugin-path DIR)") from None
        raise PluginError(f"{field}: importing module {module_name!r} failed: it imports {missing!r}, which is not "
                          "installed") from err
    except Exception as err:  # the user's module failed while it was imported
        raise PluginError(f"{field}: importing module {module_name!r} raised {type(err).__name__}: {err}") from err
    value: Any = module
    for part in attribute.split("."):
        if not hasattr(value, part):
            names = [n for n in dir(value) if not n.startswith("__")]
            close = difflib.get_close_matches(part, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PluginError(f"{field}: module {module_name!r} has no {attribute!r}{hint}")
        value = getattr(value, part)
    return value
