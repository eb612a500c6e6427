"""Typed JSON records: frozen dataclasses that read a parsed JSON value and check every field on
the way, with an error that names the field (``results.policies[1].cost: must be finite, got
nan``), write it back as the same JSON, and describe themselves as JSON Schema and as Markdown
field tables — one definition of a format instead of a writer, a checker and a document.

A :class:`Record`'s fields are annotated with their JSON type — ``str``, ``bool``, ``int``,
``float`` (a finite number; an integer stays an integer, so that the JSON written back is the
JSON read), ``tuple[T, ...]`` (a list; ``tuple[T, T]`` a list of exactly two), ``dict[str, T]``
(an object; ``dict[float, T]`` one keyed by numbers, which :class:`Keys` spells), another
record, ``T | None`` (null accepted) — and, through ``typing.Annotated``, with constraints
(:class:`Range`, :class:`OneOf`, :class:`Keys`, :class:`Size`, :class:`Pattern`, :class:`Valid`,
:class:`When`, :data:`NONEMPTY`, :data:`UNIQUE`) and a description (a plain string). A field with
a default may be absent: the default is its value, and :meth:`Record.to_dict` leaves it out
again; where that default is None, :data:`NO_NULL` refuses an explicit null. Fields whose names
start with ``_`` are not part of the JSON. Checks that span fields go in :meth:`Record.check`.

How a record reads is its class's :class:`Reading`. By default, for files this package wrote,
unknown keys are ignored and sizes are not bounded. Hostile input (a release's manifest) is read
by records that refuse unknown keys, bound every list, object and string, and read numbers as
floats; no value is computed with before its type is checked, and an error shows at most 80
characters of the value it is about.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Annotated, Any, ClassVar, Self, Union, get_args, get_origin, get_type_hints

import numpy as np

from wmaudit._schema import Node
from wmaudit.errors import WmauditError


class RecordDefinitionError(WmauditError, TypeError):
    """A record declares a field no JSON value can fill, or a document names no record."""


@dataclasses.dataclass(frozen=True)
class Reading:
    """How a record reads the JSON object it is given. ``closed``: its keys are checked before any
    value, a required key missing or an unknown key named (``unknown key 'extra'``). ``entries``
    and ``chars``: the most entries of any list or object and the longest string or key among its
    fields, where a field's :class:`Size` does not say. ``floats``: numbers are read as Python
    floats, as arithmetic takes them (an integer is then written back as a float)."""

    closed: bool = False
    entries: int | None = None
    chars: int | None = None
    floats: bool = False


@dataclasses.dataclass(frozen=True)
class Range:
    """Bounds of a number (``tol`` widens them by a rounding; ``open`` leaves the bounds out) or
    an integer."""

    low: float | None = None
    high: float | None = None
    tol: float = 0.0
    open: bool = False


@dataclasses.dataclass(frozen=True)
class OneOf:
    """The values a string may take."""

    choices: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class Keys:
    """The keys an object may have (``pattern``, matched in full), and the complaint otherwise.
    Integer keys (an in-memory mapping keyed by seed) are read as their decimal strings; the keys
    of a ``dict[float, T]`` are read as the numbers they spell (``pattern`` must only match such
    strings), and two keys spelling one number are refused."""

    pattern: str
    problem: str


@dataclasses.dataclass(frozen=True)
class Size:
    """The most entries of a list or an object, or characters of a string."""

    most: int


@dataclasses.dataclass(frozen=True)
class Pattern:
    """A regular expression a string must match in full (``'b\\n' is not allowed here``);
    ``word`` names such strings in field tables (``name``)."""

    regex: str
    word: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class Valid:
    """A check beyond the type: ``check(node, value)`` raises through ``node`` when ``value`` is
    not allowed. ``schema`` is what JSON Schema can say of it, ``word`` names such values in field
    tables (``threshold string``)."""

    check: Callable[[Node, Any], None]
    schema: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    word: str = ""


@dataclasses.dataclass(frozen=True)
class When:
    """The field is present exactly when the record's field ``field`` (read before the others) is
    one of ``values``; with ``required=False``, it may be present only then. For records whose
    :class:`Reading` is ``closed``."""

    field: str
    values: tuple[str, ...]
    required: bool = True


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

    reading: ClassVar[Reading] = Reading()
    _absent: frozenset[str] = dataclasses.field(default=frozenset(), repr=False)

    @classmethod
    def from_node(cls, node: Node) -> Self:
        """Read and check the object at ``node``."""
        value = node.object().value
        values: dict[str, Any] = {}
        if cls.reading.closed:
            _check_keys(cls, node, values)
        absent = []
        for name, read, optional in _plan(cls):
            if name in values:
                continue
            if name not in value:
                if not optional:
                    node.get(name)  # raises, naming the missing key
                absent.append(name)
                continue
            values[name] = read(value[name], partial(node.get, name))
        record = cls(**values, _absent=frozenset(absent))
        record.check(node)
        return record

    @classmethod
    def of(cls, **values: Any) -> Self:
        """A record built in code: the optional fields not given are absent, as if read without them."""
        return cls(**values, _absent=frozenset(s.name for s in _fields(cls) if s.optional and s.name not in values))

    def replace(self, **changes: Any) -> Self:
        """This record with ``changes``, each changed field present."""
        return dataclasses.replace(self, **changes, _absent=self._absent - changes.keys())

    def check(self, node: Node) -> None:
        """Checks across fields, raised through ``node``; none by default."""

    def to_dict(self) -> dict[str, Any]:
        """The JSON object this record was read from (absent fields left out again)."""
        return {spec.name: _plain(getattr(self, spec.name)) for spec in _fields(type(self))
                if spec.name not in self._absent}


@dataclasses.dataclass(frozen=True, kw_only=True)
class MappingRecord(Record, Mapping[str, Any]):
    """A record that also reads as the JSON object it is: a read-only mapping of its present
    fields (``recorded["point"]``, ``break_even.items()``)."""

    def __getitem__(self, key: str) -> Any:
        if key in self._absent or key not in _names(type(self)):
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return (spec.name for spec in _fields(type(self)) if spec.name not in self._absent)

    def __len__(self) -> int:
        return len(_fields(type(self))) - len(self._absent)


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    type: Any
    optional: bool
    when: When | None


_FIELDS: dict[type[Record], tuple[_Field, ...]] = {}


def _fields(cls: type[Record]) -> tuple[_Field, ...]:
    if cls not in _FIELDS:
        hints = get_type_hints(cls, include_extras=True)
        specs = tuple(_Field(f.name, hints[f.name], f.default is not dataclasses.MISSING
                             or f.default_factory is not dataclasses.MISSING, _one(_unwrap(hints[f.name])[1], When))
                      for f in dataclasses.fields(cls) if not f.name.startswith("_"))
        for spec in specs:
            if spec.when is not None and not (cls.reading.closed and spec.optional and any(
                    s.name == spec.when.field and not s.optional for s in specs)):
                raise RecordDefinitionError(f"{cls.__name__}.{spec.name}: When needs a closed record, a default, and a "
                                            f"required field {spec.when.field!r} to depend on")
        _FIELDS[cls] = specs
    return _FIELDS[cls]


_NAMES: dict[type[Record], frozenset[str]] = {}


def _names(cls: type[Record]) -> frozenset[str]:
    if cls not in _NAMES:
        _NAMES[cls] = frozenset(spec.name for spec in _fields(cls))
    return _NAMES[cls]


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


def _items(tp: Any) -> tuple[Any, ...] | None:
    """The entry types of a fixed-length ``tuple[A, B]``; None for ``tuple[T, ...]``."""
    args = get_args(tp)
    return None if len(args) == 2 and args[1] is Ellipsis else args


# -- reading -----------------------------------------------------------------------------------------


def _kind(value: Any) -> str:
    return "true/false" if isinstance(value, bool) else type(value).__name__


def _shown(value: Any) -> str:
    """``value`` as an error shows it: a scalar's repr, at most 80 characters, or its type."""
    if isinstance(value, str):
        return repr(value[:80])
    if value is None or isinstance(value, (bool, int, float, np.generic)):
        return repr(value)[:80]  # a parsed integer has at most 4,300 digits
    return _kind(value)


