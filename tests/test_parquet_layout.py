"""The Parquet layout inspector: honest files from polars and pyarrow read right; lying, truncated,
corrupted and deeply nested ones refused with a ManifestError, quickly, and nothing else raised.

Lies are made with the small Thrift compact-protocol codec below (written for these tests, for
trusted input only): take a file's footer or a page header apart, change one field, put it back.
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

import wmaudit.release.parquet as parquet_module
from wmaudit.release.manifest import ManifestError
from wmaudit.release.parquet import MAX_DEPTH, MAX_FOOTER_BYTES, ColumnLayout, ParquetLayout, inspect_parquet

WHERE = "arrays/rows.parquet"

# --- Thrift compact protocol, both ways (test-side) -------------------------------------------

BOOL_TRUE, BOOL_FALSE, I8, I16, I32, I64, DOUBLE, BINARY, LIST, SET, MAP, STRUCT = range(1, 13)
#: A struct is a list of [field id, compact type, value]; a list or set is (element type, [values]);
#: a map (key type, value type, [(key, value)]); a bool field's value is True/False.
Struct = list[list[Any]]


def read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, pos


def unzigzag(n: int) -> int:
    return (n >> 1) ^ -(n & 1)


def varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def zigzag(n: int) -> bytes:
    return varint((n << 1) ^ (n >> 63))


def decode_value(buf: bytes, pos: int, kind: int) -> tuple[Any, int]:
    if kind in (BOOL_TRUE, BOOL_FALSE, I8):
        return buf[pos], pos + 1
    if kind in (I16, I32, I64):
        raw, pos = read_varint(buf, pos)
        return unzigzag(raw), pos
    if kind == DOUBLE:
        return bytes(buf[pos : pos + 8]), pos + 8
    if kind == BINARY:
        n, pos = read_varint(buf, pos)
        return bytes(buf[pos : pos + n]), pos + n
    if kind in (LIST, SET):
        header = buf[pos]
        pos += 1
        n, element = header >> 4, header & 0x0F
        if n == 15:
            n, pos = read_varint(buf, pos)
        items = []
        for _ in range(n):
            item, pos = decode_value(buf, pos, element)
            items.append(item)
        return (element, items), pos
    if kind == MAP:
        n, pos = read_varint(buf, pos)
        if not n:
            return (0, 0, []), pos
        key, value = buf[pos] >> 4, buf[pos] & 0x0F
        pos += 1
        entries = []
        for _ in range(n):
            k, pos = decode_value(buf, pos, key)
            v, pos = decode_value(buf, pos, value)
            entries.append((k, v))
        return (key, value, entries), pos
    assert kind == STRUCT
    return decode_struct(buf, pos)


def decode_struct(buf: bytes, pos: int) -> tuple[Struct, int]:
    fields: Struct = []
    last = 0
    while True:
        header = buf[pos]
        pos += 1
        if header == 0:
            return fields, pos
        kind, delta = header & 0x0F, header >> 4
        if delta:
            fid = last + delta
        else:
            raw, pos = read_varint(buf, pos)
            fid = unzigzag(raw)
        last = fid
        if kind in (BOOL_TRUE, BOOL_FALSE):
            fields.append([fid, kind, kind == BOOL_TRUE])
        else:
            value, pos = decode_value(buf, pos, kind)
            fields.append([fid, kind, value])


def encode_value(kind: int, value: Any) -> bytes:
    if kind in (BOOL_TRUE, BOOL_FALSE, I8):
        return bytes([value & 0xFF])
    if kind in (I16, I32, I64):
        return zigzag(value)
    if kind == DOUBLE:
        return value
    if kind == BINARY:
        return varint(len(value)) + value
    if kind in (LIST, SET):
        element, items = value
        head = bytes([len(items) << 4 | element]) if len(items) < 15 else bytes([0xF0 | element]) + varint(len(items))
        return head + b"".join(encode_value(element, item) for item in items)
    if kind == MAP:
        key, val, entries = value
        if not entries:
            return b"\x00"
        return varint(len(entries)) + bytes([key << 4 | val]) + b"".join(
            encode_value(key, k) + encode_value(val, v) for k, v in entries)
    assert kind == STRUCT
    return encode_struct(value)


def encode_struct(fields: Struct) -> bytes:
    out = bytearray()
    last = 0
    for fid, kind, value in fields:
        if kind in (BOOL_TRUE, BOOL_FALSE):
            kind = BOOL_TRUE if value else BOOL_FALSE
        out += bytes([(fid - last) << 4 | kind]) if 0 < fid - last <= 15 else bytes([kind]) + zigzag(fid)
        last = fid
        if kind not in (BOOL_TRUE, BOOL_FALSE):
            out += encode_value(kind, value)
    out.append(0)
    return bytes(out)


def field(struct: Struct, fid: int) -> list[Any]:
    return next(f for f in struct if f[0] == fid)


def split_footer(data: bytes) -> tuple[bytes, Struct]:
    length = int.from_bytes(data[-8:-4], "little")
    start = len(data) - 8 - length
    meta, end = decode_struct(data, start)
    assert end == len(data) - 8
    return data[:start], meta


def join_footer(body: bytes, meta: Struct | bytes) -> bytes:
    footer = meta if isinstance(meta, bytes) else encode_struct(meta)
    return body + footer + len(footer).to_bytes(4, "little") + b"PAR1"


def row_group(meta: Struct, g: int) -> Struct:
    return field(meta, 4)[2][1][g]


def chunk_meta(meta: Struct, g: int, k: int) -> Struct:
    return field(field(row_group(meta, g), 1)[2][1][k], 3)[2]


def page_positions(data: bytes, g: int, k: int) -> list[int]:
    """Where each page header of row group ``g``'s column ``k`` starts."""
    _, meta = split_footer(data)
    cm = chunk_meta(meta, g, k)
    dictionary = [f[2] for f in cm if f[0] == 11]
    pos = dictionary[0] if dictionary else field(cm, 9)[2]
    end = pos + field(cm, 7)[2]
    found = []
    while pos < end:
        found.append(pos)
        header, body = decode_struct(data, pos)
        pos = body + field(header, 3)[2]
    return found


