"""Action arrays from .npy and .parquet files, streamed in batches so memory stays bounded."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from vla0_data.errors import Vla0Error

SUPPORTED = (".npy", ".parquet")


def _to_2d(values: np.ndarray, where: str) -> np.ndarray:
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim > 2:  # (N, H, D) chunks count as N * H action vectors
        values = values.reshape(-1, values.shape[-1])
    if values.dtype.kind not in "biuf":
        raise Vla0Error(f"{where}: expected numeric actions, got dtype {values.dtype}")
    return values.astype(np.float64, copy=False)


def _column_to_array(col: pa.ChunkedArray | pa.Array, where: str) -> np.ndarray:
    t = col.type
    if pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t):
        flat = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
        if flat.null_count:
            raise Vla0Error(f"{where}: {flat.null_count} null row(s)")
        lengths = np.asarray(pc.list_value_length(flat))
        if len(lengths) and (lengths != lengths[0]).any():
            row = int(np.argmax(lengths != lengths[0]))
            raise Vla0Error(f"{where}: row {row} has {lengths[row]} values, row 0 has {lengths[0]}")
        values = np.asarray(flat.flatten().to_numpy(zero_copy_only=False))
        return values.reshape(len(flat), -1 if len(flat) else 0)
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        if col.null_count:
            raise Vla0Error(f"{where}: {col.null_count} null row(s)")
        return np.asarray(col.to_numpy())
    raise Vla0Error(f"{where}: type {t} is not a numeric vector")


def iter_action_batches(path: str | os.PathLike[str], column: str = "action") -> Iterator[np.ndarray]:
    """Yield (n, D) float64 batches of the actions in a file; one row group at a time for parquet."""
    path = Path(path)
    if not path.exists():
        raise Vla0Error(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        with path.open("rb") as f:
            magic = f.read(6)
        if magic != b"\x93NUMPY":  # numpy would take it for a pickle, and advise loading it so
            raise Vla0Error(f"{path}: not a .npy file (it does not start as one)")
        try:
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError) as e:
            why = "an array of Python objects, which is never unpickled" if "object" in str(e) else e
            raise Vla0Error(f"{path}: not a readable .npy array: {why}") from None
        arr = _to_2d(np.asarray(arr), str(path))
        step = max(1, (1 << 20) // max(arr.shape[1], 1))
        for i in range(0, arr.shape[0], step):
            yield np.array(arr[i : i + step])
        return
    if suffix == ".parquet":
        try:
            f = pq.ParquetFile(path)
        except (pa.ArrowException, OSError) as e:
            raise Vla0Error(f"{path}: not a readable parquet file: {e}") from None
        names = f.schema_arrow.names
        if column not in names:
            raise Vla0Error(f"{path}: no column {column!r}; columns are {', '.join(names)}")
        for i in range(f.num_row_groups):
            try:
                table = f.read_row_group(i, columns=[column])
            except (pa.ArrowException, OSError) as e:
                raise Vla0Error(f"{path}: row group {i} is unreadable: {e}") from None
            yield _to_2d(_column_to_array(table.column(column), f"{path}: column {column!r}"), str(path))
        return
    raise Vla0Error(
        f"{path}: unsupported file type {suffix or '(none)'}; expected one of {', '.join(SUPPORTED)}"
    )
