"""Numeric arrays from a ``.npy`` or ``.npz`` file someone else wrote, read within bounds.

``np.load`` trusts the file: it allocates whatever a header declares and inflates whatever an
archive member holds, so a 2 MB ``.npz`` can ask for gigabytes of zeros, and a header that lies
about its shape fails somewhere inside NumPy. :func:`load_arrays` reads every array's header
first (for an ``.npz``, each member's header alone, through :mod:`zipfile`, inflating nothing
more), refuses object dtypes (pickles) and a total element count above ``max_elements``, checks
that the data present is exactly what the header declares (the file size of a ``.npy``; the
declared uncompressed size of an ``.npz`` member, at which reading stops), and only then reads.
Every problem is an :class:`ArrayFileError`: one line naming the file and, in an archive, the
member.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from wmaudit._files import open_regular_file
from wmaudit.errors import WmauditError

#: Total elements :func:`load_arrays` reads by default (2**26 float64 values are 512 MiB).
MAX_ELEMENTS = 2**26
#: dtype kinds read: booleans and numbers (``b`` bool, ``i``/``u`` integers, ``f`` floats, ``c`` complex).
NUMERIC_KINDS = "biufc"
_NPY_MAGIC = np.lib.format.MAGIC_PREFIX
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")  # a member's local header; the end record of an empty archive
_BLOCK = 1 << 20


class ArrayFileError(WmauditError, ValueError):
    """An array file that cannot be used; the message names the file (and the archive member)."""


@dataclass(frozen=True)
class _Header:
    """What a ``.npy`` header declares, and how many bytes the magic and header took."""

    shape: tuple[int, ...]
    fortran_order: bool
    dtype: np.dtype[Any]
    data_offset: int

    @property
    def elements(self) -> int:
        return math.prod(self.shape)

    @property
    def data_bytes(self) -> int:
        return self.elements * self.dtype.itemsize


def load_arrays(path: str | os.PathLike[str], *, max_elements: int = MAX_ELEMENTS) -> list[NDArray[Any]]:
    """The arrays of a ``.npy`` (one) or an ``.npz`` (one per member, in the order they are
    stored), equal to what ``np.load`` gives for an honest file, with at most ``max_elements``
    elements in all. The format is told by the file's first bytes, as ``np.load`` tells it."""
    try:
        handle = open_regular_file(path)
    except FileNotFoundError:
        raise ArrayFileError(f"{path}: no such file") from None
    except OSError as err:
        raise ArrayFileError(f"{path}: cannot read ({err.strerror or err})") from None
    with handle:
        try:
            start = handle.read(len(_NPY_MAGIC))
            handle.seek(0)
            if start.startswith(_ZIP_MAGICS):
                return _load_npz(path, handle, max_elements)
            if start == _NPY_MAGIC:
                return [_load_npy(path, handle, max_elements)]
        except OSError as err:
            raise ArrayFileError(f"{path}: cannot read ({err.strerror or err})") from None
    raise ArrayFileError(f"{path}: not a readable .npy/.npz array file (it starts with neither the NumPy magic "
                         "nor a zip header)")


def _load_npy(path: str | os.PathLike[str], handle: IO[bytes], max_elements: int) -> NDArray[Any]:
    where = str(path)
    header = _read_header(handle, where, max_elements)
    if header.elements > max_elements:
        raise ArrayFileError(f"{where}: shape {header.shape} holds {header.elements} elements, more than the limit "
                             f"of {max_elements}")
    present = os.fstat(handle.fileno()).st_size - header.data_offset
    if present != header.data_bytes:
        raise ArrayFileError(f"{where}: the header declares shape {header.shape} of {header.dtype} "
                             f"({header.data_bytes} bytes of data) but the file holds {present} bytes after it")
    return _read_data(handle, header, where)