def patch_page_header(data: bytes, pos: int, change: Any) -> bytes:
    """``data`` with the page header at ``pos`` changed by ``change(header)``, re-encoded to the
    same length (so nothing else in the file moves)."""
    header, end = decode_struct(data, pos)
    change(header)
    new = encode_struct(header)
    assert len(new) == end - pos, "pick a value whose varint has the same length"
    return data[:pos] + new + data[end:]


def same_width(old: int, new: int) -> int:
    """``new``, moved toward ``old`` until its zigzag varint is as long as ``old``'s."""
    while len(zigzag(new)) != len(zigzag(old)):
        new += 1 if new < old else -1
    assert new != old
    return new


def with_footer_change(data: bytes, change: Any) -> bytes:
    body, meta = split_footer(data)
    change(meta)
    return join_footer(body, meta)


# --- Files --------------------------------------------------------------------------------------


def sample_frame(n: int, seed: int = 0) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    return pl.DataFrame({
        "bank": [f"bank-{k % 3}" for k in range(n)],
        "x": rng.random(n),
        "score": rng.random(n).astype(np.float32),
        "state": rng.permutation(n).astype(np.int64),
        "maybe": pl.Series([None if k % 4 == 0 else float(k) for k in range(n)], dtype=pl.Float64),
    })


def polars_bytes(frame: pl.DataFrame, **options: Any) -> bytes:
    out = io.BytesIO()
    frame.write_parquet(out, **options)
    return out.getvalue()


def pyarrow_bytes(table: pa.Table, **options: Any) -> bytes:
    out = io.BytesIO()
    pq.write_table(table, out, **options)
    return out.getvalue()


@pytest.fixture(scope="module")
def polars_file() -> bytes:
    return polars_bytes(sample_frame(3000), compression="zstd", row_group_size=1000)


@pytest.fixture(scope="module")
def pyarrow_file() -> bytes:
    """Dictionary-encoded, version-1 pages, a few per chunk, uncompressed page bodies."""
    return pyarrow_bytes(sample_frame(3000).to_arrow(), compression="none", row_group_size=1000,
                         data_page_size=256, write_batch_size=64, use_dictionary=True)


def refused(data: bytes, *, columns: Any = None, match: str | None = None) -> str:
    """The message of the ManifestError ``inspect_parquet`` raises on ``data``, within 2 s."""
    start = time.perf_counter()
    with pytest.raises(ManifestError) as caught:
        inspect_parquet(data, where=WHERE, columns=sample_frame(0).columns if columns is None else columns)
    assert time.perf_counter() - start < 2.0
    message = str(caught.value)
    assert message.startswith(f"{WHERE}: ") and "\n" not in message
    if match is not None:
        assert match in message, message
    return message


