"""The VLA-0 action text: normalise, quantise to 0..B, write as space-separated integers.

Encoding follows the official code exactly (``round((a - min) / (max - min) * B)``, chunk
flattened timestep-major, joined by single spaces). Decoding follows the official repair rules
(cut a count that is not a multiple of D, repeat the last step when short, cut when long) but per
sample, and never raises: model output is untrusted text, so every string yields a result whose
``status`` says how much repair it needed.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np

from vla0_data.core.stats import ActionStats
from vla0_data.errors import CodecError

DEFAULT_BINS = 1000
_INT_TOKEN = re.compile(r"[+-]?\d+")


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
        # Each integer 0..B as an 8-byte, NUL-padded record ending in a separator (one uint64): a
        # batch is written by one gather and one bytes.translate, with no per-value Python work.
        table = np.zeros((2, bins + 1, 8), dtype=np.uint8)
        for v in range(bins + 1):
            for i, sep in enumerate((" ", "\n")):
                rec = f"{v}{sep}".encode()
                table[i, v, : len(rec)] = np.frombuffer(rec, np.uint8)
        self._table = table.view(np.uint64)[..., 0]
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
        x = np.asarray(chunks, dtype=np.float64)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or x.shape[1:] != (self.horizon, self.dims):
            raise CodecError(
                f"expected action chunks of shape (N, {self.horizon}, {self.dims}), got {np.shape(chunks)}"
            )
        # Scaled to 0..B in place; NaN/Inf show up in the min or max, so no extra pass finds them.
        scaled = np.subtract(x, self._lo)
        np.divide(scaled, self._safe_span, out=scaled)
        np.multiply(scaled, self._bins_or_zero, out=scaled)
        lo, hi = (scaled.min(), scaled.max()) if scaled.size else (0.0, 0.0)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            n, h, d = (int(i) for i in np.argwhere(~np.isfinite(x))[0])
            raise CodecError(
                f"non-finite action {x[n, h, d]!r} in chunk {n}, step {h}, "
                f"dimension {d} ({self.stats.names[d]!r})"
            )
        clipped = np.zeros(self.dims, dtype=np.int64)
        if lo < 0.0 or hi > self.bins:
            out = (scaled < 0.0) | (scaled > self.bins)
            if self.out_of_range == "error":
                n, h, d = (int(i) for i in np.argwhere(out)[0])
                raise CodecError(
                    f"action {x[n, h, d]!r} in chunk {n}, step {h}, dimension {d} ({self.stats.names[d]!r}) "
                    f"lies outside the stats range [{self._lo[d]!r}, {self.stats.max[d]!r}]"
                )
            clipped = out.sum(axis=(0, 1)).astype(np.int64)
            np.clip(scaled, 0.0, self.bins, out=scaled)
        q = np.rint(scaled, out=scaled).astype(np.int32)
        return Quantized(values=q, clipped=clipped)

    def dequantize(self, values: np.ndarray) -> np.ndarray:
        """Integer tokens (any shape ending in D) -> physical units."""
        out = np.multiply(values, self._step, dtype=np.float64)
        out += self._lo
        return out

    def text_from_values(self, values: np.ndarray) -> list[str]:
        """(N, H, D) integer tokens -> one action string per chunk."""
        v = np.asarray(values).reshape(len(values), -1)
        if v.size == 0:
            return [""] * len(v)
        recs = self._table[0][v]
        recs[:, -1] = self._table[1][v[:, -1]]
        return recs.tobytes().translate(None, b"\0").decode("ascii").split("\n")[:-1]

    def encode(self, chunk: np.ndarray) -> str:
        chunk = np.asarray(chunk)
        if chunk.ndim != 2:
            raise CodecError(f"encode takes one ({self.horizon}, {self.dims}) chunk, got shape {chunk.shape}")
        return self.encode_batch(chunk[None])[0]

    def encode_batch(self, chunks: np.ndarray) -> list[str]:
        return self.text_from_values(self.quantize(chunks).values)

    # -- decode ---------------------------------------------------------------------------------

    def decode(self, text: str) -> DecodeResult:
        return self.decode_batch([text])[0]

    def decode_batch(self, texts: Sequence[str]) -> list[DecodeResult]:
        """One result per string; one bad string never changes another's result."""
        texts = [t if isinstance(t, str) else "" for t in texts]
        fast = self._parse_uniform(texts)
        if fast is None:
            return [self._decode_one(t) for t in texts]
        actions = self.dequantize(fast)
        n = self.horizon * self.dims
        return [DecodeResult(actions[i], DecodeStatus.OK, (), n, t) for i, t in enumerate(texts)]

    def decode_array(self, texts: Sequence[str]) -> tuple[np.ndarray, list[DecodeStatus]]:
        """(N, H, D) actions and one status per string, without per-sample result objects."""
        texts = [t if isinstance(t, str) else "" for t in texts]
        fast = self._parse_uniform(texts)
        if fast is not None:
            return self.dequantize(fast), [DecodeStatus.OK] * len(texts)
        results = [self._decode_one(t) for t in texts]
        actions = (
            np.stack([r.actions for r in results]) if results else np.zeros((0, self.horizon, self.dims))
        )
        return actions, [r.status for r in results]

    def _parse_uniform(self, texts: Sequence[str]) -> np.ndarray | None:
        """Parse a batch in one C call when every string is clean and complete, else None.

        Clean means: only digits separated by single spaces, exactly H*D values each, each in
        0..B. The checks are whole-buffer byte operations; anything unusual takes the per-sample
        path, so this path only has to be right, not forgiving.
        """
        k, n = self.horizon * self.dims, len(texts)
        if n == 0:
            return np.zeros((0, self.horizon, self.dims), np.int64)
        if not all(t.count(" ") == k - 1 for t in texts):
            return None
        try:
            raw = " ".join(texts).encode("ascii")
        except UnicodeEncodeError:
            return None
        # With k - 1 spaces in each string, k values each means: no empty token anywhere.
        if raw.translate(None, b"0123456789 ") or b"  " in raw or raw[:1] == b" " or raw[-1:] == b" ":
            return None
        # Overlong tokens saturate at the int64 maximum and so fail the range check below.
        values = np.fromstring(raw, dtype=np.int64, sep=" ")  # text mode (sep) is not deprecated
        if values.size != k * n or values.max() > self.bins:
            return None
        return values.reshape(n, self.horizon, self.dims)

    def _token_value(self, token: str) -> int:
        """int(token), saturated just outside 0..B so that huge numbers clip instead of overflowing."""
        digits = token.lstrip("+-").lstrip("0")
        if len(digits) > 18:
            return -1 if token.startswith("-") else self.bins + 1
        return int(token)

    def _decode_one(self, text: str) -> DecodeResult:
        h, d = self.horizon, self.dims
        tokens = text.split()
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
