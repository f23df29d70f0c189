"""The work units of a conversion, as plain functions of picklable arguments (for process pools
and Ray alike): scan one source, write one episode's rows to a part file."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.config.pipeline import OutputSpec, PipelineSpec
from vla0_data.convert.chunks import episode_chunks
from vla0_data.core.prompt import prompt_messages, system_prompt
from vla0_data.core.stats import ActionStats
from vla0_data.io.durable import replace_durably, temp_path
from vla0_data.io.jsonfile import write_json_atomic
from vla0_data.shards.tiling import compose, encode
from vla0_data.sources import Episode, naming, open_recording
from vla0_data.sources.model import Drops

if TYPE_CHECKING:
    from vla0_data.curate.apply import Curation

ROWS_PER_BATCH = 64


@dataclass(frozen=True)
class EpisodeInfo:
    """What the scan learns about one episode, without decoding an image."""

    source: str
    local_index: int
    n_frames: int
    task: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    camera_names: tuple[str, ...]
    stats: dict[str, Any] | None  # ActionStats.to_dict() of its actions, None if it has none
    drops: dict[str, dict[str, int]]
    repeated: dict[str, int]  # stream -> ticks repeating the previous message (fps above its rate)


def scan_source(
    path: str, spec: PipelineSpec, native: bool = False, curation: Curation | None = None, source: int = 0
) -> list[tuple[EpisodeInfo, Episode]]:
    """Open and plan one source (no image decoded): every episode with what stats need.

    The episodes come back picklable (their plan travels, their open file does not), so any
    worker can write any of them without planning the recording again. Their images decode at
    the spec's output size, or with ``native`` at the size they were recorded. The spec travels
    as it is (it was validated where it was read): a worker parses no TOML and imports no JSON
    Schema validator. ``curation`` (source number ``source``) maps instructions and filters
    frames before the stats are taken.
    """
    with naming(path):
        return _scan(path, spec, native, curation, source)


def _scan(
    path: str, spec: PipelineSpec, native: bool, curation: Curation | None, source: int
) -> list[tuple[EpisodeInfo, Episode]]:
    rec = open_recording(path, spec.format, spec.msg_files)
    size = None if native else (spec.output.image_width, spec.output.image_height)
    try:
        eps = list(rec.episodes(spec, size))
        if curation is not None and curation.active:
            from vla0_data.curate.apply import curate_source

            eps = curate_source(eps, source, curation)
        out = []
        for i, ep in enumerate(eps):
            actions = ep.actions()
            names = ep.action_names or ActionStats.default_names(actions.shape[1])
            stats = (
                ActionStats.from_array(actions, names, where=f"{path} episode {ep.index}")
                if len(actions)
                else None
            )
            ep.ticks()  # computed now, so that it travels with the episode
            info = EpisodeInfo(
                source=path,
                local_index=i,
                n_frames=ep.n_frames,
                task=ep.task,
                state_names=tuple(ep.state_names),
                action_names=tuple(names),
                camera_names=tuple(ep.camera_names),
                stats=stats.to_dict() if stats is not None else None,
                drops=ep.drops.to_dict(),
                repeated=dict(ep.repeated),
            )
            out.append((info, ep))
    finally:
        rec.close()
    for _, ep in out:
        base = getattr(ep, "base", ep)  # a filtered episode's reader
        if hasattr(base, "recording"):
            base.recording = None  # reopened on demand by whoever writes it
    return out


def scan_task(args: tuple[Any, ...]) -> list[tuple[EpisodeInfo, Episode]]:
    """:func:`scan_source` on one (path, spec[, native[, curation, source]]) tuple, the form the
    engines submit."""
    return scan_source(*args)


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

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "drops": self.drops}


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
    tmp = temp_path(task.part_path)
    tmp.parent.mkdir(parents=True, exist_ok=True)
    rows = 0
    batch: list[tuple[int, Any, list[dict[str, Any]], int]] = []  # frame, state, images, stamp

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
            "timestamp": np.array([b[3] for b in batch], dtype=np.int64) / 1e9,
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
    with pq.ParquetWriter(tmp, schema) as writer, naming(ep.source):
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
            batch.append((i, frame.state, images, frame.timestamp_ns))
            if len(batch) == ROWS_PER_BATCH:
                flush()
                rows += len(batch)
                batch = []
        if batch:
            flush()
            rows += len(batch)
    replace_durably(tmp, task.part_path)
    drops = (ep.drops if task.start == 0 else Drops(ep.drops.counts - before)).to_dict()
    if not_usable:
        drops.setdefault("chunk", {})["end_of_run"] = not_usable
    result = PartResult(rows, drops)
    write_json_atomic(part_meta_path(task.part_path), result.to_dict())
    return result
