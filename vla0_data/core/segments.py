"""Episode boundaries inside one long recording: on time gaps, or at marker messages."""

from __future__ import annotations

import itertools

import numpy as np

from vla0_data.errors import Vla0Error


def split_on_gaps(times: np.ndarray, gap_ns: int) -> list[tuple[int, int]]:
    """(start, end) of each run of messages whose consecutive spacing is at most ``gap_ns``."""
    times = np.asarray(times, dtype=np.int64)
    if gap_ns <= 0:
        raise Vla0Error(f"episode gap must be > 0, got {gap_ns} ns")
    if len(times) == 0:
        return []
    cuts = np.flatnonzero(np.diff(times) > gap_ns) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts - 1, [len(times) - 1]])
    return [(int(times[s]), int(times[e])) for s, e in zip(starts, ends, strict=True)]


def split_on_markers(markers: np.ndarray, start_ns: int, end_ns: int) -> list[tuple[int, int]]:
    """Episodes start at each marker and end just before the next (the last at ``end_ns``).

    Data before the first marker belongs to no episode; a marker before ``start_ns`` starts an
    episode at ``start_ns``.
    """
    m = np.asarray(markers, dtype=np.int64)
    m = np.unique(np.maximum(m[m <= end_ns], start_ns))
    bounds = np.concatenate([m, [end_ns + 1]])
    return [(int(a), int(b) - 1) for a, b in itertools.pairwise(bounds) if b - 1 >= a]
