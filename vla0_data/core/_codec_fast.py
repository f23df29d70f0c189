"""The codec's fast paths: whole-batch numpy in place of per-value Python.

Private. Every function here must give exactly what the reference in :mod:`vla0_data.core.codec`
gives (``encode_reference`` / ``decode_reference``): the same strings byte for byte, the same
actions bit for bit, the same errors. ``tests/core/test_codec_properties.py`` checks that with
hypothesis over random stats, H, B, chunks and strings; a change here that breaks it is a bug
here, never in the reference.
"""

from __future__ import annotations

import functools

import numpy as np

from vla0_data.core.stats import flat_dims
from vla0_data.errors import CodecError

# Chunks per vectorised step: small enough that a block's temporaries stay in cache.
BLOCK = 512
# For 0 <= x < 2**51, x + 1.5 * 2**52 is exactly 1.5 * 2**52 + round(x) (ties to even).
_ROUNDER = 1.5 * 2.0**52
_ROUNDER_BITS = np.float64(_ROUNDER).view(np.int64)


@functools.lru_cache(maxsize=8)
def records(top: int, width: int) -> np.ndarray:
    """Each integer 0..top as one NUL-padded record of ``width`` (4 or 8) bytes ending in its
    separator, as (2, top + 1) unsigned words: [space-ended, newline-ended]. Read-only, cached.

    Writing a batch is then one gather, one NUL deletion and one split, with no per-value Python
    work. Values of up to three digits fit 4-byte records, which carry few NULs to delete; a
    value too long for the record width gets just its separator, and its row is written again wide.
    """
    if width == 4:  # the first 4 bytes of the 8-byte records, where the whole record fits
        wide = records(top, 8).view(np.uint8).reshape(2, top + 1, 8)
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


def scale(
    x: np.ndarray, lo: np.ndarray, span: np.ndarray, bins: np.ndarray, buf: np.ndarray | None = None
) -> np.ndarray:
    """(x - min) / (max - min) * B as the official code computes it, in this order (so that ties
    round the same), into ``buf[:len(x)]`` or a new array. The one place that computes it, so that
    every encoding path gives the same tokens bit for bit."""
    out = np.subtract(x, lo) if buf is None else np.subtract(x, lo, out=buf[: len(x)])
    np.divide(out, span, out=out)
    np.multiply(out, bins, out=out)
    return out


def to_tokens(scaled: np.ndarray) -> np.ndarray:
    """Values in 0..B -> int64 tokens rounded half to even (as np.rint), in place, in two passes:
    adding 1.5 * 2**52 leaves round(x) in the low mantissa bits, and subtracting the constant's
    bit pattern leaves it alone. int64 is what np.take wants as indices."""
    np.add(scaled, _ROUNDER, out=scaled)
    tokens = scaled.view(np.int64)
    tokens -= _ROUNDER_BITS
    return tokens


def write(records: np.ndarray, v: np.ndarray) -> list[str]:
    """(n, K) tokens -> n strings, by the records of :func:`records`."""
    recs = np.take(records[0], v)
    recs[:, -1] = np.take(records[1], v[:, -1])
    return recs.tobytes().replace(b"\0", b"").decode("ascii").split("\n")[:-1]


@functools.lru_cache(maxsize=8)
def record_lengths(top: int) -> np.ndarray:
    """The length of each 4-byte record of :func:`records` once its NULs are deleted."""
    lengths = (records(top, 4)[0].view(np.uint8).reshape(top + 1, 4) != 0).sum(axis=1)
    lengths.flags.writeable = False
    return lengths


def keep_masks(dtype: np.dtype) -> np.ndarray:
    """For a token of L characters ending a little-endian word: the mask of its digits' low nibbles."""
    width = np.dtype(dtype).itemsize
    nibbles = int("0F" * width, 16)
    return np.array([nibbles & ~((1 << 8 * (width - n)) - 1) for n in range(width + 1)], dtype=dtype)


def digits_value(x: np.ndarray) -> np.ndarray:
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