def _between(low: float | None, high: float | None, open_: bool = False) -> str:
    left, right = ("(", ")") if open_ else ("[", "]")
    if low is not None and high is not None:
        return f" in {left}{low}, {high}{right}"
    if low is not None:
        return f" {'>' if open_ else '>='} {low}"
    if high is not None:
        return f" {'<' if open_ else '<='} {high}"
    return ""


def _most(meta: tuple[Any, ...], default: int | None) -> int | None:
    size = _one(meta, Size)
    return default if size is None else size.most


#: Reads one JSON value: ``read(value, at)`` checks ``value`` and gives what the record holds;
#: ``at()`` gives the value's node, made only when an error names it or a record reads from it
#: (a node for every entry of a long list would cost more than reading the list).
Reader = Callable[[Any, Callable[[], Node]], Any]

_PLANS: dict[type[Record], tuple[tuple[str, Reader, bool], ...]] = {}


def _plan(cls: type[Record]) -> tuple[tuple[str, Reader, bool], ...]:
    """``(name, reader, optional)`` of each field of ``cls``, its readers compiled once."""
    if cls not in _PLANS:
        _PLANS[cls] = tuple((spec.name, _reader(spec.type, cls.reading), spec.optional) for spec in _fields(cls))
    return _PLANS[cls]


