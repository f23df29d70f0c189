"""A mixture streamed as one ``datasets.IterableDataset``: the members interleaved by the plan.

The epoch's positions are cut into contiguous blocks (240; fewer for a short epoch, see
:func:`~vla0_data.mixture.sampling.block_count`), the dataset's shards: ``datasets`` (and
Accelerate through it) hands each rank and each data-loader worker its own blocks, so every
position of an epoch is read once, by one of them. A block's rows of one member are a contiguous
run of that member's cycle (the interleave assigns ordinals in order), so every reader reads
each member's shards sequentially, row group by row group, and no two readers read the same
rows. Each block is one arrow table, so rows reach ``datasets`` as a shard's do (decoded by its
formatter, not re-encoded). Each row keeps its own action text, prompt and
stats and gains a ``member`` column; a member's task prefix is put before its instruction.
"""

from __future__ import annotations

import bisect
import os
from collections.abc import Iterator, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from vla0_data.core.masking import MaskingConfig, mask_positions, masking_rng
from vla0_data.mixture.manifest import Mixture
from vla0_data.mixture.sampling import block_bounds, block_count, member_start, rows_before_blocks, schedule

COLUMNS = (
    "images",
    "prompt",
    "completion",
    "action_text",
    "actions",
    "action_pad",
    "state",
    "episode",
    "frame",
    "timestamp",
    "task",
    "source",
)
# A member whose split's shards are this small is held in memory by each reader.
IN_MEMORY = 64 << 20


# A member's shard as the cycle reads it: (path or URI, rows, bytes, sha256), from its manifest.
Shard = tuple[str, int, int, str]


def _parquet(shard: Shard) -> Any:
    """A shard as a ``ParquetFile``, local or in object storage (a verified one from the bytes
    its check fetched)."""
    from vla0_data.storage.uri import is_uri

    path, _, _, sha256 = shard
    if not is_uri(path):
        import pyarrow.parquet as pq

        return pq.ParquetFile(path)
    from vla0_data.shards.remote import opened
    from vla0_data.storage.rpath import RemotePath

    return opened((RemotePath(path), sha256))


class MemberCycle:
    """A member's split as an endless cycle of rows in stored order, read by ordinal ranges.

    The shards' rows come from the manifest, so nothing is opened before it is read; one shard
    is open at a time (a reader goes through a member's shards in order)."""

    def __init__(self, shards: Sequence[Shard], columns: Sequence[str] = COLUMNS) -> None:
        self.columns = list(columns)
        self._shards = list(shards)
        self._starts = [0]  # each shard's first ordinal
        for _, rows, _, _ in self._shards[:-1]:
            self._starts.append(self._starts[-1] + rows)
        self.rows = sum(rows for _, rows, _, _ in self._shards)
        self._open: tuple[int, Any, list[int]] = (-1, None, [])  # shard, file, row groups' starts
        self._last: tuple[tuple[int, int], Any] = ((-1, -1), None)  # the row group read last
        self._small = sum(size for _, _, size, _ in self._shards) <= IN_MEMORY
        self._all: Any = None

    def _whole(self) -> Any:
        import pyarrow as pa

        if self._all is None:
            self._all = pa.concat_tables([_parquet(s).read(columns=self.columns) for s in self._shards])
        return self._all

    def read(self, start: int, count: int) -> Any:
        """A table of ``count`` rows from ordinal ``start`` of the cycle (wrapping round as often
        as needed)."""
        import pyarrow as pa

        parts, pos = [], start % self.rows
        while count > 0:
            take = min(count, self.rows - pos)
            parts += self._linear(pos, pos + take)
            count -= take
            pos = 0
        return pa.concat_tables(parts) if len(parts) != 1 else parts[0]

    def _file(self, k: int) -> tuple[Any, list[int]]:
        """Shard ``k`` opened, with its row groups' first ordinals (and the end)."""
        if self._open[0] != k:
            f = _parquet(self._shards[k])
            starts = [self._starts[k]]
            for g in range(f.metadata.num_row_groups):
                starts.append(starts[-1] + f.metadata.row_group(g).num_rows)
            self._open = (k, f, starts)
        return self._open[1], self._open[2]

    def _linear(self, a: int, b: int) -> list[Any]:
        if self._small:  # read once, then sliced: a small member repeats many times an epoch
            return [self._whole().slice(a, b - a)]
        out = []
        while a < b:
            k = bisect.bisect_right(self._starts, a) - 1
            f, starts = self._file(k)
            g = bisect.bisect_right(starts, a) - 1
            if self._last[0] != (k, g):  # blocks meet inside a row group: read it once
                self._last = ((k, g), f.read_row_group(g, columns=self.columns))
            end = min(b, starts[g + 1])
            out.append(self._last[1].slice(a - starts[g], end - a))
            a = end
        return out


