"""Typed JSON records: frozen dataclasses that read a parsed JSON value and check every field on
the way, with an error that names the field (``results.policies[1].cost: must be finite, got
nan``), write it back as the same JSON, and describe themselves as JSON Schema and as Markdown
field tables — one definition of a format instead of a writer, a checker and a document.

A :class:`Record`'s fields are annotated with their JSON type — ``str``, ``bool``, ``int``,
``float`` (a finite number; an integer stays an integer, so that the JSON written back is the
JSON read), ``tuple[T, ...]`` (a list), ``dict[str, T]`` (an object), another record, ``T | None``
(null accepted) — and, through ``typing.Annotated``, with constraints (:class:`Range`,
:class:`OneOf`, :class:`Keys`, :data:`NONEMPTY`, :data:`UNIQUE`) and a description (a plain
string). A field with a default may be absent: the default is its value, and :meth:`Record.to_dict`
leaves it out again; where that default is None, :data:`NO_NULL` refuses an explicit null.
Unknown keys are ignored. Checks that span fields go in :meth:`Record.check`.
"""

from __future__ import annotations

import dataclasses
import re
import types
from collections.abc import Iterable
from typing import Annotated, Any, Self, Union, get_args, get_origin, get_type_hints

import numpy as np

from wmaudit._schema import Node
from wmaudit.errors import WmauditError


class RecordDefinitionError(WmauditError, TypeError):
    """A record declares a field no JSON value can fill, or a document names no record."""


@dataclasses.dataclass(frozen=True)
class Range:
    """Bounds of a number (``tol`` widens them by a rounding) or an integer."""

    low: float | None = None
    high: float | None = None
    tol: float = 0.0


@dataclasses.dataclass(frozen=True)
class OneOf:
    """The values a string may take."""

    choices: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class Keys:
    """The keys an object may have (``pattern``, matched in full), and the complaint otherwise.
    Integer keys (an in-memory mapping keyed by seed) are read as their decimal strings."""

    pattern: str
    problem: str


@dataclasses.dataclass(frozen=True)
class Marker:
    """A constraint without parameters; ``name`` says what it asks."""

    name: str


NONEMPTY = Marker("a list that must not be empty")
UNIQUE = Marker("a list that lists no value twice")
NO_NULL = Marker("a field whose None default stands for an absent key, never for null")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Record:
    """Base of the records: ``from_node`` reads one, ``to_dict`` writes it back."""

    _absent: frozenset[str] = dataclasses.field(default=frozenset(), repr=False)

    @classmethod
    def from_node(cls, node: Node) -> Self:
        """Read and check the object at ``node``."""
        node.object()
        values: dict[str, Any] = {}
        absent = []
        for spec in _fields(cls):
            if spec.optional and spec.name not in node:
                absent.append(spec.name)
            else:
                values[spec.name] = _read(spec.type, node[spec.name])
        record = cls(**values, _absent=frozenset(absent))
        record.check(node)
        return record

    def check(self, node: Node) -> None:
        """Checks across fields, raised through ``node``; none by default."""

    def to_dict(self) -> dict[str, Any]:
        """The JSON object this record was read from (absent fields left out again)."""
        return {spec.name: _plain(getattr(self, spec.name)) for spec in _fields(type(self))
                if spec.name not in self._absent}


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    type: Any
    optional: bool


_FIELDS: dict[type[Record], tuple[_Field, ...]] = {}


def _fields(cls: type[Record]) -> tuple[_Field, ...]:
    if cls not in _FIELDS:
        hints = get_type_hints(cls, include_extras=True)
        _FIELDS[cls] = tuple(_Field(f.name, hints[f.name], f.default is not dataclasses.MISSING
                                    or f.default_factory is not dataclasses.MISSING)
                             for f in dataclasses.fields(cls) if f.name != "_absent")
    return _FIELDS[cls]


def _split(tp: Any) -> tuple[Any, tuple[Any, ...]]:
    """``Annotated[T, *meta]`` as ``(T, meta)``."""
    if get_origin(tp) is Annotated:
        base, *meta = get_args(tp)
        return base, tuple(meta)
    return tp, ()