def _once(make: Callable[[], Node]) -> Callable[[], Node]:
    made: list[Node] = []

    def get() -> Node:
        if not made:
            made.append(make())
        return made[0]

    return get


def _entry(parent: Callable[[], Node], where: str, value: Any) -> Node:
    """The node of an entry of the list or object at ``parent()``, named as :class:`Node` names it."""
    node = parent()
    return Node(value, f"{node.name}[{where}]", label=node.label, error=node.error)


def _check_keys(cls: type[Record], node: Node, values: dict[str, Any]) -> None:
    """A closed record's keys, before its values: the fields others depend on are read into
    ``values`` first; then the first required key missing or unknown key is named."""
    specs = _fields(cls)
    keys = node.value.keys()
    depended = {spec.when.field for spec in specs if spec.when is not None}
    for name, read, _ in _plan(cls):
        if name in depended:
            if name not in keys:
                raise node.fail(f"missing key {name!r}")
            values[name] = read(node.value[name], partial(node.get, name))
    required = {spec.name for spec in specs if not spec.optional}
    allowed = {spec.name for spec in specs}
    for spec in specs:
        if spec.when is not None:
            if values[spec.when.field] not in spec.when.values:
                allowed.discard(spec.name)
            elif spec.when.required:
                required.add(spec.name)
    missing = sorted(required - keys)
    if missing:
        raise node.fail(f"missing key {missing[0]!r}")
    unknown = sorted(str(key) for key in keys if key not in allowed)
    if unknown:
        raise node.fail(f"unknown key {unknown[0][:80]!r}")


def _reader(tp: Any, reading: Reading) -> Reader:
    """The reader of a field annotated ``tp`` in a record that reads as ``reading``."""
    tp, meta, nullable = _unwrap(tp)
    read = _type_reader(tp, meta, reading)
    if not nullable:
        return read

    def maybe(value: Any, at: Callable[[], Node]) -> Any:
        return None if value is None else read(value, at)

    return maybe


def _type_reader(tp: Any, meta: tuple[Any, ...], reading: Reading) -> Reader:
    if _is_record(tp):
        return lambda value, at: tp.from_node(at())
    if tp is float:
        return _number(_one(meta, Range) or Range(), reading)
    if tp is int:
        return _integer(_one(meta, Range) or Range())
    if tp is str:
        return _string(meta, reading)
    if tp is bool:
        def boolean(value: Any, at: Callable[[], Node]) -> bool:
            if not isinstance(value, bool):
                raise at().fail(f"must be true or false, got {_shown(value)}")
            return value

        return boolean
    origin, args = get_origin(tp), get_args(tp)
    if origin is tuple:
        return _list(tp, meta, reading)
    if origin is dict:
        return _object(args, meta, reading)
    raise RecordDefinitionError(f"{tp}: not a JSON type a record can hold")


