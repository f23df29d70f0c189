"""The VLA-0 action text: normalise, quantise to 0..B, write as space-separated integers.

Encoding follows the official code exactly (``round((a - min) / (max - min) * B)``, chunk
flattened timestep-major, joined by single spaces). Decoding follows the official repair rules
(cut a count that is not a multiple of D, repeat the last step when short, cut when long) but per
sample, and never raises: model output is untrusted text, so every string yields a result whose
``status`` says how much repair it needed.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np

from vla0_data.core.stats import ActionStats
from vla0_data.errors import CodecError

DEFAULT_BINS = 1000
# ASCII digits only, with an optional minus (clipped to 0, as the official code's int() would
# give a negative): \d would also take Arabic-Indic or full-width digits, int() a leading "+".
_INT_TOKEN = re.compile(r"-?[0-9]+", re.ASCII)
_SEPARATORS = re.compile(r"[ \t\r\n]+")
# Chunks per vectorised step: small enough that a block's temporaries stay in cache.
_BLOCK = 512
# For 0 <= x < 2**51, x + 1.5 * 2**52 is exactly 1.5 * 2**52 + round(x) (ties to even).
_ROUNDER = 1.5 * 2.0**52
_ROUNDER_BITS = np.float64(_ROUNDER).view(np.int64)


@functools.lru_cache(maxsize=8)
def _records(top: int, width: int) -> np.ndarray:
    """Each integer 0..top as one NUL-padded record of ``width`` (4 or 8) bytes ending in its
    separator, as (2, top + 1) unsigned words: [space-ended, newline-ended]. Read-only, cached.

    Writing a batch is then one gather, one NUL deletion and one split, with no per-value Python
    work. Values of up to three digits fit 4-byte records, which carry few NULs to delete; a
    value too long for the record width gets just its separator, and its row is written again wide.
    """
    if width == 4:  # the first 4 bytes of the 8-byte records, where the whole record fits
        wide = _records(top, 8).view(np.uint8).reshape(2, top + 1, 8)
        table = wide[..., :4].copy()
        table[:, 1000:] = 0
        table[0, 1000:, 0], table[1, 1000:, 0] = ord(" "), ord("\n")
    else:
        table = np.zeros((2, top + 1, width), dtype=np.uint8)
        for v in range(top + 1):
            for i, sep in enumerate((" ", "\n")):
                rec = f"{v}{sep}".encode()
                table[i, v, : len(rec)] = np.frombuffer(rec, np.uint8)
    words = table.view(np.uint32 if width == 4 else np.uint64)[..., 0]
    words.flags.writeable = False
    return words


def _scale(
    x: np.ndarray, lo: np.ndarray, span: np.ndarray, bins: np.ndarray, buf: np.ndarray | None = None
) -> np.ndarray:
    """(x - min) / (max - min) * B as the official code computes it, in this order (so that ties
    round the same), into ``buf[:len(x)]`` or a new array. The one place that computes it, so that
    every encoding path gives the same tokens bit for bit."""
    out = np.subtract(x, lo) if buf is None else np.subtract(x, lo, out=buf[: len(x)])
    np.divide(out, span, out=out)
    np.multiply(out, bins, out=out)
    return out


def _to_tokens(scaled: np.ndarray) -> np.ndarray:
    """Values in 0..B -> int64 tokens rounded half to even (as np.rint), in place, in two passes:
    adding 1.5 * 2**52 leaves round(x) in the low mantissa bits, and subtracting the constant's
    bit pattern leaves it alone. int64 is what np.take wants as indices."""
    np.add(scaled, _ROUNDER, out=scaled)
    tokens = scaled.view(np.int64)
    tokens -= _ROUNDER_BITS
    return tokens


def _write(records: np.ndarray, v: np.ndarray) -> list[str]:
    """(n, K) tokens -> n strings, by the records of :func:`_records`."""
    recs = np.take(records[0], v)
    recs[:, -1] = np.take(records[1], v[:, -1])
    return recs.tobytes().replace(b"\0", b"").decode("ascii").split("\n")[:-1]


@functools.lru_cache(maxsize=8)
def _record_lengths(top: int) -> np.ndarray:
    """The length of each 4-byte record of :func:`_records` once its NULs are deleted."""
    lengths = (_records(top, 4)[0].view(np.uint8).reshape(top + 1, 4) != 0).sum(axis=1)
    lengths.flags.writeable = False
    return lengths


def _keep_masks(dtype: np.dtype) -> np.ndarray:
    """For a token of L characters ending a little-endian word: the mask of its digits' low nibbles."""
    width = np.dtype(dtype).itemsize
    nibbles = int("0F" * width, 16)
    return np.array([nibbles & ~((1 << 8 * (width - n)) - 1) for n in range(width + 1)], dtype=dtype)


