"""Dimensions that break normalisation (flat: min = max, or q01 = q99) and dimensions that
look like counters or indices (whole numbers stepping one way)."""

from __future__ import annotations

import numpy as np


def flat_dims(values: np.ndarray) -> tuple[list[int], list[int]]:
    """(flat, nearly flat) dimension indices of (T, D) ``values``: min = max up to float rounding,
    the rule by which the codec writes a dimension as 0 (``core.stats.flat_dims``: a joint held
    at 0 by IK reads 1e-17 here and there); q01 = q99 only."""
    from vla0_data.core.stats import flat_dims as codec_flat

    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return [], []
    flat = codec_flat(v.min(axis=0), v.max(axis=0))
    lo, hi = np.quantile(v, [0.01, 0.99], axis=0)
    near = (lo == hi) & ~flat
    return np.flatnonzero(flat).tolist(), np.flatnonzero(near).tolist()


def counter_dims(values: np.ndarray, min_steps: int = 3) -> list[int]:
    """Dimensions holding whole numbers that only go one way, in equal nonzero steps (a frame
    counter, a sequence number, an index), at least ``min_steps`` steps of them."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < min_steps + 1:
        return []
    whole = (v == np.round(v)).all(axis=0)
    d = np.diff(v, axis=0)
    nonzero = d != 0
    steps = nonzero.sum(axis=0)
    one_way = (d >= 0).all(axis=0) | (d <= 0).all(axis=0)
    # equal steps where it moves: the smallest and largest nonzero |step| agree
    absd = np.abs(d)
    big = np.where(nonzero, absd, 0).max(axis=0)
    small = np.where(nonzero, absd, np.inf).min(axis=0)
    even = big == small
    return np.flatnonzero(whole & one_way & even & (steps >= min_steps)).tolist()