def _number(bounds: Range, reading: Reading) -> Reader:
    low, high, tol, open_ = bounds.low, bounds.high, bounds.tol, bounds.open

    def number(v: Any, at: Callable[[], Node]) -> float:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise at().fail(f"must be a number, got {_kind(v)}")
        try:
            x = float(v)
        except OverflowError:
            raise at().fail(f"must be finite, got {_shown(v)}") from None
        if not math.isfinite(x):
            raise at().fail(f"must be finite, got {x!r}")
        below = low is not None and (x <= low - tol if open_ else x < low - tol)
        above = high is not None and (x >= high + tol if open_ else x > high + tol)
        if below or above:
            raise at().fail(f"must be a number{_between(low, high, open_)}, got {x!r}")
        if reading.floats:
            return x
        return int(v) if isinstance(v, (int, np.integer)) else x

    return number


def _integer(bounds: Range) -> Reader:
    low = None if bounds.low is None else int(bounds.low)
    high = None if bounds.high is None else int(bounds.high)

    def integer(v: Any, at: Callable[[], Node]) -> int:
        ok = isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
        if not ok or (low is not None and v < low) or (high is not None and v > high):
            raise at().fail(f"must be an integer{_between(low, high)}, got {_shown(v)}")
        return int(v)

    return integer


def _string(meta: tuple[Any, ...], reading: Reading) -> Reader:
    most = _most(meta, reading.chars)
    choices = _one(meta, OneOf)
    pattern = _one(meta, Pattern)
    matches = None if pattern is None else re.compile(pattern.regex).fullmatch
    checks = [m.check for m in meta if isinstance(m, Valid)]

    def string(v: Any, at: Callable[[], Node]) -> str:
        if not isinstance(v, str):
            raise at().fail(f"must be a string, got {_kind(v)}")
        if most is not None and len(v) > most:
            raise at().fail(f"is {len(v)} characters long, more than the limit of {most}")
        if choices is not None and v not in choices.choices:
            raise at().fail(f"{_shown(v)} is not one of {', '.join(choices.choices)}")
        if matches is not None and not matches(v):
            raise at().fail(f"{_shown(v)} is not allowed here")
        for check in checks:
            check(at(), v)
        return v

    return string


def _list(tp: Any, meta: tuple[Any, ...], reading: Reading) -> Reader:
    most = _most(meta, reading.entries)
    fixed = _items(tp)
    readers = None if fixed is None else [_reader(t, reading) for t in fixed]
    each = _reader(get_args(tp)[0], reading)
    nonempty, unique = NONEMPTY in meta, UNIQUE in meta

    def entries(v: Any, at: Callable[[], Node]) -> tuple[Any, ...]:
        if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
            raise at().fail(f"must be a list, got {_kind(v)}")
        if most is not None and len(v) > most:
            raise at().fail(f"has {len(v)} entries, more than the limit of {most}")
        if readers is not None and len(v) != len(readers):
            raise at().fail(f"must be a list of {len(readers)} entries, got {len(v)}")
        if nonempty and not v:
            raise at().fail("must not be empty")
        parent = _once(at)
        per = readers if readers is not None else [each] * len(v)
        items = tuple(read(item, partial(_entry, parent, str(i), item)) for i, (read, item) in enumerate(zip(per, v)))
        if unique and len(set(items)) != len(items):
            raise at().fail("lists a value twice")
        return items

    return entries


