"""Per-dimension action statistics that merge exactly.

VLA-0 normalises every action dimension with the training set's min/max, so the stats define
the action vocabulary. They are computed per episode (or per file, or per worker) and merged:
count/min/max merge exactly, mean/std with Chan's parallel update (numerically stable), and the
optional quantiles through a log-bucketed sketch whose bucket counts simply add, so any split of
the data gives the same sketch as one pass.

Quantile accuracy: for the rank-``floor(p * (n - 1))`` order statistic ``q`` (numpy's
``method="lower"``), the reported value ``q̂`` satisfies ``|q̂ - q| <= alpha * |q| + zero_band``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vla0_data.errors import StatsError

STATS_FORMAT = "vla0-data/stats"
STATS_VERSION = 1

DEFAULT_ALPHA = 0.005
DEFAULT_ZERO_BAND = 1e-6
# The largest |value| an action, or a stats file's min, max, mean, std or quantile, may hold: far
# past any unit a robot reports (encoder ticks, microradians, millimetres), and small enough that
# the range max - min, the bin width and m2 = std^2 * count stay finite (at 1e308 they overflow,
# and a dimension would encode as zeros).
MAX_ACTION_MAGNITUDE = 1e12
_WHY_BOUND = "the action range and its spread would overflow (a wrong unit, or damaged data?)"

# A dimension whose range is at most this, relative to its values' magnitude (at least 1), is
# flat (:func:`flat_dims`): 1e-9 rad, m or mm is far below any sensor's resolution.
FLAT_TOLERANCE = 1e-9


def flat_dims(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(D,) bool: the dimensions that hold one value up to float rounding, which encode to 0.

    A joint held at 0 but computed (IK, a unit conversion) records values like 1e-17; scaling
    that range to 0..B would write the rounding noise as digits the model is asked to learn.
    A range within ``FLAT_TOLERANCE`` of the values' magnitude (at least 1) is no range."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    scale = np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    return (hi - lo) <= FLAT_TOLERANCE * scale


def _as_2d(x: np.ndarray | Sequence[Sequence[float]], where: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise StatsError(f"{where}: expected an array of shape (N, D), got shape {arr.shape}")
    return arr


def check_finite(x: np.ndarray, names: Sequence[str], where: str, row_offset: int = 0) -> None:
    """Raise naming the first non-finite value's row and dimension."""
    bad = ~np.isfinite(x)
    if bad.any():
        row, dim = (int(i) for i in np.argwhere(bad)[0])
        raise StatsError(
            f"{where}: non-finite value {x[row, dim]!r} at row {row + row_offset}, "
            f"dimension {dim} ({names[dim]!r}); {int(bad.sum())} non-finite value(s) in total"
        )
    big = np.abs(x) > MAX_ACTION_MAGNITUDE
    if big.any():
        row, dim = (int(i) for i in np.argwhere(big)[0])
        raise StatsError(
            f"{where}: value {x[row, dim]:g} at row {row + row_offset}, dimension {dim} ({names[dim]!r}) "
            f"is past +-{MAX_ACTION_MAGNITUDE:g}: {_WHY_BOUND}"
        )


def check_magnitudes(fields: dict[str, np.ndarray], names: Sequence[str], where: str) -> None:
    """Refuse stats whose values lie past :data:`MAX_ACTION_MAGNITUDE`, naming field and dimension."""
    for key, values in fields.items():
        bad = np.flatnonzero(~(np.abs(np.asarray(values, dtype=np.float64)) <= MAX_ACTION_MAGNITUDE))
        if bad.size:
            i = int(bad[0])
            raise StatsError(
                f"{where}: {key} of dimension {i} ({names[i]!r}) is {float(values[i]):g}, past "
                f"+-{MAX_ACTION_MAGNITUDE:g}: {_WHY_BOUND}"
            )


