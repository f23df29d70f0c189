"""Camera messages to uint8 HWC RGB arrays.

Compressed images are decoded by their bytes (JPEG/PNG/WebP), with the format string as a
hint; a JPEG is decoded at a reduced size through DCT scaling when the caller only needs a
smaller image, which is most of the conversion cost saved. Raw images honour row padding
(``step``) and byte order; Bayer mosaics are demosaiced and YUV converted as cv_bridge does.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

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


def decode_raw(
    data: bytes | bytearray | memoryview | np.ndarray,
    width: int,
    height: int,
    encoding: str,
    step: int = 0,
    is_bigendian: bool = False,
    min_size: Size | None = None,
) -> np.ndarray:
    """A raw image buffer to RGB, honouring row padding (``step``) and, for 16-bit data, byte
    order. The encodings are ROS's (``sensor_msgs/image_encodings``), which Foxglove's RawImage
    shares; 16-bit values keep their high byte. With ``min_size``, a Bayer mosaic may come back
    at half its size (one pixel per 2x2 tile, no interpolation), never smaller than ``min_size``
    in either dimension, as a JPEG is decoded at a reduced size."""
    enc = encoding.strip().lower()
    layout = _LAYOUTS.get(enc)
    if layout is None:
        raise ImageDecodeError(
            f"unsupported raw image encoding {encoding!r}; supported: " + ", ".join(sorted(_LAYOUTS))
        )
    if width <= 0 or height <= 0:
        raise ImageDecodeError(f"raw image has size {width}x{height}")
    _check_size(width, height, f"raw {encoding} image")
    if layout.kind == "bayer" and min(width, height) < 2:
        raise ImageDecodeError(f"raw {encoding} image has size {width}x{height}: a mosaic needs 2x2 or more")
    if layout.even and (width % 2 or (layout.kind == "nv" and height % 2)):
        sides = "width" if layout.kind != "nv" else "width and height"
        raise ImageDecodeError(f"raw {encoding} image has size {width}x{height}: its {sides} must be even")
    row = width * layout.bytes_per_pixel
    step = step or row
    if step < row:
        raise ImageDecodeError(f"raw image step {step} is smaller than a {encoding} row of {row} bytes")
    n_rows = height + height // 2 if layout.kind == "nv" else height  # NV12/NV21: the chroma rows after
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.view(np.uint8).ravel()
    )
    if buf.size < step * (n_rows - 1) + row:
        raise ImageDecodeError(f"truncated raw image: {buf.size} bytes for {n_rows} rows of step {step}")
    rows = np.lib.stride_tricks.as_strided(buf, shape=(n_rows, row), strides=(step, 1))
    if layout.itemsize == 2:  # to 8 bits: the high byte of each value, in the buffer's byte order
        rows = rows.copy().view(">u2" if is_bigendian else "<u2") >> 8
        rows = rows.astype(np.uint8)
    if layout.kind == "bayer" and min_size is not None and _halves(width, height, min_size):
        return _bayer_tiles(rows, width, height, layout.order)
    return np.ascontiguousarray(_CONVERT[layout.kind](rows, width, height, layout.order))


def _halves(width: int, height: int, min_size: Size) -> bool:
    return width // 2 >= min_size[0] and height // 2 >= min_size[1]


def _bayer_tiles(rows: np.ndarray, width: int, height: int, order: str) -> np.ndarray:
    """One pixel per whole 2x2 tile: its red, the mean of its two greens, its blue."""
    h, w = height // 2, width // 2
    tile = {k: rows[k // 2 : 2 * h : 2, k % 2 : 2 * w : 2] for k in range(4)}
    g = [tile[k].astype(np.uint16) for k in range(4) if order[k] == "g"]
    out = np.empty((h, w, 3), np.uint8)
    out[..., 0] = tile[order.index("r")]
    out[..., 1] = (g[0] + g[1] + 1) >> 1
    out[..., 2] = tile[order.index("b")]
    return out


@dataclass(frozen=True)
class _Layout:
    kind: str  # channels | bayer | yuv422 | nv
    order: str  # in memory: the channels (rgb, bgra, m: mono), the 2x2 tile, or the YUV bytes
    itemsize: int = 1
    even: bool = False  # the sides the chroma subsampling needs even

    @property
    def bytes_per_pixel(self) -> int:
        per = {"channels": len(self.order), "bayer": 1, "yuv422": 2, "nv": 1}[self.kind]
        return per * self.itemsize


def _channels(rows: np.ndarray, width: int, height: int, order: str) -> np.ndarray:
    px = rows.reshape(height, width, len(order))
    if order == "m":
        return np.repeat(px, 3, axis=2)
    return px[..., [order.index(c) for c in "rgb"]]


def _bayer(rows: np.ndarray, width: int, height: int, order: str) -> np.ndarray:
    """Bilinear demosaicing: each colour at each pixel is the weighted mean of its nearest
    samples in the 3x3 neighbourhood (a sample's own colour is kept as recorded). The mosaic is
    mirrored at its border, which keeps its tile pattern: a border pixel's missing neighbours
    are their mirror images inside it. In 16-bit integers, 7x faster than in floats."""
    raw = np.pad(rows, 1, mode="reflect").astype(np.uint16)  # 16 x 255 fits
    out = np.empty((height, width, 3), np.uint8)
    for i, c in enumerate("rgb"):
        at = np.zeros(raw.shape, bool)
        for k in (k for k in range(4) if order[k] == c):  # the tile: top-left, top-right, bottom-...
            at[(k // 2 + 1) % 2 :: 2, (k % 2 + 1) % 2 :: 2] = True  # padded row i is row i - 1
        m = np.where(at, raw, np.uint16(0))
        if c == "g":  # its 4 neighbours, or itself
            s = 4 * m[1:-1, 1:-1] + m[:-2, 1:-1] + m[2:, 1:-1] + m[1:-1, :-2] + m[1:-1, 2:]
        else:  # its 2 or 4 neighbours, or itself: [1 2 1] across, then down
            across = m[:, :-2] + 2 * m[:, 1:-1] + m[:, 2:]
            s = across[:-2] + 2 * across[1:-1] + across[2:]
        out[..., i] = (s + 2) >> 2
    return out


def _yuv422(rows: np.ndarray, width: int, height: int, order: str) -> np.ndarray:
    """Two pixels in four bytes, sharing their chroma: ``uyvy`` (ROS ``yuv422``) or ``yuyv``."""
    q = rows.reshape(height, width // 2, 4)
    y = q[..., [order.index("y"), order.rindex("y")]].reshape(height, width)
    u = np.repeat(q[..., order.index("u")], 2, axis=1)
    v = np.repeat(q[..., order.index("v")], 2, axis=1)
    return _bt601(y, u, v)


def _nv(rows: np.ndarray, width: int, height: int, order: str) -> np.ndarray:
    """A luma plane, then a plane of interleaved chroma at half the size each way (NV12: U first,
    NV21: V first)."""
    y = rows[:height]
    uv = rows[height:].reshape(height // 2, width // 2, 2)
    up = lambda c: np.repeat(np.repeat(uv[..., order.index(c)], 2, axis=0), 2, axis=1)  # noqa: E731
    return _bt601(y, up("u"), up("v"))


def _bt601(y: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Studio-range BT.601 YCbCr to RGB, as cv_bridge (OpenCV) converts a ROS YUV image."""
    c = 1.164 * (y.astype(np.float32) - 16)
    d, e = u.astype(np.float32) - 128, v.astype(np.float32) - 128
    rgb = np.stack([c + 1.596 * e, c - 0.391 * d - 0.813 * e, c + 2.018 * d], axis=-1)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


_CONVERT = {"channels": _channels, "bayer": _bayer, "yuv422": _yuv422, "nv": _nv}
_LAYOUTS: dict[str, _Layout] = {
    **{e: _Layout("channels", e[:-1]) for e in ("rgb8", "bgr8", "rgba8", "bgra8")},
    **{e: _Layout("channels", e[:-2], 2) for e in ("rgb16", "bgr16", "rgba16", "bgra16")},
    "mono8": _Layout("channels", "m"),
    "mono16": _Layout("channels", "m", 2),
    "8uc1": _Layout("channels", "m"),
    "8uc3": _Layout("channels", "bgr"),  # OpenCV's 8UC3 is BGR
    "8uc4": _Layout("channels", "bgra"),
    "16uc1": _Layout("channels", "m", 2),
    **{f"bayer_{t}8": _Layout("bayer", t) for t in ("rggb", "bggr", "gbrg", "grbg")},
    **{f"bayer_{t}16": _Layout("bayer", t, 2) for t in ("rggb", "bggr", "gbrg", "grbg")},
    "yuv422": _Layout("yuv422", "uyvy", even=True),  # ROS's yuv422 is UYVY
    "uyvy": _Layout("yuv422", "uyvy", even=True),
    "yuv422_yuy2": _Layout("yuv422", "yuyv", even=True),
    "yuyv": _Layout("yuv422", "yuyv", even=True),
    "nv12": _Layout("nv", "uv", even=True),
    "nv21": _Layout("nv", "vu", even=True),
}