def _object(args: tuple[Any, ...], meta: tuple[Any, ...], reading: Reading) -> Reader:
    most = _most(meta, reading.entries)
    keys = _one(meta, Keys)
    numbers = args[0] is float
    if numbers and keys is None:
        raise RecordDefinitionError(f"dict{list(args)}: an object keyed by numbers needs Keys to spell them")
    matches = None if keys is None else re.compile(keys.pattern).fullmatch
    read = _reader(args[1], reading)

    def members(v: Any, at: Callable[[], Node]) -> dict[Any, Any]:
        if not isinstance(v, Mapping):
            raise at().fail(f"must be an object, got {_kind(v)}")
        if most is not None and len(v) > most:
            raise at().fail(f"has {len(v)} entries, more than the limit of {most}")
        if reading.chars is not None:
            long = next((k for k in v if isinstance(k, str) and len(k) > reading.chars), None)
            if long is not None:
                raise at().fail(f"has a key {len(long)} characters long, more than the limit of {reading.chars}")
        parent = _once(at)
        out: dict[Any, Any] = {}
        for key, item in v.items():
            here = partial(_entry, parent, repr(key), item)
            if isinstance(key, int) and not isinstance(key, bool):
                key = str(key)
            if keys is not None and not (isinstance(key, str) and matches is not None and matches(key)):
                raise here().fail(keys.problem)
            name: Any = float(key) if numbers else key
            if numbers and name in out:
                raise here().fail(f"is the number {name!r}, which an earlier key names already")
            out[name] = read(item, here)
        return out

    return members


def _plain(value: Any) -> Any:
    if isinstance(value, Record):
        return value.to_dict()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {repr(k) if isinstance(k, float) else k: _plain(v) for k, v in value.items()}
    return value


# -- JSON Schema ------------------------------------------------------------------------------------


def _description(meta: Iterable[Any]) -> str:
    return " ".join(m for m in meta if isinstance(m, str))


def _schema(tp: Any, defs: dict[str, Any], reading: Reading) -> dict[str, Any]:
    tp, meta, nullable = _unwrap(tp)
    inner = _type_schema(tp, meta, defs, reading)
    return {**_described(meta), **({"anyOf": [inner, {"type": "null"}]} if nullable else inner)}


def whole(regex: str) -> str:
    """``regex`` as a JSON Schema ``pattern`` matching whole strings only. Not ``^…$``: Python's ``$``
    (which Python validators use) also matches before a final newline, and ``'b\\n'`` is no name."""
    return f"^(?:{regex})(?![\\s\\S])"


def _bound(value: float, widen: float, tp: Any) -> float:
    """A bound widened by a rounding, as a float (``0 + 0.0``), except an integer past 2**53, which a
    float would round."""
    if tp is int and isinstance(value, int) and abs(value) > 2**53:
        return value
    return value + widen


def _type_schema(tp: Any, meta: tuple[Any, ...], defs: dict[str, Any], reading: Reading) -> dict[str, Any]:
    if _is_record(tp):
        if tp.__name__ not in defs:
            defs[tp.__name__] = {}  # claimed before its fields are described, which may refer back
            defs[tp.__name__] = _record_schema(tp, defs)
        return {"$ref": f"#/$defs/{tp.__name__}"}
    bounds = _one(meta, Range)
    if tp in (float, int):
        out: dict[str, Any] = {"type": "number" if tp is float else "integer"}
        if bounds is not None and bounds.low is not None:
            out["exclusiveMinimum" if bounds.open else "minimum"] = _bound(bounds.low, -bounds.tol, tp)
        if bounds is not None and bounds.high is not None:
            out["exclusiveMaximum" if bounds.open else "maximum"] = _bound(bounds.high, bounds.tol, tp)
        return out
    most = _most(meta, reading.entries)
    if tp is str:
        out = {"type": "string"}
        choices = _one(meta, OneOf)
        if choices is not None and len(choices.choices) == 1:
            out["const"] = choices.choices[0]
        elif choices is not None:
            out["enum"] = list(choices.choices)
        chars = _most(meta, reading.chars)
        if chars is not None and choices is None:
            out["maxLength"] = chars
        pattern = _one(meta, Pattern)
        if pattern is not None:
            out["pattern"] = whole(pattern.regex)
        for valid in meta:
            if isinstance(valid, Valid):
                out |= valid.schema
        return out
    if tp is bool:
        return {"type": "boolean"}
    origin, args = get_origin(tp), get_args(tp)
    if origin is tuple:
        fixed = _items(tp)
        if fixed is not None:
            return {"type": "array", "prefixItems": [_schema(t, defs, reading) for t in fixed], "minItems": len(fixed),
                    "maxItems": len(fixed)}
        out = {"type": "array", "items": _schema(args[0], defs, reading)}
        if NONEMPTY in meta:
            out["minItems"] = 1
        if most is not None:
            out["maxItems"] = most
        if UNIQUE in meta:
            out["uniqueItems"] = True
        return out
    if origin is dict:
        out = {"type": "object", "additionalProperties": _schema(args[1], defs, reading)}
        names: dict[str, Any] = {}
        keys = _one(meta, Keys)
        if keys is not None:
            names["pattern"] = f"^(?:{keys.pattern})$"
        if reading.chars is not None:
            names["maxLength"] = reading.chars
        if names:
            out["propertyNames"] = names
        if most is not None:
            out["maxProperties"] = most
        return out
    raise RecordDefinitionError(f"{tp}: not a JSON type a record can hold")


