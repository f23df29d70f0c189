"""Shards in object storage, read as object storage is cheap to read.

Every request waits on the server for about as long as a small shard takes to decode, so the
checks fetch each small shard whole in one request, several in flight at once, and check its
sha256, its footer and its rows on the bytes (a large one streams through its hash, then is read
in ranged requests). The rows then reach ``datasets`` as Arrow tables, row
group by row group, as its own Parquet reader hands local files over: a per-row generator
would turn every row into Python objects and ``datasets`` would encode them back.
"""

from __future__ import annotations

import hashlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from itertools import islice
from typing import Any, TypeVar

from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import Manifest, ShardEntry
from vla0_data.storage.blocks import BlockCache
from vla0_data.storage.commit import sha256_of_object
from vla0_data.storage.errors import refused, storage_errors
from vla0_data.storage.rpath import WHOLE, RemotePath, arrow_source, open_parquet

IN_FLIGHT = 4  # requests at once: each mostly waits on the server; memory: this many x WHOLE
KEEP = 32 << 20  # verified shards' bytes kept for the stream, least recently used dropped first
_KEPT = BlockCache(KEEP)  # (sha256,) -> the shard's bytes
T = TypeVar("T")
R = TypeVar("R")
_NONE = object()


def concurrently(fn: Callable[[T], R], items: Iterable[T], in_flight: int = IN_FLIGHT) -> Iterator[R]:
    """``map(fn, items)`` in order, ``in_flight`` calls at a time (threads: ``fn`` waits on I/O);
    ``in_flight`` 1 maps in this thread (for local files: a disk answers before a thread starts).

    With threads, the first call is made on this thread, so that what ``fn`` imports on first use is imported
    here: threads importing modules of one package at once can find it half-initialised."""
    if in_flight <= 1:
        yield from map(fn, items)
        return
    items = iter(items)
    first = next(items, _NONE)
    if first is _NONE:
        return
    head = fn(first)  # type: ignore[arg-type]
    with ThreadPoolExecutor(in_flight, thread_name_prefix="vla0-fetch") as pool:
        pending: deque[Future[R]] = deque(pool.submit(fn, item) for item in islice(items, in_flight - 1))
        try:
            yield head
            for item in items:
                pending.append(pool.submit(fn, item))
                if len(pending) >= in_flight:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for f in pending:
                f.cancel()


@contextmanager
def _reading(p: RemotePath) -> Iterator[tuple[Any, str]]:
    """(filesystem, key) of a listed shard, its absence or any storage failure as one line."""
    fs, key = p.arrow()
    try:
        yield fs, key
    except FileNotFoundError:
        raise Vla0Error(f"{p}: shard listed in the manifest is missing") from None
    except (OSError, ValueError) as e:
        raise refused(p.uri, e) from None


def fetch(p: RemotePath) -> bytes:
    """The whole object, in one request after its lookup."""
    with _reading(p) as (fs, key), fs.open_input_stream(key) as f:
        return f.readall()


def _streamed_sha256(p: RemotePath) -> str:
    with _reading(p) as (fs, key):
        return sha256_of_object(fs, key)


def _hashed(shard: tuple[RemotePath, ShardEntry]) -> tuple[Any, bytes | None]:
    """(``ParquetFile``, its bytes) of a shard whose sha256 is the manifest's: one up to
    ``WHOLE`` bytes fetched in one request and opened in memory, a larger one hashed as it
    streams and then opened for ranged reads (memory holds a block of it, not the shard)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p, sh = shard
    data = fetch(p) if sh.bytes <= WHOLE else None
    digest = _streamed_sha256(p) if data is None else hashlib.sha256(data).hexdigest()
    if digest != sh.sha256:
        raise Vla0Error(f"{p}: sha256 does not match the manifest (the shard was changed or is corrupt)")
    return (open_parquet(p) if data is None else pq.ParquetFile(pa.BufferReader(data))), data


def verified_split(root: RemotePath, m: Manifest, split: str) -> list[str]:
    """The split's shard URIs, each shard checked as the local checks do (sha256, footer's
    binding and rows, the rows themselves: ``shards.verify``), a small one on the bytes of one
    request, ``IN_FLIGHT`` shards at a time."""
    from vla0_data.shards.verify import RowCheck

    entries = m.split(split, root).shards
    paths = [root / sh.path for sh in entries]
    rows = RowCheck(root, m, split)
    checked = concurrently(_hashed, list(zip(paths, entries, strict=True)))
    for p, sh, (f, data) in zip(paths, entries, checked, strict=True):
        m.check_footer(p, sh, f.metadata, root)
        rows.shard(p, f)
        if data is not None:  # the stream reads the bytes checked; a small split costs one request
            _KEPT.put((sh.sha256,), data)
    return [p.uri for p in paths]


def tables(files: list[str], sha256: list[str]) -> Iterator[tuple[tuple[int, int], Any]]:
    """((file, row group), Arrow table) of each shard in turn, the next shard opened (and, when
    small, fetched whole: ``open_parquet``) while this one's rows are used. ``sha256`` (the
    manifest's hashes of the files) is what the rows are: a shard verified in this process is
    read from the bytes that were verified, and ``datasets`` keys a map-style dataset's cache on
    these arguments, so a shard rewritten under the same name is never read from a stale cache."""
    shards = [(RemotePath(u), h) for u, h in zip(files, sha256, strict=True)]
    for i, f in enumerate(concurrently(opened, shards, in_flight=2)):
        for g in range(f.num_row_groups):
            yield (i, g), f.read_row_group(g)


def opened(shard: tuple[RemotePath, str]) -> Any:
    """A shard as a ``ParquetFile``: its verified bytes when kept, else from the store."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p, sha = shard
    data = _KEPT.get((sha,))
    return open_parquet(p) if data is None else pq.ParquetFile(pa.BufferReader(data))


def _schema(uri: str, sha256: str) -> Any:
    """A shard's Arrow schema: from its verified bytes when kept (no request), else its footer."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = _KEPT.get((sha256,))
    if data is not None:
        return pq.read_schema(pa.BufferReader(data))
    src, fs = arrow_source(RemotePath(uri))
    with storage_errors(uri):
        return pq.read_schema(src, filesystem=fs)


def forget_kept() -> None:
    _KEPT.clear()


def _rows(files: list[str], sha256: list[str]) -> Iterator[dict[str, Any]]:
    for _, t in tables(files, sha256):
        yield from t.to_pylist()


def dataset(files: list[str], streaming: bool, sha256: list[str]) -> Any:
    """The shards as ``load_dataset("parquet", ...)`` gives local ones: the same features (from
    the shards' own metadata) and rows, one source shard per file (so a streaming dataset splits
    across ranks and DataLoader workers by file, as it does locally).

    Streaming, the tables pass through ``datasets``' Arrow iterable, as the Parquet builder's
    do; a map-style dataset is written to ``datasets``' cache row by row, once."""
    import datasets
    from datasets.iterable_dataset import ArrowExamplesIterable

    features = datasets.Features.from_arrow_schema(_schema(files[0], sha256[0]))
    kwargs = {"files": files, "sha256": sha256}
    if not streaming:
        return datasets.Dataset.from_generator(_rows, features=features, gen_kwargs=kwargs)
    info = datasets.DatasetInfo(features=features)
    return datasets.IterableDataset(
        ArrowExamplesIterable(tables, kwargs), info=info, split=datasets.Split.TRAIN
    )
