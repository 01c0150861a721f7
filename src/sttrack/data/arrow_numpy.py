"""Arrow columns to numpy arrays without pandas: read straight from the Arrow buffers.

pyarrow's own ``Array.to_numpy`` / ``ChunkedArray.to_numpy`` (and ``np.asarray`` of an Arrow
array, ``pa.array(...)`` and ``pa.scalar(...)``) go through its pandas conversion layer, whose
first use imports pandas: ~0.2-0.3 CPU s per process, a tenth of a whole ``sttrack eval`` of 12
segments (docs/evaluation.md, Performance). The readers of :mod:`sttrack.data.io` convert with
these functions instead, which read the buffers of each chunk as the Arrow columnar format lays
them out: a fixed-width data buffer (values), a validity bitmap (LSB first, 1 = valid) and
offsets into the chunk's buffers (``Array.offset``, in elements, or in bits for bitmaps).

Nor do they use ``pyarrow.compute`` (``Array.cast``, ``is_null``, ``dictionary_encode`` and
``flatten`` import it: ~0.08 CPU s), except :func:`is_null` on types without a validity bitmap.

:func:`to_numpy` gives what ``to_numpy(zero_copy_only=False)`` gives for the types the tables
use (integers, floats, booleans, strings); any other type falls back to pyarrow's conversion.
Results are always fresh, writable arrays (never views of Arrow memory).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import pyarrow as pa

Column: TypeAlias = pa.Array | pa.ChunkedArray

_NUMPY_DTYPES: dict[pa.DataType, np.dtype] = {
    t: np.dtype(d) for t, d in [
        (pa.int8(), np.int8), (pa.int16(), np.int16), (pa.int32(), np.int32),
        (pa.int64(), np.int64), (pa.uint8(), np.uint8), (pa.uint16(), np.uint16),
        (pa.uint32(), np.uint32), (pa.uint64(), np.uint64), (pa.float16(), np.float16),
        (pa.float32(), np.float32), (pa.float64(), np.float64),
    ]
}


def _chunks(col: Column) -> list[pa.Array]:
    return list(col.chunks) if isinstance(col, pa.ChunkedArray) else [col]


def _bits(buffer: pa.Buffer, offset: int, length: int) -> np.ndarray:
    """(length,) bool of a bitmap buffer, starting ``offset`` bits in (Arrow: LSB first)."""
    first = offset // 8
    nbytes = (offset % 8 + length + 7) // 8
    raw = np.frombuffer(buffer, np.uint8, count=nbytes, offset=first)
    return np.unpackbits(raw, bitorder="little")[offset % 8:offset % 8 + length].astype(bool)


def _chunk_nulls(chunk: pa.Array) -> np.ndarray:
    n = len(chunk)
    if chunk.null_count == 0:
        return np.zeros(n, bool)
    if chunk.null_count == n:
        return np.ones(n, bool)
    validity = chunk.buffers()[0]
    if validity is None:  # types without a validity bitmap (unions, run-end encoded)
        return _chunk_bools(chunk.is_null())
    return ~_bits(validity, chunk.offset, n)


def _chunk_values(chunk: pa.Array, dtype: np.dtype) -> np.ndarray:
    """(R,) data buffer of a fixed-width chunk; slots of nulls hold unspecified values."""
    n = len(chunk)
    data = chunk.buffers()[1] if n else None
    if data is None:
        return np.zeros(n, dtype)
    return np.frombuffer(data, dtype, count=n, offset=chunk.offset * dtype.itemsize)


def _chunk_bools(chunk: pa.Array) -> np.ndarray:
    n = len(chunk)
    data = chunk.buffers()[1] if n else None
    return np.zeros(n, bool) if data is None else _bits(data, chunk.offset, n)


def is_null(col: Column) -> np.ndarray:
    """(R,) bool: which rows of a column are null."""
    parts = [_chunk_nulls(c) for c in _chunks(col)]
    return np.concatenate(parts) if parts else np.zeros(0, bool)


def numbers(col: Column) -> np.ndarray:
    """(R,) values of an integer or floating-point column, in its own numpy dtype.

    Null rows hold unspecified values: check :func:`is_null` (or use :func:`to_numpy`, which
    gives NaN there).

    Raises:
        TypeError: for a column of another type.
    """
    dtype = _NUMPY_DTYPES.get(col.type)
    if dtype is None:
        raise TypeError(f"not a fixed-width numeric column: {col.type}")
    parts = [_chunk_values(c, dtype) for c in _chunks(col)]
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


def booleans(col: Column) -> np.ndarray:
    """(R,) bool values of a boolean column (null rows hold unspecified values).

    Raises:
        TypeError: for a column of another type.
    """
    if not pa.types.is_boolean(col.type):
        raise TypeError(f"not a boolean column: {col.type}")
    parts = [_chunk_bools(c) for c in _chunks(col)]
    return np.concatenate(parts) if parts else np.zeros(0, bool)


def strings(col: Column) -> np.ndarray:
    """(R,) object array of the Python values of a string column; ``None`` for nulls."""
    out = np.empty(len(col), dtype=object)
    out[:] = col.to_pylist()
    return out


def _chunk_equals(chunk: pa.Array, value: bytes) -> np.ndarray:
    n = len(chunk)
    offset_type = np.int64 if pa.types.is_large_string(chunk.type) else np.int32
    _, offsets_buf, data_buf = chunk.buffers()
    offsets = np.frombuffer(offsets_buf, offset_type, count=n + 1, offset=chunk.offset *
                            np.dtype(offset_type).itemsize).astype(np.int64)
    same_length = np.diff(offsets) == len(value)
    if same_length.all() and n:
        # Every row has the value's length: compare the whole data buffer at once.
        start = int(offsets[0])
        data = np.frombuffer(data_buf, np.uint8, count=n * len(value), offset=start) \
            if len(value) else np.zeros(0, np.uint8)
        rows = data.reshape(n, len(value)) == np.frombuffer(value, np.uint8)
        return rows.all(axis=1) & ~_chunk_nulls(chunk)
    encoded = [v.encode() if v is not None else None for v in chunk.to_pylist()]
    return np.array([v == value for v in encoded], bool).reshape(n)


def equals(col: Column, value: str) -> np.ndarray:
    """(R,) bool: which rows of a string column equal ``value`` (nulls equal nothing).

    A column that holds one value throughout (a table's ``segment``) is checked on its buffers,
    without making a Python string per row.

    Raises:
        TypeError: for a column of another type.
    """
    if not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
        raise TypeError(f"not a string column: {col.type}")
    encoded = value.encode()
    parts = [_chunk_equals(c, encoded) for c in _chunks(col) if len(c)]
    return np.concatenate(parts) if parts else np.zeros(0, bool)


def list_values(col: Column) -> np.ndarray:
    """(R, S) values of a fixed-size list column of numbers (:func:`to_numpy` of the items).

    Null rows, and null items of floating-point lists, are NaN.

    Raises:
        TypeError: for a column of another type.
    """
    if not pa.types.is_fixed_size_list(col.type):
        raise TypeError(f"not a fixed-size list column: {col.type}")
    size = col.type.list_size
    parts = []
    for chunk in _chunks(col):
        # .values is the whole child array: the chunk's rows start `offset` lists into it.
        items = to_numpy(chunk.values).reshape(-1, size)[chunk.offset:chunk.offset + len(chunk)]
        nulls = _chunk_nulls(chunk)
        if nulls.any():
            items = items.astype(np.float64)
            items[nulls] = np.nan
        parts.append(items)
    if not parts:
        return np.zeros((0, size), _NUMPY_DTYPES.get(col.type.value_type, np.dtype(np.float64)))
    return np.concatenate(parts)


def to_numpy(col: Column) -> np.ndarray:
    """(R,) numpy values of a column, as ``col.to_numpy(zero_copy_only=False)`` gives them.

    Integers without nulls keep their dtype; with nulls they become float64 with NaN.
    Floating-point nulls are NaN. Booleans without nulls are bool; with nulls, object with
    ``None``. Strings are an object array of str with ``None``. Other types are converted by
    pyarrow (which imports pandas).
    """
    kind = col.type
    if kind in _NUMPY_DTYPES:
        values = numbers(col)
        nulls = is_null(col)
        if not nulls.any():
            return values
        out = values.astype(np.float64) if pa.types.is_integer(kind) else values.copy()
        out[nulls] = np.nan
        return out
    if pa.types.is_boolean(kind):
        flags = booleans(col)
        nulls = is_null(col)
        if not nulls.any():
            return flags
        obj = flags.astype(object)
        obj[nulls] = None
        return obj
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return strings(col)
    return np.asarray(col.to_numpy(zero_copy_only=False))
