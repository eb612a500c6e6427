"""The environment registry: every environment a protocol can name is one :class:`World` entry,
reached through one door, a ``module:object`` name.

An entry holds, as plain data, what protocols, ``wmaudit bank`` and ``wmaudit verify`` read: its
name, backends (and the pip extra each needs), task family name and task count, the primary
bootstrap schemes it allows, its regimes (bank name, descriptor, horizon each), the predictor
size presets and the default bank horizon. Its heavy parts — the adapter, the task family — are
named as ``module:object`` strings and imported only when a run, a bank or a unit check needs
them; an entry's own module imports no simulator and no torch.

Built-in environments are the packages under ``wmaudit/world/`` (``wmaudit.world.pusht:WORLD``,
``wmaudit.world.pybullet:WORLD``), entries exactly like a user's; a folder's name is the short
name a protocol may use instead (``pusht``, ``pybullet``). :func:`builtin_world` imports only
those; :func:`load_world` also imports a user's module, so only a run (or ``wmaudit bank``)
calls it, never verification.
"""

from __future__ import annotations

import functools
import pkgutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmaudit import plugins
from wmaudit.errors import WmauditError
from wmaudit.stats.bootstrap import PRIMARY_SCHEMES
from wmaudit.world.adapter import Adapter

#: The package whose sub-packages are the built-in environments.
BUILTIN_PACKAGE = "wmaudit.world"
#: The attribute of a built-in environment's package that holds its entry.
ENTRY = "WORLD"


class WorldError(WmauditError, ValueError):
    """An environment name that resolves to no usable entry, or an entry that refuses a request;
    the message names the field."""


@dataclass(frozen=True)
class Regime:
    """One bank's configuration of an environment: ``make_env(backend, name)`` builds it."""

    name: str
    #: What routers and predictors see of the regime (the adapter's ``context``); plain data here.
    descriptor: tuple[float, ...] = ()
    #: Control steps of its banks; None: the protocol's ``environment.horizon``.
    horizon: int | None = None

    @property
    def bank(self) -> str:
        """The bank's name (its directory, and its name in releases)."""
        return self.name.replace("+", "-")


@dataclass(frozen=True)
class Preset:
    """A predictor size of the protocol's (``wmaudit.models.predictors.preset_spec``)."""

    architecture: str
    width: int
    layers: int
    heads: int | None = None


