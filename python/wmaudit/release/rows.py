"""A release's rows table, read from the bytes its manifest hashed, within limits set by the
declared design.

Before polars decodes anything, the table's layout is read from its Parquet metadata
(:func:`wmaudit.release.parquet.inspect_parquet`: footer and every page header of the columns
that will be read): its row count must be the design's, the key and value columns must have
the format's types, and the bytes every page of those columns decompresses to must fit what a
column of that type and length can honestly need. Only the columns verify uses are decoded.
"""

from __future__ import annotations

import io

import numpy as np
import polars as pl

from wmaudit.release.files import ReleaseFile
from wmaudit.release.manifest import KEY_COLUMNS, Manifest
from wmaudit.release.parquet import ColumnLayout, ParquetLayout, inspect_parquet
from wmaudit.release.untrusted import ManifestError
from wmaudit.release.work import columns_read, rows

#: Bytes of page data a column may decompress to beyond twice its values' plain size (page
#: headers, levels, a dictionary that saves nothing).
SLACK_BYTES = 2**20
_INT64, _DOUBLE, _FLOAT = "INT64", "DOUBLE", "FLOAT"
#: The polars type each (physical, logical) Parquet type decodes to (the decoded frame's types are
#: checked again after decoding: an unsigned INTEGER annotation reads as UInt64).
_NAMES = {("BYTE_ARRAY", "STRING"): "String", ("INT64", None): "Int64", ("INT64", "INTEGER"): "Int64",
          ("DOUBLE", None): "Float64", ("FLOAT", None): "Float32", ("INT32", None): "Int32",
          ("INT32", "INTEGER"): "Int32", ("BOOLEAN", None): "Boolean"}


def _type_name(column: ColumnLayout) -> str:
    return _NAMES.get((column.physical, column.logical), column.physical + (f" ({column.logical})" if column.logical else ""))


def expected_types(m: Manifest) -> dict[str, str]:
    """Every column verify reads and the type the format gives it: keys, float32 router
    scores, float64 everything else."""
    scores = {p.score for p in m.policies if p.score is not None}
    types = {"bank": "String", "checkpoint": "Int64", "state": "Int64", "task": "Int64"}
    for name in sorted(columns_read(m)):
        types[name] = "Float32" if name in scores else "Float64"
    return types


def _width(m: Manifest, type_name: str) -> int:
    """Bytes a value of the type takes in a plain-encoded page."""
    if type_name == "String":
        return 4 + max(len(name.encode()) for name, _ in m.banks)
    return 4 if type_name == "Float32" else 8


def check_layout(m: Manifest, layout: ParquetLayout, wanted: dict[str, str]) -> None:
    need = rows(m)
    if layout.rows != need:
        raise ManifestError(f"{m.rows}: has {layout.rows} rows, design (banks, checkpoints, tasks) needs {need}")
    unnamed = [name for name in layout.columns if name not in wanted]
    if unnamed:
        raise ManifestError(f"{m.rows}: has {len(unnamed)} column(s) the manifest does not name, such as "
                            f"{unnamed[0][:80]!r} (a rows table holds the key columns and the value columns its "
                            "manifest names; they were not read)")
    for name, want in wanted.items():
        column = layout.columns.get(name)
        if column is None:
            if name in KEY_COLUMNS:
                raise ManifestError(f"{m.rows}: missing key column {name!r}")
            continue
        got = _type_name(column)
        if got != want:
            role = "key column" if name in KEY_COLUMNS else "column"
            raise ManifestError(f"{m.rows}: {role} {name!r} is {got}, the format needs {want}")
        limit = 2 * _width(m, want) * need + SLACK_BYTES
        if column.decoded_bytes > limit:
            raise ManifestError(f"{m.rows}: column {name!r} decompresses to {column.decoded_bytes} bytes, more than "
                                f"{limit} that {need} {want} values can need")
    # polars keeps a dictionary-encoded string as views of one copy; bounding the bank column's
    # dictionaries by the declared names bounds every entry, so no copy can grow past them.
    bank = layout.columns.get("bank")
    names = sum(4 + len(name.encode()) for name, _ in m.banks)
    if bank is not None and bank.dictionary_bytes > layout.row_groups * names:
        raise ManifestError(f"{m.rows}: the bank column's dictionaries hold {bank.dictionary_bytes} bytes, more than "
                            f"the {len(m.banks)} declared bank names need in {layout.row_groups} row group(s)")


def read_rows(file: ReleaseFile, m: Manifest) -> pl.DataFrame:
    """The key columns and every value column verify reads (those the table has), decoded from
    ``file``'s bytes after their layout is checked — the keys first, and the values only once
    the keys are the design's; refuses nulls."""
    wanted = expected_types(m)
    footer = inspect_parquet(file.data, where=m.rows)
    check_layout(m, footer, wanted)
    present = [name for name in wanted if name in footer.columns]
    check_layout(m, inspect_parquet(file.data, where=m.rows, columns=present), wanted)  # with its page headers
    keys = _decode(file, m, list(KEY_COLUMNS), wanted)
    check_keys(keys, m)
    values = _decode(file, m, [name for name in present if name not in KEY_COLUMNS], wanted)
    return keys.hstack(values)


def _decode(file: ReleaseFile, m: Manifest, columns: list[str], wanted: dict[str, str]) -> pl.DataFrame:
    if not columns:
        return pl.DataFrame()
    try:
        table = pl.read_parquet(io.BytesIO(file.data), columns=columns)
    except Exception as err:  # polars raises several types for corrupt files
        raise ManifestError(f"{m.rows}: not a readable Parquet table ({type(err).__name__}: "
                            f"{' '.join(str(err).split())[:160]})") from None
    for name in columns:
        dtype = str(table.schema[name])
        if dtype != wanted[name]:
            raise ManifestError(f"{m.rows}: column {name!r} decodes as {dtype}, the format needs {wanted[name]}")
        nulls = table[name].null_count()
        if nulls:
            raise ManifestError(f"{m.rows}: column {name!r} has {nulls} null value(s)")
    return table


def check_keys(table: pl.DataFrame, m: Manifest) -> None:
    """The key columns are the complete design in canonical order: bank (manifest order),
    checkpoint, state, task — checked bank by bank with integer arithmetic, nothing the size of
    the design allocated beyond one bank's key columns."""
    at = 0
    for name, states in m.banks:
        size = m.checkpoints * states * m.tasks
        part = table.slice(at, size)
        position = np.arange(size, dtype=np.int64)
        expected = {"checkpoint": position // (states * m.tasks), "state": (position // m.tasks) % states,
                    "task": position % m.tasks}
        same = bool((part["bank"] == name).all()) and all(
            np.array_equal(part[key].to_numpy(), values) for key, values in expected.items())
        if not same:
            raise ManifestError(f"{m.rows}: key columns are not the complete design in canonical order (bank, checkpoint, "
                                f"state, task); bank {name!r} differs")
        at += size


__all__ = ["check_keys", "check_layout", "expected_types", "read_rows"]