# --- Honest files ---------------------------------------------------------------------------------

KINDS = {"f64": (pl.Float64, pa.float64(), "DOUBLE", None), "f32": (pl.Float32, pa.float32(), "FLOAT", None),
         "i64": (pl.Int64, pa.int64(), "INT64", None), "str": (pl.String, pa.string(), "BYTE_ARRAY", "STRING")}


def column_values(kind: str, n: int, rng: np.random.Generator) -> tuple[list[Any], int]:
    """``n`` distinct values of ``kind`` and their plain size in bytes (strings without lengths)."""
    if kind == "f64":
        values = (rng.permutation(n) + rng.random()).tolist()
    elif kind == "f32":
        values = (rng.permutation(n).astype(np.float32) + np.float32(0.5)).tolist()
    elif kind == "i64":
        values = (rng.permutation(n).astype(np.int64) * 7_919_007_001 - 2**60).tolist()
    else:
        values = [f"{k}-{'é' * int(rng.integers(0, 12))}" for k in rng.permutation(n)]
        return values, sum(len(v.encode()) for v in values)
    return values, n * (4 if kind == "f32" else 8)


@st.composite
def honest_files(draw: st.DrawFn) -> tuple[bytes, dict[str, tuple[str, bool, int]], int]:
    """A file written by polars or pyarrow, its columns (kind, nullable, plain bytes of the
    non-null values) and its row count."""
    n = draw(st.integers(0, 3000))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    specs = draw(st.lists(st.tuples(st.sampled_from(sorted(KINDS)), st.booleans()), min_size=1, max_size=5))
    columns: dict[str, tuple[str, bool, int]] = {}
    arrays: dict[str, list[Any]] = {}
    for k, (kind, nullable) in enumerate(specs):
        values, plain = column_values(kind, n, rng)
        if nullable:
            keep = rng.random(n) < 0.7
            plain = plain * int(keep.sum()) // max(n, 1) if kind != "str" else sum(
                len(v.encode()) for v, kept in zip(values, keep) if kept)
            values = [v if kept else None for v, kept in zip(values, keep)]
        name = f"{kind}.{k}"
        columns[name] = (kind, nullable, plain)
        arrays[name] = values
    if draw(st.booleans()):
        frame = pl.DataFrame({name: pl.Series(values, dtype=KINDS[columns[name][0]][0]) for name, values in arrays.items()})
        data = polars_bytes(frame, compression=draw(st.sampled_from(["lz4", "uncompressed", "snappy", "gzip", "brotli",
                                                                     "zstd"])),
                            statistics=draw(st.booleans()), row_group_size=draw(st.sampled_from([None, 1, 97, 1000])),
                            data_page_size=draw(st.sampled_from([None, 512, 8192])))
    else:
        schema = pa.schema([pa.field(name, KINDS[columns[name][0]][1], nullable=columns[name][1]) for name in arrays])
        table = pa.table({name: pa.array(values, type=schema.field(name).type) for name, values in arrays.items()},
                         schema=schema)
        data = pyarrow_bytes(table, compression=draw(st.sampled_from(["none", "snappy", "gzip", "brotli", "zstd", "lz4"])),
                             data_page_version=draw(st.sampled_from(["1.0", "2.0"])),
                             use_dictionary=draw(st.booleans()), data_page_size=draw(st.sampled_from([64, 1024, 2**20])),
                             write_batch_size=draw(st.sampled_from([16, 1024])),
                             row_group_size=draw(st.sampled_from([None, 50, 1000])),
                             write_statistics=draw(st.booleans()))
    return data, columns, n


