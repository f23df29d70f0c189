"""The one model every reader produces: recordings hold episodes, episodes stream frames.

Frames are produced lazily, one at a time, so memory does not grow with recording length;
whatever was dropped on the way is counted in ``Episode.drops`` by stream and reason.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.sources.images import Size
    from vla0_data.sources.suggest import Suggestion


@dataclass(frozen=True)
class StreamInfo:
    """One topic or feature of a recording, as ``vla0-data inspect`` lists it."""

    name: str
    type: str
    count: int
    rate_hz: float
    start_ns: int
    end_ns: int
    role: str  # camera | joints | numeric | other

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "type": self.type,
            "count": self.count,
            "rate_hz": round(self.rate_hz, 3),
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "role": self.role,
        }


def rate_of(count: int, start_ns: int, end_ns: int) -> float:
    return (count - 1) / ((end_ns - start_ns) / 1e9) if count > 1 and end_ns > start_ns else 0.0


# An interval this many times a stream's mean interval is a dropout, not its rate.
DROPOUT_FACTOR = 10.0


def steady_intervals(times_ns: np.ndarray) -> np.ndarray:
    """The intervals (ns) a stream was recorded at, from its message times: between distinct
    times only (a message logged twice at one instant, by a second recorder or a bridge, is one),
    and without those of a dropout (``DROPOUT_FACTOR`` x the mean interval or more), so that a
    camera that stalled for 4 s still reads as 30 Hz."""
    d = np.diff(np.unique(np.asarray(times_ns, dtype=np.int64)))
    return d[d < DROPOUT_FACTOR * d.mean()] if len(d) else d


def steady_rate(times_ns: np.ndarray) -> float:
    """The rate of :func:`steady_intervals`; with neither duplicates nor dropouts, ``rate_of`` of
    the count and span."""
    d = steady_intervals(times_ns)
    return len(d) / (int(d.sum()) / 1e9) if len(d) and d.sum() > 0 else 0.0


@dataclass
class Drops:
    """Counts of what was dropped, keyed by (stream, reason)."""

    counts: Counter[tuple[str, str]] = field(default_factory=Counter)

    def add(self, stream: str, reason: str, n: int = 1) -> None:
        if n:
            self.counts[(stream, reason)] += int(n)

    def update(self, other: Drops) -> None:
        self.counts.update(other.counts)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def to_dict(self) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for (stream, reason), n in sorted(self.counts.items()):
            out.setdefault(stream, {})[reason] = n
        return out

    @classmethod
    def merged(cls, docs: Iterable[Mapping[str, Mapping[str, int]]]) -> Drops:
        """The sum of several :meth:`to_dict` documents (per episode, per part)."""
        out = cls()
        for doc in docs:
            for stream, reasons in doc.items():
                for reason, n in reasons.items():
                    out.add(stream, reason, n)
        return out

    def summary(self) -> str:
        """One line: ``stream reason count, ...``."""
        return ", ".join(f"{stream} {reason} {n}" for (stream, reason), n in sorted(self.counts.items()))


@dataclass(frozen=True, eq=False)
class Frame:
    """One control tick: images per camera (uint8 HWC RGB), state and action vectors."""

    index: int  # position among the episode's planned frames (rows of actions() and ticks())
    tick: int  # position on the episode's fixed-rate timeline (gaps where frames were dropped)
    timestamp_ns: int
    images: dict[str, np.ndarray]
    state: np.ndarray | None
    action: np.ndarray


class Episode(Protocol):
    """What every reader's episodes are: lazily read, ``frames()`` callable more than once (it
    re-reads). Readers subclass it for the default :meth:`frame_ranges`."""

    source: str
    index: int
    task: str
    fps: float
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    camera_names: tuple[str, ...]
    drops: Drops
    # Per stream: kept ticks that reuse the previous tick's message because the output rate is
    # above the stream's own (each vector repeated, not new information). Set by readers.
    repeated: Mapping[str, int] = MappingProxyType({})
    # Whether a frame's ``timestamp_ns`` is a clock time of the recording (a bag's log or header
    # time) rather than time since the episode's start (a LeRobot dataset's ``timestamp``).
    absolute_clock: bool = False

    @property
    def n_frames(self) -> int:
        """Frames planned; image decode errors found while reading can lower the final count."""
        ...

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """The planned frames ``start <= index < stop`` (all by default), in order."""
        ...

    def frame_ranges(self, size: int) -> list[tuple[int, int]]:
        """Ranges of at most ``size`` planned frames, as few and as even as can be, that
        :meth:`frames` reads without decoding what lies before them, so that several processes
        can write one long episode; a reader
        that must decode from the start (video) keeps the whole episode as one range."""
        return [(0, self.n_frames)]

    def actions(self) -> np.ndarray:
        """(n_frames, D) actions without reading any image: what stats need."""
        ...

    def states(self) -> np.ndarray | None: ...

    def ticks(self) -> np.ndarray:
        """(n_frames,) position of each planned frame on the fixed-rate timeline: consecutive
        numbers are one control period apart, a jump marks dropped ticks."""
        ...


class Recording(Protocol):
    """What every reader opens: a recording's streams, and its episodes under a pipeline spec.

    Everything the commands ask of a recording is here, so that a format is one reader and one
    registration (:mod:`vla0_data.sources.registry`): no caller looks at a reader's own class."""

    format: str  # its registered format name (lerobot, rosbag, mcap, ...)
    path: str

    def streams(self) -> list[StreamInfo]: ...

    def episodes(self, spec: PipelineSpec, decode_size: Size | None = None) -> Sequence[Episode]: ...

    def describe(self) -> dict[str, Any]:
        """What ``inspect`` reports beside the streams: ``episodes`` (how many it holds; 1 where
        only a spec splits them), then facts of the format's own (a LeRobot dataset's fps and
        problems), JSON-ready."""
        ...

    def default_spec(self) -> PipelineSpec:
        """The spec the recording carries of itself (a format registered with ``own_spec``, as
        LeRobot datasets are); a recording without one refuses, saying a spec is needed."""
        ...

    def suggest(self) -> Suggestion | None:
        """A spec to start from that the recording knows better than its streams tell (a LeRobot
        dataset's own), or None: ``inspect --suggest-pipeline`` then guesses one from
        :meth:`streams` and :meth:`message_times`."""
        ...

    def message_times(self, streams: Sequence[str]) -> dict[str, np.ndarray]:
        """The log time (ns) of every message of each named stream, read without decoding; a
        format sampled at a fixed rate (no messages) returns none."""
        ...

    def close(self) -> None: ...
