"""Camera images to the one model input image: each resized, tiled side by side, encoded."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np
from PIL import Image


def compose(images: Mapping[str, np.ndarray], cameras: Sequence[str], size: tuple[int, int]) -> Image.Image:
    """Resize every camera to ``size`` (w, h) and tile them left to right in ``cameras`` order."""
    w, h = size
    tiles = []
    for c in cameras:
        img = Image.fromarray(images[c])
        if img.size != (w, h):
            img = img.resize((w, h), Image.BILINEAR)
        tiles.append(img)
    if len(tiles) == 1:
        return tiles[0]
    out = Image.new("RGB", (w * len(tiles), h))
    for i, t in enumerate(tiles):
        out.paste(t, (i * w, 0))
    return out


def encode(img: Image.Image, fmt: str = "jpeg", quality: int = 95) -> bytes:
    buf = io.BytesIO()
    if fmt == "jpeg":
        img.save(buf, format="JPEG", quality=quality)
    else:
        img.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()
