"""Idle spans: stretches where a vector (the action, or the state) stays put."""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from vla0_data.errors import CurationError

DEFAULT_FRACTION = 0.01  # of each dimension's q01..q99 range


def default_threshold(values: np.ndarray, fraction: float = DEFAULT_FRACTION) -> np.ndarray:
    """(D,) per-dimension threshold: ``fraction`` of the q01..q99 range of ``values`` (T, D)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return np.zeros(v.shape[1] if v.ndim == 2 else 0)
    lo, hi = np.quantile(v, [0.01, 0.99], axis=0)
    return (hi - lo) * fraction


def thresholds(given: float | tuple[float, ...] | None, values: np.ndarray, where: str) -> np.ndarray:
    """The (D,) thresholds: ``given`` (one for all, or one per dimension) or the default."""
    dims = np.asarray(values).shape[1]
    if given is None:
        return default_threshold(values)
    t = np.asarray(given, dtype=np.float64)
    if t.ndim == 0:
        t = np.full(dims, float(t))
    elif t.shape != (dims,):
        raise CurationError(f"{where}: idle threshold has {len(t)} values, the actions {dims} dimensions")
    if not np.isfinite(t).all() or (t < 0).any():
        raise CurationError(f"{where}: idle threshold must be finite and >= 0, got {list(map(float, t))}")
    return t


def idle_mask(values: np.ndarray, threshold: np.ndarray, window: int) -> np.ndarray:
    """(T,) True for frames inside some ``window`` consecutive frames over which every dimension
    moves (max - min) at most its threshold."""
    v = np.asarray(values, dtype=np.float64)
    n = len(v)
    if window < 2:
        raise CurationError(f"idle window must be at least 2 frames, got {window}")
    if n < window:
        return np.zeros(n, dtype=bool)
    win = sliding_window_view(v, window, axis=0)  # (n - w + 1, D, w)
    still = ((win.max(axis=2) - win.min(axis=2)) <= threshold).all(axis=1)
    # frame i is idle if any window starting in [i - w + 1, i] is still: a running count
    starts = np.concatenate([[0], np.cumsum(still)])
    lo = np.clip(np.arange(n) - window + 1, 0, len(still))
    hi = np.clip(np.arange(n) + 1, 0, len(still))
    return (starts[hi] - starts[lo]) > 0


def spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of each run of True."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def trim_edges(mask: np.ndarray, keep_edges: int) -> np.ndarray:
    """``mask`` less ``keep_edges`` frames at each end of every run (a run too short is gone)."""
    out = np.zeros(len(mask), dtype=bool)
    for a, b in spans(mask):
        if b - a > 2 * keep_edges:
            out[a + keep_edges : b - keep_edges] = True
    return out
