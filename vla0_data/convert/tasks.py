"""The work unit of a conversion, as a plain function of picklable arguments (for process pools
and Ray alike): write one episode's rows to a part file (the scan is :mod:`vla0_data.runner.scan`).

A part's location is a local path or a URI. For a URI the task writes a temporary file of its
own machine and PUTs it, then its metadata: nothing goes through the process that planned the
run, nor touches its disk, so a task runs on any node that reaches the store."""

from __future__ import annotations

import os
import tempfile
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.config.pipeline import OutputSpec
from vla0_data.convert.chunks import episode_chunks
from vla0_data.core.prompt import prompt_messages, system_prompt
from vla0_data.io.durable import written
from vla0_data.io.jsonfile import json_text, write_json_atomic
from vla0_data.shards.manifest import sha256_of
from vla0_data.shards.tiling import compose, encode
from vla0_data.sources import Episode, naming
from vla0_data.sources.model import Drops

ROWS_PER_BATCH = 64


# Planned frames per part: one long episode is written by several processes at once. Fixed, not
# derived from the worker count, so the parts (and so the shards) are the same for any count.
FRAMES_PER_PART = 128


@dataclass(frozen=True)
class WriteTask:
    """Write planned frames ``start <= index < stop`` of one episode to one part file."""

    episode: Episode
    output: OutputSpec
    part_path: str  # a path, or a URI (the part is then PUT there)
    source_name: str  # the source column: a name, not a path, so shards do not depend on where
    start: int = 0
    stop: int | None = None


@dataclass(frozen=True)
class PartResult:
    rows: int
    drops: dict[str, dict[str, int]]
    sha256: str  # of the part file: a resumed run re-makes a part that no longer matches

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "drops": self.drops, "sha256": self.sha256}


def part_meta_path(part_path: str | os.PathLike[str]) -> str:
    """Where a part's :class:`PartResult` lies; written after the part, so its presence means
    the part is complete."""
    text = os.fspath(part_path)
    if _is_uri(text):
        head, _, query = text.partition("?")
        return f"{head.removesuffix('.parquet')}.json{'?' + query if query else ''}"
    return str(Path(text).with_suffix(".json"))


def _is_uri(location: str) -> bool:
    from vla0_data.storage.uri import is_uri  # imports nothing beyond the standard library

    return is_uri(location)


@contextmanager
def output_file(location: str) -> Iterator[Path]:
    """``with output_file(location) as tmp:`` write the whole file to ``tmp``; when the block ends
    it becomes ``location``: a local path by a durable rename, a URI by one PUT (whole or absent)
    from a temporary folder of this machine. On failure nothing is left under either name."""
    if not _is_uri(location):
        Path(location).parent.mkdir(parents=True, exist_ok=True)
        with written(location) as tmp:
            yield tmp
        return
    from vla0_data.storage.commit import put_file

    with tempfile.TemporaryDirectory(prefix="vla0-put-") as folder:
        tmp = Path(folder) / Path(location.split("?", 1)[0]).name
        yield tmp
        put_file(tmp, location)


def write_meta(location: str, doc: dict[str, Any]) -> None:
    """A part's metadata: atomically, in the same bytes, on disk or as one object."""
    if _is_uri(location):
        from vla0_data.storage.commit import put_bytes

        put_bytes(json_text(doc).encode(), location)
    else:
        write_json_atomic(location, doc)


def write_episode(task: WriteTask) -> PartResult:
    """Encode one episode's frames into rows and write them, whole, to ``task.part_path``.

    A part holds everything that does not depend on the stats, so it can be written while other
    sources are still being scanned; the action text (which does) is added at assembly."""
    # pyarrow here, not at the top: the process that plans a conversion submits these tasks
    # (so imports this module) before it needs pyarrow, which it imports while workers write
    import pyarrow.parquet as pq

    from vla0_data.io.arrow import table
    from vla0_data.shards.schema import part_schema

    out = task.output
    ep = task.episode
    actions = ep.actions()
    chunks, pad, usable = episode_chunks(actions, ep.ticks(), out.horizon, out.end)
    system = system_prompt(out.horizon, actions.shape[1], out.bins)
    schema = part_schema(out.horizon, actions.shape[1])
    cams = list(ep.camera_names)
    size, fmt = (out.image_width, out.image_height), out.image_format
    rows = 0
    batch: list[tuple[int, Any, list[dict[str, Any]], int, int]] = []  # frame, state, images, stamp, tick

    def flush() -> None:
        idx = np.array([b[0] for b in batch], dtype=np.int64)
        n = len(batch)
        columns = {
            "images": [b[2] for b in batch],
            "prompt": [prompt_messages(system, ep.task, n_images=len(b[2])) for b in batch],
            "actions": chunks[idx],
            "action_pad": pad[idx],
            "state": [[] if b[1] is None else b[1].tolist() for b in batch],
            "frame": idx,
            "timestamp": np.array([b[4] for b in batch], dtype=np.int64) / ep.fps,
            "log_time_ns": (
                np.array([b[3] for b in batch], dtype=np.int64) if ep.absolute_clock else [None] * n
            ),
            "task": [ep.task] * n,
            "source": [task.source_name] * n,
        }
        writer.write_table(table(columns, schema))

    not_usable = 0
    before = Counter(ep.drops.counts)  # the scan's drops: reported by an episode's first part only
    # A frame holding the same decoded images as the one before (a camera slower than the frame
    # rate, or a late message held) reuses its encoded bytes: the arrays are kept, so `is` cannot
    # be fooled by a reused id.
    held: list[np.ndarray] = []
    encoded = b""
    with output_file(task.part_path) as tmp:
        with pq.ParquetWriter(tmp, schema) as writer, naming(ep.source):
            for frame in ep.frames(task.start, task.stop):
                i = frame.index
                if not usable[i]:
                    not_usable += 1
                    continue
                images = []
                if cams:
                    arrays = [frame.images[c] for c in cams]
                    same = len(arrays) == len(held) and all(a is b for a, b in zip(arrays, held, strict=True))
                    if not same:
                        encoded = encode(compose(frame.images, cams, size), fmt, out.jpeg_quality)
                        held = arrays
                    images = [{"bytes": encoded, "path": None}]
                batch.append((i, frame.state, images, frame.timestamp_ns, frame.tick))
                if len(batch) == ROWS_PER_BATCH:
                    flush()
                    rows += len(batch)
                    batch = []
            if batch:
                flush()
                rows += len(batch)
        digest = sha256_of(tmp)  # of what is written, before it leaves this machine
    drops = (ep.drops if task.start == 0 else Drops(ep.drops.counts - before)).to_dict()
    if not_usable:
        drops.setdefault("chunk", {})["end_of_run"] = not_usable
    result = PartResult(rows, drops, digest)
    write_meta(part_meta_path(task.part_path), result.to_dict())
    return result
