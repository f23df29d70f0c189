"""Camera messages to uint8 HWC RGB arrays.

Compressed images are decoded by their bytes (JPEG/PNG/WebP), with the format string as a
hint; a JPEG is decoded at a reduced size through DCT scaling when the caller only needs a
smaller image, which is most of the conversion cost saved. Raw images honour row padding
(``step``) and byte order.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, UnidentifiedImageError

from vla0_data.errors import Vla0Error

Size = tuple[int, int]  # (width, height)
# The largest image decoded: a header claiming more (a decompression bomb, or a flipped size field)
# makes that one frame a decode error, counted as dropped, before any pixel memory is allocated.
MAX_IMAGE_SIDE = 16_384
MAX_IMAGE_PIXELS = 8192 * 8192


class ImageDecodeError(Vla0Error):
    """One image could not be decoded; readers count these as dropped frames."""


def warn_undecodable(source: str, camera: str, where: str, error: ImageDecodeError) -> None:
    """Say why a camera's images are dropped: the count alone (``decode_error``) does not tell an
    unsupported encoding from a few corrupt frames. Readers call it on a camera's first
    undecodable image of a pass."""
    import warnings

    from vla0_data.errors import Vla0Warning

    warnings.warn(
        f"{source}: camera {camera!r} ({where}): {error}; the frames that show such an image are "
        "dropped (counted as decode_error)",
        Vla0Warning,
        stacklevel=2,
    )


def _to_rgb(img: Image.Image) -> np.ndarray:
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(img, dtype=np.uint32)
        return np.repeat((a >> 8).astype(np.uint8)[..., None], 3, axis=2)
    if img.mode != "RGB":
        img = img.convert("RGB")
    return np.asarray(img)


def decode_compressed(
    data: bytes | bytearray | memoryview | np.ndarray, fmt: str = "", min_size: Size | None = None
) -> np.ndarray:
    """Decode JPEG/PNG/WebP bytes; with ``min_size``, a JPEG may come back smaller than stored
    but never smaller than ``min_size`` in either dimension."""
    buf = bytes(data) if not isinstance(data, bytes) else data
    if not buf:
        raise ImageDecodeError(f"empty compressed image (format {fmt!r})")
    try:
        img = Image.open(io.BytesIO(buf))
        _check_size(*img.size, f"compressed image (format {fmt!r})")
        if min_size is not None and img.format == "JPEG":
            img.draft("RGB", min_size)
        img.load()
    except Image.DecompressionBombError as e:  # PIL's own limit, where ours would let it pass
        raise ImageDecodeError(f"compressed image (format {fmt!r}) refused: {e}") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise ImageDecodeError(f"corrupt or unsupported compressed image (format {fmt!r}): {e}") from None
    return _to_rgb(img)


def _check_size(width: int, height: int, what: str) -> None:
    if max(width, height) > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        raise ImageDecodeError(
            f"{what} claims {width}x{height} pixels, more than this reader decodes "
            f"({MAX_IMAGE_SIDE} a side, {MAX_IMAGE_PIXELS} in all): dropped"
        )


_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3, "8uc4": 4}
_CHANNELS16 = {"mono16": 1, "16uc1": 1}


def decode_raw(
    data: bytes | bytearray | memoryview | np.ndarray,
    width: int,
    height: int,
    encoding: str,
    step: int = 0,
    is_bigendian: bool = False,
) -> np.ndarray:
    """A raw image buffer to RGB, honouring row padding and, for 16-bit data, byte order."""
    enc = encoding.strip().lower()
    if enc in _CHANNELS:
        ch, itemsize = _CHANNELS[enc], 1
    elif enc in _CHANNELS16:
        ch, itemsize = _CHANNELS16[enc], 2
    else:
        raise ImageDecodeError(
            f"unsupported raw image encoding {encoding!r}; supported: "
            + ", ".join(sorted({*_CHANNELS, *_CHANNELS16}))
        )
    row = width * ch * itemsize
    step = step or row
    if width <= 0 or height <= 0:
        raise ImageDecodeError(f"raw image has size {width}x{height}")
    _check_size(width, height, f"raw {encoding} image")
    if step < row:
        raise ImageDecodeError(f"raw image step {step} is smaller than a {encoding} row of {row} bytes")
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.view(np.uint8).ravel()
    )
    if buf.size < step * (height - 1) + row:
        raise ImageDecodeError(f"truncated raw image: {buf.size} bytes for {height} rows of step {step}")
    rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1))
    if itemsize == 2:
        px = rows.copy().view(">u2" if is_bigendian else "<u2").reshape(height, width, ch)
        px8 = (px >> 8).astype(np.uint8)
    else:
        px8 = rows.reshape(height, width, ch)
    if ch == 1:
        return np.repeat(px8, 3, axis=2)
    if enc.startswith("bgr") or enc in ("8uc3", "8uc4"):  # OpenCV's 8UC3 is BGR
        px8 = px8[..., [2, 1, 0]]
    return np.ascontiguousarray(px8[..., :3])
