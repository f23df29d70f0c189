"""The sampling math of a mixture: shares, rows per epoch, repeats and the interleave. No I/O.

Shares are the members' weights (``weight``), their rows (``size``) or rows^(1/T)
(``temperature``), normalised. An epoch is ``total`` rows: a fixed number, or with ``largest``
as many as make the largest member pass exactly once (``rows_L / share_L``). Member ``i`` gives
``count_i`` of them (largest remainders, so the counts add up to ``total``), which is
``repeats_i = count_i / rows_i`` passes over it. Its rows are read in stored order as one
endless cycle: epoch ``e`` takes ordinals ``e * count_i .. (e + 1) * count_i`` of it, so a member
that repeats less than once shows every row before any row again, and a member that repeats
exactly once shows each row exactly once per epoch. The order of members within an epoch is a
permutation of the members' labels drawn from (seed, epoch).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

# Contiguous pieces of an epoch that ranks and data-loader workers divide among themselves: 240
# divides evenly by 1-6, 8, 10, 12, 15, 16, 20, 24, 30, 40, 48, 60, 80, 120 and 240 consumers.
# An epoch too short for 240 blocks of BLOCK_ROWS rows has fewer (each block costs a table).
BLOCKS = 240
BLOCK_ROWS = 64
_SALT = 0x6D6978  # "mix": keeps the interleave's stream apart from the masking generator's


@dataclass(frozen=True)
class Plan:
    """One epoch of a mixture: per member its share, rows taken and passes over it."""

    rows: tuple[int, ...]
    shares: tuple[float, ...]
    counts: tuple[int, ...]
    total: int

    @property
    def repeats(self) -> tuple[float, ...]:
        return tuple(c / n for c, n in zip(self.counts, self.rows, strict=True))


def shares(sampling: str, weights: list[float], rows: list[int], temperature: float = 1.0) -> np.ndarray:
    """Each member's share of an epoch (they add up to 1)."""
    if sampling == "weight":
        w = np.asarray(weights, dtype=np.float64)
    elif sampling == "size":
        w = np.asarray(rows, dtype=np.float64)
    elif sampling == "temperature":
        w = np.asarray(rows, dtype=np.float64) ** (1.0 / temperature)
    else:
        raise ValueError(f"sampling {sampling!r}")
    return w / w.sum()


def apportion(p: np.ndarray, total: int) -> np.ndarray:
    """Integers proportional to ``p`` adding up to ``total`` (largest remainders, ties to the first)."""
    exact = p / p.sum() * total
    out = np.floor(exact).astype(np.int64)
    left = total - int(out.sum())
    order = np.argsort(-(exact - out), kind="stable")
    out[order[:left]] += 1
    return out


def plan(sampling: str, weights: list[float], rows: list[int], temperature: float, epoch: str | int) -> Plan:
    """The per-epoch rows of each member; ``epoch`` is ``"largest"`` or a row count."""
    p = shares(sampling, weights, rows, temperature)
    if epoch == "largest":
        big = int(np.argmax(rows))
        total = max(rows[big], round(rows[big] / p[big]))
        counts = np.zeros(len(rows), dtype=np.int64)
        counts[big] = rows[big]
        rest = [i for i in range(len(rows)) if i != big]
        if rest:
            counts[rest] = apportion(p[rest], total - rows[big])
    else:
        total = int(epoch)
        counts = apportion(p, total)
    return Plan(tuple(rows), tuple(float(x) for x in p), tuple(int(c) for c in counts), int(counts.sum()))


def schedule(counts: tuple[int, ...], seed: int, epoch: int) -> np.ndarray:
    """The member of every position of an epoch: each member ``counts[i]`` times, in an order
    drawn from (seed, epoch)."""
    labels = np.repeat(np.arange(len(counts), dtype=np.int32), counts)
    rng = np.random.Generator(np.random.Philox(np.random.SeedSequence([seed, epoch, _SALT])))
    return rng.permutation(labels)


def block_count(total: int) -> int:
    """How many blocks an epoch of ``total`` rows is cut into."""
    return max(1, min(BLOCKS, total // BLOCK_ROWS))


def block_bounds(total: int, blocks: int) -> list[tuple[int, int]]:
    """``blocks`` contiguous [start, end) pieces of ``total`` positions, sizes differing by at most one."""
    edges = [total * k // blocks for k in range(blocks + 1)]
    return list(itertools.pairwise(edges))


def member_start(counts: tuple[int, ...], epoch: int, taken_before: np.ndarray) -> np.ndarray:
    """The ordinal in each member's endless cycle of its first row after ``taken_before`` rows of
    the epoch ``epoch``."""
    return np.asarray(counts, dtype=np.int64) * epoch + taken_before


def rows_before_blocks(labels: np.ndarray, members: int, total: int, blocks: int) -> np.ndarray:
    """(blocks + 1, members): how many rows each member gave before each block boundary."""
    edges = np.asarray([e for e, _ in block_bounds(total, blocks)] + [total])
    out = np.zeros((blocks + 1, members), dtype=np.int64)
    for i in range(members):
        ones = np.concatenate([[0], np.cumsum(labels == i)])
        out[:, i] = ones[edges]
    return out
