"""Environments as protocols name them: the registry (:mod:`wmaudit.world.registry`), the
adapter every environment provides (:mod:`wmaudit.world.adapter`) and, one package each, the
built-in environments (``pusht/``, ``pybullet/``), registered exactly as a user's would be."""

from wmaudit.world.adapter import Adapter
from wmaudit.world.registry import Preset, Regime, World, WorldError, builtin_names, builtin_world, load_world

__all__ = ["Adapter", "Preset", "Regime", "World", "WorldError", "builtin_names", "builtin_world", "load_world"]
