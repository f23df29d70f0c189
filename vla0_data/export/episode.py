"""One episode's share of an export, as a plain function of picklable arguments (any worker,
process pool or Ray): its rows' ticks and vectors to a part file, each camera to its own mp4
(or PNG cells), and the pixel histograms its image stats come from. Where the rows land in the
dataset is decided later, in order.

pyarrow is imported where a part is written, in the worker: the planning process imports this
module for :class:`EpisodeTask` before its scan, and pyarrow is a tenth of a second of import."""

from __future__ import annotations

import contextlib
import functools
import io
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.core import feature_stats as fs
from vla0_data.export.video import VideoEncoder, VideoSettings, check_video_size
from vla0_data.io.durable import replace_durably, temp_path, written
from vla0_data.io.jsonfile import write_json_atomic
from vla0_data.shards.manifest import sha256_of
from vla0_data.sources import Episode, naming
from vla0_data.sources.model import Drops

if TYPE_CHECKING:
    import pyarrow as pa

Size = tuple[int, int]  # (width, height)


@dataclass(frozen=True)
class EpisodeTask:
    """Export the episode's frames into ``work/stem.*``, every camera at ``size`` (w, h), or
    with None at its first frame's size."""

    episode: Episode
    work: str
    stem: str
    size: Size | None
    video: VideoSettings | None  # None: images as PNG bytes in the parquet (LeRobot "image")

    @property
    def part(self) -> Path:
        return Path(self.work) / f"{self.stem}.parquet"

    @property
    def meta(self) -> Path:
        return Path(self.work) / f"{self.stem}.json"

    def video_path(self, camera: int) -> Path:
        return Path(self.work) / f"{self.stem}.cam{camera}.mp4"


def part_schema(dims: int, state_dims: int | None, image_cameras: int) -> pa.Schema:
    import pyarrow as pa

    cols = [
        pa.field("tick", pa.int64()),
        pa.field("action", pa.list_(pa.float32(), dims)),
    ]
    if state_dims is not None:
        cols.append(pa.field("state", pa.list_(pa.float32(), state_dims)))
    image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    cols += [pa.field(f"image{c}", image) for c in range(image_cameras)]
    return pa.schema(cols)


def export_episode(task: EpisodeTask) -> dict[str, Any]:
    """One pass over the episode's frames, every camera's encoder fed at once; the part, the
    videos, then the meta (last: its presence means the rest is whole)."""
    ep = task.episode
    cams = list(ep.camera_names)
    actions, states = ep.actions(), ep.states()
    sampled = set(fs.sample_indices(ep.n_frames).tolist())
    hists: list[np.ndarray | None] = [None for _ in cams]
    cells: list[list[dict[str, Any]]] = [[] for _ in cams]
    rows: list[int] = []
    ticks: list[int] = []
    before = Counter(ep.drops.counts)
    tmps = [temp_path(task.video_path(c)) for c in range(len(cams))]
    sizes: list[Size] = []
    encoders: list[VideoEncoder] = []
    try:
        with naming(ep.source):
            for k, frame in enumerate(ep.frames()):
                if not rows:
                    sizes = [task.size or _size_of(frame.images[cam]) for cam in cams]
                    if task.video is not None:
                        for cam, size in zip(cams, sizes, strict=True):
                            check_video_size(size, task.video.encoder, f"camera {cam!r}")
                        encoders = [VideoEncoder(t, ep.fps, sizes[c], task.video) for c, t in enumerate(tmps)]
                rows.append(frame.index)
                ticks.append(frame.tick)
                for c, cam in enumerate(cams):
                    image = _sized(frame.images[cam], sizes[c])
                    if k in sampled:
                        h = fs.pixel_histogram(fs.downsample(image))
                        hists[c] = h if hists[c] is None else hists[c] + h
                    if encoders:
                        encoders[c].add(frame.tick - ticks[0], image)
                    else:
                        cells[c].append({"bytes": png(image), "path": None})
        for e in encoders:
            e.close()
        for c in range(len(encoders)):  # none when the episode yielded no frame
            replace_durably(tmps[c], task.video_path(c))
    except BaseException:  # a full disk, a refused write: no half video left behind
        for e in encoders:
            with contextlib.suppress(Exception):  # closed already, or failing as the write did
                e.close()
        for t in tmps:
            t.unlink(missing_ok=True)
        raise
    idx = np.array(rows, dtype=np.int64)
    columns: dict[str, Any] = {"tick": np.array(ticks, dtype=np.int64), "action": actions[idx]}
    if states is not None:
        columns["state"] = states[idx]
    if task.video is None:
        columns |= {f"image{c}": cells[c] for c in range(len(cams))}
    schema = part_schema(
        actions.shape[1], None if states is None else states.shape[1], 0 if task.video else len(cams)
    )
    _write_part(task.part, columns, schema)
    outputs = [task.part] + [task.video_path(c) for c in range(len(encoders))]
    doc = {
        "rows": len(rows),
        "sizes": [list(z) for z in sizes],
        "read_drops": Drops(ep.drops.counts - before).to_dict(),  # what reading the images dropped
        "pixel_histograms": [None if h is None else h.tolist() for h in hists],  # of sampled frames
        "sha256": {p.name: sha256_of(p) for p in outputs},  # what a resumed export checks
    }
    write_json_atomic(task.meta, doc)
    trim_heap()
    return doc


def _write_part(path: Path, columns: dict[str, Any], schema: pa.Schema) -> None:
    import pyarrow.parquet as pq

    from vla0_data.io.arrow import table

    with written(path) as tmp:
        pq.write_table(table(columns, schema), tmp)


def trim_heap() -> None:
    """Hand the heap's freed pages back to the OS (glibc's ``malloc_trim``; nothing elsewhere).
    Decoding and encoding an episode leave megabytes of freed buffers resident; without this the
    next phase stacks its own on top, so a 5-minute recording peaked 24 MB higher than with it."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim() -> Any:
    try:
        import ctypes

        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


def _size_of(image: np.ndarray) -> Size:
    return int(image.shape[1]), int(image.shape[0])


def _sized(image: np.ndarray, size: Size) -> np.ndarray:
    from PIL import Image

    w, h = size
    if image.shape[1] == w and image.shape[0] == h:
        return image
    return np.asarray(Image.fromarray(image).resize((w, h), Image.BILINEAR))


def png(image: np.ndarray) -> bytes:
    """An HWC frame as the PNG bytes of a LeRobot ``image`` cell."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()
