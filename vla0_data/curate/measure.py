"""What the detectors need from a recording, read through the project's readers: a thumbnail
of every frame's camera images (decoded at a reduced size) and every stream's clocks."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vla0_data.curate.clock import ClockReport, clock_report
from vla0_data.curate.frozen import THUMB, frozen_mask, thumbnail
from vla0_data.errors import Vla0Error
from vla0_data.sources.model import Drops, Episode

SMALL = (THUMB, THUMB)  # what a JPEG is decoded to at least (DCT scaling: 1/8 of a 640x480 is 80x60)


@dataclass(frozen=True)
class CameraTrace:
    """One camera over an episode's planned frames."""

    thumbs: np.ndarray  # (n, 16, 16) uint8
    new: np.ndarray  # (n,) the frame shows another message than the frame before
    read: np.ndarray  # (n,) the frame's images were read (False: a decode error dropped it)

    def frozen(self, tolerance: float) -> np.ndarray:
        return frozen_mask(self.thumbs, self.new, tolerance) & self.read


def camera_traces(ep: Episode) -> dict[str, CameraTrace]:
    """Every camera's thumbnails over the episode, from one pass over its frames decoded at a
    reduced size where the reader can (its own drop counts are left alone)."""
    cams = list(ep.camera_names)
    if not cams:
        return {}
    small = _small(ep)
    n = ep.n_frames
    thumbs = {c: np.zeros((n, THUMB, THUMB), dtype=np.uint8) for c in cams}
    new = {c: np.ones(n, dtype=bool) for c in cams}
    read = np.zeros(n, dtype=bool)
    held: dict[str, np.ndarray | None] = {c: None for c in cams}
    last = -2
    for frame in small.frames():
        i = frame.index
        read[i] = True
        for c in cams:
            img = frame.images[c]
            if img is held[c] and last == i - 1:
                thumbs[c][i] = thumbs[c][i - 1]
                new[c][i] = False
            else:
                thumbs[c][i] = thumbnail(img)
            held[c] = img
        last = i
    return {c: CameraTrace(thumbs[c], new[c], read) for c in cams}


def message_pass(
    rec: object, topics: Sequence[str], cameras: dict[str, str]
) -> tuple[dict[str, StreamClock], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """One pass over a message recording's ``topics``: every stream's clock, and for each camera
    topic (``cameras``: topic -> message type, still images only) every message's thumbnail in
    log order with whether it decoded. What :func:`camera_traces` gives, per message."""
    from vla0_data.sources.camera import CameraDecoder
    from vla0_data.sources.images import ImageDecodeError

    backend = rec.backend  # type: ignore[attr-defined]
    decoders = {t: CameraDecoder(m, SMALL) for t, m in cameras.items()}
    thumbs: dict[str, list[np.ndarray]] = {t: [] for t in cameras}
    ok: dict[str, list[bool]] = {t: [] for t in cameras}
    blank = np.zeros((THUMB, THUMB), dtype=np.uint8)
    clocks = _Clocks(topics)
    for topic, t_log, raw in backend.iter_raw(list(topics)):
        clocks.take(backend, topic, t_log, raw)
        dec = decoders.get(topic)
        if dec is not None:
            try:
                thumbs[topic].append(thumbnail(dec.decode(backend.decode(topic, raw))))
                ok[topic].append(True)
            except ImageDecodeError:
                thumbs[topic].append(blank)
                ok[topic].append(False)
    per_topic = {
        t: (
            np.stack(thumbs[t]) if thumbs[t] else np.zeros((0, THUMB, THUMB), np.uint8),
            np.array(ok[t], bool),
        )
        for t in cameras
    }
    return clocks.result(), per_topic


def plan_traces(ep: Episode, per_topic: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, CameraTrace]:
    """:func:`camera_traces` of a message episode from :func:`message_pass`'s thumbnails: the
    same arrays, without reading the recording again."""
    plan = ep.plan  # type: ignore[attr-defined]
    out = {}
    n = ep.n_frames
    read = np.ones(n, dtype=bool)
    shown = {}
    for c, topic in plan.cam_topics.items():
        ordinals = np.asarray(plan.cam_ordinals[c], dtype=np.int64)
        thumbs, ok = per_topic[topic]
        read &= ok[ordinals]
        shown[c] = (thumbs[ordinals], ordinals)
    for c, (thumbs, ordinals) in shown.items():
        new = np.ones(n, dtype=bool)
        new[1:] = ordinals[1:] != ordinals[:-1]
        out[c] = CameraTrace(thumbs, new, read.copy())
    return out


def _small(ep: Episode) -> Episode:
    """A copy of the episode that decodes images small and counts its drops apart."""
    if not hasattr(ep, "_decode_size"):
        return ep
    small = copy.copy(ep)
    small._decode_size = SMALL  # type: ignore[attr-defined]
    small.drops = Drops()
    return small


@dataclass(frozen=True)
class StreamClock:
    report: ClockReport
    log_ns: np.ndarray  # (m,) in message order
    stamp_ns: np.ndarray | None  # (m,) header stamps; None: the stream has none


class _Clocks:
    """Log times and header stamps per topic, gathered message by message."""

    def __init__(self, topics: Sequence[str]) -> None:
        self.topics = list(topics)
        self.logs: dict[str, list[int]] = {t: [] for t in topics}
        self.stamps: dict[str, list[int]] = {t: [] for t in topics}
        self.stamped = dict.fromkeys(topics, True)

    def take(self, backend: Any, topic: str, t_log: int, raw: Any) -> None:
        self.logs[topic].append(t_log)
        if self.stamped[topic]:
            try:
                s = backend.header_stamp(topic, raw)
            except Vla0Error:
                s = None
            if s is None:
                self.stamped[topic] = False
            else:
                self.stamps[topic].append(s)

    def result(self) -> dict[str, StreamClock]:
        out = {}
        for t in self.topics:
            log = np.asarray(self.logs[t], dtype=np.int64)
            if self.stamped[t] and len(self.stamps[t]) == len(log) and len(log):
                st = np.asarray(self.stamps[t], dtype=np.int64)
                out[t] = StreamClock(clock_report(st, log), log, st)
            else:
                out[t] = StreamClock(clock_report(log), log, None)
        return out


def message_clocks(rec: object, topics: Sequence[str]) -> dict[str, StreamClock]:
    """Per topic of a message recording: its header stamps against its log times (a topic
    without header stamps: its log times alone), from one pass over the raw messages."""
    backend = rec.backend  # type: ignore[attr-defined]
    clocks = _Clocks(topics)
    for topic, t_log, raw in backend.iter_raw(list(topics)):
        clocks.take(backend, topic, t_log, raw)
    return clocks.result()


def frame_index_clock(ep: Episode) -> ClockReport | None:
    """A LeRobot episode's timestamps against ``frame_index / fps``; None for other readers."""
    from vla0_data.sources.lerobot.episode import LeRobotEpisode

    if not isinstance(ep, LeRobotEpisode):
        return None
    ep.actions()  # reads the rows
    ts = np.asarray(ep._row_ts, dtype=np.float64)  # type: ignore[attr-defined]
    fi = np.asarray(ep._frame_index, dtype=np.float64)  # type: ignore[attr-defined]
    fps = ep.rec.fps  # type: ignore[attr-defined]
    return clock_report(np.round(ts * 1e9).astype(np.int64), np.round(fi / fps * 1e9).astype(np.int64))