# ``datasets`` calls the generator once per block: what every block of a reader shares is kept.
@lru_cache(maxsize=16)
def _cycle(shards: tuple[Shard, ...]) -> MemberCycle:
    return MemberCycle(shards)


@lru_cache(maxsize=2)
def _epoch(counts: tuple[int, ...], seed: int, epoch: int) -> tuple[np.ndarray, np.ndarray]:
    """The epoch's labels, and per block boundary the rows each member gave before it."""
    labels = schedule(counts, seed, epoch)
    total = len(labels)
    return labels, rows_before_blocks(labels, len(counts), total, block_count(total))


def _prefixed(t: Any, prefix: str) -> Any:
    """The member's task prefix before its instruction, in ``task`` and in the user turn."""
    import pyarrow as pa

    tasks = t.column("task").to_pylist()
    prompts = t.column("prompt").to_pylist()
    for task, prompt in zip(tasks, prompts, strict=True):
        for msg in prompt:
            if msg["role"] == "user":
                for part in msg["content"]:
                    if part["type"] == "text" and part["text"] == task:
                        part["text"] = prefix + task
    t = t.set_column(t.schema.get_field_index("task"), "task", pa.array([prefix + x for x in tasks]))
    i = t.schema.get_field_index("prompt")
    return t.set_column(i, "prompt", pa.array(prompts, type=t.schema.field("prompt").type))


def mixture_tables(
    blocks: list[int],
    mix: Mixture,
    files: tuple[tuple[Shard, ...], ...],
    epochs: tuple[int, ...],
    masking: MaskingConfig | None,
    mask_seed: int,
) -> Iterator[tuple[str, Any]]:
    """One arrow table per block of ``blocks`` (block ids, each epoch of ``epochs`` in turn), its
    rows in the interleave's order. ``datasets`` runs this once per block, in each reader."""
    import pyarrow as pa

    from vla0_data.shards.load import sample_key

    cycles = [_cycle(f) for f in files]
    names = np.asarray([m.name for m in mix.members])
    prefixes = [m.spec.task_prefix for m in mix.members]
    schema = _common_schema()
    bounds = block_bounds(mix.plan.total, block_count(mix.plan.total))
    for epoch in epochs:
        labels, taken = _epoch(mix.plan.counts, mix.spec.seed, epoch)
        for b in blocks:
            lo, hi = bounds[b]
            if lo == hi:
                continue
            part = labels[lo:hi]
            start = member_start(mix.plan.counts, epoch, taken[b])
            here = taken[b + 1] - taken[b]
            tables = []
            for i in np.flatnonzero(here):
                t = cycles[i].read(int(start[i]), int(here[i]))
                if prefixes[i]:
                    t = _prefixed(t, prefixes[i])
                tables.append(t.cast(schema))
            # the members' rows, concatenated member by member, put in the interleave's order
            where = np.empty(len(part), dtype=np.int64)
            where[np.argsort(part, kind="stable")] = np.arange(len(part))
            t = pa.concat_tables(tables).take(pa.array(where))
            t = t.append_column("member", pa.array(names[part].tolist(), type=pa.string()))
            if masking is not None:
                lengths = pa.compute.utf8_length(t.column("action_text")).to_numpy()
                keys = zip(t.column("episode").to_numpy(), t.column("frame").to_numpy(), strict=True)
                masks = [
                    mask_positions(int(n), masking_rng(mask_seed, epoch, sample_key(e, f)), masking).tolist()
                    for n, (e, f) in zip(lengths, keys, strict=True)
                ]
                t = t.append_column("mask_positions", pa.array(masks, type=pa.list_(pa.int64())))
            yield f"{epoch}:{b}", t