def _nullable(tp: Any) -> tuple[Any, bool]:
    """``T | None`` as ``(T, True)``, anything else as ``(tp, False)``."""
    if get_origin(tp) in (Union, types.UnionType):
        members = [a for a in get_args(tp) if a is not type(None)]
        if len(members) != 1:
            raise RecordDefinitionError(f"{tp}: a record field is one type, or one type or None")
        return members[0], len(members) < len(get_args(tp))
    return tp, False


def _unwrap(tp: Any) -> tuple[Any, tuple[Any, ...], bool]:
    """``tp`` without its annotations and ``| None``: ``(type, annotations, null accepted)``."""
    tp, meta = _split(tp)
    tp, nullable = _nullable(tp)
    tp, more = _split(tp)
    meta += more
    return tp, meta, nullable and NO_NULL not in meta


def _is_record(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, Record)


def _one(meta: Iterable[Any], kind: type[Any]) -> Any:
    return next((m for m in meta if isinstance(m, kind)), None)


def _read(tp: Any, node: Node) -> Any:
    tp, meta, nullable = _unwrap(tp)
    if node.value is None and nullable:
        return None
    if _is_record(tp):
        return tp.from_node(node)
    bounds = _one(meta, Range) or Range()
    if tp is float:
        node.number(bounds.low, bounds.high, tol=bounds.tol)
        v = node.value
        return int(v) if isinstance(v, (int, np.integer)) else float(v)
    if tp is int:
        low = None if bounds.low is None else int(bounds.low)
        high = None if bounds.high is None else int(bounds.high)
        return node.integer(low, high)
    if tp is str:
        choices = _one(meta, OneOf)
        return node.string(None if choices is None else choices.choices)
    if tp is bool:
        return node.boolean()
    origin, args = get_origin(tp), get_args(tp)
    if origin is tuple:
        items = tuple(_read(args[0], item) for item in node.items(nonempty=NONEMPTY in meta))
        if UNIQUE in meta and len(set(items)) != len(items):
            raise node.fail("lists a value twice")
        return items
    if origin is dict:
        keys = _one(meta, Keys)
        out = {}
        for key, member in node.members():
            if isinstance(key, int) and not isinstance(key, bool):
                key = str(key)
            if keys is not None and not (isinstance(key, str) and re.fullmatch(keys.pattern, key)):
                raise member.fail(keys.problem)
            out[key] = _read(args[1], member)
        return out
    raise RecordDefinitionError(f"{tp}: not a JSON type a record can hold")


def _plain(value: Any) -> Any:
    if isinstance(value, Record):
        return value.to_dict()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


# -- JSON Schema ------------------------------------------------------------------------------------


def _description(meta: Iterable[Any]) -> str:
    return " ".join(m for m in meta if isinstance(m, str))


def _schema(tp: Any, defs: dict[str, Any]) -> dict[str, Any]:
    tp, meta, nullable = _unwrap(tp)
    inner = _type_schema(tp, meta, defs)
    return {**_described(meta), **({"anyOf": [inner, {"type": "null"}]} if nullable else inner)}


def _type_schema(tp: Any, meta: tuple[Any, ...], defs: dict[str, Any]) -> dict[str, Any]:
    if _is_record(tp):
        if tp.__name__ not in defs:
            defs[tp.__name__] = {}  # claimed before its fields are described, which may refer back
            defs[tp.__name__] = _record_schema(tp, defs)
        return {"$ref": f"#/$defs/{tp.__name__}"}
    bounds = _one(meta, Range)
    if tp in (float, int):
        out: dict[str, Any] = {"type": "number" if tp is float else "integer"}
        if bounds is not None and bounds.low is not None:
            out["minimum"] = bounds.low - bounds.tol
        if bounds is not None and bounds.high is not None:
            out["maximum"] = bounds.high + bounds.tol
        return out
    if tp is str:
        choices = _one(meta, OneOf)
        if choices is None:
            return {"type": "string"}
        if len(choices.choices) == 1:
            return {"type": "string", "const": choices.choices[0]}
        return {"type": "string", "enum": list(choices.choices)}
    if tp is bool:
        return {"type": "boolean"}
    origin, args = get_origin(tp), get_args(tp)
    if origin is tuple:
        out = {"type": "array", "items": _schema(args[0], defs)}
        if NONEMPTY in meta:
            out["minItems"] = 1
        if UNIQUE in meta:
            out["uniqueItems"] = True
        return out
    if origin is dict:
        out = {"type": "object", "additionalProperties": _schema(args[1], defs)}
        keys = _one(meta, Keys)
        if keys is not None:
            out["propertyNames"] = {"pattern": f"^(?:{keys.pattern})$"}
        return out
    raise RecordDefinitionError(f"{tp}: not a JSON type a record can hold")


