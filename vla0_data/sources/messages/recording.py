"""One ROS bag or MCAP file (or bag folder) read through a :class:`Backend`: its streams, and its
episodes as :mod:`~vla0_data.sources.messages.planning` plans them."""

from __future__ import annotations

from array import array
from collections import defaultdict
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.sources.backend import Backend
from vla0_data.sources.extract import detect_kind, is_image_type, numeric_leaves
from vla0_data.sources.images import Size
from vla0_data.sources.messages.episode import MessageEpisode, RecordingRef
from vla0_data.sources.messages.planning import plan_episodes
from vla0_data.sources.model import StreamInfo, steady_rate

if TYPE_CHECKING:
    from vla0_data.sources.suggest import Suggestion


class MessageRecording:
    """One ROS bag or MCAP file (or bag folder) read through a :class:`Backend`."""

    def __init__(self, backend: Backend, fmt: str, msg_files: tuple[str, ...] = ()) -> None:
        self.backend = backend
        self.path = backend.path
        self.format = fmt
        self.msg_files = tuple(msg_files)
        self._twice: dict[str, int] = {}  # topic -> messages logged at an instant already seen

    def streams(self) -> list[StreamInfo]:
        """Every topic with type, count, rate and time span (one pass over timestamps)."""
        info = self.backend.topics()
        first: dict[str, int] = {}
        times: dict[str, array] = defaultdict(lambda: array("q"))
        has_numbers: dict[str, bool] = {}
        for topic, t, raw in self.backend.iter_raw(list(info)):
            if topic not in first:
                first[topic] = t
                kind = detect_kind(info[topic].msgtype)
                if not kind and not is_image_type(info[topic].msgtype):
                    try:  # an unknown type counts as numeric if its first message has numbers
                        has_numbers[topic] = bool(numeric_leaves(self.backend.decode(topic, raw)))
                    except Vla0Error:
                        has_numbers[topic] = False
            times[topic].append(t)
        out = []
        self._twice.clear()
        for topic, ti in info.items():
            t = np.frombuffer(times[topic], dtype=np.int64) if topic in times else np.zeros(0, np.int64)
            n, s, e = len(t), (int(t.min()) if len(t) else 0), (int(t.max()) if len(t) else 0)
            twice = n - len(np.unique(t))
            if twice:
                self._twice[topic] = twice
            kind = detect_kind(ti.msgtype)
            if is_image_type(ti.msgtype):
                role = "camera"
            elif kind == "joint_state":
                role = "joints"
            elif kind or has_numbers.get(topic):
                role = "numeric"
            else:
                role = "other"
            out.append(StreamInfo(topic, ti.msgtype, n, steady_rate(t), s, e, role))
        return out

    def episodes(self, spec: PipelineSpec, decode_size: Size | None = None) -> list[MessageEpisode]:
        return plan_episodes(self, spec, decode_size)

    def msgtype(self, topic: str) -> str:
        return self.backend.topics()[topic].msgtype

    def ref(self) -> RecordingRef:
        """What a plan made in another process needs of this recording (see read_streams)."""
        types = {t: info.msgtype for t, info in self.backend.topics().items()}
        return RecordingRef(self.path, self.format, self.msg_files, types)

    def time_span(self) -> tuple[int, int] | None:
        """(first, last) log time in ns, from the recording's index; None where it has none."""
        return self.backend.time_span()

    def describe(self) -> dict[str, Any]:
        """One episode (split only under a spec: gaps, markers); after :meth:`streams`, the
        topics that hold messages logged twice at one instant, as problems."""
        problems = [
            f"topic {topic!r}: {n} message(s) logged at the same instant as another of the topic "
            "(recorded twice, by a second recorder or a bridge?): the rate counts each instant once"
            for topic, n in self._twice.items()
        ]
        return {"episodes": 1, **({"problems": problems} if problems else {})}

    def default_spec(self) -> PipelineSpec:
        raise Vla0Error(
            f"{self.path}: a {self.format} recording carries no pipeline spec; pass --pipeline FILE"
        )

    def suggest(self) -> Suggestion | None:
        return None  # guessed from the streams

    def message_times(self, streams: Sequence[str]) -> dict[str, np.ndarray]:
        times: dict[str, list[int]] = {t: [] for t in streams}
        for topic, t, _ in self.backend.iter_raw(list(streams)):
            times[topic].append(t)
        return {topic: np.asarray(ts, dtype=np.int64) for topic, ts in times.items()}

    def close(self) -> None:
        self.backend.close()
