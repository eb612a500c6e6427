"""The layout of an untrusted Parquet file, read from its own bookkeeping before anything is decoded.

A release's rows table is hostile input, and a Parquet decoder believes the file: a file of a
few hundred KB can honestly compress (or falsely declare) pages that decode to gigabytes.
:func:`inspect_parquet` reads only the file's metadata — the Thrift footer and, for the columns
the caller will decode, every page header — and returns the layout: rows, row groups, and per
column the physical and logical type, nullability and the bytes its pages decompress to. The
caller compares that against limits derived from the declared design and only then lets polars
decode the same bytes.

The footer and page headers are Thrift compact-protocol structs, read here by a small reader that
never trusts a length: every varint is at most 10 bytes, every binary, list and map length is
checked against the bytes actually left before anything is taken, nesting is at most
:data:`MAX_DEPTH` deep, and fields it does not know are skipped (so newer writers still work).

What it refuses (each a :class:`ManifestError` whose one-line message starts with ``where``):
a file without ``PAR1`` at both ends, an encrypted one, a footer over :data:`MAX_FOOTER_BYTES`
or outside the file; a nested schema, a repeated or duplicate column, row groups whose columns
are not the schema's in order or whose rows do not add up to the file's; a column chunk kept in
another file, compressed with a codec polars cannot read, or lying outside the bytes between the
magic and the footer; and, for every inspected column, a page walk that does not end exactly at
the chunk's end, an unexpected or misplaced page, or page headers that disagree with the footer
(value counts, compressed or uncompressed sizes) — a footer that disagrees with its pages is a
lie, and the decoder would believe one of the two. At most :data:`MAX_PAGES` page headers,
:data:`MAX_COLUMNS` columns and :data:`MAX_COLUMN_CHUNKS` column chunks are read per file, so
neither the walk nor what it holds grows with what a file claims.

What a layout bounds: polars allocates (and zero-fills) each page's ``uncompressed_page_size``
before decompressing into it, so ``decoded_bytes`` bounds the decompression buffers whether the
headers are honest or not. It does not look inside pages: a page whose compressed bytes are
corrupt still fails in the decoder, and the length of each dictionary entry is not known (an
entry is at most ``dictionary_bytes`` long; polars 2.2 keeps a repeated entry as views of one
copy, but anything that materialises the strings pays rows × entry length).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass

from wmaudit.errors import ArgumentTypeError
from wmaudit.release.untrusted import ManifestError

MAGIC = b"PAR1"
ENCRYPTED_MAGIC = b"PARE"
#: Largest footer read: a 1.4M-row release of 54 columns has a 55 KB footer (polars, 11 row
#: groups), and a hostile 4 MiB footer of what is slowest to skip takes about 2 s to refuse.
MAX_FOOTER_BYTES = 4 * 2**20
#: Deepest nesting of Thrift structs, lists and maps (Parquet's own metadata needs about 6).
MAX_DEPTH = 32
#: Page headers read per file, over all inspected columns and row groups: about 10-20 µs each,
#: so 2 s at most. Writers' default pages (about 0.5-1 MB) put 100,000 pages in 50 GB of data.
MAX_PAGES = 100_000
#: Columns in the schema, and column chunks (and row groups) in the file: what the footer may make
#: this module hold. A release has some hundred columns in a few row groups.
MAX_COLUMNS = 10_000
MAX_COLUMN_CHUNKS = 100_000
_MAX_VARINT_BYTES = 10

PHYSICAL_TYPES = ("BOOLEAN", "INT32", "INT64", "INT96", "FLOAT", "DOUBLE", "BYTE_ARRAY", "FIXED_LEN_BYTE_ARRAY")
#: Codecs polars decodes (parquet.thrift's CompressionCodec); LZO (3) is not among them.
CODECS = {0: "UNCOMPRESSED", 1: "SNAPPY", 2: "GZIP", 4: "BROTLI", 5: "LZ4", 6: "ZSTD", 7: "LZ4_RAW"}
_UNCOMPRESSED = 0
_REQUIRED, _OPTIONAL = 0, 1
_DATA_PAGE, _DICTIONARY_PAGE, _DATA_PAGE_V2 = 0, 2, 3
#: LogicalType union members by field id, and the ConvertedType each older annotation means.
_LOGICAL_TYPES = {1: "STRING", 2: "MAP", 3: "LIST", 4: "ENUM", 5: "DECIMAL", 6: "DATE", 7: "TIME", 8: "TIMESTAMP",
                  10: "INTEGER", 11: "UNKNOWN", 12: "JSON", 13: "BSON", 14: "UUID", 15: "FLOAT16", 16: "VARIANT",
                  17: "GEOMETRY", 18: "GEOGRAPHY", 19: "FILE", 20: "FINITE_VECTOR"}
_CONVERTED_TYPES = {0: "STRING", 1: "MAP", 2: "MAP", 3: "LIST", 4: "ENUM", 5: "DECIMAL", 6: "DATE", 7: "TIME",
                    8: "TIME", 9: "TIMESTAMP", 10: "TIMESTAMP", **{k: "INTEGER" for k in range(11, 19)},
                    19: "JSON", 20: "BSON", 21: "INTERVAL"}


@dataclass(frozen=True)
class ColumnLayout:
    name: str
    physical: str  # one of PHYSICAL_TYPES
    logical: str | None  # "STRING" for UTF8/String, another LogicalType name, or None
    optional: bool  # nullable (repetition OPTIONAL); REPEATED is refused
    #: Sum over row groups of every page's uncompressed_page_size (data and dictionary pages), from
    #: the page headers; 0 for a column not inspected.
    decoded_bytes: int
    dictionary_bytes: int  # the dictionary pages' part of decoded_bytes
    pages: int


@dataclass(frozen=True)
class ParquetLayout:
    rows: int
    row_groups: int
    columns: dict[str, ColumnLayout]  # every top-level column, in schema order


def inspect_parquet(data: bytes | memoryview, *, where: str, columns: Collection[str] = ()) -> ParquetLayout:
    """The layout of the Parquet file ``data``, with the pages of ``columns`` walked and counted.

    ``where`` starts every error message (the file's name in the release). Raises
    :class:`ManifestError`, and nothing else, for any file that is not a plain, flat,
    self-consistent Parquet table.
    """
    if isinstance(columns, str):
        raise ArgumentTypeError("columns: must be a collection of column names, not one string")
    view = memoryview(data).cast("B")
    footer = _read_footer(view, where)
    leaves = _leaves(footer.schema, where)
    _check_row_groups(footer, leaves, where)
    index = {leaf.name: k for k, leaf in enumerate(leaves)}
    for name in columns:
        if name not in index:
            raise ManifestError(f"{where}: has no column {_show(name)}")
    walked = {name: _PageTotals() for name in columns}
    pages_left = MAX_PAGES
    for g, group in enumerate(footer.row_groups):
        for name, totals in walked.items():
            chunk = group.chunks[index[name]]
            pages_left -= _walk_pages(view, chunk, f"{where}: row group {g} column {_show(name)}", pages_left, totals)
    layouts = {}
    for leaf in leaves:
        totals = walked.get(leaf.name, _PageTotals())
        layouts[leaf.name] = ColumnLayout(leaf.name, _physical_name(leaf.physical), leaf.logical,
                                          leaf.repetition == _OPTIONAL, totals.decoded, totals.dictionary, totals.pages)
    return ParquetLayout(rows=footer.num_rows, row_groups=len(footer.row_groups), columns=layouts)


def _show(name: str) -> str:
    """``name`` quoted for a one-line message, however long or odd it is."""
    return repr(name[:80] + ("…" if len(name) > 80 else ""))


# --- Thrift compact protocol -------------------------------------------------------------------

_BOOL_TRUE, _BOOL_FALSE, _I8, _I16, _I32, _I64, _DOUBLE, _BINARY, _LIST, _SET, _MAP, _STRUCT = range(1, 13)
_BOOL = _BOOL_TRUE  # the type to ask for a bool field: either nibble matches
_TYPE_NAMES = {_BOOL_TRUE: "bool", _BOOL_FALSE: "bool", _I8: "i8", _I16: "i16", _I32: "i32", _I64: "i64",
               _DOUBLE: "double", _BINARY: "binary", _LIST: "list", _SET: "set", _MAP: "map", _STRUCT: "struct"}
#: The fewest bytes one value of each type takes inside a list, set or map.
_SMALLEST = {_BOOL_TRUE: 1, _BOOL_FALSE: 1, _I8: 1, _I16: 1, _I32: 1, _I64: 1, _DOUBLE: 8, _BINARY: 1, _LIST: 1,
             _SET: 1, _MAP: 1, _STRUCT: 1}


class _CompactReader:
    """Reads Thrift compact-protocol values from ``data[start:end]``, never past ``end``.

    ``what`` names the struct being read in error messages; offsets in them are the file's.
    A struct is read by iterating :meth:`fields` and, for each field, calling exactly one
    reading method (or :meth:`skip`) before asking for the next.
    """

    def __init__(self, data: bytes | memoryview, start: int, end: int, where: str, what: str, offset: int = 0) -> None:
        self._data = data
        self.pos = start
        self._end = end
        self._where = where
        self._what = what
        self._offset = offset  # where data[0] is in the file
        self._depth = 0

    def fail(self, problem: str) -> ManifestError:
        return ManifestError(f"{self._where}: {self._what}: {problem} (at byte {self._offset + self.pos})")

    def _byte(self) -> int:
        if self.pos >= self._end:
            raise self.fail("ends inside a Thrift value")
        value = self._data[self.pos]
        self.pos += 1
        return value

    def _take(self, count: int) -> bytes | memoryview:
        start = self.pos
        self._advance(count)
        return self._data[start : self.pos]

    def _advance(self, count: int) -> None:
        if count > self._end - self.pos:
            raise self.fail(f"a value claims {count} bytes but only {self._end - self.pos} remain")
        self.pos += count

    def _varint(self) -> int:
        pos = self.pos
        if pos < self._end and self._data[pos] < 0x80:  # the common one-byte case, fast
            self.pos = pos + 1
            return self._data[pos]
        value = 0
        for k in range(_MAX_VARINT_BYTES):
            byte = self._byte()
            value |= (byte & 0x7F) << (7 * k)
            if byte < 0x80:
                if value >> 64:
                    raise self.fail("a varint exceeds 64 bits")
                return value
        raise self.fail(f"a varint is longer than {_MAX_VARINT_BYTES} bytes")

    def _zigzag(self, bits: int) -> int:
        raw = self._varint()
        value = (raw >> 1) ^ -(raw & 1)
        if not -(1 << (bits - 1)) <= value < 1 << (bits - 1):
            raise self.fail(f"the integer {value} does not fit in i{bits}")
        return value

    def _enter(self) -> None:
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise self.fail(f"Thrift values are nested more than {MAX_DEPTH} deep")

    def _element_type(self, nibble: int) -> int:
        if nibble not in _TYPE_NAMES:
            raise self.fail(f"unknown Thrift element type {nibble}")
        return nibble

    def fields(self) -> Iterator[tuple[int, int]]:
        """(field id, compact type) of each field of the struct starting here, up to its stop byte."""
        self._enter()
        last = 0
        while True:
            header = self._byte()
            if header == 0:
                break
            kind, delta = header & 0x0F, header >> 4
            if kind not in _TYPE_NAMES:
                raise self.fail(f"unknown Thrift field type {kind}")
            field_id = last + delta if delta else self._zigzag(16)
            if field_id > 0x7FFF:
                raise self.fail(f"field id {field_id} does not fit in i16")
            last = field_id
            yield field_id, kind
        self._depth -= 1

    def expect(self, kind: int, wanted: int, name: str) -> None:
        """Refuse field ``name`` unless its header's compact type ``kind`` is ``wanted``."""
        if kind != wanted and not (wanted == _BOOL and kind == _BOOL_FALSE):
            raise self.fail(f"{name} is a Thrift {_TYPE_NAMES[kind]}, expected {_TYPE_NAMES[wanted]}")

    def value(self, kind: int, wanted: int, name: str) -> int:
        """The bool (0/1), i32 or i64 field ``name`` whose header said ``kind``."""
        self.expect(kind, wanted, name)
        if wanted == _BOOL:
            return int(kind == _BOOL_TRUE)
        return self._zigzag(32 if wanted == _I32 else 64)

    def text(self, kind: int, name: str) -> str:
        """The string field ``name`` (UTF-8)."""
        self.expect(kind, _BINARY, name)
        return self._utf8(name)

    def _utf8(self, name: str) -> str:
        raw = self._take(self._varint())
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError:
            raise self.fail(f"{name} is not UTF-8") from None

    def list_of(self, kind: int, element: int, name: str) -> int:
        """The length of the list field ``name`` of ``element`` values; its elements follow."""
        self.expect(kind, _LIST, name)
        count, element_kind = self._list_header(name)
        if count and element_kind != element and not (element == _BOOL and element_kind == _BOOL_FALSE):
            raise self.fail(f"{name} holds Thrift {_TYPE_NAMES[element_kind]} values, expected {_TYPE_NAMES[element]}")
        return count

    def texts(self, kind: int, name: str) -> list[str]:
        """The list<string> field ``name``."""
        return [self._utf8(name) for _ in range(self.list_of(kind, _BINARY, name))]

    def union(self, kind: int, name: str) -> int:
        """The field id of the one member of the union field ``name`` (its value is skipped)."""
        self.expect(kind, _STRUCT, name)
        members = []
        for field_id, member_kind in self.fields():
            members.append(field_id)
            self.skip(member_kind)
        if len(members) != 1:
            raise self.fail(f"the union {name} has {len(members)} members, not one")
        return members[0]

    def _list_header(self, name: str) -> tuple[int, int]:
        header = self._byte()
        count, element = header >> 4, header & 0x0F
        if count == 15:
            count = self._varint()
        if count == 0:  # some writers give an empty list no element type
            return 0, _I8
        self._element_type(element)
        left = self._end - self.pos
        if count * _SMALLEST[element] > left:
            raise self.fail(f"{name} claims {count} elements but only {left} bytes remain")
        return count, element

    def skip(self, kind: int) -> None:
        """Skip a field's value of compact type ``kind`` (a bool field's value is in its header)."""
        if kind not in (_BOOL_TRUE, _BOOL_FALSE):
            self._skip(kind)

    def _skip(self, kind: int) -> None:
        if kind in (_BOOL_TRUE, _BOOL_FALSE, _I8):  # inside a container a bool takes a byte
            self._advance(1)
        elif kind in (_I16, _I32, _I64):
            self._varint()
        elif kind == _DOUBLE:
            self._advance(8)
        elif kind == _BINARY:
            self._advance(self._varint())
        elif kind in (_LIST, _SET):
            count, element = self._list_header("a list")
            self._enter()
            if element in (_BOOL_TRUE, _BOOL_FALSE, _I8, _DOUBLE):
                self._advance(count * _SMALLEST[element])
            else:
                for _ in range(count):
                    self._skip(element)
            self._depth -= 1
        elif kind == _MAP:
            count = self._varint()
            if count:
                types = self._byte()
                key, value = self._element_type(types >> 4), self._element_type(types & 0x0F)
                left = self._end - self.pos
                if count * (_SMALLEST[key] + _SMALLEST[value]) > left:
                    raise self.fail(f"a map claims {count} entries but only {left} bytes remain")
                self._enter()
                for _ in range(count):
                    self._skip(key)
                    self._skip(value)
                self._depth -= 1
        else:
            for _, field_kind in self.fields():
                self.skip(field_kind)

    def struct(self, known: Mapping[int, tuple[str, int]],
               other: Callable[[int, int], bool] | None = None) -> dict[str, int]:
        """Read the struct starting here. Fields ``known`` maps to (name, bool/i32/i64 type) are
        returned by name; ``other(field id, type)`` reads any other field it wants and returns
        True; the rest are skipped. A field given twice is refused (readers disagree on which
        copy wins)."""
        values: dict[str, int] = {}
        seen: set[int] = set()
        for field_id, kind in self.fields():
            if field_id in seen:
                raise self.fail(f"field {field_id} appears twice")
            seen.add(field_id)
            if field_id in known:
                name, wanted = known[field_id]
                values[name] = self.value(kind, wanted, name)
            elif other is None or not other(field_id, kind):
                self.skip(kind)
        return values

    def require(self, values: Mapping[str, int], *names: str) -> None:
        for name in names:
            if name not in values:
                raise self.fail(f"the required field {name} is missing")


# --- Footer ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _SchemaElement:
    name: str
    physical: int | None
    repetition: int | None
    num_children: int | None
    logical: str | None


@dataclass(frozen=True, slots=True)
class _Chunk:
    physical: int
    path: list[str]
    codec: int
    num_values: int
    total_uncompressed_size: int
    total_compressed_size: int
    data_page_offset: int
    dictionary_page_offset: int | None


@dataclass(frozen=True, slots=True)
class _RowGroup:
    chunks: list[_Chunk]
    num_rows: int


@dataclass(frozen=True)
class _Footer:
    start: int  # the footer's first byte: column data lies in [4, start)
    num_rows: int
    schema: list[_SchemaElement]
    row_groups: list[_RowGroup]


def _read_footer(data: memoryview, where: str) -> _Footer:
    size = len(data)
    if size < 12:
        raise ManifestError(f"{where}: is {size} bytes, too short for a Parquet file")
    tail = bytes(data[size - 4 :])
    if tail == ENCRYPTED_MAGIC:
        raise ManifestError(f"{where}: is an encrypted Parquet file (PARE), which is refused")
    if bytes(data[:4]) != MAGIC or tail != MAGIC:
        raise ManifestError(f"{where}: is not a Parquet file (no PAR1 at both ends)")
    length = int.from_bytes(data[size - 8 : size - 4], "little")
    if length > MAX_FOOTER_BYTES:
        raise ManifestError(f"{where}: footer claims {length} bytes, more than the limit of {MAX_FOOTER_BYTES}")
    start = size - 8 - length
    if start < 4:
        raise ManifestError(f"{where}: footer claims {length} bytes but the file has only {size - 12} between its magic")
    reader = _CompactReader(bytes(data[start : size - 8]), 0, length, where, "footer", offset=start)
    footer = _file_metadata(reader, start)
    if reader.pos != length:
        raise ManifestError(f"{where}: footer: {length - reader.pos} bytes follow the FileMetaData struct")
    return footer


def _file_metadata(r: _CompactReader, start: int) -> _Footer:
    schema: list[_SchemaElement] = []
    row_groups: list[_RowGroup] = []

    def other(field_id: int, kind: int) -> bool:
        if field_id == 2:
            count = r.list_of(kind, _STRUCT, "schema")
            if count > MAX_COLUMNS + 1:
                raise r.fail(f"the schema has {count - 1} columns, more than the limit of {MAX_COLUMNS}")
            schema.extend(_schema_element(r) for _ in range(count))
        elif field_id == 4:
            room = MAX_COLUMN_CHUNKS  # column chunks left, over all row groups
            count = r.list_of(kind, _STRUCT, "row_groups")
            if count > room:
                raise r.fail(f"footer claims {count} row groups, more than the limit of {room}")
            for _ in range(count):
                row_groups.append(_row_group(r, room))
                room -= len(row_groups[-1].chunks)
        elif field_id in (8, 9):
            raise r.fail("the file is encrypted (encryption_algorithm or footer_signing_key_metadata), which is refused")
        else:
            return False
        return True

    values = r.struct({1: ("version", _I32), 3: ("num_rows", _I64)}, other)
    r.require(values, "version", "num_rows")
    if not schema:
        raise r.fail("FileMetaData has no schema")
    if values["num_rows"] < 0:
        raise r.fail(f"num_rows is {values['num_rows']}")
    return _Footer(start, values["num_rows"], schema, row_groups)


def _schema_element(r: _CompactReader) -> _SchemaElement:
    names: list[str] = []
    logical: list[str] = []

    def other(field_id: int, kind: int) -> bool:
        if field_id == 4:
            names.append(r.text(kind, "SchemaElement.name"))
        elif field_id == 10:
            member = r.union(kind, "SchemaElement.logicalType")
            logical.append(_LOGICAL_TYPES.get(member, f"logicalType member {member}"))
        else:
            return False
        return True

    values = r.struct({1: ("type", _I32), 3: ("repetition_type", _I32), 5: ("num_children", _I32),
                       6: ("converted_type", _I32)}, other)
    if not names:
        raise r.fail("a SchemaElement has no name")
    physical = values.get("type")
    if physical is not None and not 0 <= physical < len(PHYSICAL_TYPES):
        raise r.fail(f"column {_show(names[0])} has unknown physical type {physical}")
    converted = values.get("converted_type")
    converted_name = None if converted is None else _CONVERTED_TYPES.get(converted, f"converted type {converted}")
    logical_name = logical[0] if logical else None
    if logical_name is not None and converted_name is not None and logical_name != converted_name:
        raise r.fail(f"column {_show(names[0])} says logicalType {logical_name} but converted_type {converted_name}")
    return _SchemaElement(names[0], physical, values.get("repetition_type"), values.get("num_children"),
                          logical_name or converted_name)


def _row_group(r: _CompactReader, room: int) -> _RowGroup:
    """A RowGroup, refused when it has more than ``room`` column chunks."""
    chunks: list[_Chunk] = []

    def other(field_id: int, kind: int) -> bool:
        if field_id != 1:
            return False
        count = r.list_of(kind, _STRUCT, "RowGroup.columns")
        if count > room:
            raise r.fail(f"the row groups hold more than {MAX_COLUMN_CHUNKS} column chunks")
        chunks.extend(_column_chunk(r) for _ in range(count))
        return True

    values = r.struct({3: ("num_rows", _I64)}, other)
    r.require(values, "num_rows")
    return _RowGroup(chunks, values["num_rows"])


def _column_chunk(r: _CompactReader) -> _Chunk:
    meta: list[_Chunk] = []

    def other(field_id: int, kind: int) -> bool:
        if field_id == 1:
            raise r.fail("a column chunk is kept in another file (file_path), which is refused")
        if field_id in (8, 9):
            raise r.fail("a column chunk is encrypted, which is refused")
        if field_id != 3:
            return False
        r.expect(kind, _STRUCT, "ColumnChunk.meta_data")
        meta.append(_column_meta_data(r))
        return True

    r.struct({}, other)
    if not meta:
        raise r.fail("a column chunk has no meta_data")
    return meta[0]


_COLUMN_META_DATA = {1: ("type", _I32), 4: ("codec", _I32), 5: ("num_values", _I64),
                     6: ("total_uncompressed_size", _I64), 7: ("total_compressed_size", _I64),
                     9: ("data_page_offset", _I64), 11: ("dictionary_page_offset", _I64)}


def _column_meta_data(r: _CompactReader) -> _Chunk:
    paths: list[list[str]] = []

    def other(field_id: int, kind: int) -> bool:
        if field_id != 3:
            return False
        paths.append(r.texts(kind, "path_in_schema"))
        return True

    values = r.struct(_COLUMN_META_DATA, other)
    r.require(values, "type", "codec", "num_values", "total_uncompressed_size", "total_compressed_size",
              "data_page_offset")
    if not paths:
        raise r.fail("the required field path_in_schema is missing")
    return _Chunk(values["type"], paths[0], values["codec"], values["num_values"], values["total_uncompressed_size"],
                  values["total_compressed_size"], values["data_page_offset"], values.get("dictionary_page_offset"))


# --- Schema and row groups ---------------------------------------------------------------------


def _leaves(schema: list[_SchemaElement], where: str) -> list[_SchemaElement]:
    """The root's children, every one a flat, uniquely named, required or optional column."""
    root, leaves = schema[0], schema[1:]
    if root.physical is not None or root.num_children is None:
        raise ManifestError(f"{where}: the schema's root is a column, not a group")
    seen: set[str] = set()
    for leaf in leaves:
        if leaf.physical is None or leaf.num_children:  # a leaf may carry num_children = 0
            raise ManifestError(f"{where}: column {_show(leaf.name)} is a group; nested schemas are refused")
        if leaf.repetition is None:
            raise ManifestError(f"{where}: column {_show(leaf.name)} has no repetition_type")
        if leaf.repetition not in (_REQUIRED, _OPTIONAL):
            raise ManifestError(f"{where}: column {_show(leaf.name)} is repeated (a list); nested schemas are refused")
        if leaf.name in seen:
            raise ManifestError(f"{where}: the schema names column {_show(leaf.name)} twice")
        seen.add(leaf.name)
    if root.num_children != len(leaves):
        raise ManifestError(f"{where}: the schema's root claims {root.num_children} columns but {len(leaves)} follow it")
    return leaves


def _check_row_groups(footer: _Footer, leaves: list[_SchemaElement], where: str) -> None:
    """Every row group has the schema's columns in order, each chunk inside the column data."""
    total = 0
    for g, group in enumerate(footer.row_groups):
        at = f"{where}: row group {g}"
        if group.num_rows < 0:
            raise ManifestError(f"{at} claims {group.num_rows} rows")
        total += group.num_rows
        if len(group.chunks) != len(leaves):
            raise ManifestError(f"{at} has {len(group.chunks)} column chunks but the schema {len(leaves)} columns")
        for k, (leaf, chunk) in enumerate(zip(leaves, group.chunks)):
            column = f"{at} column {_show(leaf.name)}"
            if chunk.path != [leaf.name]:
                shown = ".".join(chunk.path)
                raise ManifestError(f"{at}: column chunk {k} is for {_show(shown)}, not the schema's {_show(leaf.name)}")
            if chunk.physical != leaf.physical:
                raise ManifestError(f"{column}: the chunk's type {_physical_name(chunk.physical)} is not the schema's "
                                    f"{_physical_name(leaf.physical)}")
            if chunk.codec not in CODECS:
                codec = "LZO" if chunk.codec == 3 else f"codec {chunk.codec}"
                raise ManifestError(f"{column} is compressed with {codec}, which polars cannot read")
            if chunk.num_values != group.num_rows:
                raise ManifestError(f"{column} claims {chunk.num_values} values but the row group {group.num_rows} rows")
            _check_chunk_bytes(chunk, footer.start, column)
    if total != footer.num_rows:
        raise ManifestError(f"{where}: footer claims {footer.num_rows} rows but its {len(footer.row_groups)} row groups "
                            f"hold {total}")


def _physical_name(physical: int | None) -> str:
    if physical is None:
        return "none"
    if 0 <= physical < len(PHYSICAL_TYPES):
        return PHYSICAL_TYPES[physical]
    return f"type {physical}"


def _chunk_start(chunk: _Chunk) -> int:
    """Where a decoder starts reading the chunk: its dictionary page when it declares one."""
    return chunk.data_page_offset if chunk.dictionary_page_offset is None else chunk.dictionary_page_offset


def _check_chunk_bytes(chunk: _Chunk, footer_start: int, column: str) -> None:
    if chunk.total_compressed_size < 0 or chunk.total_uncompressed_size < 0:
        raise ManifestError(f"{column}: negative total size ({chunk.total_compressed_size} compressed, "
                            f"{chunk.total_uncompressed_size} uncompressed)")
    if chunk.total_compressed_size == 0:  # no pages (an empty row group): where it "starts" is moot
        return
    start = _chunk_start(chunk)
    end = start + chunk.total_compressed_size
    if start < 4 or end > footer_start:
        raise ManifestError(f"{column}: the chunk claims bytes [{start}, {end}), outside the column data "
                            f"[4, {footer_start})")


# --- Page headers ------------------------------------------------------------------------------


@dataclass
class _PageTotals:
    decoded: int = 0
    dictionary: int = 0
    pages: int = 0


@dataclass(frozen=True)
class _Page:
    kind: int
    uncompressed_size: int
    compressed_size: int
    num_values: int
    stored_raw: bool  # the page body is not compressed, so both sizes must agree


_PAGE_HEADER = {1: ("type", _I32), 2: ("uncompressed_page_size", _I32), 3: ("compressed_page_size", _I32)}
_PAGE_TYPE_NAMES = {_DATA_PAGE: "DATA_PAGE", 1: "INDEX_PAGE", _DICTIONARY_PAGE: "DICTIONARY_PAGE",
                    _DATA_PAGE_V2: "DATA_PAGE_V2"}
#: PageHeader's per-type headers by field id: their names and the fields read from them.
_SUBHEADERS: dict[int, tuple[str, dict[int, tuple[str, int]]]] = {
    5: ("data_page_header", {1: ("num_values", _I32)}),
    6: ("index_page_header", {}),
    7: ("dictionary_page_header", {1: ("num_values", _I32)}),
    8: ("data_page_header_v2", {1: ("num_values", _I32), 2: ("num_nulls", _I32), 3: ("num_rows", _I32),
                                5: ("definition_levels_byte_length", _I32),
                                6: ("repetition_levels_byte_length", _I32), 7: ("is_compressed", _BOOL)}),
}
#: The per-type header each page type must carry (and no other).
_SUBHEADER_OF = {_DATA_PAGE: 5, _DICTIONARY_PAGE: 7, _DATA_PAGE_V2: 8}


def _page_header(r: _CompactReader) -> _Page:
    subheaders: dict[int, dict[str, int]] = {}

    def other(field_id: int, kind: int) -> bool:
        if field_id not in _SUBHEADERS:
            return False
        name, fields = _SUBHEADERS[field_id]
        r.expect(kind, _STRUCT, name)
        subheaders[field_id] = r.struct(fields)
        return True

    values = r.struct(_PAGE_HEADER, other)
    r.require(values, "type", "uncompressed_page_size", "compressed_page_size")
    kind = values["type"]
    if kind not in _SUBHEADER_OF:
        raise r.fail(f"page type {_PAGE_TYPE_NAMES.get(kind, kind)} is not a data or dictionary page")
    field_id = _SUBHEADER_OF[kind]
    if set(subheaders) != {field_id}:
        raise r.fail(f"a {_PAGE_TYPE_NAMES[kind]} page must carry its {_SUBHEADERS[field_id][0]} and no other "
                     "page header")
    uncompressed, compressed = values["uncompressed_page_size"], values["compressed_page_size"]
    if uncompressed < 0 or compressed < 0:
        raise r.fail(f"negative page size ({compressed} compressed, {uncompressed} uncompressed)")
    sub = subheaders[field_id]
    r.require(sub, "num_values")
    num_values = sub["num_values"]
    if num_values < 0:
        raise r.fail(f"the page claims {num_values} values")
    stored_raw = False
    if kind == _DATA_PAGE_V2:
        r.require(sub, "num_nulls", "num_rows", "definition_levels_byte_length", "repetition_levels_byte_length")
        if sub["num_rows"] != num_values or not 0 <= sub["num_nulls"] <= num_values:
            raise r.fail(f"a flat column's page has {num_values} values, {sub['num_rows']} rows and "
                         f"{sub['num_nulls']} nulls")
        levels = sub["definition_levels_byte_length"]
        if sub["repetition_levels_byte_length"] != 0 or not 0 <= levels <= min(compressed, uncompressed):
            raise r.fail(f"level lengths ({levels} definition, {sub['repetition_levels_byte_length']} repetition) "
                         f"do not fit a flat column's page of {compressed} bytes")
        stored_raw = sub.get("is_compressed", 1) == 0
    return _Page(kind, uncompressed, compressed, num_values, stored_raw)


def _walk_pages(data: memoryview, chunk: _Chunk, column: str, pages_left: int, totals: _PageTotals) -> int:
    """Read every page header of ``chunk``, check them against its footer entry, add them to
    ``totals``; returns the number of pages read (refused beyond ``pages_left``)."""
    start = _chunk_start(chunk)
    end = start + chunk.total_compressed_size  # inside [4, footer_start): _check_chunk_bytes
    pos = start
    pages = values = uncompressed = 0
    first_data_page = True
    while pos < end:
        if pages >= pages_left:
            raise ManifestError(f"{column}: the inspected columns have more than {MAX_PAGES} pages")
        reader = _CompactReader(data, pos, end, column, f"page header at byte {pos}")
        page = _page_header(reader)
        header_bytes = reader.pos - pos
        if page.compressed_size > end - reader.pos:
            raise ManifestError(f"{column}: the page at byte {pos} claims {page.compressed_size} bytes, past the "
                                f"chunk's end at byte {end}")
        if page.kind == _DICTIONARY_PAGE:
            if pages:
                raise ManifestError(f"{column}: the dictionary page at byte {pos} is not the chunk's first page")
            totals.dictionary += page.uncompressed_size
        else:
            # Without a dictionary_page_offset the chunk starts at data_page_offset, whatever page is there.
            if first_data_page and chunk.dictionary_page_offset is not None and pos != chunk.data_page_offset:
                raise ManifestError(f"{column}: the first data page is at byte {pos}, not at data_page_offset "
                                    f"{chunk.data_page_offset}")
            first_data_page = False
            values += page.num_values
        if (chunk.codec == _UNCOMPRESSED or page.stored_raw) and page.uncompressed_size != page.compressed_size:
            raise ManifestError(f"{column}: the uncompressed page at byte {pos} claims {page.uncompressed_size} "
                                f"decoded bytes but stores {page.compressed_size}")
        uncompressed += header_bytes + page.uncompressed_size
        totals.decoded += page.uncompressed_size
        pages += 1
        pos = reader.pos + page.compressed_size
    # The walk ended exactly at ``end``, so its headers and pages add up to total_compressed_size.
    if values != chunk.num_values:
        raise ManifestError(f"{column}: its data pages hold {values} values but the footer claims {chunk.num_values}")
    if uncompressed != chunk.total_uncompressed_size:
        raise ManifestError(f"{column}: its page headers add up to {uncompressed} uncompressed bytes but the footer "
                            f"claims {chunk.total_uncompressed_size}")
    totals.pages += pages
    return pages