@dataclass(frozen=True)
class World:
    """A registry entry. ``adapter`` (and ``tasks``) are ``module:object`` names imported on first
    use, or the objects themselves (a user's entry may hold its :class:`Adapter` directly)."""

    name: str
    adapter: str | Adapter | Callable[[], Adapter]
    #: Backends ``make_env`` accepts, the default first; None: any name, passed through as it is.
    backends: tuple[str, ...] | None = None
    #: Backend → the pip extra it needs (``wmaudit[extra]``), for the message when it is missing.
    extras: Mapping[str, str] = field(default_factory=dict)
    #: The built-in task family's name as protocols declare it (``[tasks] family``), its
    #: ``module:object`` and its task count; None where protocols name a family as ``module:object``.
    task_family: str | None = None
    tasks: str | None = None
    task_count: int | None = None
    #: Primary bootstrap schemes a protocol of this environment may declare.
    schemes: tuple[str, ...] = PRIMARY_SCHEMES
    #: One bank per regime a protocol names (it must name at least one); none: one bank, ``name``.
    regimes: tuple[Regime, ...] = ()
    #: Capacity (``"medium"``, ``"full"``) → predictor size.
    presets: Mapping[str, Preset] = field(default_factory=dict)
    #: ``wmaudit bank``'s control steps where neither ``--horizon`` nor a regime sets them.
    horizon: int = 30

    def __post_init__(self) -> None:
        banks = [r.bank for r in self.regimes]
        if len(set(banks)) != len(banks):
            raise WorldError(f"regimes: {self.name} names a regime (or bank) twice: {', '.join(banks)}")
        if self.task_family is not None and (self.tasks is None or self.task_count is None):
            raise WorldError(f"task_family: {self.name} declares {self.task_family!r} without its tasks and task_count")

    def regime(self, name: str, where: str = "environment.regimes") -> Regime:
        for regime in self.regimes:
            if regime.name == name:
                return regime
        if not self.regimes:
            raise WorldError(f"{where}: {self.name} has no regimes")
        raise WorldError(f"{where}: {name!r} is not a regime of {self.name} (one of {', '.join(self.regime_names)})")

    @property
    def regime_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.regimes)

    def banks(self, regimes: Sequence[str]) -> list[tuple[str, str | None]]:
        """``(bank name, regime)`` per bank: one per regime, or the one bank ``name``."""
        if not self.regimes:
            if regimes:
                raise WorldError(f"environment.regimes: {self.name} has no regimes")
            return [(self.name, None)]
        if not regimes:
            raise WorldError(f"environment.regimes: a {self.name} protocol names its regimes (one bank each)")
        return [(self.regime(r).bank, r) for r in regimes]

    def bank_horizon(self, regime: str | None, default: int) -> int:
        """Control steps of a bank of ``regime``: the regime's own, else ``default``."""
        own = self.regime(regime).horizon if regime is not None else None
        return own if own is not None else default

    def load_adapter(self) -> Adapter:
        found: Any = self.adapter
        if isinstance(found, str):
            found = plugins.resolve(found, "environment.adapter")
        if not isinstance(found, Adapter) and callable(found):
            found = found()
        if not isinstance(found, Adapter):
            raise plugins.PluginError(f"environment.adapter: {self.name}'s adapter is a {type(found).__name__}, "
                                      "not a wmaudit.adapters.Adapter")
        return found

    def load_tasks(self) -> Any:
        """The built-in task family (a :class:`wmaudit.tasks.family.TaskFamily`)."""
        if self.tasks is None:
            raise WorldError(f"tasks.family: {self.name} has no built-in task family; name one as 'module:object'")
        return plugins.resolve(self.tasks, "tasks.family")


@functools.cache
def builtin_names() -> dict[str, str]:
    """Short name → ``module:object`` of every built-in environment: the packages under
    ``wmaudit/world/`` (listed, not imported)."""
    found = pkgutil.iter_modules([str(Path(__file__).parent)])
    return {info.name: f"{BUILTIN_PACKAGE}.{info.name}:{ENTRY}" for info in sorted(found, key=lambda i: i.name) if info.ispkg}


def builtin_world(name: str) -> World | None:
    """The built-in entry ``name`` names (its short name or its ``module:object``), or None for
    any other name. Imports only wmaudit's own entry modules, which need the core install alone."""
    names = builtin_names()
    reference = names.get(name, name)
    if reference not in names.values():
        return None
    return _entry(reference)


@functools.cache
def _entry(reference: str) -> World:
    found = plugins.resolve(reference, "environment.name")
    if not isinstance(found, World):
        raise WorldError(f"environment.name: {reference!r} is a {type(found).__name__}, not a wmaudit.world.World")
    return found


def load_world(name: str) -> World:
    """The entry ``environment.name`` names: a built-in, or a user's ``module:object`` (imported
    here), which is a :class:`World`, an :class:`Adapter` (one bank, no regimes, named after its
    ``environment``), or a callable returning either."""
    builtin = builtin_world(name)
    if builtin is not None:
        return builtin
    if not plugins.is_plugin(name):
        raise WorldError(f"environment.name: {name!r} is not a registered environment "
                         f"(known: {', '.join(builtin_names())}, or 'module:object')")
    found: Any = plugins.resolve(name, "environment.name")
    if not isinstance(found, (World, Adapter)) and callable(found):
        found = found()
    if isinstance(found, Adapter):
        return World(name=found.environment, adapter=found)
    if not isinstance(found, World):
        raise plugins.PluginError(f"environment.name: {name!r} is a {type(found).__name__}, "
                                  "not a wmaudit.world.World or a wmaudit.adapters.Adapter")
    return found