@given(honest_files(), st.data())
def test_honest_files_are_read_right(case: tuple[bytes, dict[str, tuple[str, bool, int]], int], data: st.DataObject) -> None:
    raw, columns, n = case
    inspected = data.draw(st.sets(st.sampled_from(sorted(columns))))
    layout = inspect_parquet(raw, where=WHERE, columns=inspected)
    oracle = pq.ParquetFile(io.BytesIO(raw))  # pyarrow's own reading of the same metadata
    assert isinstance(layout, ParquetLayout)
    assert layout.rows == n == oracle.metadata.num_rows
    assert layout.row_groups == oracle.metadata.num_row_groups
    assert list(layout.columns) == list(columns)
    for k, (name, (kind, nullable, plain)) in enumerate(columns.items()):
        column = layout.columns[name]
        _, _, physical, logical = KINDS[kind]
        assert column.name == name and column.physical == physical and column.logical == logical
        assert column.physical == oracle.schema.column(k).physical_type
        assert column.optional == (oracle.schema.column(k).max_definition_level == 1)
        if nullable:
            assert column.optional
        if name in inspected:
            assert column.decoded_bytes >= plain
            assert 0 <= column.dictionary_bytes <= column.decoded_bytes
            assert column.pages >= (layout.row_groups if n else 0)
        else:
            assert (column.decoded_bytes, column.dictionary_bytes, column.pages) == (0, 0, 0)
    if inspected:  # and polars decodes what was inspected
        assert pl.read_parquet(io.BytesIO(raw), columns=sorted(inspected)).height == n


def test_layout_of_a_known_file(pyarrow_file: bytes) -> None:
    layout = inspect_parquet(memoryview(pyarrow_file), where=WHERE, columns=["x", "maybe"])
    assert (layout.rows, layout.row_groups) == (3000, 3)
    assert layout.columns["bank"] == ColumnLayout("bank", "BYTE_ARRAY", "STRING", True, 0, 0, 0)
    x = layout.columns["x"]
    metadata = pq.ParquetFile(io.BytesIO(pyarrow_file)).metadata
    chunks = [metadata.row_group(g).column(1) for g in range(3)]
    assert x.pages == sum(len(page_positions(pyarrow_file, g, 1)) for g in range(3)) > 3
    assert x.dictionary_bytes == 3000 * 8  # distinct doubles: the dictionaries hold every value
    assert x.decoded_bytes < sum(c.total_uncompressed_size for c in chunks)  # page headers are not counted


def test_the_test_codec_round_trips(polars_file: bytes, pyarrow_file: bytes) -> None:
    for data in (polars_file, pyarrow_file):
        body, meta = split_footer(data)
        assert join_footer(body, meta) == data
        for pos in page_positions(data, 1, 0):
            header, end = decode_struct(data, pos)
            assert encode_struct(header) == data[pos:end]


# --- Lies in the footer ---------------------------------------------------------------------------


def test_footer_total_uncompressed_size_lie(polars_file: bytes) -> None:
    def lie(meta: Struct) -> None:
        field(chunk_meta(meta, 1, 1), 6)[2] += 1

    message = refused(with_footer_change(polars_file, lie), match="row group 1 column 'x'")
    assert "uncompressed bytes but the footer claims" in message
    inspect_parquet(with_footer_change(polars_file, lie), where=WHERE, columns=["bank"])  # not walked: not checked


def test_footer_total_compressed_size_lie(pyarrow_file: bytes) -> None:
    def shorter(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 2), 7)[2] -= 1

    def longer(meta: Struct) -> None:
        field(chunk_meta(meta, 2, 2), 7)[2] += 7

    refused(with_footer_change(pyarrow_file, shorter), match="row group 0 column 'score'")
    refused(with_footer_change(pyarrow_file, longer), match="row group 2 column 'score'")


def test_footer_value_and_row_counts(polars_file: bytes) -> None:
    def values(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 3), 5)[2] += 1

    def rows(meta: Struct) -> None:
        field(meta, 3)[2] += 1

    def group_rows(meta: Struct) -> None:
        field(row_group(meta, 2), 3)[2] -= 1

    refused(with_footer_change(polars_file, values), match="column 'state' claims 1001 values")
    refused(with_footer_change(polars_file, rows), match="footer claims 3001 rows")
    refused(with_footer_change(polars_file, group_rows), match="row group 2")


def test_column_chunk_in_another_file(polars_file: bytes) -> None:
    def elsewhere(meta: Struct) -> None:
        field(row_group(meta, 0), 1)[2][1][2].insert(0, [1, BINARY, b"../../etc/other.parquet"])

    refused(with_footer_change(polars_file, elsewhere), match="another file")


