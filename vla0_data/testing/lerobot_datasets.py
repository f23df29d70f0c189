"""LeRobot v3.0 datasets from arrays, for tests and benchmarks, written by the exporter's own
writer (``vla0_data.export``): the project has one LeRobot writer."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from vla0_data.export.episode import EpisodeTask, export_episode
from vla0_data.export.lerobot_v3_writer import DatasetWriter, Layout
from vla0_data.export.video import VideoSettings
from vla0_data.io.arrow import to_numpy
from vla0_data.sources.model import Drops, Frame

ENCODERS = {"h264": "libx264", "av1": "libsvtav1", "mpeg4": "mpeg4"}


@dataclass(frozen=True)
class EpisodeData:
    actions: np.ndarray  # (T, D)
    states: np.ndarray  # (T, S)
    images: dict[str, np.ndarray]  # camera (feature key) -> (T, H, W, 3) uint8
    task: str


@dataclass
class _ArrayEpisode:
    """An :class:`EpisodeData` as a reader's episode: every frame planned and kept."""

    data: EpisodeData
    fps: float
    source: str = "arrays"
    index: int = 0
    drops: Drops = field(default_factory=Drops)

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(sorted(self.data.images))

    @property
    def n_frames(self) -> int:
        return len(self.data.actions)

    def actions(self) -> np.ndarray:
        return np.asarray(self.data.actions)

    def states(self) -> np.ndarray:
        return np.asarray(self.data.states)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        for i in range(start, self.n_frames if stop is None else stop):
            images = {c: self.data.images[c][i] for c in self.camera_names}
            yield Frame(i, i, round(i / self.fps * 1e9), images, self.data.states[i], self.data.actions[i])


def write_lerobot_v3(
    root: str | os.PathLike[str],
    episodes: Sequence[EpisodeData],
    fps: int = 30,
    action_names: Sequence[str] = (),
    state_names: Sequence[str] = (),
    codec: str = "h264",
    image_mode: str = "video",  # video | image (PNG bytes in the parquet)
    robot_type: str = "so100_follower",
    crf: int = 18,
) -> Path:
    """One dataset of ``episodes`` (every episode with the same cameras, all frames kept)."""
    root = Path(root)
    d, s = episodes[0].actions.shape[1], episodes[0].states.shape[1]
    video = VideoSettings.lerobot(ENCODERS[codec], crf) if image_mode == "video" else None
    cams = sorted(episodes[0].images)
    h, w = episodes[0].images[cams[0]].shape[1:3] if cams else (0, 0)
    layout = Layout(
        fps=fps,
        action_names=tuple(action_names) or tuple(f"a{i}" for i in range(d)),
        state_names=tuple(state_names) or tuple(f"s{i}" for i in range(s)),
        cameras=tuple((c, w, h) for c in cams),
        video=video,
        robot_type=robot_type,
    )
    writer = DatasetWriter(root, layout)
    with tempfile.TemporaryDirectory(dir=root.parent if root.parent.exists() else None) as work:
        for i, data in enumerate(episodes):
            task = EpisodeTask(_ArrayEpisode(data, fps, index=i), work, f"ep-{i:06d}", (w, h), video)  # type: ignore[arg-type]
            doc = export_episode(task)
            part = pq.ParquetFile(task.part).read()
            writer.add(
                data.task,
                to_numpy(part.column("tick")),
                np.asarray(data.actions),
                np.asarray(data.states),
                images=[part.column(f"image{c}").combine_chunks() for c in range(len(cams))]
                if not video
                else (),
                videos=[task.video_path(c) for c in range(len(cams))] if video else (),
                histograms=[np.asarray(hist) for hist in doc["pixel_histograms"] if hist is not None],
                nbytes=task.part.stat().st_size,
            )
        writer.close()
    return root
