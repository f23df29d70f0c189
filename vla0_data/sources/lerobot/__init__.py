"""LeRobot datasets, v2.0/v2.1 and v3.0, read from disk without lerobot.

``layout`` (where a dataset keeps its files: named path constants and the checked templates of
``info.json``), ``meta_v2`` / ``meta_v3`` (each version's task and episode metadata, to one
``meta.EpisodeMeta``), ``recording`` (the dataset: its problems, streams and episodes),
``episode`` (one episode's rows and camera frames).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vla0_data.sources.lerobot.recording import LeRobotRecording

__all__ = ["LeRobotRecording"]


def __getattr__(name: str) -> Any:
    """``LeRobotRecording`` on first use: ``layout``'s path constants are imported by commands
    that read no LeRobot dataset (export's planning process, before its scan), without the
    reader's pyarrow."""
    if name == "LeRobotRecording":
        from vla0_data.sources.lerobot.recording import LeRobotRecording

        return LeRobotRecording
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
