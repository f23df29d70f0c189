"""What the detectors need from a recording, read through the project's readers: a thumbnail
of every frame's camera images (decoded at a reduced size) and every stream's clocks."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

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


def message_clocks(rec: object, topics: Sequence[str]) -> dict[str, StreamClock]:
    """Per topic of a message recording: its header stamps against its log times (a topic
    without header stamps: its log times alone), from one pass over the raw messages."""
    backend = rec.backend  # type: ignore[attr-defined]
    logs: dict[str, list[int]] = {t: [] for t in topics}
    stamps: dict[str, list[int]] = {t: [] for t in topics}
    stamped = dict.fromkeys(topics, True)
    for topic, t_log, raw in backend.iter_raw(list(topics)):
        logs[topic].append(t_log)
        if stamped[topic]:
            try:
                s = backend.header_stamp(topic, raw)
            except Vla0Error:
                s = None
            if s is None:
                stamped[topic] = False
            else:
                stamps[topic].append(s)
    out = {}
    for t in topics:
        log = np.asarray(logs[t], dtype=np.int64)
        if stamped[t] and len(stamps[t]) == len(log) and len(log):
            st = np.asarray(stamps[t], dtype=np.int64)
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
