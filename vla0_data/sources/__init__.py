"""Recording sources: one facade over ROS bags, MCAP and LeRobot datasets.

``open_recording(path)`` detects the format and returns a :class:`~vla0_data.sources.model.Recording`:
``streams()`` (what is in it) and ``episodes(spec)`` (lazily read, aligned episodes).

Message recordings (``messages``) read any :class:`~vla0_data.sources.backend.Backend`:
``rosbags_backend`` (ROS 1/ROS 2 bags) or ``mcap_backend`` (non-ROS MCAP). LeRobot datasets
have their own reader (``lerobot/``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.sources.backend import RecordingError
from vla0_data.sources.mcap_backend import McapBackend
from vla0_data.sources.messages import MessageRecording
from vla0_data.sources.model import Drops, Episode, Frame, Recording, StreamInfo
from vla0_data.sources.rosbags_backend import RosbagsBackend

if TYPE_CHECKING:
    from vla0_data.sources.lerobot import LeRobotRecording


def __getattr__(name: str) -> Any:
    """``LeRobotRecording`` loads on first use: a bag's conversion never imports the LeRobot
    reader (pyarrow.parquet and its metadata code, a fifth of a second of start-up)."""
    if name == "LeRobotRecording":
        from vla0_data.sources.lerobot import LeRobotRecording

        return LeRobotRecording
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@contextmanager
def naming(path: str | os.PathLike[str]) -> Iterator[None]:
    """Every error raised while reading recording ``path`` names it (readers name the topic,
    message or field; this adds the file where they did not)."""
    try:
        yield
    except Vla0Error as e:
        if str(path) in str(e):
            raise
        raise type(e)(f"{path}: {e}") from None  # the same kind of error (a refusal stays one)


def detect_format(path: str | os.PathLike[str]) -> str:
    """``lerobot``, ``rosbag`` or ``mcap`` (non-ROS MCAP), from the path and file header."""
    p = Path(path)
    if not p.exists():
        raise Vla0Error(f"{p}: no such file or folder")
    if p.is_dir():
        from vla0_data.shards.manifest import MANIFEST, WORK  # names only: no import cycle at load

        if (p / MANIFEST).exists():
            raise Vla0Error(f"{p}: a vla0-data shards folder ({MANIFEST}), not a recording")
        if (p / WORK).is_dir():
            raise Vla0Error(f"{p}: conversion not finished: no {MANIFEST}; rerun convert (it resumes)")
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
) -> MessageRecording | LeRobotRecording:
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt == "lerobot":
        from vla0_data.sources.lerobot import LeRobotRecording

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
