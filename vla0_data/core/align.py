"""Multi-rate alignment onto a control-rate timeline, with a reason for every dropped tick.

Every stream is a sorted array of message times (ns). Each tick asks every stream for a sample:

- ``hold``: the last message at or before the tick ("as of"), at most ``max_age`` old. It never
  looks into the future, so it is the default: a policy at run time only has the past.
- ``nearest``: the closest message within ``tolerance`` either side.
- ``interp``: linear interpolation between the messages around the tick (numeric streams only),
  when they are at most ``max_gap`` apart.

A tick a stream cannot serve gets a reason code; the caller drops the frame and counts it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from vla0_data.errors import Vla0Error

Method = Literal["hold", "nearest", "interp"]

OK = 0
BEFORE_FIRST = 1  # no message yet at the tick
STALE = 2  # hold: the last message is older than max_age
NO_MATCH = 3  # nearest: no message within the tolerance
GAP = 4  # interp: the neighbours are too far apart, or the tick is past the last message
REASONS = {BEFORE_FIRST: "before_first", STALE: "stale", NO_MATCH: "no_match", GAP: "gap"}


@dataclass(frozen=True)
class AlignPolicy:
    method: Method = "hold"
    max_age_ns: int = 100_000_000
    tolerance_ns: int = 20_000_000
    max_gap_ns: int = 100_000_000

    def __post_init__(self) -> None:
        if self.method not in ("hold", "nearest", "interp"):
            raise Vla0Error(f"unknown alignment method {self.method!r}; use 'hold', 'nearest' or 'interp'")
        for name in ("max_age_ns", "tolerance_ns", "max_gap_ns"):
            if getattr(self, name) < 0:
                raise Vla0Error(f"alignment {name} must be >= 0, got {getattr(self, name)}")


def make_ticks(start_ns: int, end_ns: int, fps: float) -> np.ndarray:
    """Tick times start, start + 1/fps, ... up to end (inclusive), exact in integer ns."""
    if fps <= 0:
        raise Vla0Error(f"fps must be > 0, got {fps}")
    if end_ns < start_ns:
        return np.zeros(0, dtype=np.int64)
    n = int(np.floor((end_ns - start_ns) * fps / 1e9 + 1e-9)) + 1
    return start_ns + np.round(np.arange(n) * (1e9 / fps)).astype(np.int64)


def outside_overlap(firsts: np.ndarray, lasts: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The ticks a timeline would have outside the span every stream covers (from the last first
    message to the first last one), on the same grid: those before it, each counted for the first
    stream (in the order given) that has no message yet, and those after it, for the first that
    has none any more. Two arrays of counts per stream: (before the span, after it)."""
    f = np.asarray(firsts, dtype=np.int64)
    last = np.asarray(lasts, dtype=np.int64)
    period = 1e9 / fps
    start, end = int(f.max()), int(last.min())
    before = np.arange(1, int(np.floor((start - f.min()) / period + 1e-9)) + 1)
    after = np.arange(1, int(np.floor((last.max() - end) / period + 1e-9)) + 1)
    lead = start - np.round(before * period).astype(np.int64)
    trail = end + np.round(after * period).astype(np.int64)
    n = len(f)
    lead_by = np.argmax(f[None, :] > lead[:, None], axis=1) if len(lead) else np.zeros(0, np.int64)
    trail_by = np.argmax(last[None, :] < trail[:, None], axis=1) if len(trail) else np.zeros(0, np.int64)
    return np.bincount(lead_by, minlength=n), np.bincount(trail_by, minlength=n)


def align_indices(ticks: np.ndarray, times: np.ndarray, policy: AlignPolicy) -> tuple[np.ndarray, np.ndarray]:
    """Index of the message serving each tick (-1 if none) and a reason code per tick.

    ``interp`` returns the index of the message at or before the tick (the left neighbour).
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    times = np.asarray(times, dtype=np.int64)
    reason = np.zeros(len(ticks), dtype=np.int8)
    if len(times) == 0:
        reason[:] = BEFORE_FIRST
        return np.full(len(ticks), -1, dtype=np.int64), reason
    left = np.searchsorted(times, ticks, side="right") - 1
    if policy.method == "hold":
        idx = left.copy()
        reason[left < 0] = BEFORE_FIRST
        age = ticks - times[np.maximum(left, 0)]
        reason[(left >= 0) & (age > policy.max_age_ns)] = STALE
    elif policy.method == "nearest":
        right = np.minimum(left + 1, len(times) - 1)
        lcl = np.maximum(left, 0)
        d_left = np.where(left >= 0, ticks - times[lcl], np.iinfo(np.int64).max)
        d_right = np.where(times[right] >= ticks, times[right] - ticks, np.iinfo(np.int64).max)
        idx = np.where(d_right < d_left, right, lcl)
        reason[np.minimum(d_left, d_right) > policy.tolerance_ns] = NO_MATCH
    else:
        idx = left.copy()
        reason[left < 0] = BEFORE_FIRST
        exact = (left >= 0) & (times[np.maximum(left, 0)] == ticks)
        has_right = left + 1 < len(times)
        gap = times[np.minimum(left + 1, len(times) - 1)] - times[np.maximum(left, 0)]
        bad = (left >= 0) & ~exact & (~has_right | (gap > policy.max_gap_ns))
        reason[bad] = GAP
    idx[reason != OK] = -1
    return idx, reason


def sample(
    ticks: np.ndarray, times: np.ndarray, values: np.ndarray, policy: AlignPolicy
) -> tuple[np.ndarray, np.ndarray]:
    """(T, D) values of a numeric stream at the ticks (NaN where dropped) and reason codes."""
    values = np.asarray(values, dtype=np.float64)
    idx, reason = align_indices(ticks, times, policy)
    out = np.full((len(ticks), values.shape[1]), np.nan)
    ok = reason == OK
    if policy.method != "interp":
        out[ok] = values[idx[ok]]
        return out, reason
    lo = idx[ok]
    hi = np.minimum(lo + 1, len(times) - 1)
    span = (times[hi] - times[lo]).astype(np.float64)
    w = np.divide(ticks[ok] - times[lo], span, out=np.zeros(len(lo)), where=span > 0)[:, None]
    out[ok] = values[lo] * (1 - w) + values[hi] * w
    return out, reason
