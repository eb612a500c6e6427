"""JSON as data that someone else may have written: stricter than Python's ``json``.

A key twice in one object, ``NaN``, ``Infinity`` and numbers that overflow to infinity are
refused; nesting is bounded by Python's recursion limit (caught) and integers by its 4,300-digit
limit. Releases' manifests and seals and a run's own seal are read with it.
"""

from __future__ import annotations

import json
import math
from typing import Any
from wmaudit.errors import ArgumentError


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ArgumentError(f"the key {key[:80]!r} appears twice in one object")
        out[key] = value
    return out


def _constant(name: str) -> None:
    raise ArgumentError(f"{name} is not a JSON number")


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ArgumentError(f"the number {text[:40]} overflows a float64")
    return value


def loads_strict(data: bytes | str) -> Any:
    """``data`` (UTF-8 bytes or text) parsed strictly; every refusal is a ``ValueError`` with one line."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        return json.loads(text, object_pairs_hook=_pairs, parse_constant=_constant, parse_float=_float)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as err:
        raise ArgumentError(" ".join(str(err).split())[:200] or type(err).__name__) from None


__all__ = ["loads_strict"]
