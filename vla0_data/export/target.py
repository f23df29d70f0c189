"""The export target seam: what ``export`` hands a dataset format, and what it gets back.

``export`` reads the recordings (the runner's scan), prepares every episode in parallel (its
vectors to a part file, each camera to an mp4 or PNG cells, the pixel histograms), then, in
episode order, hands each one to the target's writer: :meth:`ExportTarget.begin` with the
dataset's :class:`DatasetShape`, :meth:`TargetWriter.add_episode` per episode,
:meth:`TargetWriter.finish` for the :class:`TargetReport`. A target is one module that
implements these (LeRobot v3.0: :mod:`vla0_data.export.lerobot_v3`), listed in ``TARGETS``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    import pyarrow as pa

    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.export.run import ExportOptions
    from vla0_data.export.video import VideoSettings


@dataclass(frozen=True)
class DatasetShape:
    """What every episode of the dataset shares, known once the first episode is prepared."""

    fps: float
    robot_type: str
    action_names: tuple[str, ...]
    state_names: tuple[str, ...] | None  # None: no state
    cameras: tuple[tuple[str, int, int], ...]  # (the target's camera key, width, height)
    video: VideoSettings | None  # None: images as PNG cells


@dataclass(frozen=True)
class ExportedEpisode:
    """One prepared episode, handed to the writer in dataset order."""

    task: str
    ticks: np.ndarray  # 1/fps periods from its first row (gaps where ticks were dropped)
    action: np.ndarray  # (n, D)
    state: np.ndarray | None  # (n, S)
    images: Sequence[pa.Array] = ()  # per camera, PNG cells, when not video
    videos: Sequence[Path] = ()  # per camera, its mp4, when video
    histograms: Sequence[np.ndarray] = ()  # per camera, (3, 256) pixel counts of sampled frames
    nbytes: int = 0  # its rows' size on disk (for rolling files over)


@dataclass(frozen=True)
class TargetReport:
    """What the target wrote."""

    episodes: int
    frames: int


class TargetWriter(Protocol):
    def add_episode(self, episode: ExportedEpisode) -> None: ...

    def finish(self) -> TargetReport:
        """Finish every file and write the metadata."""
        ...

    def abort(self) -> None:
        """Stop after a failure: remove the files being filled (they would be half-written)."""
        ...


class ExportTarget(Protocol):
    """A dataset format ``export`` writes."""

    name: str
    report_path: str  # where export's own report (schemas/export_report.schema.json) lies in it

    def check(self, spec: PipelineSpec, options: ExportOptions) -> None:
        """Refuse, before any work, what the format cannot hold (LeRobot: a fractional fps)."""
        ...

    def video(self, options: ExportOptions) -> VideoSettings | None:
        """How cameras are encoded (None: PNG cells in the rows)."""
        ...

    def camera_key(self, camera: str) -> str:
        """A camera's name in the dataset (LeRobot: ``observation.images.<camera>``)."""
        ...

    def holds_dataset(self, out: Path) -> bool:
        """Whether ``out`` holds a dataset of this format (refused without --overwrite)."""
        ...

    def owns(self, name: str) -> bool:
        """Whether a file or folder of this name at a dataset's top is the dataset's: what
        --overwrite may discard (anything else in the folder refuses the export)."""
        ...

    def begin(self, out: Path, shape: DatasetShape, options: ExportOptions) -> TargetWriter: ...

    def card(self, out: Path, report: Mapping[str, Any]) -> str:
        """The dataset's card (``README.md`` at its root: the Hugging Face dataset card format),
        from the finished dataset in ``out`` and export's ``report``."""
        ...
