"""Arrow arrays from Python values and numpy arrays, built from buffers.

``pa.array`` and ``pa.Table.from_pylist`` import pandas on their first call (pyarrow asks it
whether the input is a pandas object): 0.6 s of every conversion's start-up, for a library the
writer never uses. Building each column from its buffers needs no pandas and gives the same
arrays, hence the same parquet bytes (``tests/shards/test_shards.py`` checks both against
pyarrow's own conversion). Numeric, boolean, string, binary, list, fixed-size list and struct
types are supported: what the shards and the LeRobot export write.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa

_NUMPY = {
    pa.float64(): np.float64,
    pa.float32(): np.float32,
    pa.int64(): np.int64,
    pa.int32(): np.int32,
}


def table(columns: Mapping[str, Any], schema: pa.Schema) -> pa.Table:
    """A table of ``schema``'s columns, each a list of Python values or a numpy array."""
    return pa.Table.from_arrays([array(columns[f.name], f.type) for f in schema], schema=schema)


def array(values: Any, type_: pa.DataType) -> pa.Array:
    """One column: a list of Python values (``None`` is null), an Arrow array (taken as it is)
    or, for numeric, boolean and fixed-size list types, a numpy array with one leading axis per
    row."""
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if isinstance(values, pa.Array):
        if values.type != type_:
            raise TypeError(f"an Arrow column of {values.type} where {type_} is wanted")
        return values
    if isinstance(values, np.ndarray):
        return _from_numpy(values, type_)
    return _from_values(list(values), type_)


def _validity(values: Sequence[Any]) -> tuple[pa.Buffer | None, int]:
    nulls = np.fromiter((v is None for v in values), dtype=bool, count=len(values))
    n = int(nulls.sum())
    return (_bits(~nulls) if n else None), n


def _bits(mask: np.ndarray) -> pa.Buffer:
    return pa.py_buffer(np.packbits(mask, bitorder="little"))


def _from_numpy(values: np.ndarray, type_: pa.DataType) -> pa.Array:
    n = len(values)
    if pa.types.is_fixed_size_list(type_):
        size = type_.list_size
        if values.shape[1] != size:
            raise ValueError(f"rows have {values.shape[1]} values, the type {type_} wants {size}")
        child = _from_numpy(values.reshape((n * size, *values.shape[2:])), type_.value_type)
        return pa.FixedSizeListArray.from_arrays(child, size)
    if pa.types.is_boolean(type_):
        return pa.Array.from_buffers(type_, n, [None, _bits(values.astype(bool, copy=False))])
    data = np.ascontiguousarray(values, dtype=_NUMPY[type_])
    return pa.Array.from_buffers(type_, n, [None, pa.py_buffer(data)])


def _offsets(lengths: Sequence[int]) -> np.ndarray:
    out = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=out[1:])
    return out


def _from_values(values: list[Any], type_: pa.DataType) -> pa.Array:
    n = len(values)
    validity, null_count = _validity(values)
    if pa.types.is_string(type_) or pa.types.is_binary(type_):
        data = [b"" if v is None else (v.encode() if isinstance(v, str) else bytes(v)) for v in values]
        buffers = [validity, pa.py_buffer(_offsets([len(d) for d in data])), pa.py_buffer(b"".join(data))]
        return pa.Array.from_buffers(type_, n, buffers, null_count=null_count)
    if pa.types.is_list(type_):
        items = [() if v is None else v for v in values]
        child = _from_values([x for v in items for x in v], type_.value_type)
        offsets = pa.py_buffer(_offsets([len(v) for v in items]))
        return pa.Array.from_buffers(type_, n, [validity, offsets], null_count=null_count, children=[child])
    if pa.types.is_fixed_size_list(type_):
        if null_count:
            raise ValueError(f"null rows in a column of {type_}")
        size = type_.list_size
        if any(len(v) != size for v in values):
            raise ValueError(f"a row of a column of {type_} does not have {size} values")
        child = _from_values([x for v in values for x in v], type_.value_type)
        return pa.FixedSizeListArray.from_arrays(child, size)
    if pa.types.is_struct(type_):
        fields = [type_.field(i) for i in range(type_.num_fields)]
        children = [
            _from_values([None if v is None else v.get(f.name) for v in values], f.type) for f in fields
        ]
        return pa.Array.from_buffers(type_, n, [validity], null_count=null_count, children=children)
    if pa.types.is_boolean(type_) or type_ in _NUMPY:
        zero = False if pa.types.is_boolean(type_) else 0
        filled = np.array([zero if v is None else v for v in values], dtype=_NUMPY.get(type_, bool))
        arr = _from_numpy(filled, type_)
        if not null_count:
            return arr
        return pa.Array.from_buffers(type_, n, [validity, arr.buffers()[1]], null_count=null_count)
    raise TypeError(f"no buffer builder for Arrow type {type_}")


def to_numpy(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A null-free numeric or fixed-size list column as one numpy array (one axis per list
    level), read from its buffers: ``to_numpy`` and ``flatten`` import pandas and
    ``pyarrow.compute``."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    out = [_chunk_to_numpy(c) for c in chunks]
    if not out:
        raise ValueError("an empty column has no shape")
    return np.concatenate(out) if len(out) > 1 else out[0]


def _chunk_to_numpy(arr: pa.Array) -> np.ndarray:
    shape = [len(arr)]
    lo, count = 0, len(arr)  # a logical range of the current level
    while pa.types.is_fixed_size_list(arr.type):
        if arr.null_count:
            raise ValueError(f"null rows in a column of {arr.type}")
        size = arr.type.list_size
        shape.append(size)
        lo, count = (arr.offset + lo) * size, count * size
        arr = arr.values
    if arr.null_count or arr.type not in _NUMPY:
        raise TypeError(f"no numpy view of {arr.type} with {arr.null_count} nulls")
    start = arr.offset + lo
    flat = np.frombuffer(arr.buffers()[1], dtype=_NUMPY[arr.type])[start : start + count]
    return flat.reshape(shape)
