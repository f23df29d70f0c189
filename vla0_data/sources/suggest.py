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
from vla0_data.sources.extract import numeric_leaves
from vla0_data.sources.model import Recording, StreamInfo, steady_intervals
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
    cams, twins = distinct_cameras([s for s in streams if s.role == "camera" and s.count])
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
    # The rate of the slowest stream a frame needs, so that ticks rarely repeat a message.
    slowest = min([*cams, state, *([command] if command else [])], key=lambda s: s.rate_hz)
    fps, why = control_rate(slowest.rate_hz)
    taken: set[str] = set()
    names = {c.name: camera_name(c.name, taken) for c in cams}
    notes = [f"fps = {fps:g}: {slowest.name} (the slowest stream a frame needs) {why}"]
    notes += [
        f"{left} left out: the same camera as {kept} (same frame count, rate and span), and {kept} "
        "decodes every frame on its own"
        for left, kept in twins
    ]
    if not cams:
        notes.append("no camera topic found: add a [[cameras]] entry; VLA-0 rows need an image")
    align = _hold(periods.get(state.name))
    state_vec = VectorSpec(state.name, align=align, field=_joint_field(rec, state, notes))
    action = (
        ActionSpec(
            "topic",
            VectorSpec(
                command.name, align=_hold(periods.get(command.name)), field=_joint_field(rec, command, notes)
            ),
        )
        if command
        else ActionSpec("next_state")
    )
    table = _table_fields(rec, state) if command is None and state.role == "numeric" else None
    if table is not None:
        state_paths, action_paths, left = table
        state_vec = VectorSpec(state.name, kind="fields", paths=state_paths, align=align)
        action = ActionSpec("topic", VectorSpec(state.name, kind="fields", paths=action_paths, align=align))
        notes.append(
            f"{state.name} carries state and action side by side: state = {', '.join(state_paths)}; "
            f"action = {', '.join(action_paths)}"
            + (f"; left out as counters or times: {', '.join(left)}" if left else "")
        )
    elif command is None:
        notes.append(
            f"no command topic found (named like action, command, leader or target): the action is the "
            f"next state of {state.name}; set [action] source = 'topic' and [action.vector] to use one"
        )
    task, task_note = _task_from_streams(rec, streams)
    notes.append(task_note)
    spec = PipelineSpec(
        name=os.path.basename(os.path.normpath(rec.path)) or "recording",
        format=rec.format,  # type: ignore[arg-type]
        fps=fps,
        task=task,
        cameras=tuple(CameraSpec(names[c.name], c.name, _hold(periods.get(c.name))) for c in cams),
        state=state_vec,
        action=action,
    )
    return Suggestion(spec, tuple(notes))


# Bookkeeping a table message carries beside the vectors: never a state or action dimension.
_COUNTER = re.compile(
    r"(^|[._])(episode|frame|index|idx|task|timestamp|time|stamp|step|seq|count)s?([._]|$)", re.I
)


def _joint_field(rec: Recording, stream: StreamInfo, notes: list[str]) -> str | None:
    """The JointState array that holds the values: None (position) where it is filled, else the
    first of velocity and effort that is, said in a note; a driver that reports only velocities
    leaves position empty."""
    if stream.role != "joints":
        return None
    first = next(iter(rec.backend.iter_raw([stream.name])), None)
    if first is None:
        return None
    msg = rec.backend.decode(first[0], first[2])
    filled = [f for f in ("position", "velocity", "effort") if len(getattr(msg, f, ())) > 0]
    if not filled or filled[0] == "position":
        return None
    notes.append(f"{stream.name}: its messages carry no positions; field = {filled[0]!r}, its filled array")
    return filled[0]


def _table_fields(
    rec: Recording, stream: StreamInfo
) -> tuple[tuple[str, ...], tuple[str, ...], list[str]] | None:
    """A message that holds the state, the action and bookkeeping columns side by side (one
    message per frame, as some MCAP writers log a dataset's rows): its numeric fields split by
    name into (state paths, action paths, left out), or None when it is not such a message."""
    first = next(iter(rec.backend.iter_raw([stream.name])), None)
    if first is None:
        return None
    paths = numeric_leaves(rec.backend.decode(first[0], first[2]))
    left = [p for p in paths if _COUNTER.search(p)]
    actions = tuple(p for p in paths if p not in left and COMMAND.search(p))
    states = tuple(p for p in paths if p not in left and p not in actions)
    return (states, actions, left) if states and actions else None


