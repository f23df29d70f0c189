"""Every Parquet read of a LeRobot dataset: the path checked first (a FIFO would block), page
checksums verified where the writer stored them, and any damage one :class:`Vla0Error` naming
the file (pyarrow's own messages, "Couldn't deserialize thrift" among them, do not)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.errors import Vla0Error
from vla0_data.io.paths import check_readable
from vla0_data.sources.backend import short_error

T = TypeVar("T")


def guarded(path: Path, what: str, read: Callable[[], T]) -> T:
    """``read()``, with whatever pyarrow raises on a damaged file turned into one line."""
    try:
        return read()
    except (pa.ArrowException, OSError, ValueError, IndexError) as e:
        raise Vla0Error(f"{path}: damaged {what} (not readable as Parquet: {short_error(e)})") from None


def _present(path: Any, what: str) -> tuple[Any, Any]:
    """(source, filesystem) for pyarrow: a local path checked first, a remote one (a
    :class:`~vla0_data.storage.rpath.RemotePath`) as its path in its filesystem."""
    from vla0_data.storage.rpath import arrow_source

    if not check_readable(path, what):
        raise Vla0Error(f"{path}: no such {what}")
    return arrow_source(path)


def parquet_file(path: Path, what: str) -> pq.ParquetFile:
    src, fs = _present(path, what)
    return guarded(path, what, lambda: pq.ParquetFile(src, filesystem=fs, page_checksum_verification=True))


def read_table(path: Path, what: str, **kw: Any) -> pa.Table:
    src, fs = _present(path, what)
    return guarded(
        path, what, lambda: pq.read_table(src, filesystem=fs, page_checksum_verification=True, **kw)
    )


def read_schema(path: Path, what: str) -> pa.Schema:
    return parquet_file(path, what).schema_arrow
