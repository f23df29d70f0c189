"""Pass 1 over a message recording, the plan: read the numeric topics (decoded to small vectors)
and only the timestamps of the camera topics; split episodes, build the tick timeline, align
every stream and decide which ticks survive, counting every drop by stream and reason.

The reading (:func:`read_streams`) is apart from the planning (:func:`episodes_from_streams`):
a long recording can be read in log-time windows by several processes, and the windows'
:class:`Streams`, joined in order (:func:`merge_streams`), are what one pass over it reads."""

from __future__ import annotations

from array import array
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.config.pipeline import PipelineSpec, VectorSpec
from vla0_data.core import align as al
from vla0_data.core.actions import derive_actions, derived_names, has_next
from vla0_data.core.segments import split_on_gaps, split_on_markers
from vla0_data.errors import Vla0Error
from vla0_data.sources.extract import detect_kind, is_image_type, make_extractor
from vla0_data.sources.images import Size
from vla0_data.sources.messages.episode import EpisodePlan, MessageEpisode, RecordingRef
from vla0_data.sources.model import Drops

if TYPE_CHECKING:
    from vla0_data.sources.messages.recording import MessageRecording

    RecordingLike = MessageRecording | RecordingRef  # what a plan is made for: open, or read before

JOINT_BATCH = 4096  # JointState messages held raw at a time (bounded memory)


@dataclass
class _Numeric:
    """A numeric stream read in pass 1, kept in flat typed arrays (8 bytes a value)."""

    spec: VectorSpec
    times: array = field(default_factory=lambda: array("q"))
    values: array = field(default_factory=lambda: array("d"))
    names: list[str] = field(default_factory=list)
    extractor: Any = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.frombuffer(self.times, dtype=np.int64) if len(self.times) else np.zeros(0, np.int64)
        v = (np.frombuffer(self.values, dtype=np.float64) if len(self.values) else np.zeros(0)).reshape(
            len(t), -1
        )
        if not (t[1:] < t[:-1]).any():  # in order, as recorded: views, not sorted copies (at the
            return t, v  # peak of a long recording's scan the copies were a second set of streams)
        order = np.argsort(t, kind="stable")
        return t[order], v[order]