@dataclass(frozen=True, eq=False)
class QuantileSketch:
    """Mergeable relative-error quantile sketch (DDSketch-style), one histogram per dimension.

    A positive value ``x > zero_band`` falls in bucket ``i = ceil(log_gamma(x))`` covering
    ``(gamma**(i-1), gamma**i]``; negative values mirror it; ``|x| <= zero_band`` counts as zero.
    Buckets are stored sparsely as sorted ``(index, count)`` arrays.
    """

    alpha: float
    zero_band: float
    pos: tuple[tuple[np.ndarray, np.ndarray], ...]
    neg: tuple[tuple[np.ndarray, np.ndarray], ...]
    zero: tuple[int, ...]

    @property
    def gamma(self) -> float:
        return (1.0 + self.alpha) / (1.0 - self.alpha)

    @classmethod
    def empty(
        cls, dims: int, alpha: float = DEFAULT_ALPHA, zero_band: float = DEFAULT_ZERO_BAND
    ) -> QuantileSketch:
        if not 0.0 < alpha < 1.0:
            raise StatsError(f"quantile sketch alpha must lie in (0, 1), got {alpha}")
        e = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        return cls(alpha, zero_band, (e,) * dims, (e,) * dims, (0,) * dims)

    @classmethod
    def from_array(
        cls, x: np.ndarray, alpha: float = DEFAULT_ALPHA, zero_band: float = DEFAULT_ZERO_BAND
    ) -> QuantileSketch:
        x = np.asarray(x, dtype=np.float64)
        lg = math.log((1.0 + alpha) / (1.0 - alpha))
        pos, neg, zero = [], [], []
        for col in x.T:
            mag = np.abs(col)
            is_zero = mag <= zero_band
            idx = np.ceil(np.log(np.where(is_zero, 1.0, mag)) / lg).astype(np.int64)
            pos.append(np.unique(idx[(col > 0) & ~is_zero], return_counts=True))
            neg.append(np.unique(idx[(col < 0) & ~is_zero], return_counts=True))
            zero.append(int(is_zero.sum()))
        return cls(alpha, zero_band, tuple(pos), tuple(neg), tuple(zero))

    def merge(self, other: QuantileSketch) -> QuantileSketch:
        if (self.alpha, self.zero_band) != (other.alpha, other.zero_band) or len(self.zero) != len(
            other.zero
        ):
            raise StatsError(
                "cannot merge quantile sketches with different alpha, zero band or dimension count"
            )

        def add(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]):
            keys = np.concatenate([a[0], b[0]])
            counts = np.concatenate([a[1], b[1]])
            uniq, inv = np.unique(keys, return_inverse=True)
            return uniq, np.bincount(inv, weights=counts, minlength=len(uniq)).astype(np.int64)

        return QuantileSketch(
            self.alpha,
            self.zero_band,
            tuple(add(a, b) for a, b in zip(self.pos, other.pos, strict=True)),
            tuple(add(a, b) for a, b in zip(self.neg, other.neg, strict=True)),
            tuple(a + b for a, b in zip(self.zero, other.zero, strict=True)),
        )

    def quantile(self, p: float) -> np.ndarray:
        """Estimate of numpy's ``quantile(x, p, method="lower")`` per dimension."""
        g = self.gamma
        out = np.empty(len(self.zero))
        for d in range(len(self.zero)):
            nk, nc = self.neg[d]
            pk, pc = self.pos[d]
            # Ascending value order: negatives by descending magnitude, zero, positives ascending.
            values = np.concatenate(
                [
                    -2.0 * g ** nk[::-1].astype(np.float64) / (g + 1.0),
                    [0.0],
                    2.0 * g ** pk.astype(np.float64) / (g + 1.0),
                ]
            )
            counts = np.concatenate([nc[::-1], [self.zero[d]], pc])
            n = int(counts.sum())
            if n == 0:
                out[d] = np.nan
                continue
            rank = math.floor(p * (n - 1))
            out[d] = values[int(np.searchsorted(np.cumsum(counts), rank, side="right"))]
        return out

    def to_dict(self) -> dict[str, Any]:
        def pairs(kc: tuple[np.ndarray, np.ndarray]) -> list[list[int]]:
            return [[int(k), int(c)] for k, c in zip(kc[0], kc[1], strict=True)]

        return {
            "alpha": self.alpha,
            "zero_band": self.zero_band,
            "dims": [
                {"neg": pairs(n), "zero": z, "pos": pairs(p)}
                for n, z, p in zip(self.neg, self.zero, self.pos, strict=True)
            ],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QuantileSketch:
        def arrays(pairs: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
            a = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
            return a[:, 0].copy(), a[:, 1].copy()

        dims = d["dims"]
        return cls(
            float(d["alpha"]),
            float(d["zero_band"]),
            tuple(arrays(x["pos"]) for x in dims),
            tuple(arrays(x["neg"]) for x in dims),
            tuple(int(x["zero"]) for x in dims),
        )


@dataclass(frozen=True, eq=False)
class ActionStats:
    """Count, min, max, mean and std per action dimension, with names.

    Immutable; ``update`` and ``merge`` return new objects. ``m2`` is the sum of squared
    deviations from the mean (population variance times count), the quantity Chan's merge needs.
    """

    names: tuple[str, ...]
    count: int
    min: np.ndarray
    max: np.ndarray
    mean: np.ndarray
    m2: np.ndarray
    sketch: QuantileSketch | None = field(default=None)

    def __post_init__(self) -> None:
        d = len(self.names)
        for name in ("min", "max", "mean", "m2"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (d,):
                raise StatsError(f"stats field {name!r} has shape {arr.shape}, expected ({d},) for {d} names")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if len(set(self.names)) != d:
            raise StatsError(f"dimension names must be unique, got {list(self.names)}")

    @property
    def dims(self) -> int:
        return len(self.names)

    @property
    def std(self) -> np.ndarray:
        """Population standard deviation (ddof=0), as numpy's and LeRobot's default."""
        if self.count == 0:
            return np.full(self.dims, np.nan)
        return np.sqrt(np.maximum(self.m2, 0.0) / self.count)

    @property
    def range(self) -> np.ndarray:
        return self.max - self.min

    @staticmethod
    def default_names(dims: int) -> tuple[str, ...]:
        return tuple(f"a{i}" for i in range(dims))

    @classmethod
    def empty(
        cls, names: Sequence[str] | int, quantiles: bool = False, alpha: float = DEFAULT_ALPHA
    ) -> ActionStats:
        names = cls.default_names(names) if isinstance(names, int) else tuple(names)
        d = len(names)
        return cls(
            names=names,
            count=0,
            min=np.full(d, np.inf),
            max=np.full(d, -np.inf),
            mean=np.zeros(d),
            m2=np.zeros(d),
            sketch=QuantileSketch.empty(d, alpha) if quantiles else None,
        )

    @classmethod
    def from_array(
        cls,
        x: np.ndarray | Sequence[Sequence[float]],
        names: Sequence[str] | None = None,
        quantiles: bool = False,
        alpha: float = DEFAULT_ALPHA,
        where: str = "actions",
        row_offset: int = 0,
    ) -> ActionStats:
        """Stats of an (N, D) array in one two-pass (stable) computation.

        ``where`` and ``row_offset`` only serve error messages (file name, first row's index).
        """
        arr = _as_2d(x, where)
        names = cls.default_names(arr.shape[1]) if names is None else tuple(names)
        if len(names) != arr.shape[1]:
            raise StatsError(f"{where}: {len(names)} names given for {arr.shape[1]} dimensions")
        check_finite(arr, names, where, row_offset)
        if arr.shape[0] == 0:
            return cls.empty(names, quantiles, alpha)
        mean = arr.mean(axis=0)
        return cls(
            names=names,
            count=int(arr.shape[0]),
            min=arr.min(axis=0),
            max=arr.max(axis=0),
            mean=mean,
            m2=((arr - mean) ** 2).sum(axis=0),
            sketch=QuantileSketch.from_array(arr, alpha) if quantiles else None,
        )

    def update(self, x: np.ndarray | Sequence[Sequence[float]], where: str = "actions") -> ActionStats:
        """Stats of everything seen so far plus the rows of ``x``."""
        alpha = self.sketch.alpha if self.sketch is not None else DEFAULT_ALPHA
        return self.merge(ActionStats.from_array(x, self.names, self.sketch is not None, alpha, where))

    def merge(self, other: ActionStats) -> ActionStats:
        if self.names != other.names:
            raise StatsError(
                f"cannot merge stats with different dimensions: {list(self.names)} vs {list(other.names)}"
            )
        if (self.sketch is None) != (other.sketch is None):
            raise StatsError("cannot merge stats with quantiles and stats without them")
        if other.count == 0:
            return self
        if self.count == 0:
            return other
        n = self.count + other.count
        delta = other.mean - self.mean
        return ActionStats(
            names=self.names,
            count=n,
            min=np.minimum(self.min, other.min),
            max=np.maximum(self.max, other.max),
            mean=self.mean + delta * (other.count / n),
            m2=self.m2 + other.m2 + delta**2 * (self.count * other.count / n),
            sketch=self.sketch.merge(other.sketch) if self.sketch is not None else None,  # type: ignore[arg-type]
        )

    @staticmethod
    def merge_all(parts: Sequence[ActionStats]) -> ActionStats:
        if not parts:
            raise StatsError("no stats to merge")
        out = parts[0]
        for p in parts[1:]:
            out = out.merge(p)
        return out

    def quantile(self, p: float) -> np.ndarray:
        if self.sketch is None:
            raise StatsError("these stats were computed without quantiles (use quantiles=True / --quantiles)")
        return self.sketch.quantile(p)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, described by ``schemas/stats.schema.json``."""
        if self.count == 0:
            raise StatsError("cannot save stats of zero samples")
        out: dict[str, Any] = {
            "format": STATS_FORMAT,
            "version": STATS_VERSION,
            "names": list(self.names),
            "count": self.count,
            "min": self.min.tolist(),
            "max": self.max.tolist(),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
        }
        if self.sketch is not None:
            out["q01"] = self.sketch.quantile(0.01).tolist()
            out["q99"] = self.sketch.quantile(0.99).tolist()
            out["quantile_sketch"] = self.sketch.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ActionStats:
        """Inverse of :meth:`to_dict`; the dict must already satisfy the schema."""
        count = int(d["count"])
        std = np.asarray(d["std"], dtype=np.float64)
        sketch = QuantileSketch.from_dict(d["quantile_sketch"]) if "quantile_sketch" in d else None
        return cls(
            names=tuple(d["names"]),
            count=count,
            min=np.asarray(d["min"], dtype=np.float64),
            max=np.asarray(d["max"], dtype=np.float64),
            mean=np.asarray(d["mean"], dtype=np.float64),
            m2=std**2 * count,
            sketch=sketch,
        )

    def allclose(self, other: ActionStats, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        return (
            self.names == other.names
            and self.count == other.count
            and np.array_equal(self.min, other.min)
            and np.array_equal(self.max, other.max)
            and np.allclose(self.mean, other.mean, rtol=rtol, atol=atol)
            and np.allclose(self.std, other.std, rtol=rtol, atol=atol)
        )
