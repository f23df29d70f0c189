"""The work unit of a conversion, as a plain function of picklable arguments (for process pools
and Ray alike): write one episode's rows to a part file (the scan is :mod:`vla0_data.runner.scan`)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.config.pipeline import OutputSpec
from vla0_data.convert.chunks import episode_chunks
from vla0_data.core.prompt import prompt_messages, system_prompt
from vla0_data.io.durable import written
from vla0_data.io.jsonfile import write_json_atomic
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
    part_path: str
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


def part_meta_path(part_path: str | os.PathLike[str]) -> Path:
    """Where a part's :class:`PartResult` lies; written after the part, so its presence means
    the part is complete."""
    return Path(part_path).with_suffix(".json")


def write_episode(task: WriteTask) -> PartResult:
    """Encode one episode's frames into rows and write them, atomically, to ``task.part_path``.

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
    size = (out.image_width, out.image_height)
    Path(task.part_path).parent.mkdir(parents=True, exist_ok=True)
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
    with written(task.part_path) as tmp, pq.ParquetWriter(tmp, schema) as writer, naming(ep.source):
        for frame in ep.frames(task.start, task.stop):
            i = frame.index
            if not usable[i]:
                not_usable += 1
                continue
            images = []
            if cams:
                arrays = [frame.images[c] for c in cams]
                if len(arrays) != len(held) or any(a is not b for a, b in zip(arrays, held, strict=False)):
                    encoded = encode(compose(frame.images, cams, size), out.image_format, out.jpeg_quality)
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
    drops = (ep.drops if task.start == 0 else Drops(ep.drops.counts - before)).to_dict()
    if not_usable:
        drops.setdefault("chunk", {})["end_of_run"] = not_usable
    result = PartResult(rows, drops, sha256_of(task.part_path))
    write_json_atomic(part_meta_path(task.part_path), result.to_dict())
    return result
