"""Clock problems of one stream: stamps that run backwards, gaps, and drift of its stamps
against another clock (its log time, or ``frame_index / fps``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAP_FACTOR = 3.0  # a gap: an interval this many times the stream's median interval, or more


@dataclass(frozen=True)
class ClockReport:
    messages: int
    backwards: int  # intervals < 0 in the stamps
    log_backwards: int  # intervals < 0 in the reference clock (log time)
    gaps: int  # intervals >= GAP_FACTOR x the median
    longest_gap_s: float
    offset_ms: float  # median of stamp - reference
    drift_ms: float  # change of stamp - reference over the stream, from a least-squares line
    rate_hz: float
    unset: bool = False  # every header stamp one value (0, most often): the publisher leaves it unset

    def to_dict(self) -> dict[str, float | int]:
        return {
            "messages": self.messages,
            "backwards": self.backwards,
            "log_backwards": self.log_backwards,
            "gaps": self.gaps,
            "longest_gap_s": round(self.longest_gap_s, 6),
            "offset_ms": round(self.offset_ms, 3),
            "drift_ms": round(self.drift_ms, 3),
            "rate_hz": round(self.rate_hz, 3),
            "unset_stamps": self.unset,
        }

    @property
    def problem(self) -> bool:
        return bool(self.backwards or self.gaps or self.unset)


def clock_report(stamps_ns: np.ndarray, reference_ns: np.ndarray | None = None) -> ClockReport:
    """The clock of one stream from its stamps (in message order) and, where it has one, a
    reference time per message (the recorder's log time; ``frame_index / fps``)."""
    s = np.asarray(stamps_ns, dtype=np.int64)
    n = len(s)
    ref = s if reference_ns is None else np.asarray(reference_ns, dtype=np.int64)
    d = np.diff(s)
    back = int((d < 0).sum())
    log_back = int((np.diff(ref) < 0).sum()) if reference_ns is not None else 0
    ds = np.sort(s)
    dd = np.diff(ds)
    med = float(np.median(dd)) if len(dd) else 0.0
    gap = dd >= GAP_FACTOR * med if med > 0 else np.zeros(len(dd), dtype=bool)
    span = (int(ds[-1]) - int(ds[0])) / 1e9 if n > 1 else 0.0
    offset = (s - ref).astype(np.float64) / 1e6
    drift = 0.0
    if n > 2 and reference_ns is not None:
        x = (ref - ref[0]).astype(np.float64) / 1e9
        if x.max() > x.min():
            slope = np.polyfit(x, offset, 1)[0]  # ms per second
            drift = float(slope * (x.max() - x.min()))
    return ClockReport(
        messages=n,
        backwards=back,
        log_backwards=log_back,
        gaps=int(gap.sum()),
        longest_gap_s=float(dd.max()) / 1e9 if len(dd) else 0.0,
        offset_ms=float(np.median(offset)) if n else 0.0,
        drift_ms=drift,
        rate_hz=(n - 1) / span if span > 0 else 0.0,
        unset=reference_ns is not None and n > 1 and span == 0,
    )


def stopped_s(end_ns: int, recording_end_ns: int) -> float:
    """How long before the recording's last message a stream's last message came (s)."""
    return max(0, recording_end_ns - end_ns) / 1e9