def _described(meta: Iterable[Any]) -> dict[str, Any]:
    text = _description(meta)
    return {"description": text} if text else {}


def _record_schema(cls: type[Record], defs: dict[str, Any]) -> dict[str, Any]:
    doc = " ".join((cls.__doc__ or "").split())
    return {"type": "object", **({"description": doc} if doc else {}),
            "properties": {spec.name: _schema(spec.type, defs) for spec in _fields(cls)},
            "required": [spec.name for spec in _fields(cls) if not spec.optional]}


def json_schema(root: type[Record], *, title: str, schema_id: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``root``: the types, bounds, choices and required keys
    of every field. Checks across fields (:meth:`Record.check`) are in the descriptions only."""
    defs: dict[str, Any] = {}
    body = _record_schema(root, defs)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": schema_id, "title": title, **body,
            "$defs": dict(sorted(defs.items()))}


# -- Markdown field tables --------------------------------------------------------------------------


_WORDS = {str: ("string", "strings"), bool: ("bool", "bools"), int: ("int", "int"), float: ("number", "numbers")}


def _bounds(bounds: Range | None) -> str:
    if bounds is None or (bounds.low is None and bounds.high is None):
        return ""
    if bounds.low is not None and bounds.high is not None:
        return f" in [{bounds.low:g}, {bounds.high:g}]"
    return f" ≥ {bounds.low:g}" if bounds.low is not None else f" ≤ {bounds.high:g}"


def _words(tp: Any, *, plural: bool = False) -> str:
    tp, meta, nullable = _unwrap(tp)
    if nullable:
        return f"{_words(tp, plural=plural)} or null"
    if tp in _WORDS:
        return _WORDS[tp][plural] + _bounds(_one(meta, Range))
    if _is_record(tp) or get_origin(tp) is dict:
        return "objects" if plural else "object"
    item = get_args(tp)[0]
    return "list" if _is_record(_unwrap(item)[0]) else f"list of {_words(item, plural=True)}"


def field_table(cls: type[Record]) -> str:
    """A Markdown table ``field | type | meaning`` of ``cls``'s fields, in declaration order;
    neighbours of the same type and meaning share a row (``low``, ``high``)."""
    rows: list[tuple[list[str], str, str]] = []
    for spec in _fields(cls):
        meaning = _description(_unwrap(spec.type)[1])
        if spec.optional:
            meaning = f"*optional*: {meaning}" if meaning else "*optional*"
        kind = _words(spec.type)
        if rows and rows[-1][1:] == (kind, meaning):
            rows[-1][0].append(spec.name)
        else:
            rows.append(([spec.name], kind, meaning))
    lines = ["| field | type | meaning |", "|---|---|---|"]
    for names, kind, meaning in rows:
        escaped = meaning.replace("|", "\\|")
        lines.append(f"| {', '.join(f'`{n}`' for n in names)} | {kind} | {escaped} |")
    return "\n".join(lines) + "\n"


_TABLE = re.compile(r"(<!-- fields: (\w+) -->\n).*?(<!-- /fields -->)", re.S)


def render_tables(text: str, records: dict[str, type[Record]]) -> str:
    """``text`` with every ``<!-- fields: NAME -->`` … ``<!-- /fields -->`` block replaced by
    the field table of ``records[NAME]``."""
    def table(match: re.Match[str]) -> str:
        name = match.group(2)
        if name not in records:
            raise RecordDefinitionError(f"<!-- fields: {name} -->: no such record (records: {', '.join(records)})")
        return f"{match.group(1)}\n{field_table(records[name])}\n{match.group(3)}"

    return _TABLE.sub(table, text)


__all__ = ["NONEMPTY", "NO_NULL", "UNIQUE", "Keys", "OneOf", "Range", "Record", "RecordDefinitionError", "field_table",
           "json_schema", "render_tables"]
