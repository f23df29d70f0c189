"""``vla0-data inspect``: what a recording holds, and a pipeline spec to start from."""

from __future__ import annotations

import os
import re
from typing import Any

from vla0_data.config.pipeline import ActionSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.errors import Vla0Error
from vla0_data.jobs.spec import camera_name
from vla0_data.sources import LeRobotRecording, Recording, naming, open_recording
from vla0_data.sources.model import StreamInfo

_COMMAND = re.compile(r"(command|cmd|leader|action|target|goal)", re.IGNORECASE)
_STATE = re.compile(r"(joint|state|pose|position|odom|follower)", re.IGNORECASE)


def inspect_recording(path: str | os.PathLike[str]) -> dict[str, Any]:
    """One JSON-ready summary: streams, episodes, detected cameras and joint topics, problems."""
    with naming(path):
        return _inspect(path)


def _inspect(path: str | os.PathLike[str]) -> dict[str, Any]:
    rec = open_recording(path)
    try:
        streams = rec.streams()
        out: dict[str, Any] = {
            "path": str(path),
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


def suggest_spec(path: str | os.PathLike[str]) -> PipelineSpec:
    """A spec from what the recording holds, for the user to edit."""
    with naming(path):
        return _suggest(path)


def _suggest(path: str | os.PathLike[str]) -> PipelineSpec:
    rec = open_recording(path)
    try:
        if isinstance(rec, LeRobotRecording):
            return rec.default_spec()
        return _suggest_from_streams(rec, rec.streams())
    finally:
        rec.close()


def _suggest_from_streams(rec: Recording, streams: list[StreamInfo]) -> PipelineSpec:
    cams = [s for s in streams if s.role == "camera" and s.count]
    vectors = [s for s in streams if s.role in ("joints", "numeric") and s.count]
    if not vectors:
        listing = ", ".join(f"{s.name} ({s.type})" for s in streams) or "none"
        raise Vla0Error(f"{rec.path}: no joint or numeric topic to use as state; topics: {listing}")
    commands = [s for s in vectors if _COMMAND.search(s.name)]
    states = [s for s in vectors if s not in commands] or vectors
    state = max(states, key=lambda s: (s.role == "joints", bool(_STATE.search(s.name)), s.count))
    command = max(commands, key=lambda s: s.count) if commands and commands[0] is not state else None
    fps = round(min(c.rate_hz for c in cams)) if cams else round(state.rate_hz)
    taken: set[str] = set()
    names = {c.name: camera_name(c.name, taken) for c in cams}
    return PipelineSpec(
        name=os.path.basename(os.path.normpath(rec.path)) or "recording",
        format=rec.format,  # type: ignore[arg-type]
        fps=float(max(fps, 1)),
        cameras=tuple(CameraSpec(names[c.name], c.name) for c in cams),
        state=VectorSpec(state.name),
        action=ActionSpec("topic", VectorSpec(command.name)) if command else ActionSpec("next_state"),
    )
