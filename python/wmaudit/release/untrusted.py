"""Reading JSON that someone else wrote: a release's manifest and the seal it carries.

The parser is strict where Python's ``json`` is lenient (:mod:`wmaudit._json`: a key twice in
one object, ``NaN``, ``Infinity`` and numbers that overflow to infinity are refused) and the
field readers type-check a value before anything computes with it: a string where an integer
belongs is refused by name, never multiplied or measured. Every failure is a
:class:`ManifestError` whose message starts with the field (``files[0].bytes: must be an
integer, got str``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from typing import Any

from wmaudit._json import loads_strict
from wmaudit.errors import WmauditError

#: Names of banks, policies, comparisons, gates, columns and profiles (matched whole: no newline).
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}")
SHA256 = re.compile(r"[0-9a-f]{64}")
#: Entries of any one list in a manifest or seal.
MAX_ENTRIES = 10_000


class ManifestError(WmauditError, ValueError):
    """The release (its manifest, or a file it names) cannot be used; the message names the field."""


def fail(where: str, problem: str) -> ManifestError:
    return ManifestError(f"{where}: {problem}")


def parse_json(data: bytes, where: str) -> Any:
    """``data`` as strict JSON (:func:`wmaudit._json.loads_strict`); ``where`` names the file in the error."""
    try:
        return loads_strict(data)
    except ValueError as err:
        raise ManifestError(f"{where}: not valid JSON data ({err})") from None


def check_object(where: str, value: Any, required: Collection[str], optional: Collection[str] = frozenset(), *,
                 strict: bool = True) -> dict[str, Any]:
    """An object with every ``required`` key; with ``strict``, no key outside ``required`` and ``optional``."""
    if not isinstance(value, dict):
        raise fail(where, f"must be an object, got {_kind(value)}")
    missing = sorted(set(required) - value.keys())
    if missing:
        raise fail(where, f"missing key {missing[0]!r}")
    unknown = sorted(value.keys() - set(required) - set(optional)) if strict else []
    if unknown:
        raise fail(where, f"unknown key {unknown[0][:80]!r}")
    return value


def check_string(where: str, value: Any, pattern: re.Pattern[str] | None = None, longest: int = 4096) -> str:
    if not isinstance(value, str):
        raise fail(where, f"must be a string, got {_kind(value)}")
    if len(value) > longest:
        raise fail(where, f"is {len(value)} characters long, more than the limit of {longest}")
    if pattern is not None and not pattern.fullmatch(value):
        raise fail(where, f"{value[:80]!r} is not allowed here")
    return value


def check_int(where: str, value: Any, low: int = 0, high: int = 2**128 - 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f"must be an integer, got {_kind(value)}")
    if not low <= value <= high:
        raise fail(where, f"{value} is outside [{low}, {high}]")
    return value


def check_float(where: str, value: Any, low: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, f"must be a number, got {_kind(value)}")
    if not math.isfinite(value):
        raise fail(where, f"must be finite, got {value}")
    if low is not None and value < low:
        raise fail(where, f"must be >= {low}, got {value!r}")
    return float(value)


def check_optional_float(where: str, value: Any) -> float | None:
    return None if value is None else check_float(where, value)


def check_list(where: str, value: Any, limit: int = MAX_ENTRIES) -> list[Any]:
    if not isinstance(value, list):
        raise fail(where, f"must be a list, got {_kind(value)}")
    if len(value) > limit:
        raise fail(where, f"has {len(value)} entries, more than the limit of {limit}")
    return value


def _kind(value: Any) -> str:
    return "null" if value is None else "true/false" if isinstance(value, bool) else type(value).__name__


__all__ = ["MAX_ENTRIES", "NAME", "SHA256", "ManifestError", "check_float", "check_int", "check_list", "check_object",
           "check_optional_float", "check_string", "fail", "parse_json"]