def test_chunk_bytes_outside_the_column_data(polars_file: bytes) -> None:
    def before(meta: Struct) -> None:
        assert not any(f[0] == 11 for f in chunk_meta(meta, 0, 1))  # no dictionary page
        field(chunk_meta(meta, 0, 1), 9)[2] = 2

    def dictionary_before_the_file(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 0), 11)[2] = 0

    def dictionary_after_data(meta: Struct) -> None:  # polars would start reading there
        cm = chunk_meta(meta, 0, 0)
        field(cm, 11)[2] = field(cm, 9)[2] + 1

    def into_footer(meta: Struct) -> None:
        field(chunk_meta(meta, 2, 4), 7)[2] += 10**6

    refused(with_footer_change(polars_file, before), match="outside the column data")
    refused(with_footer_change(polars_file, dictionary_before_the_file), match="outside the column data")
    refused(with_footer_change(polars_file, dictionary_after_data), match="row group 0 column 'bank'")
    refused(with_footer_change(polars_file, into_footer), match="outside the column data")


def test_codec_polars_cannot_read(polars_file: bytes) -> None:
    def lzo(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 1), 4)[2] = 3

    def unknown(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 1), 4)[2] = 99

    refused(with_footer_change(polars_file, lzo), match="LZO")
    refused(with_footer_change(polars_file, unknown), match="codec 99")


def test_schema_the_row_groups_do_not_match(polars_file: bytes) -> None:
    def swapped(meta: Struct) -> None:
        chunks = field(row_group(meta, 1), 1)[2][1]
        chunks[0], chunks[1] = chunks[1], chunks[0]

    def renamed_path(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 1), 3)[2] = (BINARY, [b"x", b"inner"])

    def missing_chunk(meta: Struct) -> None:
        field(row_group(meta, 0), 1)[2][1].pop()

    def duplicate(meta: Struct) -> None:
        field(field(meta, 2)[2][1][3], 4)[2] = b"x"  # 'score' renamed 'x', in the schema and its chunks
        for g in range(3):
            field(chunk_meta(meta, g, 2), 3)[2] = (BINARY, [b"x"])

    def wrong_type(meta: Struct) -> None:
        field(chunk_meta(meta, 0, 1), 1)[2] = 4  # FLOAT, where the schema says DOUBLE

    refused(with_footer_change(polars_file, swapped), match="row group 1: column chunk 0 is for 'x'")
    refused(with_footer_change(polars_file, renamed_path), match="'x.inner'")
    refused(with_footer_change(polars_file, missing_chunk), match="has 4 column chunks")
    refused(with_footer_change(polars_file, duplicate), match="names column 'x' twice")
    refused(with_footer_change(polars_file, wrong_type), match="FLOAT is not the schema's DOUBLE")


def test_nested_and_repeated_columns_are_refused() -> None:
    table = pa.table({"a": [1.0, 2.0], "s": [{"u": 1, "v": "w"}, {"u": 2, "v": "z"}]})
    refused(pyarrow_bytes(table), columns=[], match="column 's' is a group")
    table = pa.table({"a": [1.0, 2.0], "l": [[1, 2], []]})
    refused(pyarrow_bytes(table), columns=[], match="nested schemas are refused")

    def repeated(meta: Struct) -> None:
        field(field(meta, 2)[2][1][1], 3)[2] = 2

    refused(with_footer_change(polars_bytes(sample_frame(10)), repeated), columns=[], match="is repeated")

    def uncounted(meta: Struct) -> None:
        field(field(meta, 2)[2][1][0], 5)[2] = 4

    refused(with_footer_change(polars_bytes(sample_frame(10)), uncounted), columns=[], match="root claims 4 columns")


def test_string_annotations_must_agree() -> None:
    data = polars_bytes(sample_frame(10))

    def conflict(meta: Struct) -> None:
        bank = field(meta, 2)[2][1][1]
        bank[:] = [f for f in bank if f[0] != 10] + [[10, STRUCT, [[12, STRUCT, []]]]]  # JSON, with converted UTF8

    assert inspect_parquet(data, where=WHERE).columns["bank"].logical == "STRING"
    refused(with_footer_change(data, conflict), columns=[], match="logicalType JSON but converted_type STRING")