def _is_video(s: StreamInfo) -> bool:
    return s.type.replace("/msg/", "/").split("/")[-1].split(".")[-1] == "CompressedVideo"


def _same_frames(a: StreamInfo, b: StreamInfo) -> bool:
    """Two camera streams that carry the same frames: as many messages (within 1 %, at least 1),
    over the same span (within a frame period)."""
    period = 1e9 / max(a.rate_hz, b.rate_hz, 1e-9)
    return (
        abs(a.count - b.count) <= max(1, 0.01 * max(a.count, b.count))
        and abs(a.start_ns - b.start_ns) <= period
        and abs(a.end_ns - b.end_ns) <= period
    )


def distinct_cameras(cams: list[StreamInfo]) -> tuple[list[StreamInfo], list[tuple[str, str]]]:
    """The camera streams less those that repeat another's frames as a compressed video stream
    (a camera published both as images and as video is one camera): the images are kept, since
    each decodes on its own where video needs every frame before it. Also (left out, kept)."""
    stills = [c for c in cams if not _is_video(c)]
    kept, twins = [], []
    for c in cams:
        twin = next((s for s in stills if s is not c and _same_frames(c, s)), None) if _is_video(c) else None
        if twin is None:
            kept.append(c)
        else:
            twins.append((c.name, twin.name))
    return kept, twins


_TASK_TOPIC = re.compile(r"(task|instruction|prompt|language|goal_text)", re.IGNORECASE)


def _task_from_streams(rec: Recording, streams: list[StreamInfo]) -> tuple[str, str]:
    """The instruction a recording carries (the first message of a string topic named like a
    task), and a note saying where it came from or what the user must write."""
    for s in streams:
        if s.count and s.type.split("/")[-1] == "String" and _TASK_TOPIC.search(s.name):
            for topic, _, raw in rec.backend.iter_raw([s.name]):
                text = str(getattr(rec.backend.decode(topic, raw), "data", "")).strip()
                if text:
                    return text, f"task: the first message of {s.name}; check that it holds for every episode"
                break
    return "", (
        "task: the recording names no instruction (no string topic named like task or instruction); "
        'write it in task = "..." (convert refuses an empty one unless given --task "")'
    )


# Rates recorders and cameras are set to; a measured rate this close to one was recorded at it.
USUAL_HZ = (
    1,
    2,
    5,
    10,
    12,
    15,
    20,
    24,
    25,
    30,
    40,
    50,
    60,
    90,
    100,
    120,
    125,
    150,
    200,
    240,
    250,
    300,
    400,
    500,
    1000,
)
_NEAR = 0.03


def control_rate(measured_hz: float) -> tuple[float, str]:
    """The rate a stream measured at ``measured_hz`` was recorded at, and why: the nearest usual
    rate within 3 % (49.996 Hz is 50, 19.8 is 20, 29.97 is 30), else the measured rate itself to
    0.01 Hz, within 0.01 .. 1000 Hz."""
    if not math.isfinite(measured_hz) or measured_hz <= 0:
        return 1.0, "has no measurable rate; 1 Hz, set fps to the rate it was recorded at"
    nearest = min(USUAL_HZ, key=lambda r: abs(r - measured_hz))
    if abs(nearest - measured_hz) <= _NEAR * nearest:
        return float(nearest), f"runs at {measured_hz:.6g} Hz, within {_NEAR:.0%} of the usual {nearest} Hz"
    exact = min(1000.0, max(0.01, round(measured_hz, 2)))
    return exact, f"runs at {measured_hz:.6g} Hz, no usual rate within {_NEAR:.0%}: its measured rate"


def _hold(p99_ms: float | None) -> AlignSpec:
    """``hold`` with room for the stream's own jitter: 1.5 x its 99th-percentile message
    interval, never less than the default."""
    default = AlignSpec()
    if p99_ms is None:
        return default
    return replace(default, max_age_ms=float(max(default.max_age_ms, math.ceil(1.5 * p99_ms))))


def _periods_ms(rec: Recording, topics: list[str]) -> dict[str, float]:
    """99th-percentile interval between consecutive messages of each topic (log time; no decode),
    a dropout's left out: what the stream's jitter asks of ``max_age_ms``; a dropout is a gap,
    whose ticks are dropped as stale rather than held."""
    out = {}
    for topic, ts in rec.message_times(topics).items():
        steady = steady_intervals(ts)
        if len(steady) > 1:
            out[topic] = float(np.percentile(steady, 99)) / 1e6
    return out
