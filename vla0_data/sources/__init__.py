"""Recording sources: one facade over ROS bags, MCAP and LeRobot datasets.

``open_recording(path)`` detects the format and returns an object with ``streams()`` (what is
in it) and ``episodes(spec)`` (lazily read, aligned episodes).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from vla0_data.errors import Vla0Error
from vla0_data.sources.backends import McapBackend, RecordingError, RosbagsBackend
from vla0_data.sources.lerobot import LeRobotRecording
from vla0_data.sources.messages import MessageRecording
from vla0_data.sources.model import Drops, Episode, Frame, StreamInfo

Recording = MessageRecording | LeRobotRecording


def detect_format(path: str | os.PathLike[str]) -> str:
    """``lerobot``, ``rosbag`` or ``mcap`` (non-ROS MCAP), from the path and file header."""
    p = Path(path)
    if not p.exists():
        raise Vla0Error(f"{p}: no such file or folder")
    if p.is_dir():
        if (p / "meta" / "info.json").exists():
            return "lerobot"
        if (p / "metadata.yaml").exists() or any(p.glob("*.db3")) or any(p.glob("*.mcap")):
            return "rosbag"
        raise Vla0Error(f"{p}: not a LeRobot dataset (meta/info.json) nor a ROS 2 bag (metadata.yaml)")
    if p.stat().st_size == 0:
        raise Vla0Error(f"{p}: empty file")
    suffix = p.suffix.lower()
    if suffix in (".bag", ".db3"):
        return "rosbag"
    if suffix == ".mcap":
        with McapBackend(p) as b:
            return "rosbag" if b.profile == "ros2" else "mcap"
    raise Vla0Error(
        f"{p}: unknown recording type {suffix or '(no suffix)'}; expected .bag, .db3, .mcap or a folder"
    )


def open_recording(
    path: str | os.PathLike[str], fmt: str = "auto", msg_files: Sequence[str] = ()
) -> Recording:
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt == "lerobot":
        return LeRobotRecording(path)
    if fmt == "rosbag":
        return MessageRecording(RosbagsBackend(path, msg_files), "rosbag", tuple(msg_files))
    if fmt == "mcap":
        return MessageRecording(McapBackend(path), "mcap")
    raise Vla0Error(f"unknown recording format {fmt!r}; use auto, rosbag, mcap or lerobot")


__all__ = [
    "Drops",
    "Episode",
    "Frame",
    "LeRobotRecording",
    "MessageRecording",
    "Recording",
    "RecordingError",
    "StreamInfo",
    "detect_format",
    "open_recording",
]