@dataclass
class _Camera:
    """A camera stream's timestamps from pass 1; ``log`` keeps log times for pass-2 windows."""

    name: str
    topic: str
    times: array = field(default_factory=lambda: array("q"))
    log: array = field(default_factory=lambda: array("q"))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sorted times, their ordinals in log order, and log times."""
        t = np.asarray(self.times, dtype=np.int64)
        order = np.argsort(t, kind="stable")
        return t[order], order, np.asarray(self.log, dtype=np.int64)


def require_topics(rec: MessageRecording, topics: list[str]) -> None:
    have = rec.backend.topics()
    missing = [t for t in topics if t not in have]
    if missing:
        listing = ", ".join(f"{t} ({i.msgtype})" for t, i in have.items()) or "none"
        raise Vla0Error(f"{rec.path}: topic(s) {', '.join(missing)} not in the recording; it has: {listing}")


@dataclass
class Streams:
    """What pass 1 reads from a recording, or from one log-time window of it: picklable (the
    streams' extractors are dropped), so a window read in one process is planned in another."""

    numeric: dict[str, _Numeric]  # role (state, action) -> its stream
    cams: dict[str, _Camera]  # camera name -> its message times
    markers: list[int]  # the marker topic's times (episodes split = "marker")
    drops: Drops


# Shown every message pass 1 reads, as (topic, log time, raw message): what else a caller
# gathers in the same pass (the doctor's clocks).
Observer = Callable[[str, int, Any], None]


def plan_episodes(
    rec: MessageRecording, spec: PipelineSpec, decode_size: Size | None, observe: Observer | None = None
) -> list[MessageEpisode]:
    return episodes_from_streams(rec, spec, decode_size, read_streams(rec, spec, observe=observe))


def read_streams(
    rec: MessageRecording,
    spec: PipelineSpec,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    observe: Observer | None = None,
) -> Streams:
    """Pass 1 over the messages logged at ``start_ns <= t < stop_ns`` (None: no bound), each
    also shown to ``observe``."""
    if spec.state is None and spec.action.source != "topic":
        raise Vla0Error(
            f"{rec.path}: the pipeline names no state topic, "
            f"and action source {spec.action.source!r} needs one"
        )
    if spec.action.source == "topic" and spec.action.vector is None:
        raise Vla0Error("action source 'topic' needs [action.vector] with a topic")
    numeric: dict[str, _Numeric] = {}
    if spec.state is not None:
        numeric["state"] = _Numeric(spec.state)
    if spec.action.source == "topic":
        numeric["action"] = _Numeric(spec.action.vector)  # type: ignore[arg-type]
    cams = {c.name: _Camera(c.name, c.topic) for c in spec.cameras}
    marker = spec.episodes.marker_topic if spec.episodes.split == "marker" else ""
    topics = sorted(
        {n.spec.topic for n in numeric.values()}
        | {c.topic for c in cams.values()}
        | ({marker} if marker else set())
    )
    require_topics(rec, topics)
    types = rec.backend.topics()
    for c in cams.values():
        if not is_image_type(types[c.topic].msgtype):
            raise Vla0Error(
                f"{rec.path}: camera topic {c.topic!r} has type {types[c.topic].msgtype}, not an image type"
            )
    drops = Drops()
    markers: list[int] = []
    header = spec.timeline == "header"
    fp = _FirstPass(rec, header, drops)
    by_topic_num = defaultdict(list)
    for role, n in numeric.items():
        by_topic_num[n.spec.topic].append((role, n))
    by_topic_cam = defaultdict(list)
    for c in cams.values():
        by_topic_cam[c.topic].append(c)

    # JointState topics are decoded in bounded batches, column-wise where the layout allows.
    batched = {
        topic: []
        for topic, roles in by_topic_num.items()
        if all(_kind(rec, n) == "joint_state" for _, n in roles)
    }
    for topic, t_log, raw in rec.backend.iter_raw(topics, start_ns, stop_ns):
        if observe is not None:
            observe(topic, t_log, raw)
        if topic == marker:
            markers.append(t_log if not header else (rec.backend.header_stamp(topic, raw) or t_log))
        for c in by_topic_cam.get(topic, ()):
            stamp = rec.backend.header_stamp(topic, raw) if header else t_log
            if stamp is None:
                raise Vla0Error(f'{rec.path}: topic {topic!r} has no header stamp; use timeline = "log"')
            c.times.append(stamp)
            c.log.append(t_log)
        pending = batched.get(topic)
        if pending is not None:
            pending.append((t_log, raw))
            if len(pending) == JOINT_BATCH:
                fp.take_joint_states(by_topic_num[topic], topic, pending)
                pending.clear()
        elif topic in by_topic_num:
            msg = rec.backend.decode(topic, raw)
            for role, n in by_topic_num[topic]:
                fp.take_numeric(role, n, msg, t_log)
    for topic, pending in batched.items():
        fp.take_joint_states(by_topic_num[topic], topic, pending)
    for n in numeric.values():
        n.extractor = None  # built from the first message; a closure, not picklable
    return Streams(numeric, cams, markers, drops)


def merge_streams(windows: list[Streams]) -> Streams | None:
    """The windows of one recording, in log-time order, joined into what one pass over the whole
    reads; None where they disagree on a stream's dimensions (each window names them from its
    own first message, one pass from the recording's): that recording is read in one pass."""
    numeric = {}
    for role, first in windows[0].numeric.items():
        parts = [w.numeric[role] for w in windows]
        named = [n.names for n in parts if n.names]  # the windows that saw a message of it
        if any(names != named[0] for names in named):
            return None
        joined = _Numeric(first.spec, names=list(named[0]) if named else [])
        for n in parts:
            joined.times.extend(n.times)
            joined.values.extend(n.values)
        numeric[role] = joined
    cams = {}
    for name, first in windows[0].cams.items():
        joined_cam = _Camera(first.name, first.topic)
        for w in windows:
            joined_cam.times.extend(w.cams[name].times)
            joined_cam.log.extend(w.cams[name].log)
        cams[name] = joined_cam
    drops = Drops()
    for w in windows:
        drops.update(w.drops)
    return Streams(numeric, cams, [t for w in windows for t in w.markers], drops)


def episodes_from_streams(
    rec: RecordingLike, spec: PipelineSpec, decode_size: Size | None, streams: Streams
) -> list[MessageEpisode]:
    """Split, align and plan the episodes of a recording from what pass 1 read of it."""
    for role, n in streams.numeric.items():
        if not n.times:
            raise Vla0Error(f"{rec.path}: {role} topic {n.spec.topic!r} has no usable messages")
    if spec.timeline == "header":
        _check_stamped(rec, streams)
    timeline = _Timeline.of(rec, spec, decode_size, streams.numeric, streams.cams)
    return _episodes_from_streams(timeline, streams.markers, streams.drops)


def _kind(rec: MessageRecording, n: _Numeric) -> str:
    if n.spec.kind != "auto":
        return n.spec.kind
    return detect_kind(rec.backend.topics()[n.spec.topic].msgtype) or "fields"


@dataclass
class _FirstPass:
    """The first pass over a recording: where its messages go and what is dropped on the way."""

    rec: MessageRecording
    header: bool  # times from header stamps, else log times
    drops: Drops

    def take_joint_states(self, roles: list[tuple[str, _Numeric]], topic: str, items: list) -> None:
        _take_joint_states(self, roles, topic, items)

    def take_numeric(self, role: str, n: _Numeric, msg: Any, t_log: int) -> None:
        _take_numeric(self, role, n, msg, t_log)


def _take_joint_states(fp: _FirstPass, roles: list[tuple[str, _Numeric]], topic: str, items: list) -> None:
    """A batch of (log time, raw) JointState messages into each role's stream.

    Column-wise when the backend can decode them so (one layout): the extractor, a selection of
    joints by name or order, is then applied once to a message whose values are their indices.
    Otherwise message by message; both give the same streams and drop counts.
    """
    rec, header, drops = fp.rec, fp.header, fp.drops
    cols = rec.backend.joint_state_columns(topic, [raw for _, raw in items]) if items else None
    if cols is None:
        for t_log, raw in items:
            msg = rec.backend.decode(topic, raw)
            for role, n in roles:
                _take_numeric(fp, role, n, msg, t_log)
        return
    from vla0_data.sources.fastcdr import Header, JointStateView, Time

    t = cols.stamp_ns if header else np.fromiter((t for t, _ in items), dtype=np.int64, count=len(items))
    arrays = (cols.position, cols.velocity, cols.effort)
    header0 = Header(Time(0, 0), cols.frame_id)
    indices = JointStateView(header0, cols.name, *(np.arange(a.shape[1], dtype=np.float64) for a in arrays))
    for role, n in roles:
        if n.extractor is None:
            _build_extractor(rec, n, JointStateView(header0, cols.name, *(a[0].copy() for a in arrays)))
        order = n.extractor(indices).astype(np.intp)
        if len(order) != len(n.names):
            raise Vla0Error(
                f"{rec.path}: topic {n.spec.topic!r}: a message has {len(order)} values, "
                f"expected {len(n.names)}"
            )
        values = getattr(cols, n.spec.field or "position")[:, order]
        ok = np.isfinite(values).all(axis=1)
        drops.add(role, "non_finite_message", int(len(ok) - ok.sum()))
        n.times.frombytes(np.ascontiguousarray(t[ok], dtype=np.int64).tobytes())
        n.values.frombytes(np.ascontiguousarray(values[ok], dtype=np.float64).tobytes())


def _build_extractor(rec: MessageRecording, n: _Numeric, msg: Any) -> None:
    n.extractor, names = make_extractor(
        _kind(rec, n),
        msg,
        n.spec.topic,
        joints=n.spec.joints,
        field=n.spec.field,
        paths=n.spec.paths,
        indices=n.spec.indices,
        rotation=n.spec.rotation,
    )
    if n.spec.names and len(n.spec.names) != len(names):
        raise Vla0Error(
            f"{rec.path}: topic {n.spec.topic!r}: {len(n.spec.names)} names given for {len(names)} values"
        )
    n.names = list(n.spec.names or names)


def _take_numeric(fp: _FirstPass, role: str, n: _Numeric, msg: Any, t_log: int) -> None:
    from vla0_data.sources.extract import stamp_ns

    rec, header, drops = fp.rec, fp.header, fp.drops
    try:
        if n.extractor is None:
            _build_extractor(rec, n, msg)
        vec = n.extractor(msg)
    except Vla0Error as e:
        text = str(e) if rec.path in str(e) else f"{rec.path}: {e}"
        raise Vla0Error(f"{text} (the message logged at {t_log / 1e9:.6f} s)") from None
    if len(vec) != len(n.names):
        raise Vla0Error(
            f"{rec.path}: topic {n.spec.topic!r}: a message has {len(vec)} values, expected {len(n.names)}"
        )
    if not np.isfinite(vec).all():
        drops.add(role, "non_finite_message")
        return
    t = t_log
    if header:
        st = stamp_ns(msg)
        if st is None:
            raise Vla0Error(f'{rec.path}: topic {n.spec.topic!r} has no header stamp; use timeline = "log"')
        t = st
    n.times.append(t)
    n.values.extend(vec.tolist())


def _check_stamped(rec: RecordingLike, streams: Streams) -> None:
    """Refuse a header timeline on a stream whose stamps are all one value (most often 0: its
    publisher leaves the header unset). Aligned on it, every message would fall on one instant,
    and the conversion would fail later saying only that no frame was usable."""
    times = [(n.spec.topic, n.times) for n in streams.numeric.values()]
    times += [(c.topic, c.times) for c in streams.cams.values()]
    for topic, stamps in times:
        t = np.frombuffer(stamps, dtype=np.int64)
        if len(t) > 1 and t.min() == t.max():
            raise Vla0Error(
                f"{rec.path}: topic {topic!r}: all {len(t)} header stamps are {t[0] / 1e9:.9f} s, so "
                'its messages cannot be placed in time by them; use timeline = "log"'
            )


@dataclass(frozen=True)
class _Timeline:
    """A recording's streams after the first pass, as sorted arrays: what every episode's
    segment is aligned from."""

    rec: RecordingLike
    spec: PipelineSpec
    decode_size: Size | None
    arrays: dict[str, tuple[np.ndarray, np.ndarray]]  # role -> (times, values)
    cam_arrays: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # camera -> (times, ordinals, log)
    names: dict[str, tuple[str, ...]]  # role -> dimension names
    reordered: dict[str, int]  # stream -> stamps that ran backwards (sorted, kept)

    @classmethod
    def of(
        cls,
        rec: RecordingLike,
        spec: PipelineSpec,
        decode_size: Size | None,
        numeric: dict[str, _Numeric],
        cams: dict[str, _Camera],
    ) -> _Timeline:
        reordered = {role: int((np.diff(np.asarray(n.times)) < 0).sum()) for role, n in numeric.items()}
        reordered |= {
            f"camera:{name}": int((np.diff(np.asarray(c.times)) < 0).sum()) for name, c in cams.items()
        }
        return cls(
            rec,
            spec,
            decode_size,
            {role: n.arrays() for role, n in numeric.items()},
            {name: c.arrays() for name, c in cams.items()},
            {role: tuple(n.names) for role, n in numeric.items()},
            reordered,
        )


def _episodes_from_streams(tl: _Timeline, markers: list[int], drops: Drops) -> list[MessageEpisode]:
    rec, spec, arrays, cam_arrays = tl.rec, tl.spec, tl.arrays, tl.cam_arrays
    # Stamps that run backwards are put in order (nothing is lost) and counted for the report.
    reordered = tl.reordered
    all_times = [t for t, _ in arrays.values()] + [t for t, _, _ in cam_arrays.values()]
    if any(len(t) == 0 for t in all_times):
        empty = [r for r, (t, _) in arrays.items() if len(t) == 0] + [
            n for n, (t, _, _) in cam_arrays.items() if len(t) == 0
        ]
        raise Vla0Error(f"{rec.path}: stream(s) {', '.join(empty)} have no messages")
    start = max(int(t[0]) for t in all_times)
    end = min(int(t[-1]) for t in all_times)
    ep_drops = Drops()
    ep_drops.update(drops)
    _count_outside_overlap(tl, ep_drops)
    ref = arrays["state"][0] if "state" in arrays else arrays["action"][0]
    if spec.episodes.split == "file":
        segments = [(start, end)]
    elif spec.episodes.split == "gap":
        segments = split_on_gaps(ref, int(spec.episodes.gap_s * 1e9))
    else:
        if not markers:
            raise Vla0Error(f"{rec.path}: marker topic {spec.episodes.marker_topic!r} has no messages")
        segments = split_on_markers(np.asarray(markers), int(ref[0]), int(ref[-1]))
    episodes = []
    for seg_start, seg_end in segments:
        s = max(seg_start, start)
        e = min(seg_end, end)
        ep = _align_segment(tl, s, e, len(episodes))
        if ep is None:
            continue
        ep.reordered = {k: v for k, v in reordered.items() if v}
        if ep.n_frames < spec.episodes.min_frames:
            ep_drops.update(ep.drops)
            ep_drops.add("episode", "too_few_frames")
            continue
        episodes.append(ep)
    # Recording-level drops (messages, short episodes) go to the first episode's report.
    if episodes:
        episodes[0].drops.update(ep_drops)
    elif segments:
        raise Vla0Error(f"{rec.path}: no episode has a usable frame; dropped: {ep_drops.to_dict()}")
    return episodes


def _count_outside_overlap(tl: _Timeline, drops: Drops) -> None:
    """The timeline runs while every stream a frame needs has messages: from the last stream's
    first message to the first stream's last. What a timeline over the whole recording would
    have had before and after that is counted (``before_first``, ``after_last``), for the stream
    that was missing, in the order the ticks are judged (state, action, cameras)."""
    streams = [(role, t) for role, (t, _) in tl.arrays.items() if role in ("state", "action")]
    streams.sort(key=lambda s: s[0] != "state")
    streams += [(f"camera:{c.name}", tl.cam_arrays[c.name][0]) for c in tl.spec.cameras]
    lead, trail = al.outside_overlap(
        np.array([int(t[0]) for _, t in streams]), np.array([int(t[-1]) for _, t in streams]), tl.spec.fps
    )
    for (name, _), n_before, n_after in zip(streams, lead.tolist(), trail.tolist(), strict=True):
        drops.add(name, "before_first", n_before)
        drops.add(name, "after_last", n_after)


def _align_segment(tl: _Timeline, start: int, end: int, index: int) -> MessageEpisode | None:
    rec, spec, arrays, cam_arrays = tl.rec, tl.spec, tl.arrays, tl.cam_arrays
    ticks = al.make_ticks(start, end, spec.fps)
    if len(ticks) == 0:
        return None
    drops = Drops()
    ok = np.ones(len(ticks), dtype=bool)

    def account(stream: str, reason: np.ndarray) -> None:
        nonlocal ok
        for code, name in al.REASONS.items():
            drops.add(stream, name, int(((reason == code) & ok).sum()))
        ok &= reason == al.OK

    state = action = None
    if "state" in arrays:
        t, v = arrays["state"]
        state, r = al.sample(ticks, t, v, spec.state.align.policy())
        account("state", r)
    if spec.action.source == "topic":
        t, v = arrays["action"]
        action, r = al.sample(ticks, t, v, spec.action.vector.align.policy())
        account("action", r)
    else:
        action = derive_actions(state, spec.action.source)
        valid_next = has_next(ok)  # the next tick's state must itself be sound
        drops.add("action", "no_next_state", int((~valid_next & ok).sum()))
        ok &= valid_next
    cam_idx = {}
    for c in spec.cameras:
        t, ordinals, _ = cam_arrays[c.name]
        idx, r = al.align_indices(ticks, t, c.align.policy())
        account(f"camera:{c.name}", r)
        cam_idx[c.name] = np.where(idx >= 0, ordinals[np.maximum(idx, 0)], -1)
    kept = np.flatnonzero(ok)
    repeated = {}
    for role, vec in (("state", spec.state), ("action", spec.action.vector)):
        if role in arrays and vec is not None:
            n = _repeated_ticks(ticks[kept], arrays[role][0], vec.align.policy(), spec.fps, start, end)
            if n:
                repeated[role] = n
    for c in spec.cameras:  # a 15 Hz wrist camera at --fps 30 shows each image twice
        n = _repeated_ticks(ticks[kept], cam_arrays[c.name][0], c.align.policy(), spec.fps, start, end)
        if n:
            repeated[f"camera:{c.name}"] = n
    state_names = tl.names.get("state", ())
    action_names = (
        tl.names["action"] if "action" in tl.names else derived_names(state_names, spec.action.source)
    )
    plan = EpisodePlan(
        index=index,
        task=spec.task,
        fps=spec.fps,
        ticks=ticks[kept],
        tick_index=kept,
        state=state[kept] if state is not None else None,
        action=action[kept],
        cam_topics={c.name: c.topic for c in spec.cameras},
        cam_ordinals={n: i[kept] for n, i in cam_idx.items()},
        cam_log=cam_arrays,
        state_names=state_names,
        action_names=action_names,
        repeated=repeated,
    )
    return MessageEpisode(rec, plan, drops, tl.decode_size)


def _repeated_ticks(ticks, times, policy, fps: float, start: int, end: int) -> int:
    """Kept ticks served by the same message as the tick before, when ``fps`` is above the
    stream's own rate over the segment (below it, a repeat is only jitter)."""
    inside = times[(times >= start) & (times <= end)]
    if len(inside) < 2 or len(ticks) < 2:
        return 0
    rate = (len(inside) - 1) / ((int(inside[-1]) - int(inside[0])) / 1e9)
    if fps <= rate * 1.05:
        return 0
    idx, _ = al.align_indices(ticks, times, policy)
    return int((idx[1:] == idx[:-1]).sum())