class FastCodec:
    """Per-codec tables and scratch for the fast paths: the per-dimension constants tiled over a
    flattened chunk, so that every numpy loop runs over H*D contiguous values instead of D."""

    def __init__(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        horizon: int,
        bins: int,
        names: tuple[str, ...],
        out_of_range: str = "clip",
    ) -> None:
        self.horizon, self.dims, self.bins, self.names = horizon, len(lo), bins, names
        self.out_of_range = out_of_range
        span = hi - lo
        self._lo, self._hi, self._span = lo, hi, span
        # A flat dimension (stats.flat_dims) normalises to 0 and decodes to its value.
        live = ~flat_dims(lo, hi)
        self._safe_span = np.where(live, span, 1.0)
        self._bins_or_zero = np.where(live, float(bins), 0.0)
        self._step = span / bins
        k = horizon * self.dims
        self._lo_k = np.tile(lo, horizon)
        self._span_k = np.tile(self._safe_span, horizon)
        self._bins_k = np.tile(self._bins_or_zero, horizon)
        self._step_k = np.tile(self._step, horizon)
        self._narrow = records(bins, 4)
        self._wide = records(bins, 8) if bins > 999 else None
        self._k = k
        self._keep = keep_masks(np.dtype("<u4" if len(str(bins)) <= 4 else "<u8"))  # words are little-endian

    def quantize_block(
        self, block: np.ndarray, start: int, scaled_buf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(tokens, clip counts, largest token) of chunks ``start``... of the batch; the tokens
        are a view of ``scaled_buf``."""
        # NaN/Inf show up in the min or max, so no extra pass finds them.
        flat = block.reshape(len(block), self._k)
        scaled = scale(flat, self._lo_k, self._span_k, self._bins_k, scaled_buf)
        lo, hi = scaled.min(), scaled.max()
        if not (np.isfinite(lo) and np.isfinite(hi)):
            n, h, d = (int(i) for i in np.argwhere(~np.isfinite(block))[0])
            raise CodecError(
                f"non-finite action {block[n, h, d]!r} in chunk {start + n}, step {h}, "
                f"dimension {d} ({self.names[d]!r})"
            )
        clipped = np.zeros(self.dims, dtype=np.int64)
        if lo < 0.0 or hi > self.bins:
            out = (scaled < 0.0) | (scaled > self.bins)
            if self.out_of_range == "error":
                n, j = (int(i) for i in np.argwhere(out)[0])
                h, d = divmod(j, self.dims)
                raise CodecError(
                    f"action {block[n, h, d]!r} in chunk {start + n}, step {h}, dimension {d} "
                    f"({self.names[d]!r}) lies outside the stats range "
                    f"[{self._lo[d]!r}, {self._hi[d]!r}]"
                )
            clipped = out.reshape(-1, self.dims).sum(axis=0, dtype=np.int64)
            np.clip(scaled, 0.0, self.bins, out=scaled)
        return to_tokens(scaled), clipped, int(np.rint(min(hi, self.bins)))

    def dequantize_flat(self, values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n, H*D) tokens -> (n, H*D) physical units, by loops over whole chunks."""
        if out is None:
            out = np.empty(values.shape, dtype=np.float64)
        out[...] = values
        out *= self._step_k
        out += self._lo_k
        return out

    def text_block(self, v: np.ndarray, top: int | None = None) -> list[str]:
        """(n, H*D) tokens -> strings; the rare rows with a 4+ digit value are rewritten wide.
        ``top``, the block's largest token where the caller knows it, saves a pass."""
        texts = write(self._narrow, v)
        if self._wide is not None and (v.max() if top is None else top) > 999:
            wide = np.unique(np.flatnonzero(v > 999) // v.shape[1])
            for i, text in zip(wide.tolist(), write(self._wide, v[wide]), strict=True):
                texts[i] = text
        return texts

    def run_texts(self, block: np.ndarray) -> list[str] | None:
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
        scaled = scale(run, self._lo, self._safe_span, self._bins_or_zero)  # the per-chunk path's tokens
        hi = scaled.max()
        if not (scaled.min() >= 0.0 and hi <= self.bins):
            return None
        tokens = to_tokens(scaled)
        recs = np.take(self._narrow[0], tokens)  # every value space-ended
        text = recs.tobytes().replace(b"\0", b"").decode("ascii")
        # Where each step's text ends; chunk i runs from step i's start to step i + H - 1's end
        # (less its last space).
        ends = np.cumsum(np.take(record_lengths(self.bins), tokens.ravel()))[d - 1 :: d]
        bounds = [0, *ends.tolist()]
        texts = [text[a : b - 1] for a, b in zip(bounds[:n], bounds[h:], strict=True)]
        if self._wide is not None and np.rint(hi) > 999:  # chunks holding a value too long for 4 bytes
            wide_steps = np.flatnonzero((tokens > 999).any(axis=1))
            affected = np.unique((wide_steps[:, None] - np.arange(h)).ravel())
            affected = affected[(affected >= 0) & (affected < n)]
            window = affected[:, None] * d + np.arange(h * d)
            for i, t in zip(affected.tolist(), write(self._wide, tokens.ravel()[window]), strict=True):
                texts[i] = t
        return texts

    def parse_uniform(self, joined: str, n: int) -> np.ndarray | None:
        """Parse a block with whole-buffer numpy operations when every string is clean, else None.

        Clean means: only digits separated by single spaces, exactly H*D values each, each in 0..B
        and at most W characters long. ``joined`` is the n strings joined by newlines; each value is read
        as the W-byte word that ends at its separator, masked to its length, and converted by
        :func:`digits_value`. Anything unusual takes the per-sample path, so this path only has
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
        values = digits_value(keys)
        if values.max() > self.bins:
            return None
        return values.reshape(n, k)
