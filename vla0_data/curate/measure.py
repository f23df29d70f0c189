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


class Thumbnails:
    """For each still-image camera topic (``cameras``: topic -> message type), every message's
    thumbnail in log order and whether it decoded, gathered message by message (``take`` is a
    pass 1 observer: messages of other topics are passed over). What :func:`camera_traces`
    gives, per message."""

    def __init__(self, backend: Any, cameras: dict[str, str]) -> None:
        from vla0_data.sources.camera import CameraDecoder

        self.backend = backend
        self.decoders = {t: CameraDecoder(m, SMALL) for t, m in cameras.items()}
        self.thumbs: dict[str, list[np.ndarray]] = {t: [] for t in cameras}
        self.ok: dict[str, list[bool]] = {t: [] for t in cameras}
        self.blank = np.zeros((THUMB, THUMB), dtype=np.uint8)

    def take(self, topic: str, t_log: int, raw: Any) -> None:
        from vla0_data.sources.images import ImageDecodeError

        dec = self.decoders.get(topic)
        if dec is None:
            return
        try:
            self.thumbs[topic].append(thumbnail(dec.decode(self.backend.decode(topic, raw))))
            self.ok[topic].append(True)
        except ImageDecodeError:
            self.thumbs[topic].append(self.blank)
            self.ok[topic].append(False)

    def result(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {
            t: (
                np.stack(self.thumbs[t]) if self.thumbs[t] else np.zeros((0, THUMB, THUMB), np.uint8),
                np.array(self.ok[t], bool),
            )
            for t in self.thumbs
        }


def plan_traces(ep: Episode, per_topic: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, CameraTrace]:
    """:func:`camera_traces` of a message episode from :class:`Thumbnails`'s thumbnails: the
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


class Clocks:
    """Log times and header stamps of ``topics``, gathered message by message (``take`` is a
    pass 1 observer: messages of other topics are passed over)."""

    def __init__(self, backend: Any, topics: Sequence[str]) -> None:
        self.backend = backend
        self.topics = list(topics)
        self.logs: dict[str, list[int]] = {t: [] for t in topics}
        self.stamps: dict[str, list[int]] = {t: [] for t in topics}
        self.stamped = dict.fromkeys(topics, True)

    def take(self, topic: str, t_log: int, raw: Any) -> None:
        logs = self.logs.get(topic)
        if logs is None:
            return
        logs.append(t_log)
        if self.stamped[topic]:
            try:
                s = self.backend.header_stamp(topic, raw)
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