def _described(meta: Iterable[Any]) -> dict[str, Any]:
    text = _description(meta)
    return {"description": text} if text else {}


def _conditions(cls: type[Record]) -> list[dict[str, Any]]:
    """The :class:`When` fields of ``cls`` as ``if``/``then``/``else`` on the field they depend on."""
    groups: dict[tuple[str, tuple[str, ...]], list[_Field]] = {}
    for spec in _fields(cls):
        if spec.when is not None:
            groups.setdefault((spec.when.field, spec.when.values), []).append(spec)
    out = []
    for (field, values), specs in groups.items():
        test = {"const": values[0]} if len(values) == 1 else {"enum": list(values)}
        rule: dict[str, Any] = {"if": {"properties": {field: test}, "required": [field]}}
        required = [s.name for s in specs if s.when is not None and s.when.required]
        if required:
            rule["then"] = {"required": required}
        rule["else"] = {"not": {"anyOf": [{"required": [s.name]} for s in specs]}}
        out.append(rule)
    return out


def _record_schema(cls: type[Record], defs: dict[str, Any]) -> dict[str, Any]:
    doc = " ".join((cls.__doc__ or "").split())
    out: dict[str, Any] = {"type": "object", **({"description": doc} if doc else {}),
                           "properties": {spec.name: _schema(spec.type, defs, cls.reading) for spec in _fields(cls)},
                           "required": [spec.name for spec in _fields(cls) if not spec.optional]}
    if cls.reading.closed:
        out["additionalProperties"] = False
    conditions = _conditions(cls)
    if conditions:
        out["allOf"] = conditions
    return out


