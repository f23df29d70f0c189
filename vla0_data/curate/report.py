"""What ``vla0-data doctor`` finds: one report per episode, per stream and per dimension, and a
summary (``schemas/doctor_report.schema.json``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vla0_data.curate.clock import ClockReport
from vla0_data.curate.idle import spans


def span_list(mask: np.ndarray) -> list[list[int]]:
    return [[a, b] for a, b in spans(mask)]


@dataclass(frozen=True)
class EpisodeReport:
    id: str
    source: str
    index: int
    frames: int
    seconds: float
    task: str
    task_problem: str | None  # empty | placeholder | shared | None
    idle_action: np.ndarray  # (n,) bool
    idle_state: np.ndarray | None
    frozen: dict[str, np.ndarray]  # camera -> (n,) bool
    stale: dict[str, np.ndarray]  # camera -> (n,) frames since its picture last changed
    motion: np.ndarray  # (n,) largest action step, as a share of its dimension's range
    dropped: dict[str, dict[str, int]]  # what the reader dropped
    would_drop: dict[str, int]  # what the spec's [filter] removes, by reason
    frame_clock: ClockReport | None = None  # LeRobot: timestamps vs frame_index / fps

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "source": self.source,
            "index": self.index,
            "frames": self.frames,
            "seconds": round(self.seconds, 6),
            "task": self.task,
            "task_problem": self.task_problem,
            "idle_action": {"frames": int(self.idle_action.sum()), "spans": span_list(self.idle_action)},
            "idle_state": None
            if self.idle_state is None
            else {"frames": int(self.idle_state.sum()), "spans": span_list(self.idle_state)},
            "frozen": {c: {"frames": int(m.sum()), "spans": span_list(m)} for c, m in self.frozen.items()},
            "dropped": self.dropped,
            "would_drop": self.would_drop,
            "frame_clock": None if self.frame_clock is None else self.frame_clock.to_dict(),
        }


@dataclass(frozen=True)
class StreamReport:
    source: str
    topic: str
    role: str
    clock: ClockReport
    stopped_s: float  # its last message before the recording's last (of the streams read)
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (k, 2): s, ms (plot)

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "topic": self.topic,
            "role": self.role,
            **self.clock.to_dict(),
            "stopped_s": round(self.stopped_s, 6),
        }


@dataclass(frozen=True)
class DimReport:
    source: str
    vector: str  # action | state
    names: tuple[str, ...]
    flat: list[int]
    nearly_flat: list[int]
    counters: list[int]
    idle_threshold: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "vector": self.vector,
            "names": list(self.names),
            "flat": [self.names[i] for i in self.flat],
            "nearly_flat": [self.names[i] for i in self.nearly_flat],
            "counters": [self.names[i] for i in self.counters],
            "idle_threshold": [float(f"{t:.6g}") for t in self.idle_threshold],
        }


@dataclass(frozen=True)
class DoctorReport:
    episodes: list[EpisodeReport]
    streams: list[StreamReport]
    dims: list[DimReport]
    idle_window: int
    frozen_tolerance: float

    def summary(self) -> dict[str, Any]:
        eps = self.episodes
        frames = sum(e.frames for e in eps)
        return {
            "episodes": len(eps),
            "frames": frames,
            "idle_action_frames": sum(int(e.idle_action.sum()) for e in eps),
            "idle_state_frames": sum(int(e.idle_state.sum()) for e in eps if e.idle_state is not None),
            "frozen_frames": sum(int(m.sum()) for e in eps for m in e.frozen.values()),
            "would_drop": _sum_dicts(e.would_drop for e in eps),
            "task_problems": sum(1 for e in eps if e.task_problem),
            "clock_problems": sum(1 for s in self.streams if s.clock.problem),
            "flat_dims": sum(len(d.flat) + len(d.nearly_flat) for d in self.dims),
            "counter_dims": sum(len(d.counters) for d in self.dims),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "idle_window": self.idle_window,
            "frozen_tolerance": self.frozen_tolerance,
            "summary": self.summary(),
            "dims": [d.to_dict() for d in self.dims],
            "streams": [s.to_dict() for s in self.streams],
            "episodes": [e.to_dict() for e in self.episodes],
        }


def _sum_dicts(docs: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in docs:
        for k, v in d.items():
            out[k] = out.get(k, 0) + v
    return out
