"""The built-in recording formats, registered in detection order: a LeRobot dataset folder first,
then ROS bags (ROS 1 ``.bag``, ROS 2 ``.db3``/``.mcap`` and bag folders), then MCAP files of other
profiles. Each reader is imported when a recording of its format is opened, not here."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from vla0_data.sources.registry import RecordingFormat, register

if TYPE_CHECKING:
    from vla0_data.sources.model import Recording


def _open_lerobot(path: str | os.PathLike[str], msg_files: tuple[str, ...]) -> Recording:
    # loaded here: a bag's conversion never imports the LeRobot reader (pyarrow.parquet and its
    # metadata code, a fifth of a second of start-up)
    from vla0_data.sources.lerobot import LeRobotRecording

    return LeRobotRecording(path)


def _open_rosbag(path: str | os.PathLike[str], msg_files: tuple[str, ...]) -> Recording:
    from vla0_data.sources.messages import MessageRecording
    from vla0_data.sources.rosbags_backend import RosbagsBackend

    return MessageRecording(RosbagsBackend(path, msg_files), "rosbag", tuple(msg_files))


def _open_mcap(path: str | os.PathLike[str], msg_files: tuple[str, ...]) -> Recording:
    from vla0_data.sources.mcap_backend import McapBackend
    from vla0_data.sources.messages import MessageRecording

    return MessageRecording(McapBackend(path), "mcap")


def _ros2_mcap(p: Path) -> bool:
    """Whether the MCAP file's header names the ros2 profile (its first record: a file cut short
    is told by it too, without being read whole)."""
    from vla0_data.sources.mcap_backend import header_profile

    return header_profile(p) == "ros2"


register(
    RecordingFormat(
        "lerobot",
        "LeRobot datasets",
        _open_lerobot,
        claims_folder=lambda p: (p / "meta" / "info.json").exists(),
        folder="a LeRobot dataset (meta/info.json)",
        own_spec=True,
        cameras_decide_frames=False,
    )
)
register(
    RecordingFormat(
        "rosbag",
        "ROS bags (.bag, .db3, bag folders)",
        _open_rosbag,
        claims_file=lambda p: (
            p.suffix.lower() in (".bag", ".db3") or (p.suffix.lower() == ".mcap" and _ros2_mcap(p))
        ),
        claims_folder=lambda p: (
            (p / "metadata.yaml").exists() or any(p.glob("*.db3")) or any(p.glob("*.mcap"))
        ),
        suffixes=(".bag", ".db3", ".mcap"),
        folder="a ROS 2 bag (metadata.yaml)",
        scans_in_windows=True,
    )
)
register(
    RecordingFormat(
        "mcap",
        "MCAP files (.mcap)",
        _open_mcap,
        claims_file=lambda p: p.suffix.lower() == ".mcap",
        suffixes=(".mcap",),
        scans_in_windows=True,
    )
)