@lru_cache(maxsize=1)
def _common_schema() -> Any:
    """A shard row's arrow schema with actions of any H and D: every member's rows fit it."""
    import pyarrow as pa

    from vla0_data.shards.schema import row_schema

    base = row_schema(1, 1)
    fields = []
    for name in COLUMNS:
        f = base.field(name)
        if name == "actions":
            f = pa.field(name, pa.list_(pa.list_(pa.float64())))
        elif name == "action_pad":
            f = pa.field(name, pa.list_(pa.bool_()))
        fields.append(f)
    return pa.schema(fields)


def member_shards(mix: Mixture, verify: bool) -> tuple[tuple[Shard, ...], ...]:
    """Each member's split's shards, checked as ``load_shards`` checks a shard folder's."""
    from vla0_data.shards.load import shard_paths
    from vla0_data.storage.rpath import path_of

    out = []
    for m in mix.members:
        files = shard_paths(m.spec.shards, m.spec.split, verify, m.manifest)
        entries = m.manifest.split(m.spec.split, path_of(m.spec.shards)).shards
        out.append(tuple((f, e.rows, e.bytes, e.sha256) for f, e in zip(files, entries, strict=True)))
    return tuple(out)


def first_rows(path: str | os.PathLike[str], n: int) -> list[dict[str, Any]]:
    """The first ``n`` rows of a mixture's epoch 0 as stored (images as bytes), for a preview."""
    from vla0_data.mixture.manifest import read_mixture

    mix = read_mixture(path, verify=False)
    files = member_shards(mix, verify=True)
    rows: list[dict[str, Any]] = []
    for _, t in mixture_tables(list(range(block_count(mix.plan.total))), mix, files, (0,), None, 0):
        rows += t.slice(0, n - len(rows)).to_pylist()
        if len(rows) >= n:
            break
    return rows


def features(masking: bool) -> Any:
    """The rows' ``datasets.Features``: a shard's, with actions of any H and D, and ``member``."""
    import datasets

    from vla0_data.shards.schema import row_schema

    base = datasets.Features.from_arrow_schema(row_schema(1, 1))
    f = datasets.Features({k: base[k] for k in COLUMNS})
    f["actions"] = datasets.List(datasets.List(datasets.Value("float64")))
    f["action_pad"] = datasets.List(datasets.Value("bool"))
    f["member"] = datasets.Value("string")
    if masking:
        f["mask_positions"] = datasets.List(datasets.Value("int64"))
    return f


def load_mixture(
    path: str | os.PathLike[str],
    masking: MaskingConfig | None,
    seed: int = 0,
    epoch: int = 0,
    epochs: int = 1,
    verify: bool = True,
) -> Any:
    """The ``datasets.IterableDataset`` of a mixture folder's epochs ``epoch .. epoch + epochs - 1``
    (``seed`` seeds the masking; the interleave's seed is the mixture's)."""
    import datasets
    from datasets.iterable_dataset import ArrowExamplesIterable

    from vla0_data.mixture.manifest import read_mixture
    from vla0_data.shards.load import decoded_once

    mix = read_mixture(path, verify=False)
    files = member_shards(mix, verify)

    kwargs = {
        # the one list: datasets divides it among ranks and workers
        "blocks": list(range(block_count(mix.plan.total))),
        "mix": mix,
        "files": files,
        "epochs": tuple(range(epoch, epoch + epochs)),
        "masking": masking,
        "mask_seed": seed,
    }
    info = datasets.DatasetInfo(features=features(masking is not None))
    # as a shard folder's rows: datasets alone would decode each row's image twice
    return decoded_once(datasets.IterableDataset(ArrowExamplesIterable(mixture_tables, kwargs), info=info))
