"""One planned episode of a message recording: its aligned timeline (the plan, which travels to
the workers) and its frames, streamed from the camera topics in a second pass that decodes only
the images a kept frame uses, each once."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.sources.backend import Backend
from vla0_data.sources.camera import CameraDecoder
from vla0_data.sources.images import ImageDecodeError, Size, warn_undecodable
from vla0_data.sources.model import Drops, Episode, Frame

if TYPE_CHECKING:
    from vla0_data.sources.messages.recording import MessageRecording


@dataclass(frozen=True)
class EpisodePlan:
    """One episode's aligned timeline: the kept ticks and, for each, its state, its action and
    the camera messages it shows. What a worker needs to write the episode's rows."""

    index: int
    task: str
    fps: float
    ticks: np.ndarray  # (n,) ns of each kept tick
    tick_index: np.ndarray  # (n,) its position on the fixed-rate timeline
    state: np.ndarray | None
    action: np.ndarray
    cam_topics: dict[str, str]  # camera -> topic
    cam_ordinals: dict[str, np.ndarray]  # camera -> (n,) ordinal of the message each tick shows
    cam_log: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    repeated: dict[str, int]


@dataclass(frozen=True)
class RecordingRef:
    """A message recording as a plan made in another process than the one that read it needs it:
    where it lies and how to open it, and its topics' types; no open file."""

    path: str
    format: str
    msg_files: tuple[str, ...]
    types: dict[str, str]  # topic -> message type

    def msgtype(self, topic: str) -> str:
        return self.types[topic]


class MessageEpisode(Episode):
    absolute_clock = True  # log or header time

    def __init__(
        self,
        recording: MessageRecording | RecordingRef,
        plan: EpisodePlan,
        drops: Drops,
        decode_size: Size | None,
    ) -> None:
        # a RecordingRef is opened on demand, as an open recording is after pickling
        self.recording: MessageRecording | None = None if isinstance(recording, RecordingRef) else recording
        self._reopen = (recording.path, recording.format, recording.msg_files)
        self.source = recording.path
        self.index = plan.index
        self.task = plan.task
        self.fps = plan.fps
        self.plan = plan
        self.state_names = plan.state_names
        self.action_names = plan.action_names
        self.camera_names = tuple(plan.cam_topics)
        self.drops = drops
        self.reordered: dict[str, int] = {}  # per stream: timestamps that ran backwards (sorted, kept)
        self.repeated = dict(plan.repeated)
        self._decode_size = decode_size
        self._video = any(CameraDecoder(recording.msgtype(t)).is_video for t in plan.cam_topics.values())

    @property
    def n_frames(self) -> int:
        return len(self.plan.ticks)

    def actions(self) -> np.ndarray:
        return self.plan.action

    def states(self) -> np.ndarray | None:
        return self.plan.state

    def ticks(self) -> np.ndarray:
        return self.plan.tick_index

    def frame_ranges(self, size: int) -> list[tuple[int, int]]:
        n = len(self.plan.ticks)
        if n == 0 or self._video:
            return [(0, n)]
        k = -(-n // size)  # as few ranges as fit, as even as can be: no short last one, so the
        return [(i * n // k, (i + 1) * n // k) for i in range(k)]  # workers finish together

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        n = len(self.plan.ticks)
        stop = n if stop is None else min(stop, n)
        if start >= stop:
            return
        if not self.plan.cam_topics:
            for i in range(start, stop):
                yield self._frame(i, {})
            return
        backend = self._backend()
        types = backend.topics()
        cams = list(self.plan.cam_topics)
        decoders = {
            c: CameraDecoder(types[t].msgtype, self._decode_size) for c, t in self.plan.cam_topics.items()
        }
        # A camera message is known by (log time, occurrence among equal log times): that survives
        # time-windowed reads and files whose messages are not in log-time order.
        keys: dict[str, list[tuple[int, int]]] = {}
        last_use: dict[str, dict[tuple[int, int], int]] = {}
        for c in cams:
            log = self.plan.cam_log[c][2]
            occurrence: dict[int, int] = defaultdict(int)
            key_of = []
            for t in log.tolist():
                key_of.append((t, occurrence[t]))
                occurrence[t] += 1
            keys[c] = [key_of[o] for o in self.plan.cam_ordinals[c].tolist()]
            last_use[c] = {keys[c][i]: i for i in range(start, stop)}
        # Log-time window holding every needed message (a video needs its stream from the start).
        lo = min(0 if decoders[c].is_video else min(k[0] for k in keys[c][start:stop]) for c in cams)
        hi = max(max(k[0] for k in keys[c][start:stop]) for c in cams)
        by_topic = defaultdict(list)
        for c in cams:
            by_topic[self.plan.cam_topics[c]].append(c)
        seen: dict[str, dict[int, int]] = {c: defaultdict(int) for c in cams}
        images: dict[str, dict[tuple[int, int], np.ndarray | None]] = {c: {} for c in cams}
        undecodable: set[str] = set()  # cameras whose first undecodable image was told
        nxt = start
        for topic, t, raw in backend.iter_raw(list(by_topic), lo, hi + 1):
            msg = None
            for c in by_topic[topic]:
                key = (t, seen[c][t])
                seen[c][t] += 1
                want = key in last_use[c]
                dec = decoders[c]
                if not (want or dec.is_video):
                    continue
                msg = msg if msg is not None else backend.decode(topic, raw)
                try:
                    img = dec.feed(msg, want) if dec.is_video else dec.decode(msg)
                except ImageDecodeError as e:
                    img = None  # the frames using it are dropped and counted below
                    if c not in undecodable:
                        undecodable.add(c)
                        warn_undecodable(self.source, c, f"topic {topic!r}", e)
                if want:
                    images[c][key] = img
            while nxt < stop and all(keys[c][nxt] in images[c] for c in cams):
                frame_imgs = {c: images[c][keys[c][nxt]] for c in cams}
                bad = [c for c, im in frame_imgs.items() if im is None]
                for c in bad:
                    self.drops.add(f"camera:{c}", "decode_error")
                if not bad:
                    yield self._frame(nxt, frame_imgs)  # type: ignore[arg-type]
                for c in cams:  # forget images no later frame needs
                    if last_use[c][keys[c][nxt]] == nxt:
                        del images[c][keys[c][nxt]]
                nxt += 1
        if nxt < stop:
            self.drops.add("camera", "missing_message", stop - nxt)

    def _backend(self) -> Backend:
        if self.recording is None:  # unpickled in another process: reopen (reads the index only)
            from vla0_data.sources.reopen import reopen_recording

            self.recording = reopen_recording(*self._reopen)
        return self.recording.backend  # type: ignore[union-attr]

    def __getstate__(self) -> dict[str, Any]:
        """Picklable: the plan (arrays) travels, the open file does not."""
        state = self.__dict__.copy()
        state["recording"] = None
        return state

    def _frame(self, i: int, images: dict[str, np.ndarray]) -> Frame:
        return Frame(
            index=i,
            tick=int(self.plan.tick_index[i]),
            timestamp_ns=int(self.plan.ticks[i]),
            images=images,
            state=self.plan.state[i] if self.plan.state is not None else None,
            action=self.plan.action[i],
        )
