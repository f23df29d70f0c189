"""A pipeline spec to start from, guessed from what a recording holds (``inspect --suggest``)."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.errors import Vla0Error
from vla0_data.sources import naming, open_recording
from vla0_data.sources.model import Recording, StreamInfo
from vla0_data.sources.resolve import camera_name

COMMAND = re.compile(r"(command|cmd|leader|action|target|goal)", re.IGNORECASE)
_STATE = re.compile(r"(joint|state|pose|position|odom|follower)", re.IGNORECASE)


@dataclass(frozen=True)
class Suggestion:
    """A spec to start from, and what the user must still do (written as comments above it)."""

    spec: PipelineSpec
    notes: tuple[str, ...] = ()

    def text(self) -> str:
        return "".join(f"# {n}\n" for n in self.notes) + self.spec.dumps()

    def save(self, path: str | os.PathLike[str]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.text())
        return path


def suggest_spec(path: str | os.PathLike[str]) -> Suggestion:
    """A spec from what the recording holds, for the user to edit."""
    with naming(path):
        return _suggest(path)


def _suggest(path: str | os.PathLike[str]) -> Suggestion:
    rec = open_recording(path)
    try:
        own = rec.suggest()
        return own if own is not None else _suggest_from_streams(rec, rec.streams())
    finally:
        rec.close()


# Never a state or an action: logs, diagnostics, transforms, clocks, parameter and service events.
_NOT_A_VECTOR_TOPIC = re.compile(
    r"(^|/)(rosout(_agg)?|diagnostics(_agg|_toplevel_state)?|tf(_static)?|clock|parameter_events)$"
    r"|/_service_event$|(^|/)events(/|$)"
)
_NOT_A_VECTOR_TYPE = re.compile(
    r"^(rcl_interfaces/msg/(Log|ParameterEvent)|rosgraph_msgs/msg/(Log|Clock)|diagnostic_msgs/|tf2_msgs/|"
    r"lifecycle_msgs/|action_msgs/|rosbag2_interfaces/|statistics_msgs/)"
)
PLACEHOLDER = "FILL_IN"


def _usable(s: StreamInfo) -> bool:
    return bool(s.count) and not _NOT_A_VECTOR_TOPIC.search(s.name) and not _NOT_A_VECTOR_TYPE.match(s.type)


def _suggest_from_streams(rec: Recording, streams: list[StreamInfo]) -> Suggestion:
    cams = [s for s in streams if s.role == "camera" and s.count]
    vectors = [s for s in streams if s.role in ("joints", "numeric") and _usable(s)]
    if not vectors:
        listing = ", ".join(f"{s.name} ({s.type})" for s in streams) or "none"
        raise Vla0Error(f"{rec.path}: no joint or numeric topic to use as state; topics: {listing}")
    commands = [s for s in vectors if COMMAND.search(s.name)]
    states = [s for s in vectors if s not in commands] or vectors
    state = max(states, key=lambda s: (s.role == "joints", bool(_STATE.search(s.name)), s.count))
    others = [s for s in commands if s is not state]
    command = max(others, key=lambda s: (s.role == "joints", s.count)) if others else None
    periods = _periods_ms(rec, [c.name for c in cams] + [state.name] + ([command.name] if command else []))
    # No faster than the slowest stream a frame needs, so that no tick repeats a message.
    rates = [c.rate_hz for c in cams] + [state.rate_hz] + ([command.rate_hz] if command else [])
    fps = float(max(1, min(1000, math.floor(min(rates) + 1e-6))))
    taken: set[str] = set()
    names = {c.name: camera_name(c.name, taken) for c in cams}
    notes = []
    if not cams:
        notes.append("no camera topic found: add a [[cameras]] entry; VLA-0 rows need an image")
    if command is None:
        notes.append(
            f"no command topic found (named like action, command, leader or target): the action is the "
            f"next state of {state.name}; set [action] source = 'topic' and [action.vector] to use one"
        )
    spec = PipelineSpec(
        name=os.path.basename(os.path.normpath(rec.path)) or "recording",
        format=rec.format,  # type: ignore[arg-type]
        fps=fps,
        cameras=tuple(CameraSpec(names[c.name], c.name, _hold(periods.get(c.name))) for c in cams),
        state=VectorSpec(state.name, align=_hold(periods.get(state.name))),
        action=ActionSpec("topic", VectorSpec(command.name, align=_hold(periods.get(command.name))))
        if command
        else ActionSpec("next_state"),
    )
    return Suggestion(spec, tuple(notes))


def _hold(p99_ms: float | None) -> AlignSpec:
    """``hold`` with room for the stream's own jitter: 1.5 x its 99th-percentile message
    interval, never less than the default."""
    default = AlignSpec()
    if p99_ms is None:
        return default
    return replace(default, max_age_ms=float(max(default.max_age_ms, math.ceil(1.5 * p99_ms))))


def _periods_ms(rec: Recording, topics: list[str]) -> dict[str, float]:
    """99th-percentile interval between consecutive messages of each topic (log time; no decode)."""
    out = {}
    for topic, ts in rec.message_times(topics).items():
        if len(ts) > 2:
            gaps = np.diff(np.sort(ts))
            out[topic] = float(np.percentile(gaps, 99)) / 1e6
    return out
