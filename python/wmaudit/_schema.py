"""Typed access to the parsed contents of a trusted file — a protocol's TOML, inference results,
a fitted artifact — where every error names the field it is about (``prices.primary: ...``,
``results.policies[1].cost: ...``).

A :class:`Node` wraps one parsed value and its path. Reading a key of an object node marks the
key as read, so :meth:`Node.done` can refuse the keys nobody asked for. Release manifests are
hostile input and have their own hardened reader (:mod:`wmaudit.release.manifest`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_MISSING: Any = object()


def _kind(value: Any) -> str:
    return "true/false" if isinstance(value, bool) else type(value).__name__


def _bounds(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f" in [{low}, {high}]"
    if low is not None:
        return f" >= {low}"
    if high is not None:
        return f" <= {high}"
    return ""


class Node:
    """One value of a parsed file at path ``where`` (``label`` names the root when ``where`` is
    empty); failures raise ``error`` with the path first."""

    def __init__(self, value: Any, where: str = "", *, label: str = "record", error: type[Exception] = ValueError):
        self.value, self.where, self.label, self.error = value, where, label, error
        self._read: set[str] = set()

    @property
    def name(self) -> str:
        return self.where or self.label

    def fail(self, problem: str) -> Exception:
        return self.error(f"{self.name}: {problem}")

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def _child(self, value: Any, where: str) -> Node:
        return Node(value, where, label=self.label, error=self.error)

    # --- structure -----------------------------------------------------------------------------

    def object(self) -> Node:
        if not isinstance(self.value, Mapping):
            raise self.fail(f"must be an object, got {_kind(self.value)}")
        return self

    def __contains__(self, key: str) -> bool:
        return isinstance(self.value, Mapping) and key in self.value

    def __getitem__(self, key: str) -> Node:
        return self.get(key)

    def get(self, key: str, default: Any = _MISSING) -> Node:
        """The member ``key`` (``default`` when absent, or an error when there is none)."""
        self.object()
        self._read.add(key)
        if key not in self.value:
            if default is _MISSING:
                raise self.error(f"{self._path(key)}: missing")
            return self._child(default, self._path(key))
        return self._child(self.value[key], self._path(key))

    def members(self) -> list[tuple[str, Node]]:
        """Every ``(key, member)`` of an object."""
        self.object()
        self._read.update(self.value)
        return [(k, self._child(v, f"{self.name}[{k!r}]")) for k, v in self.value.items()]

    def items(self, *, nonempty: bool = False) -> list[Node]:
        """The entries of a list."""
        if isinstance(self.value, (str, bytes)) or not isinstance(self.value, Sequence):
            raise self.fail(f"must be a list, got {_kind(self.value)}")
        if nonempty and not self.value:
            raise self.fail("must not be empty")
        return [self._child(v, f"{self.name}[{i}]") for i, v in enumerate(self.value)]

    def done(self) -> None:
        """Refuse the keys of an object that were never read."""
        unknown = sorted(set(self.object().value) - self._read)
        if unknown:
            raise self.error(f"{self._path(unknown[0])}: unknown key")

    # --- scalars -------------------------------------------------------------------------------

    def string(self, choices: Sequence[str] | None = None) -> str:
        if not isinstance(self.value, str):
            raise self.fail(f"must be a string, got {_kind(self.value)}")
        if choices is not None and self.value not in choices:
            raise self.fail(f"{self.value!r} is not one of {', '.join(choices)}")
        return self.value

    def boolean(self) -> bool:
        if not isinstance(self.value, bool):
            raise self.fail(f"must be true or false, got {self.value!r}")
        return self.value

    def integer(self, low: int | None = None, high: int | None = None) -> int:
        v = self.value
        ok = isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
        if not ok or (low is not None and v < low) or (high is not None and v > high):
            raise self.fail(f"must be an integer{_bounds(low, high)}, got {v!r}")
        return int(v)

    def number(self, low: float | None = None, high: float | None = None, *, null: bool = False,
               tol: float = 0.0) -> float | None:
        """A finite number (``None`` too when ``null``); ``tol`` widens the bounds by a rounding."""
        v = self.value
        if v is None and null:
            return None
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise self.fail(f"must be a number{' or null' if null else ''}, got {_kind(v)}")
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(f"must be finite, got {x!r}")
        if (low is not None and x < low - tol) or (high is not None and x > high + tol):
            raise self.fail(f"must be a number{_bounds(low, high)}, got {x!r}")
        return x

    def finite(self, low: float | None = None, high: float | None = None) -> float:
        """A finite number, never null."""
        x = self.number(low, high)
        assert x is not None
        return x

    def strings(self, choices: Sequence[str] | None = None, *, unique: bool = True) -> tuple[str, ...]:
        values = tuple(item.string(choices) for item in self.items())
        if unique and len(set(values)) != len(values):
            raise self.fail("lists a value twice")
        return values

    def integers(self, low: int | None = None, high: int | None = None, *, unique: bool = True) -> tuple[int, ...]:
        values = tuple(item.integer(low, high) for item in self.items())
        if unique and len(set(values)) != len(values):
            raise self.fail("lists a value twice")
        return values

    def numbers(self, low: float | None = None) -> tuple[float, ...]:
        return tuple(item.finite(low) for item in self.items())


__all__ = ["Node"]
