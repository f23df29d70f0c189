"""Assemble per-episode part files into shards: contiguous, even row counts, written atomically.

Rows keep episode order, so the shards depend only on the parts, never on which worker wrote
which part or when; shards are independent jobs, written in parallel like the parts. Assembly
adds the columns that need the stats (the action text) or the episode's global id.

Parts and shards are local paths or URIs alike: a shard task reads its parts with ranged reads
and, for a URI, PUTs its shard from a temporary file of its own machine (:func:`output_file`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.convert.tasks import output_file
from vla0_data.core.codec import ActionCodec
from vla0_data.core.prompt import completion_messages
from vla0_data.core.stats import ActionStats
from vla0_data.io.arrow import array, to_numpy
from vla0_data.shards.manifest import ShardEntry, sha256_of
from vla0_data.storage.rpath import open_parquet
from vla0_data.storage.uri import under

# Shard counts that divide evenly among typical process x dataloader-worker counts.
SHARD_COUNTS = (1, 2, 4, 8, 16, 48, 96, 192, 384, 768, 1536, 3072)
MIN_SHARDS = 16
ROW_GROUP = 256


def shard_count(rows: int, total_bytes: int, shard_bytes: float) -> int:
    """The smallest count in SHARD_COUNTS that keeps shards under ``shard_bytes`` and gives at
    least MIN_SHARDS shards, never more shards than rows."""
    if rows == 0:
        return 0
    need = max(math.ceil(total_bytes / shard_bytes), MIN_SHARDS)
    fitting = [n for n in SHARD_COUNTS if n <= rows]
    return next((n for n in fitting if n >= need), fitting[-1])


@dataclass(frozen=True)
class ShardJob:
    """One shard: which row ranges of which parts it holds, in order, and how to encode them."""

    out_dir: str  # a folder, or a URI prefix
    path: str  # relative
    pieces: tuple[tuple[str, int, int, int], ...]  # (part file, first row, row count, episode id)
    schema: pa.Schema
    stats: dict[str, Any]  # ActionStats.to_dict()
    horizon: int
    bins: int


def plan_shards(
    parts: Sequence[tuple[str | Path, int]],
    out_dir: str | Path,
    split: str,
    schema: pa.Schema,
    shard_bytes: float,
    stats: dict[str, Any],
    horizon: int,
    bins: int,
    sizes: Sequence[tuple[int, int]] | None = None,
) -> list[ShardJob]:
    """Cut the concatenated rows of ``parts`` ((part file, episode id) pairs) into shards of
    equal row counts (+-1). ``sizes``, each part's (rows, bytes), saves opening the parts (the
    conversion knows them from the parts' metadata and a listing); without it, they are read."""
    if sizes is None:
        sizes = [(pq.ParquetFile(p).metadata.num_rows, Path(p).stat().st_size) for p, _ in parts]
    rows = [r for r, _ in sizes]
    total = sum(rows)
    n = shard_count(total, sum(b for _, b in sizes), shard_bytes)
    starts = [0]
    for r in rows:
        starts.append(starts[-1] + r)
    jobs = []
    for k in range(n):
        lo, hi = k * total // n, (k + 1) * total // n
        pieces = []
        for (p, episode), s0, r in zip(parts, starts, rows, strict=False):
            a, b = max(lo, s0), min(hi, s0 + r)
            if a < b:
                pieces.append((str(p), a - s0, b - a, episode))
        path = f"data/{split}-{k:05d}-of-{n:05d}.parquet"
        jobs.append(ShardJob(str(out_dir), path, tuple(pieces), schema, stats, horizon, bins))
    return jobs


def complete_rows(part_rows: pa.Table, episode: int, codec: ActionCodec, schema: pa.Schema) -> pa.Table:
    """A part's rows with the LATE columns added, in the shard schema's column order."""
    n = part_rows.num_rows
    texts = codec.encode_batch(to_numpy(part_rows.column("actions")).reshape(n, codec.horizon, codec.dims))
    late = {
        "completion": array([completion_messages(t) for t in texts], schema.field("completion").type),
        "action_text": array(texts, pa.string()),
        "episode": array(np.full(n, episode, dtype=np.int64), pa.int64()),
    }
    columns = [late[f.name] if f.name in late else part_rows.column(f.name) for f in schema]
    return pa.Table.from_arrays(columns, schema=schema)


def write_shard(job: ShardJob) -> ShardEntry:
    """Write one shard atomically and hash it, in row groups of ROW_GROUP rows; memory holds one
    part row group and at most one shard row group at a time."""
    codec = ActionCodec(ActionStats.from_dict(job.stats), job.horizon, job.bins)
    rows = 0
    pending: list[pa.Table] = []
    with output_file(under(job.out_dir, job.path)) as tmp:
        with pq.ParquetWriter(tmp, job.schema, compression="snappy") as w:
            for piece in _pieces(job, codec):
                pending.append(piece)
                rows += piece.num_rows
                if sum(t.num_rows for t in pending) >= ROW_GROUP:
                    group = pa.concat_tables(pending)
                    while group.num_rows >= ROW_GROUP:
                        _write_group(w, group.slice(0, ROW_GROUP))
                        group = group.slice(ROW_GROUP)
                    pending = [group] if group.num_rows else []
            if pending:
                _write_group(w, pa.concat_tables(pending))
        entry = ShardEntry(job.path, rows, tmp.stat().st_size, sha256_of(tmp))
    return entry


def _write_group(writer: pq.ParquetWriter, rows: pa.Table) -> None:
    """One row group from contiguous columns: where the pieces' chunk boundaries fall (which
    parts, hence which frame ranges, they came from) must not move the writer's page breaks."""
    writer.write_table(rows.combine_chunks(), row_group_size=ROW_GROUP)


def _pieces(job: ShardJob, codec: ActionCodec) -> Iterator[pa.Table]:
    """The shard's rows, completed, one part row group (or less) at a time."""
    for part, first, count, episode in job.pieces:
        with open_parquet(part) as f:  # on disk or in object storage, in few requests
            group_start = 0
            for g in range(f.num_row_groups):
                g_rows = f.metadata.row_group(g).num_rows
                a, b = max(first, group_start), min(first + count, group_start + g_rows)
                if a < b:
                    yield complete_rows(
                        f.read_row_group(g).slice(a - group_start, b - a), episode, codec, job.schema
                    )
                group_start += g_rows
