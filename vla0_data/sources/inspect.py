"""``vla0-data inspect`` on a recording: its streams, episodes, cameras and joint topics."""

from __future__ import annotations

import os
from typing import Any

from vla0_data.sources import LeRobotRecording, naming, open_recording
from vla0_data.storage.uri import display


def inspect_recording(path: str | os.PathLike[str]) -> dict[str, Any]:
    """One JSON-ready summary: streams, episodes, detected cameras and joint topics, problems."""
    with naming(path):
        return _inspect(path)


def _inspect(path: str | os.PathLike[str]) -> dict[str, Any]:
    rec = open_recording(path)
    try:
        streams = rec.streams()
        out: dict[str, Any] = {
            "path": display(str(path)),
            "format": rec.format,
            "streams": [s.to_dict() for s in streams],
            "episodes": len(rec.meta) if isinstance(rec, LeRobotRecording) else 1,
            "cameras": [s.name for s in streams if s.role == "camera"],
            "joint_topics": [s.name for s in streams if s.role == "joints"],
        }
        if isinstance(rec, LeRobotRecording):
            out["fps"] = rec.fps
            out["problems"] = rec.problems()
        return out
    finally:
        rec.close()
