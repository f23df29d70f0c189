"""Assemble per-episode part files into shards: contiguous, even row counts, written atomically.

Rows keep episode order, so the shards depend only on the parts, never on which worker wrote
which part or when. Memory holds one record batch at a time.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

# Shard counts that divide evenly among typical process x dataloader-worker counts.
SHARD_COUNTS = (1, 2, 4, 8, 16, 48, 96, 192, 384, 768, 1536, 3072)
MIN_SHARDS = 16
ROW_GROUP = 256


@dataclass(frozen=True)
class ShardInfo:
    path: str  # relative to the output folder
    rows: int
    bytes: int
    sha256: str

    def to_dict(self) -> dict[str, object]:
        return {"path": self.path, "rows": self.rows, "bytes": self.bytes, "sha256": self.sha256}


def shard_count(rows: int, total_bytes: int, shard_bytes: float) -> int:
    """The smallest count in SHARD_COUNTS that keeps shards under ``shard_bytes`` and gives at
    least MIN_SHARDS shards, never more shards than rows."""
    if rows == 0:
        return 0
    need = max(math.ceil(total_bytes / shard_bytes), MIN_SHARDS)
    fitting = [n for n in SHARD_COUNTS if n <= rows]
    return next((n for n in fitting if n >= need), fitting[-1])


def sha256_of(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def assemble(
    parts: Sequence[Path], out_dir: Path, split: str, schema: pa.Schema, shard_bytes: float
) -> list[ShardInfo]:
    rows_per_part = [pq.ParquetFile(p).metadata.num_rows for p in parts]
    total = sum(rows_per_part)
    n = shard_count(total, sum(p.stat().st_size for p in parts), shard_bytes)
    bounds = [k * total // n for k in range(n + 1)] if n else [0]
    (out_dir / "data").mkdir(parents=True, exist_ok=True)
    shards: list[ShardInfo] = []
    batches = _batches(parts)
    carry: pa.Table | None = None
    for k in range(n):
        want = bounds[k + 1] - bounds[k]
        rel = f"data/{split}-{k:05d}-of-{n:05d}.parquet"
        tmp = out_dir / (rel + ".tmp")
        with pq.ParquetWriter(tmp, schema, compression="snappy") as w:
            written = 0
            while written < want:
                if carry is None or carry.num_rows == 0:
                    carry = next(batches)
                take = min(want - written, carry.num_rows)
                w.write_table(carry.slice(0, take), row_group_size=ROW_GROUP)
                carry = carry.slice(take)
                written += take
        os.replace(tmp, out_dir / rel)
        shards.append(ShardInfo(rel, want, (out_dir / rel).stat().st_size, sha256_of(out_dir / rel)))
    return shards


def _batches(parts: Sequence[Path]):
    for p in parts:
        f = pq.ParquetFile(p)
        for i in range(f.num_row_groups):
            yield f.read_row_group(i)
