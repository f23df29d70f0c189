"""LeRobot's per-feature statistics (``meta/stats.json`` and each episode's ``stats/...``).

LeRobot normalises policy inputs and outputs with these, so an exported dataset must carry them
in LeRobot's shapes: a vector feature gets (D,) arrays, an image feature per-channel (3, 1, 1)
arrays in [0, 1] computed over a sample of its frames (LeRobot's sampling), ``count`` is (1,).
Vector stats over a whole dataset are computed from every frame; image stats from the sum of
the episodes' pixel histograms. Both are exact, quantiles included (LeRobot itself averages the
episodes' quantiles, which is not a quantile of the whole).
"""

from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)

Stats = dict[str, np.ndarray]


def vector_stats(values: np.ndarray) -> Stats:
    """Stats of an (N, D) or (N,) array over its rows."""
    x = np.asarray(values, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    if not len(x):
        raise ValueError("no rows to compute stats from")
    q = np.quantile(x, QUANTILES, axis=0)
    return {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)]),
        **{k: q[i] for i, k in enumerate(QUANTILE_KEYS)},
    }


def sample_indices(n: int) -> np.ndarray:
    """Which of an episode's ``n`` frames its image stats use: LeRobot's sampling, about
    n ** 0.75 frames spread evenly, at least 100 (or all) and at most 10,000."""
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    k = min(n, max(100, min(10_000, int(n**0.75))))
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.int64))


def downsample(image: np.ndarray) -> np.ndarray:
    """An HWC frame as LeRobot reduces it for stats: every k-th pixel once it is 300 px or more."""
    h, w = image.shape[:2]
    if max(h, w) < 300:
        return image
    k = int(w / 150) if w > h else int(h / 150)
    return image[::k, ::k]


def pixel_histogram(frame: np.ndarray) -> np.ndarray:
    """(C, 256) counts of each uint8 value per channel of an HWC frame; histograms add."""
    c = frame.shape[-1]
    px = np.asarray(frame, dtype=np.uint8).reshape(-1, c)
    return np.stack([np.bincount(px[:, ch], minlength=256) for ch in range(c)]).astype(np.int64)


def histogram_stats(hist: np.ndarray, count: int) -> Stats:
    """Per-channel stats, in [0, 1], of pixels given as a (C, 256) histogram; exact, quantiles
    included (numpy's default linear interpolation between order statistics)."""
    values = np.arange(256, dtype=np.float64)
    n = hist.sum(axis=1).astype(np.float64)
    mean = (hist * values).sum(axis=1) / n
    var = (hist * (values - mean[:, None]) ** 2).sum(axis=1) / n
    cum = np.cumsum(hist, axis=1)
    nonzero = hist > 0
    lo = np.argmax(nonzero, axis=1)
    hi = 255 - np.argmax(nonzero[:, ::-1], axis=1)

    def at_rank(r: np.ndarray) -> np.ndarray:  # the value of order statistic r (0-based)
        return np.array(
            [np.searchsorted(cum[ch], r[ch], side="right") for ch in range(len(r))], dtype=np.float64
        )

    quantiles = {}
    for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
        pos = q * (n - 1)
        below = np.floor(pos)
        a, b = at_rank(below), at_rank(np.minimum(below + 1, n - 1))
        quantiles[key] = a + (pos - below) * (b - a)
    chan = lambda v: np.asarray(v, dtype=np.float64).reshape(-1, 1, 1) / 255.0  # noqa: E731
    return {
        "min": chan(lo),
        "max": chan(hi),
        "mean": chan(mean),
        "std": chan(np.sqrt(var)),
        "count": np.array([count]),
        **{k: chan(v) for k, v in quantiles.items()},
    }


def to_lists(stats: Stats) -> dict[str, list]:
    """JSON-ready: every array as nested lists (``count`` as integers)."""
    return {k: np.asarray(v).tolist() for k, v in stats.items()}