def _digits_value(x: np.ndarray) -> np.ndarray:
    """Words holding one decimal digit per byte, most significant first -> their values.

    Adjacent lanes are merged pairwise (SWAR): bytes to 2-digit values, those to 4-digit values,
    and so on, so a word of W digits takes log2(W) multiply-shift-mask steps.
    """
    bits = x.dtype.itemsize * 8
    lane, mult = 8, 10
    while lane < bits:
        keep = int(("0" * (lane // 4) + "F" * (lane // 4)) * (bits // (2 * lane)), 16)
        x = (x * x.dtype.type(mult) + (x >> x.dtype.type(lane))) & x.dtype.type(keep)
        lane, mult = lane * 2, mult * mult
    return x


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
        if not 1 <= bins <= 999_999:
            raise CodecError(f"bins must lie in 1..999999, got {bins}")
        if out_of_range not in ("clip", "error"):
            raise CodecError(f"out_of_range must be 'clip' or 'error', got {out_of_range!r}")
        if stats.count == 0:
            raise CodecError("stats of zero samples cannot define an action range")
        self.stats = stats
        self.horizon = horizon
        self.dims = stats.dims
        self.bins = bins
        self.out_of_range = out_of_range
        self._lo = stats.min.copy()
        self._span = stats.range.copy()
        # A dimension with max == min has span 0: it normalises to 0 and decodes to its value.
        # Computed as the official code does, (a - min) / (max - min) * B, so ties round the same.
        self._safe_span = np.where(self._span > 0, self._span, 1.0)
        self._bins_or_zero = np.where(self._span > 0, float(bins), 0.0)
        self._step = self._span / bins
        # The same per-dimension constants tiled over a flattened chunk, so that every numpy loop
        # runs over H*D contiguous values instead of D at a time.
        k = horizon * self.dims
        self._lo_k = np.tile(self._lo, horizon)
        self._span_k = np.tile(self._safe_span, horizon)
        self._bins_k = np.tile(self._bins_or_zero, horizon)
        self._step_k = np.tile(self._step, horizon)
        self._narrow = _records(bins, 4)
        self._wide = _records(bins, 8) if bins > 999 else None
        self._k = k
        self._keep = _keep_masks(np.dtype("<u4" if len(str(bins)) <= 4 else "<u8"))  # words are little-endian
        self._midrange = self.dequantize(np.full((horizon, self.dims), bins // 2))

    @property
    def max_chars(self) -> int:
        """Length of the longest possible action string (every value = B)."""
        return self.horizon * self.dims * (len(str(self.bins)) + 1) - 1

    @property
    def bound(self) -> np.ndarray:
        """Worst-case round-trip error per dimension for in-range values: range / (2B)."""
        return self._span / (2 * self.bins)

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
        scaled_buf = np.empty((min(len(x), _BLOCK), self._k))
        for start in range(0, len(x), _BLOCK):
            yield start, *self._quantize_block(x[start : start + _BLOCK], start, scaled_buf)

    def _quantize_block(
        self, block: np.ndarray, start: int, scaled_buf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(tokens, clip counts, largest token) of chunks ``start``... of the batch; the tokens
        are a view of ``scaled_buf``."""
        # NaN/Inf show up in the min or max, so no extra pass finds them.
        flat = block.reshape(len(block), self._k)
        scaled = _scale(flat, self._lo_k, self._span_k, self._bins_k, scaled_buf)
        lo, hi = scaled.min(), scaled.max()
        if not (np.isfinite(lo) and np.isfinite(hi)):
            n, h, d = (int(i) for i in np.argwhere(~np.isfinite(block))[0])
            raise CodecError(
                f"non-finite action {block[n, h, d]!r} in chunk {start + n}, step {h}, "
                f"dimension {d} ({self.stats.names[d]!r})"
            )
        clipped = np.zeros(self.dims, dtype=np.int64)
        if lo < 0.0 or hi > self.bins:
            out = (scaled < 0.0) | (scaled > self.bins)
            if self.out_of_range == "error":
                n, j = (int(i) for i in np.argwhere(out)[0])
                h, d = divmod(j, self.dims)
                raise CodecError(
                    f"action {block[n, h, d]!r} in chunk {start + n}, step {h}, dimension {d} "
                    f"({self.stats.names[d]!r}) lies outside the stats range "
                    f"[{self._lo[d]!r}, {self.stats.max[d]!r}]"
                )
            clipped = out.reshape(-1, self.dims).sum(axis=0, dtype=np.int64)
            np.clip(scaled, 0.0, self.bins, out=scaled)
        return _to_tokens(scaled), clipped, int(np.rint(min(hi, self.bins)))

    def dequantize(self, values: np.ndarray) -> np.ndarray:
        """Integer tokens (any shape ending in D) -> physical units."""
        out = np.multiply(values, self._step, dtype=np.float64)
        out += self._lo
        return out

    def _dequantize_flat(self, values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n, H*D) tokens -> (n, H*D) physical units, by loops over whole chunks."""
        if out is None:
            out = np.empty(values.shape, dtype=np.float64)
        out[...] = values
        out *= self._step_k
        out += self._lo_k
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
        for start in range(0, len(v), _BLOCK):
            texts += self._text_block(v[start : start + _BLOCK])
        return texts

    def _text_block(self, v: np.ndarray, top: int | None = None) -> list[str]:
        """(n, H*D) tokens -> strings; the rare rows with a 4+ digit value are rewritten wide.
        ``top``, the block's largest token where the caller knows it, saves a pass."""
        texts = _write(self._narrow, v)
        if self._wide is not None and (v.max() if top is None else top) > 999:
            wide = np.unique(np.flatnonzero(v > 999) // v.shape[1])
            for i, text in zip(wide.tolist(), _write(self._wide, v[wide]), strict=True):
                texts[i] = text
        return texts

    def encode(self, chunk: np.ndarray) -> str:
        chunk = np.asarray(chunk)
        if chunk.ndim != 2:
            raise CodecError(f"encode takes one ({self.horizon}, {self.dims}) chunk, got shape {chunk.shape}")
        return self.encode_batch(chunk[None])[0]

    def encode_batch(self, chunks: np.ndarray) -> list[str]:
        x = self._check_chunks(chunks)
        texts: list[str] = []
        scaled_buf = np.empty((min(len(x), _BLOCK), self._k))
        for start in range(0, len(x), _BLOCK):
            block = x[start : start + _BLOCK]
            run = self._run_texts(block)
            if run is None:
                q, _, top = self._quantize_block(block, start, scaled_buf)
                run = self._text_block(q, top)
            texts += run
        return texts

    def _run_texts(self, block: np.ndarray) -> list[str] | None:
        """The texts of chunks cut from one run of actions, as an episode's chunks are (each is
        the last moved on one step), with each action written once: chunk i's text is a slice of
        the text of the whole run. About a fifth less time than writing every chunk on its own.

        None for any other block, and for one holding a value to clip or refuse (NaN never
        compares equal, Inf fails the range check): the per-chunk path handles those.
        """
        n, h, d = block.shape
        if n < 2 or h < 2 or not np.array_equal(block[1, :-1], block[0, 1:]):  # cheap refusal first
            return None
        if not np.array_equal(block[1:, :-1], block[:-1, 1:]):
            return None
        run = np.concatenate([block[:, 0], block[-1, 1:]])  # (n + H - 1, D) actions
        scaled = _scale(run, self._lo, self._safe_span, self._bins_or_zero)  # the per-chunk path's tokens
        hi = scaled.max()
        if not (scaled.min() >= 0.0 and hi <= self.bins):
            return None
        tokens = _to_tokens(scaled)
        recs = np.take(self._narrow[0], tokens)  # every value space-ended
        text = recs.tobytes().replace(b"\0", b"").decode("ascii")
        # Where each step's text ends; chunk i runs from step i's start to step i + H - 1's end
        # (less its last space).
        ends = np.cumsum(np.take(_record_lengths(self.bins), tokens.ravel()))[d - 1 :: d]
        bounds = [0, *ends.tolist()]
        texts = [text[a : b - 1] for a, b in zip(bounds[:n], bounds[h:], strict=True)]
        if self._wide is not None and np.rint(hi) > 999:  # chunks holding a value too long for 4 bytes
            wide_steps = np.flatnonzero((tokens > 999).any(axis=1))
            affected = np.unique((wide_steps[:, None] - np.arange(h)).ravel())
            affected = affected[(affected >= 0) & (affected < n)]
            window = affected[:, None] * d + np.arange(h * d)
            for i, t in zip(affected.tolist(), _write(self._wide, tokens.ravel()[window]), strict=True):
                texts[i] = t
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
                actions = self._dequantize_flat(values).reshape(-1, self.horizon, self.dims)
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
                self._dequantize_flat(values, out=dest.reshape(len(block), self._k))
            start += len(block)
        return actions, statuses

    def _parse_blocks(self, texts: Sequence[str]) -> Iterator[tuple[list[str], np.ndarray | None]]:
        """Blocks of strings, each with its (n, H*D) tokens when the fast parse took it, else None."""
        for start in range(0, len(texts), _BLOCK):
            block = list(texts[start : start + _BLOCK])
            try:
                joined = "\n".join(block)
            except TypeError:  # not a string: decoded like empty model output
                block = [t if isinstance(t, str) else "" for t in block]
                joined = "\n".join(block)
            yield block, self._parse_uniform(joined, len(block))

    def _parse_uniform(self, joined: str, n: int) -> np.ndarray | None:
        """Parse a block with whole-buffer numpy operations when every string is clean, else None.

        Clean means: only digits separated by single spaces, exactly H*D values each, each in 0..B
        and at most W characters long. ``joined`` is the n strings joined by newlines; each value is read
        as the W-byte word that ends at its separator, masked to its length, and converted by
        :func:`_digits_value`. Anything unusual takes the per-sample path, so this path only has
        to be right, not forgiving.
        """
        k = self._k
        try:
            raw = joined.encode("ascii")
        except UnicodeEncodeError:
            return None
        width = self._keep.dtype.itemsize
        buf = np.zeros(len(raw) + width, dtype=np.uint8)
        body = buf[width:]
        body[:] = np.frombuffer(raw, dtype=np.uint8)
        # n - 1 newlines, n * (k - 1) spaces, and no byte that is neither those nor a digit ...
        if np.count_nonzero(body == 10) != n - 1 or np.count_nonzero(body == 32) != n * (k - 1):
            return None
        if (body > ord("9")).any():
            return None
        seps = np.flatnonzero(body < ord("0"))
        if len(seps) != n * k - 1:
            return None
        # ... with every k-th separator a newline: k values per string.
        if not (body[seps[k - 1 :: k]] == 10).all():
            return None
        ends = np.empty(n * k, dtype=np.intp)
        ends[:-1], ends[-1] = seps, len(raw)
        lens = np.empty_like(ends)
        lens[0] = ends[0]
        np.subtract(ends[1:], ends[:-1], out=lens[1:])
        lens[1:] -= 1
        if lens.min() < 1 or lens.max() > width:
            return None
        # words[i] is the (unaligned) word buf[i : i + width], that is body[i - width : i].
        words = np.ndarray((len(raw) + 1,), dtype=self._keep.dtype, buffer=buf, strides=(1,))
        keys = np.take(words, ends)
        keys &= np.take(self._keep, lens)
        values = _digits_value(keys)
        if values.max() > self.bins:
            return None
        return values.reshape(n, k)

    def _token_value(self, token: str) -> int:
        """int(token), saturated just outside 0..B so that huge numbers clip instead of overflowing."""
        digits = token.lstrip("-").lstrip("0")
        if len(digits) > 18:
            return -1 if token.startswith("-") else self.bins + 1
        return int(token)

    def _decode_one(self, text: str) -> DecodeResult:
        h, d = self.horizon, self.dims
        tokens = [t for t in _SEPARATORS.split(text) if t]
        if not tokens or not all(_INT_TOKEN.fullmatch(t) for t in tokens):
            return DecodeResult(self._midrange.copy(), DecodeStatus.INVALID, (DecodeStatus.INVALID,), 0, text)
        vals = np.array([self._token_value(t) for t in tokens], dtype=np.int64)
        issues: list[DecodeStatus] = []
        n_steps = len(vals) // d
        if n_steps == 0:
            return DecodeResult(
                self._midrange.copy(), DecodeStatus.INVALID, (DecodeStatus.INVALID,), len(vals), text
            )
        if len(vals) % d or n_steps > h:
            issues.append(DecodeStatus.TRUNCATED)
        steps = vals[: min(n_steps, h) * d].reshape(-1, d)
        if n_steps < h:
            issues.append(DecodeStatus.PADDED)
            steps = np.concatenate([steps, np.repeat(steps[-1:], h - n_steps, axis=0)])
        if ((steps < 0) | (steps > self.bins)).any():
            issues.append(DecodeStatus.CLIPPED)
            steps = np.clip(steps, 0, self.bins)
        status = max(issues, key=lambda s: s.severity, default=DecodeStatus.OK)
        return DecodeResult(self.dequantize(steps), status, tuple(issues), len(vals), text)