def json_schema(root: type[Record], *, title: str, schema_id: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``root``: the types, bounds, sizes, patterns, choices,
    required and allowed keys of every field. Checks across fields (:meth:`Record.check`) and
    :class:`Valid` checks a schema cannot express are in the descriptions only."""
    defs: dict[str, Any] = {}
    body = _record_schema(root, defs)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": schema_id, "title": title, **body,
            "$defs": dict(sorted(defs.items()))}


# -- Markdown field tables --------------------------------------------------------------------------


_WORDS = {str: ("string", "strings"), bool: ("bool", "bools"), int: ("int", "int"), float: ("number", "numbers")}
_SUPERSCRIPT = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")


def _number_text(value: float) -> str:
    """A bound as a table shows it: ``0.5``, ``100,000``, ``2³¹``, ``2¹²⁸ − 1``."""
    if not isinstance(value, int):
        return f"{value:g}"
    for power, suffix in ((value, ""), (value + 1, " − 1")):
        if power >= 2**16 and power & (power - 1) == 0:
            return f"2{str(power.bit_length() - 1).translate(_SUPERSCRIPT)}{suffix}"
    return f"{value:,}"


def _bounds(bounds: Range | None) -> str:
    if bounds is None or (bounds.low is None and bounds.high is None):
        return ""
    if bounds.low is not None and bounds.high is not None:
        left, right = ("(", ")") if bounds.open else ("[", "]")
        return f" in {left}{_number_text(bounds.low)}, {_number_text(bounds.high)}{right}"
    if bounds.low is not None:
        return f" {'>' if bounds.open else '≥'} {_number_text(bounds.low)}"
    assert bounds.high is not None
    return f" {'<' if bounds.open else '≤'} {_number_text(bounds.high)}"


def _word(meta: tuple[Any, ...]) -> str:
    """The name a :class:`Valid` or :class:`Pattern` gives such strings, if any."""
    return next((m.word for m in reversed(meta) if isinstance(m, (Valid, Pattern)) and m.word), "")


def _words(tp: Any, *, plural: bool = False) -> str:
    tp, meta, nullable = _unwrap(tp)
    if nullable:
        return f"{_words(tp, plural=plural)} or null"
    if tp is str and _word(meta):
        return _word(meta) + ("s" if plural else "")
    if tp in _WORDS:
        return _WORDS[tp][plural] + _bounds(_one(meta, Range))
    size = _one(meta, Size)
    limit = "" if size is None else f" (at most {_number_text(size.most)})"
    if _is_record(tp) or get_origin(tp) is dict:
        return ("objects" if plural else "object") + limit
    fixed = _items(tp)
    if fixed is not None:
        return f"list of {len(fixed)} {_words(fixed[0], plural=True)}"
    item = get_args(tp)[0]
    return ("list" if _is_record(_unwrap(item)[0]) else f"list of {_words(item, plural=True)}") + limit


def _optional(spec: _Field) -> str:
    """The italic prefix of an optional field's meaning."""
    if spec.when is None:
        return "*optional*"
    values = " or ".join(f"`{v}`" for v in spec.when.values)
    return f"*{'' if spec.when.required else 'optional, '}only when `{spec.when.field}` is {values}*"


def field_table(cls: type[Record]) -> str:
    """A Markdown table ``field | type | meaning`` of ``cls``'s fields, in declaration order;
    neighbours of the same type and meaning share a row (``low``, ``high``)."""
    rows: list[tuple[list[str], str, str]] = []
    for spec in _fields(cls):
        meaning = _description(_unwrap(spec.type)[1])
        if spec.optional:
            meaning = f"{_optional(spec)}: {meaning}" if meaning else _optional(spec)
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


def regenerate(prog: str, format: str, schema_text: Callable[[], str], render_docs: Callable[[str], str],
               schema_file: Path, doc_file: Path, argv: Sequence[str] | None = None) -> int:
    """The ``--schema`` / ``--docs`` command of a format whose records generate its JSON Schema
    and its documentation's field tables (``python -m wmaudit.results``, ``… release.manifest``)."""
    parser = argparse.ArgumentParser(prog=prog, description=f"Regenerate what the {format} records define.")
    parser.add_argument("--schema", nargs="?", const=schema_file, type=Path, metavar="PATH",
                        help=f"write the JSON Schema (default {schema_file})")
    parser.add_argument("--docs", nargs="?", const=doc_file, type=Path, metavar="PATH",
                        help=f"rewrite the field tables of the format's documentation (default {doc_file})")
    args = parser.parse_args(argv)
    if args.schema is None and args.docs is None:
        parser.error("nothing to do: give --schema, --docs or both")
    if args.schema is not None:
        args.schema.write_text(schema_text(), encoding="utf-8")
    if args.docs is not None:
        args.docs.write_text(render_docs(args.docs.read_text(encoding="utf-8")), encoding="utf-8")
    return 0


__all__ = ["NONEMPTY", "NO_NULL", "UNIQUE", "Keys", "MappingRecord", "OneOf", "Pattern", "Range", "Reading", "Record",
           "RecordDefinitionError", "Size", "Valid", "When", "field_table", "json_schema", "regenerate", "render_tables",
           "whole"]
