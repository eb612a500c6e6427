"""The adapter a protocol's environment resolves to, through the registry, and a picklable
environment factory built from it.

:class:`Adapter` (defined in :mod:`wmaudit.world.adapter`) says how one environment's bank
arrays become model inputs and back; this module finds the one an ``environment.name`` names —
a built-in (``pusht``, ``pybullet`` or their ``module:object``) or a user's ``module:object`` —
and, with a ``tasks.family`` named ``module:object``, puts that family in its place.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from wmaudit import plugins
from wmaudit.tasks.family import TaskFamily
from wmaudit.world.adapter import Adapter
from wmaudit.world.registry import load_world

__all__ = ["Adapter", "EnvFactory", "adapter"]


def adapter(environment: str, family: str | None = None) -> Adapter:
    """The adapter of the environment ``environment`` names (:func:`wmaudit.world.load_world`:
    a registry entry, or a user's :class:`Adapter`, or a callable returning either); with a
    ``family`` named ``"module:object"``, that :class:`TaskFamily` scores it instead."""
    found = load_world(environment).load_adapter()
    if family is not None and plugins.is_plugin(family):
        tasks = plugins.resolve(family, "tasks.family")
        if not isinstance(tasks, TaskFamily):
            raise plugins.PluginError(f"tasks.family: {family!r} is a {type(tasks).__name__}, not a wmaudit.tasks.family.TaskFamily")
        if tasks.outcome_fields != found.family.outcome_fields:
            raise plugins.PluginError(f"tasks.family: {family!r} reads outcome fields {tasks.outcome_fields}, "
                                      f"the environment's are {found.family.outcome_fields}")
        found = replace(found, family=tasks)
    return found


@dataclass(frozen=True)
class EnvFactory:
    """``make_env(backend, regime)`` of the environment ``environment`` names, as a picklable
    call (bank generation and rendering may run it in worker processes)."""

    environment: str
    backend: str
    regime: str | None

    def __call__(self) -> Any:
        return adapter(self.environment).make_env(self.backend, self.regime)