def _load_npz(path: str | os.PathLike[str], handle: IO[bytes], max_elements: int) -> list[NDArray[Any]]:
    try:
        with zipfile.ZipFile(handle) as archive:
            members = archive.infolist()
            if not members:
                raise ArrayFileError(f"{path}: the archive holds no arrays")
            headers, total, seen = [], 0, set()
            for member in members:  # every header before any data: the limit is on the whole archive
                where = f"{path}: {_printable(member.filename)}"
                if member.filename in seen:
                    raise ArrayFileError(f"{where}: appears twice in the archive")
                seen.add(member.filename)
                with archive.open(member) as stream:
                    header = _read_header(stream, where, max_elements)
                total += header.elements
                if total > max_elements:
                    raise ArrayFileError(f"{where}: shape {header.shape} brings the archive to {total} elements, "
                                         f"more than the limit of {max_elements}")
                if member.file_size != header.data_offset + header.data_bytes:
                    raise ArrayFileError(f"{where}: the header declares shape {header.shape} of {header.dtype} "
                                         f"({header.data_bytes} bytes of data) but the archive declares "
                                         f"{member.file_size - header.data_offset} bytes after it")
                headers.append(header)
            arrays = []
            for member, header in zip(members, headers):
                with archive.open(member) as stream:
                    stream.read(header.data_offset)
                    arrays.append(_read_data(stream, header, f"{path}: {_printable(member.filename)}"))
                    stream.read(1)  # nothing past the declared size; zipfile checks the CRC at that end
            return arrays
    except ArrayFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError,
            ValueError, OverflowError) as err:
        # RuntimeError: an encrypted member; NotImplementedError: an unknown compression method;
        # ValueError, OverflowError: offsets and sizes in the zip records that make no sense
        raise ArrayFileError(f"{path}: not a readable .npz archive ({' '.join(str(err).split())})") from None


def _printable(name: str) -> str:
    """A member name as it may appear in a one-line message (the archive chose it)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in name)


def _read_header(stream: IO[bytes], where: str, limit: int) -> _Header:
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ArrayFileError(f"{where}: .npy format version {version[0]}.{version[1]} is not read here "
                                 "(versions 1.0 and 2.0 are)")
    except ArrayFileError:
        raise
    except (ValueError, TypeError, SyntaxError, RecursionError, MemoryError) as err:
        raise ArrayFileError(f"{where}: not a readable .npy header ({' '.join(str(err).split())})") from None
    if dtype.hasobject:
        raise ArrayFileError(f"{where}: holds Python objects (dtype {dtype}, stored as a pickle); only numeric "
                             "arrays are read, and pickles never")
    if dtype.kind not in NUMERIC_KINDS:
        raise ArrayFileError(f"{where}: dtype {dtype} is not numeric; only boolean and numeric arrays are read")
    if any(d < 0 for d in shape):
        raise ArrayFileError(f"{where}: shape {shape} has a negative dimension")
    if math.prod(shape) == 0 and any(d > limit for d in shape):  # holds nothing, yet no array could take that shape
        raise ArrayFileError(f"{where}: shape {shape} has a dimension above the limit of {limit} elements")
    return _Header(tuple(shape), bool(fortran_order), dtype, stream.tell())


def _read_data(stream: IO[bytes], header: _Header, where: str) -> NDArray[Any]:
    """Exactly ``header.data_bytes`` bytes, in blocks, into an array of the declared dtype."""
    flat = np.empty(header.elements, dtype=header.dtype)
    raw = flat.view(np.uint8)
    got = 0
    while got < header.data_bytes:
        block = stream.read(min(_BLOCK, header.data_bytes - got))
        if not block:
            raise ArrayFileError(f"{where}: the header declares {header.data_bytes} bytes of data but only {got} "
                                 "are present")
        raw[got:got + len(block)] = np.frombuffer(block, dtype=np.uint8)
        got += len(block)
    return flat.reshape(header.shape, order="F" if header.fortran_order else "C")
