"""Frozen cameras: consecutive camera messages showing the same picture.

Each image is reduced to a 16x16 grey thumbnail (a cheap perceptual hash, taken from an image
decoded at a reduced size); two messages are the same picture when their thumbnails differ by
at most ``tolerance`` grey levels on average (0: identical thumbnails).
"""

from __future__ import annotations

import numpy as np

THUMB = 16


def thumbnail(image: np.ndarray) -> np.ndarray:
    """(16, 16) uint8 grey thumbnail of an HWC (or HW) uint8 image: block means (PIL's box filter)."""
    from PIL import Image

    a = np.ascontiguousarray(image, dtype=np.uint8)
    img = Image.fromarray(a[..., :3] if a.ndim == 3 and a.shape[2] > 3 else a)
    return np.asarray(img.convert("L").resize((THUMB, THUMB), Image.BOX))


def frozen_mask(thumbs: np.ndarray, new_message: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
    """(T,) True for frames showing a camera message that repeats the picture of the message
    before it. ``thumbs`` (T, 16, 16), one per frame; ``new_message`` (T,) False where a frame
    shows the same message as the frame before (held, a camera slower than the frame rate: not
    frozen in itself, but frozen if the message it holds is)."""
    t = np.asarray(thumbs, dtype=np.int16).reshape(len(thumbs), -1)
    n = len(t)
    out = np.zeros(n, dtype=bool)
    if n < 2:
        return out
    diff = np.abs(t[1:] - t[:-1]).mean(axis=1) <= tolerance
    new = np.asarray(new_message, dtype=bool)
    same_picture = np.concatenate([[False], diff])
    frozen_new = same_picture & new
    # a held frame inherits its message's state: the state at the last new message
    last_new = np.maximum.accumulate(np.where(new, np.arange(n), 0))
    out = frozen_new[last_new]
    out[0] = False
    return out


def frames_since_change(frozen: np.ndarray, new_message: np.ndarray) -> np.ndarray:
    """(T,) frames since the camera last showed a new picture: what the freshness plot shows."""
    n = len(frozen)
    fresh = np.asarray(new_message, dtype=bool) & ~np.asarray(frozen, dtype=bool)
    if n:
        fresh[0] = True
    last = np.maximum.accumulate(np.where(fresh, np.arange(n), 0))
    return np.arange(n) - last
