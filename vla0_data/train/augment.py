"""The official image augmentation, in PIL and numpy (no torchvision).

Training: per camera tile, a random crop of 0.875 of each side, resized back, and colour jitter
(brightness 0.2, contrast 0.2, saturation 0.2, hue 0.05, the hue as a rotation about the grey
axis) in random order. Evaluation and the
policy: the matching centre crop. Seeded per (seed, epoch, sample), so it does not depend on
workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageEnhance, ImageStat


@dataclass(frozen=True)
class AugmentConfig:
    enabled: bool = True
    crop_scale: float = 0.875
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.05


def _crop_box(w: int, h: int, scale: float, rng: np.random.Generator | None) -> tuple[int, int, int, int]:
    cw, ch = max(1, round(w * scale)), max(1, round(h * scale))
    if rng is None:
        x, y = (w - cw) // 2, (h - ch) // 2
    else:
        x, y = int(rng.integers(0, w - cw + 1)), int(rng.integers(0, h - ch + 1))
    return x, y, x + cw, y + ch


def _hue_shift(img: Image.Image, shift: float) -> Image.Image:
    """Rotate the hue by ``shift`` turns: a rotation of RGB about the grey axis, applied as one
    colour matrix in C (the HSV round trip costs ten times more for the same visual effect)."""
    a = 2 * math.pi * shift
    c, s, t = math.cos(a), math.sin(a) / math.sqrt(3), (1 - math.cos(a)) / 3
    m = (c + t, t - s, t + s, 0, t + s, c + t, t - s, 0, t - s, t + s, c + t, 0)
    return img.convert("RGB", m)


_RAMP = Image.frombytes("RGB", (256, 1), bytes(v for v in range(256) for _ in range(3)))


def _blend_table(base: int, factor: float) -> list[int]:
    """What ``Image.blend(solid(base), img, factor)`` does to each byte value, as a ``point``
    table: computed by PIL's own blend on a ramp of all 256 values, so applying it is
    bit-identical to the blend (on any platform) at a fraction of the cost. Brightness and
    contrast are such blends with a solid image (black; the image's mean grey)."""
    out = Image.blend(Image.new("RGB", (256, 1), (base,) * 3), _RAMP, factor).tobytes()
    return list(out[0::3]) * 3


def _point(img: Image.Image, table: list[int]) -> Image.Image:
    """``img.point(table)`` for an RGB image and a table of ints, without ``point``'s rounding
    of every entry in Python (a fifth of the call)."""
    return img._new(img.im.point(table, None))


def _brightness(img: Image.Image, factor: float) -> Image.Image:
    """``ImageEnhance.Brightness(img).enhance(factor)``."""
    return _point(img, _blend_table(0, factor))


def _contrast(img: Image.Image, factor: float) -> Image.Image:
    """``ImageEnhance.Contrast(img).enhance(factor)``: a blend with the mean grey."""
    mean = int(ImageStat.Stat(img.convert("L")).mean[0] + 0.5)
    return _point(img, _blend_table(mean, factor))


def _jitter(img: Image.Image, cfg: AugmentConfig, rng: np.random.Generator) -> Image.Image:
    ops = rng.permutation(4)
    factors = [
        rng.uniform(1 - cfg.brightness, 1 + cfg.brightness),
        rng.uniform(1 - cfg.contrast, 1 + cfg.contrast),
        rng.uniform(1 - cfg.saturation, 1 + cfg.saturation),
        rng.uniform(-cfg.hue, cfg.hue),
    ]
    for op in ops:
        if op == 0:
            img = _brightness(img, factors[0])
        elif op == 1:
            img = _contrast(img, factors[1])
        elif op == 2:
            img = ImageEnhance.Color(img).enhance(factors[2])
        elif cfg.hue:
            img = _hue_shift(img, factors[3])
    return img


def augment(
    img: Image.Image, cameras: int, cfg: AugmentConfig, rng: np.random.Generator | None
) -> Image.Image:
    """Crop (random with ``rng``, centre without) and, in training, jitter each camera tile."""
    if not cfg.enabled:
        return img
    if img.mode != "RGB":
        img = img.convert("RGB")
    w, h = img.size
    n = max(cameras, 1)
    tw = w // n
    out = Image.new("RGB", (w, h))
    for k in range(n):
        tile = img.crop((k * tw, 0, (k + 1) * tw, h))
        tile = tile.crop(_crop_box(tw, h, cfg.crop_scale, rng)).resize((tw, h), Image.BILINEAR)
        if rng is not None:
            tile = _jitter(tile, cfg, rng)
        out.paste(tile, (k * tw, 0))
    return out