def test_unknown_columns_and_unknown_fields(polars_file: bytes) -> None:
    refused(polars_file, columns=["x", "no-such\ncolumn"], match="has no column 'no-such\\ncolumn'")

    def future_fields(meta: Struct) -> None:  # fields a newer writer might add are skipped
        meta.append([200, MAP, (BINARY, LIST, [(b"k", (I32, [1, 2, 3]))])])
        field(row_group(meta, 0), 1)[2][1][0].append([77, SET, (DOUBLE, [b"\0" * 8])])
        chunk_meta(meta, 1, 1).append([99, STRUCT, [[1, BOOL_TRUE, True], [2, I8, 5], [300, I16, -4]]])

    changed = with_footer_change(polars_file, future_fields)
    assert inspect_parquet(changed, where=WHERE, columns=["x"]) == inspect_parquet(polars_file, where=WHERE, columns=["x"])


def test_encrypted_files_are_refused(polars_file: bytes) -> None:
    refused(polars_file[:-4] + b"PARE", match="encrypted")

    def plaintext_footer(meta: Struct) -> None:
        meta.append([8, STRUCT, [[1, STRUCT, []]]])

    refused(with_footer_change(polars_file, plaintext_footer), match="encrypted")


def test_fields_given_twice_or_of_the_wrong_type(polars_file: bytes) -> None:
    def twice(meta: Struct) -> None:
        cm = chunk_meta(meta, 0, 1)
        cm.append(list(field(cm, 6)))  # total_uncompressed_size again (long-form header: id goes back)

    def wrong_type(meta: Struct) -> None:
        field(meta, 3)[1] = I32

    refused(with_footer_change(polars_file, twice), match="field 6 appears twice")
    refused(with_footer_change(polars_file, wrong_type), match="num_rows is a Thrift i32, expected i64")


# --- Lies in the page headers ------------------------------------------------------------------------


