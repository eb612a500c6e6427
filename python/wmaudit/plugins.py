"""User components named in a protocol as ``"module:object"``: an environment adapter, a task
family, a predictor architecture.

A name is resolved by importing ``module`` (an installed or importable module: the current
directory is not added to the path) and reading ``object`` from it, dotted attributes allowed
(``"mypkg.sim:Factory.ADAPTER"``). Resolution happens only where a protocol being run names the
component; a release's verification never imports one, and a checkpoint naming a plugin
architecture is refused unless the protocol being run declares that same name.
"""

from __future__ import annotations

import importlib
import re
from typing import Any

from wmaudit.errors import WmauditError

_NAME = re.compile(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*")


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
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise PluginError(f"{field}: cannot import {module_name!r} for {name!r} ({err})") from None
    value: Any = module
    for part in attribute.split("."):
        if not hasattr(value, part):
            raise PluginError(f"{field}: module {module_name!r} has no {attribute!r}")
        value = getattr(value, part)
    return value
