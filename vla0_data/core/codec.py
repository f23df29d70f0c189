"""The VLA-0 action text: normalise, quantise to 0..B, write as space-separated integers.

:func:`encode_reference` and :func:`decode_reference` are the spec, in a few plain lines.
:class:`ActionCodec` gives exactly the same results on whole batches, through the fast paths
of the private :mod:`vla0_data.core._codec_fast` (property-tested against the reference).

Encoding follows the official code exactly (``round((a - min) / (max - min) * B)``, chunk
flattened timestep-major, joined by single spaces). Decoding follows the official repair rules
(cut a count that is not a multiple of D, repeat the last step when short, cut when long) but per
sample, and never raises: model output is untrusted text, so every string yields a result whose
``status`` says how much repair it needed.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np

from vla0_data.core import _codec_fast as fast
from vla0_data.core.stats import ActionStats, check_magnitudes, flat_dims
from vla0_data.errors import CodecError, StatsError

DEFAULT_BINS = 1000
# ASCII digits only, with an optional minus (clipped to 0, as the official code's int() would
# give a negative): \d would also take Arabic-Indic or full-width digits, int() a leading "+".
_INT_TOKEN = re.compile(r"-?[0-9]+", re.ASCII)
_SEPARATORS = re.compile(r"[ \t\r\n]+")
# A token longer than this is not a number a model meant (B < 10^6: at most 6 digits): that sample is
# invalid, and int() never sees it (it refuses strings past 4300 digits, leading zeros included).
MAX_TOKEN_CHARS = 32


class DecodeStatus(StrEnum):
    """How a decoded string was repaired, from clean to unusable (ordered by severity)."""

    OK = "ok"
    PADDED = "padded"  # fewer than H steps: the last complete step was repeated
    TRUNCATED = "truncated"  # more than H steps, or a trailing partial step, was cut
    CLIPPED = "clipped"  # a value outside 0..B was clipped
    INVALID = "invalid"  # nothing usable: actions are the mid-range action

    @property
    def severity(self) -> int:
        return _SEVERITY[self]


_SEVERITY = {s: i for i, s in enumerate(DecodeStatus)}


@dataclass(frozen=True, eq=False)
class DecodeResult:
    """One decoded string: (H, D) actions in physical units and what repair it took."""

    actions: np.ndarray
    status: DecodeStatus
    issues: tuple[DecodeStatus, ...]
    n_values: int
    text: str

    @property
    def ok(self) -> bool:
        return self.status is DecodeStatus.OK


@dataclass(frozen=True, eq=False)
class Quantized:
    """Integer tokens of a batch and how many values per dimension were out of range."""

    values: np.ndarray  # (N, H, D) int32 in 0..B
    clipped: np.ndarray  # (D,) int64


# -- the reference ----------------------------------------------------------------------------------


def encode_reference(chunk: np.ndarray, stats: ActionStats, bins: int = DEFAULT_BINS) -> str:
    """One (H, D) chunk as the official code writes it: ``round((a - min) / (max - min) * B)``,
    clipped to 0..B (a flat dimension, see :func:`flat_dims`, writes 0), timestep-major, single
    spaces."""
    span = stats.max - stats.min
    live = ~flat_dims(stats.min, stats.max)
    scaled = (np.asarray(chunk, dtype=np.float64) - stats.min) / np.where(live, span, 1.0)
    scaled = scaled * np.where(live, float(bins), 0.0)
    return " ".join(str(int(v)) for v in np.rint(np.clip(scaled, 0, bins)).ravel())


def decode_reference(text: str, stats: ActionStats, horizon: int, bins: int = DEFAULT_BINS) -> DecodeResult:
    """Model output back to (H, D) actions, with the official repairs: cut a trailing partial
    step and steps past H, repeat the last step up to H, clip values to 0..B. Text that holds no
    whole step decodes to the mid-range action, ``invalid``."""
    d, step = stats.dims, (stats.max - stats.min) / bins
    tokens = [t for t in _SEPARATORS.split(text) if t]
    whole = all(len(t) <= MAX_TOKEN_CHARS and _INT_TOKEN.fullmatch(t) for t in tokens)
    values = np.array([_saturated(t, bins) for t in tokens] if whole else [], dtype=np.int64)
    n_steps = len(values) // d
    if n_steps == 0:
        mid = np.full((horizon, d), bins // 2) * step + stats.min
        return DecodeResult(mid, DecodeStatus.INVALID, (DecodeStatus.INVALID,), len(values), text)
    issues = [DecodeStatus.TRUNCATED] if len(values) % d or n_steps > horizon else []
    steps = values[: min(n_steps, horizon) * d].reshape(-1, d)
    if n_steps < horizon:
        issues.append(DecodeStatus.PADDED)
        steps = np.concatenate([steps, np.repeat(steps[-1:], horizon - n_steps, axis=0)])
    if ((steps < 0) | (steps > bins)).any():
        issues.append(DecodeStatus.CLIPPED)
        steps = np.clip(steps, 0, bins)
    status = max(issues, key=lambda s: s.severity, default=DecodeStatus.OK)
    return DecodeResult(steps * step + stats.min, status, tuple(issues), len(values), text)


def _saturated(token: str, bins: int) -> int:
    """int(token), saturated just outside 0..B so that a huge number clips instead of overflowing."""
    if len(token.lstrip("-").lstrip("0")) > 18:
        return -1 if token.startswith("-") else bins + 1
    return int(token)


class ActionCodec:
    """Encode (H, D) action chunks as VLA-0 text and decode model output back.

    ``out_of_range="clip"`` clips values outside the stats' [min, max] (count them with
    :meth:`quantize`); ``"error"`` raises :class:`CodecError` naming the dimension and value.
    """

    def __init__(
        self,
        stats: ActionStats,
        horizon: int,
        bins: int = DEFAULT_BINS,
        out_of_range: Literal["clip", "error"] = "clip",
    ) -> None:
        if horizon < 1:
            raise CodecError(f"horizon must be >= 1, got {horizon}")
        if not 2 <= bins <= 999_999:
            raise CodecError(
                f"bins must lie in 2..999999 (B = 1 leaves each value only min or max), got {bins}"
            )
        if out_of_range not in ("clip", "error"):
            raise CodecError(f"out_of_range must be 'clip' or 'error', got {out_of_range!r}")
        if stats.count == 0:
            raise CodecError("stats of zero samples cannot define an action range")
        try:
            check_magnitudes({"min": stats.min, "max": stats.max}, stats.names, "action stats")
        except StatsError as e:
            raise CodecError(str(e)) from None
        self.stats = stats
        self.horizon = horizon
        self.dims = stats.dims
        self.bins = bins
        self.out_of_range = out_of_range
        self._k = horizon * self.dims
        self._fast = fast.FastCodec(
            stats.min.copy(), stats.max.copy(), horizon, bins, stats.names, out_of_range
        )
        self._step = stats.range / bins
        self._lo = stats.min.copy()
        self._midrange = self.dequantize(np.full((horizon, self.dims), bins // 2))

    @property
    def max_chars(self) -> int:
        """Length of the longest possible action string (every value = B)."""
        return self.horizon * self.dims * (len(str(self.bins)) + 1) - 1

    @property
    def bound(self) -> np.ndarray:
        """Worst-case round-trip error per dimension for in-range values: range / (2B), and for a
        flat dimension (every value decodes to its min) its whole range, at most 1e-9 of it."""
        r = self.stats.range
        return np.where(flat_dims(self.stats.min, self.stats.max), r, r / (2 * self.bins))

    # -- encode ---------------------------------------------------------------------------------

    def quantize(self, chunks: np.ndarray) -> Quantized:
        """(N, H, D) or (H, D) floats -> integer tokens 0..B, with out-of-range counts."""
        x = self._check_chunks(chunks)
        values = np.empty(x.shape, dtype=np.int32)
        clipped = np.zeros(self.dims, dtype=np.int64)
        for start, q, c, _ in self._quantized_blocks(x):
            values[start : start + len(q)] = q.reshape(-1, self.horizon, self.dims)
            clipped += c
        return Quantized(values=values, clipped=clipped)

    def _check_chunks(self, chunks: np.ndarray) -> np.ndarray:
        x = np.asarray(chunks, dtype=np.float64)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or x.shape[1:] != (self.horizon, self.dims):
            raise CodecError(
                f"expected action chunks of shape (N, {self.horizon}, {self.dims}), got {np.shape(chunks)}"
            )
        return x

    def _quantized_blocks(self, x: np.ndarray) -> Iterator[tuple[int, np.ndarray, np.ndarray, int]]:
        """Per block of (n, H, D) chunks: its start, (n, H*D) int64 tokens, clip counts and its
        largest token (the rounded maximum, as rounding keeps order).

        The token array is scratch reused by the next block: use it before advancing.
        """
        scaled_buf = np.empty((min(len(x), fast.BLOCK), self._k))
        for start in range(0, len(x), fast.BLOCK):
            yield start, *self._fast.quantize_block(x[start : start + fast.BLOCK], start, scaled_buf)

    def dequantize(self, values: np.ndarray) -> np.ndarray:
        """Integer tokens (any shape ending in D) -> physical units."""
        out = np.multiply(values, self._step, dtype=np.float64)
        out += self._lo
        return out

    def text_from_values(self, values: np.ndarray) -> list[str]:
        """(N, H, D) integer tokens in 0..B -> one action string per chunk."""
        v = np.asarray(values)
        if v.ndim < 1 or v.size != len(v) * self._k:
            raise CodecError(f"expected tokens of shape (N, {self.horizon}, {self.dims}), got {v.shape}")
        v = v.reshape(len(v), self._k)
        if v.size and (v.min() < 0 or v.max() > self.bins):
            raise CodecError(f"tokens must lie in 0..{self.bins}, got {v.min()}..{v.max()}")
        texts: list[str] = []
        for start in range(0, len(v), fast.BLOCK):
            texts += self._fast.text_block(v[start : start + fast.BLOCK])
        return texts

    def encode(self, chunk: np.ndarray) -> str:
        chunk = np.asarray(chunk)
        if chunk.ndim != 2:
            raise CodecError(f"encode takes one ({self.horizon}, {self.dims}) chunk, got shape {chunk.shape}")
        return self.encode_batch(chunk[None])[0]

    def encode_batch(self, chunks: np.ndarray) -> list[str]:
        x = self._check_chunks(chunks)
        texts: list[str] = []
        scaled_buf = np.empty((min(len(x), fast.BLOCK), self._k))
        for start in range(0, len(x), fast.BLOCK):
            block = x[start : start + fast.BLOCK]
            run = self._fast.run_texts(block)
            if run is None:
                q, _, top = self._fast.quantize_block(block, start, scaled_buf)
                run = self._fast.text_block(q, top)
            texts += run
        return texts

    # -- decode ---------------------------------------------------------------------------------

    def decode(self, text: str) -> DecodeResult:
        return self.decode_batch([text])[0]

    def decode_batch(self, texts: Sequence[str]) -> list[DecodeResult]:
        """One result per string; one bad string never changes another's result."""
        results: list[DecodeResult] = []
        for block, values in self._parse_blocks(texts):
            if values is None:
                results += [self._decode_one(t) for t in block]
            else:
                actions = self._fast.dequantize_flat(values).reshape(-1, self.horizon, self.dims)
                ok = DecodeStatus.OK
                results += [DecodeResult(a, ok, (), self._k, t) for a, t in zip(actions, block, strict=True)]
        return results

    def decode_array(self, texts: Sequence[str]) -> tuple[np.ndarray, list[DecodeStatus]]:
        """(N, H, D) actions and one status per string, without per-sample result objects."""
        actions = np.empty((len(texts), self.horizon, self.dims), dtype=np.float64)
        statuses = [DecodeStatus.OK] * len(texts)
        start = 0
        for block, values in self._parse_blocks(texts):
            dest = actions[start : start + len(block)]
            if values is None:
                for i, t in enumerate(block):
                    r = self._decode_one(t)
                    dest[i], statuses[start + i] = r.actions, r.status
            else:
                self._fast.dequantize_flat(values, out=dest.reshape(len(block), self._k))
            start += len(block)
        return actions, statuses

    def _parse_blocks(self, texts: Sequence[str]) -> Iterator[tuple[list[str], np.ndarray | None]]:
        """Blocks of strings, each with its (n, H*D) tokens when the fast parse took it, else None."""
        for start in range(0, len(texts), fast.BLOCK):
            block = list(texts[start : start + fast.BLOCK])
            try:
                joined = "\n".join(block)
            except TypeError:  # not a string: decoded like empty model output
                block = [t if isinstance(t, str) else "" for t in block]
                joined = "\n".join(block)
            yield block, self._fast.parse_uniform(joined, len(block))

    def _decode_one(self, text: str) -> DecodeResult:
        return decode_reference(text, self.stats, self.horizon, self.bins)