def test_page_header_uncompressed_size_lie(polars_file: bytes, pyarrow_file: bytes) -> None:
    for data, k in ((polars_file, 1), (pyarrow_file, 1), (pyarrow_file, 0)):
        for pos in page_positions(data, 1, k)[:2]:
            for smaller in (True, False):
                def lie(header: Struct) -> None:
                    size = field(header, 2)[2]
                    field(header, 2)[2] = same_width(size, size // 2 if smaller else size * 2)

                name = sample_frame(0).columns[k]
                message = refused(patch_page_header(data, pos, lie), columns=[name],
                                  match=f"row group 1 column {name!r}")
                assert "uncompressed" in message


def test_page_header_value_count_lie(pyarrow_file: bytes) -> None:
    data_pages = page_positions(pyarrow_file, 0, 3)[1:]  # after the dictionary page

    def lie(header: Struct) -> None:
        sub = field(header, 5)[2]
        field(sub, 1)[2] += 1

    refused(patch_page_header(pyarrow_file, data_pages[-1], lie), columns=["state"],
            match="data pages hold 1001 values but the footer claims 1000")


def test_page_header_compressed_size_and_type_lies(pyarrow_file: bytes) -> None:
    pos = page_positions(pyarrow_file, 0, 1)[1]

    def longer(header: Struct) -> None:
        field(header, 3)[2] += 1

    def index_page(header: Struct) -> None:
        field(header, 1)[2] = 1

    def negative(header: Struct) -> None:
        field(header, 2)[2] = -field(header, 2)[2]

    def second_dictionary(header: Struct) -> None:
        field(header, 1)[2] = 2
        field(header, 5)[0] = 7

    refused(patch_page_header(pyarrow_file, pos, longer), columns=["x"], match="row group 0 column 'x'")
    refused(patch_page_header(pyarrow_file, pos, index_page), columns=["x"], match="INDEX_PAGE")
    refused(patch_page_header(pyarrow_file, pos, negative), columns=["x"], match="negative page size")
    refused(patch_page_header(pyarrow_file, pos, second_dictionary), columns=["x"], match="not the chunk's first page")


def test_data_page_v2_lies() -> None:
    data = pyarrow_bytes(sample_frame(1000).to_arrow(), data_page_version="2.0", compression="zstd",
                         use_dictionary=False, data_page_size=1024, write_batch_size=64)
    pos = page_positions(data, 0, 4)[1]  # a page of the nullable column 'maybe'
    assert field(decode_struct(data, pos)[0], 1)[2] == 3  # DATA_PAGE_V2

    def nulls(header: Struct) -> None:
        field(field(header, 8)[2], 2)[2] = -1

    def rows(header: Struct) -> None:
        sub = field(header, 8)[2]
        field(sub, 3)[2] = same_width(field(sub, 3)[2], field(sub, 3)[2] - 1)

    def levels(header: Struct) -> None:
        field(field(header, 8)[2], 5)[2] = -1

    def repetition(header: Struct) -> None:
        field(field(header, 8)[2], 6)[2] = 1

    def stored_raw(header: Struct) -> None:
        assert field(header, 2)[2] != field(header, 3)[2]
        field(field(header, 8)[2], 7)[2] = False  # is_compressed = false, yet it is

    inspect_parquet(data, where=WHERE, columns=["maybe"])
    refused(patch_page_header(data, pos, nulls), columns=["maybe"], match="nulls")
    refused(patch_page_header(data, pos, rows), columns=["maybe"], match="rows")
    refused(patch_page_header(data, pos, levels), columns=["maybe"], match="level lengths")
    refused(patch_page_header(data, pos, repetition), columns=["maybe"], match="level lengths")
    alone = pyarrow_bytes(sample_frame(1000).select("maybe").to_arrow(), data_page_version="2.0", compression="zstd",
                          use_dictionary=False)
    refused(relaid(alone, page_positions(alone, 0, 0)[0], stored_raw), columns=["maybe"],
            match="decoded bytes but stores")


def relaid(data: bytes, pos: int, change: Any) -> bytes:
    """``data`` (one row group of one column) with the page header at ``pos`` changed by
    ``change(header)`` and re-encoded at any length, and the footer's totals made to agree."""
    body, meta = split_footer(data)
    header, end = decode_struct(data, pos)
    old = field(header, 2)[2]
    change(header)
    new = encode_struct(header)
    shift = len(new) - (end - pos)
    cm = chunk_meta(meta, 0, 0)
    field(cm, 7)[2] += shift
    field(cm, 6)[2] += shift + field(header, 2)[2] - old
    return join_footer(body[:pos] + new + body[end:], meta)


def test_a_consistent_lie_is_what_decoded_bytes_reports() -> None:
    """Polars allocates what a page header claims (docs: the caller's limit is what bounds it), so
    a footer and page headers that agree on a lie must report the lie."""
    table = pa.table({"x": np.zeros(20_000)})
    data = pyarrow_bytes(table, compression="snappy", use_dictionary=False, write_statistics=False)
    (pos,) = page_positions(data, 0, 0)
    honest = inspect_parquet(data, where=WHERE, columns=["x"]).columns["x"].decoded_bytes
    assert honest == 20_000 * 8 + 8  # plain doubles, plus pyarrow's 8 bytes of definition levels
    def claim(header: Struct) -> None:
        field(header, 2)[2] = 2**31 - 1

    lie = relaid(data, pos, claim)
    assert inspect_parquet(lie, where=WHERE, columns=["x"]).columns["x"].decoded_bytes == 2**31 - 1


def test_page_budget(pyarrow_file: bytes, monkeypatch: pytest.MonkeyPatch) -> None:
    pages = inspect_parquet(pyarrow_file, where=WHERE, columns=["x"]).columns["x"].pages
    monkeypatch.setattr(parquet_module, "MAX_PAGES", pages - 1)
    refused(pyarrow_file, columns=["x"], match=f"more than {pages - 1} pages")
    inspect_parquet(pyarrow_file, where=WHERE, columns=["bank"])


# --- Broken files, random damage, hostile Thrift -------------------------------------------------------


def test_truncated_and_misframed_files(polars_file: bytes) -> None:
    refused(b"", match="too short")
    refused(polars_file[:11], match="too short")
    refused(polars_file[:-1], match="no PAR1")
    refused(b"XXXX" + polars_file[4:], match="no PAR1")
    size = len(polars_file)
    for length in (size - 11, size, 2**32 - 1):
        refused(polars_file[:-8] + length.to_bytes(4, "little") + b"PAR1")
    refused(polars_file[:-8] + (MAX_FOOTER_BYTES + 1).to_bytes(4, "little") + b"PAR1", match="more than the limit")
    body, meta = split_footer(polars_file)
    refused(join_footer(body, encode_struct(meta)[:-1]), match="ends inside a Thrift value")
    refused(join_footer(body, encode_struct(meta) + b"\0"), match="1 bytes follow the FileMetaData")
    chopped = polars_file[: len(body) // 2] + polars_file[len(body):]  # the last row groups' bytes lost
    refused(chopped, match="outside the column data")


@given(st.data())
def test_any_truncation_is_refused(polars_file: bytes, data: st.DataObject) -> None:
    cut = data.draw(st.integers(0, len(polars_file) - 1))
    refused(polars_file[:cut])


@given(st.data())
def test_random_damage_to_the_metadata(polars_file: bytes, pyarrow_file: bytes, data: st.DataObject) -> None:
    raw = bytearray(data.draw(st.sampled_from([polars_file, pyarrow_file])))
    footer_start = len(raw) - 8 - int.from_bytes(raw[-8:-4], "little")
    headers = [p for g in range(3) for k in range(5) for p in page_positions(bytes(raw), g, k)]
    for _ in range(data.draw(st.integers(1, 4))):
        where = data.draw(st.one_of(st.integers(footer_start, len(raw) - 1),
                                    st.sampled_from(headers).flatmap(lambda p: st.integers(p, p + 12))))
        raw[where] ^= data.draw(st.integers(1, 255))
    start = time.perf_counter()
    try:
        layout = inspect_parquet(bytes(raw), where=WHERE, columns=data.draw(st.sets(st.sampled_from(sample_frame(0).columns))))
        assert isinstance(layout, ParquetLayout)
    except ManifestError as err:
        assert str(err).startswith(f"{WHERE}: ") and "\n" not in str(err)
    assert time.perf_counter() - start < 2.0


def hostile_footer(fields: bytes) -> bytes:
    """A file whose footer is the struct ``fields`` (followed by its stop byte)."""
    return join_footer(b"PAR1", fields + b"\0")


def test_deep_nesting_is_refused_not_a_recursion_error() -> None:
    depth = 100_000
    structs = b"\xfc" * depth + b"\0" * depth  # field 15 (unknown), a struct, inside a struct, ...
    refused(hostile_footer(structs), match=f"nested more than {MAX_DEPTH} deep")
    lists = b"\xf9" + b"\x19" * depth + b"\x05\x00"  # field 15, a list of one list of one list ...
    refused(hostile_footer(lists), match=f"nested more than {MAX_DEPTH} deep")
    maps = b"\xfb" + b"\x01\xbb" * depth  # field 15, a map whose one key is a map whose one key ...
    refused(hostile_footer(maps), match=f"nested more than {MAX_DEPTH} deep")
    fine = b"\xfc" * (MAX_DEPTH - 1) + b"\0" * (MAX_DEPTH - 1)
    assert "nested" not in refused(hostile_footer(fine))


def test_lengths_are_checked_before_anything_is_taken() -> None:
    refused(hostile_footer(b"\x29\xfc" + varint(2**40)), match="schema claims 1099511627776 elements")
    refused(hostile_footer(b"\xf8" + varint(2**62)), match="claims 4611686018427387904 bytes")
    refused(hostile_footer(b"\xfb" + varint(2**33) + b"\x55"), match="map claims 8589934592 entries")
    refused(hostile_footer(b"\x15" + b"\xff" * 11), match="longer than 10 bytes")
    refused(hostile_footer(b"\x15" + b"\xff" * 9 + b"\x7f"), match="exceeds 64 bits")
    refused(hostile_footer(b"\x15" + zigzag(2**31)), match="does not fit in i32")
    refused(hostile_footer(b"\x1d"), match="unknown Thrift field type 13")
    refused(hostile_footer(b"\x15\x02" + b"\x0c" + zigzag(2**15)), match="does not fit in i16")


def test_a_large_hostile_footer_is_still_fast() -> None:
    """Footers near the size limit made of what is slowest to skip."""
    room = MAX_FOOTER_BYTES - 64
    shapes = {
        "empty structs": b"\xf9" + b"\xfc" + varint(room) + b"\0" * room,  # field 15: list<struct>
        "varints": b"\xf9" + b"\xf5" + varint(room) + b"\x01" * room,  # list<i32>
        "short strings": b"\xf9" + b"\xf8" + varint(room) + b"\0" * room,  # list<binary>
    }
    for name, fields in shapes.items():
        start = time.perf_counter()
        with pytest.raises(ManifestError):
            inspect_parquet(hostile_footer(fields), where=WHERE)
        elapsed = time.perf_counter() - start
        assert elapsed < 10, (name, elapsed)
