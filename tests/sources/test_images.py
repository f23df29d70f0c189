import io

import numpy as np
import pytest
from PIL import Image

from vla0_data.sources.images import ImageDecodeError, decode_compressed, decode_raw


@pytest.fixture
def rgb():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(6, 5, 3), dtype=np.uint8)


@pytest.mark.parametrize("pad", [0, 3])
def test_raw_encodings_with_row_padding(rgb, pad):
    h, w, _ = rgb.shape

    def padded(arr):  # rows of `w * channels * itemsize` bytes followed by `pad` junk bytes
        rows = arr.reshape(h, -1)
        return np.concatenate([rows, np.full((h, pad), 7, np.uint8)], axis=1).tobytes(), rows.shape[1] + pad

    for enc, arr, expect in [
        ("rgb8", rgb, rgb),
        ("bgr8", rgb[..., ::-1], rgb),
        ("rgba8", np.concatenate([rgb, np.zeros((h, w, 1), np.uint8)], 2), rgb),
        ("bgra8", np.concatenate([rgb[..., ::-1], np.zeros((h, w, 1), np.uint8)], 2), rgb),
        ("mono8", rgb[..., :1], np.repeat(rgb[..., :1], 3, 2)),
    ]:
        data, step = padded(np.ascontiguousarray(arr))
        assert np.array_equal(decode_raw(data, w, h, enc, step), expect), enc


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_byte_order(bigendian):
    v = np.array([[0, 256, 65535], [4660, 1, 32768]], dtype=np.uint16)
    data = v.astype(">u2" if bigendian else "<u2").tobytes()
    out = decode_raw(data + b"\0\0", 3, 2, "mono16", step=6, is_bigendian=bigendian)
    assert np.array_equal(out[..., 0], (v >> 8).astype(np.uint8))


def test_raw_errors_are_named():
    with pytest.raises(ImageDecodeError, match="unsupported raw image encoding 'yuv422'"):
        decode_raw(b"\0" * 100, 5, 5, "yuv422")
    with pytest.raises(ImageDecodeError, match="truncated raw image"):
        decode_raw(b"\0" * 10, 5, 5, "rgb8")
    with pytest.raises(ImageDecodeError, match="step 4 is smaller"):
        decode_raw(b"\0" * 100, 5, 5, "rgb8", step=4)


def _encode(img, fmt):
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format=fmt)
    return buf.getvalue()


def test_compressed_png_exact_and_jpeg_reduced_size():
    img = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    assert np.array_equal(decode_compressed(_encode(img, "PNG"), "png"), img)
    jpg = _encode(img, "JPEG")
    assert decode_compressed(jpg, "jpeg").shape == (480, 640, 3)
    small = decode_compressed(jpg, "rgb8; jpeg compressed bgr8", min_size=(224, 224))
    assert small.shape == (240, 320, 3)  # DCT scaling by 1/2: the smallest scale still >= 224
    assert decode_compressed(jpg, "jpeg", min_size=(100, 60)).shape == (120, 160, 3)


def test_corrupt_and_empty_compressed_images():
    jpg = _encode(np.zeros((32, 32, 3), np.uint8), "JPEG")
    with pytest.raises(ImageDecodeError, match="corrupt"):
        decode_compressed(jpg[:40], "jpeg")
    with pytest.raises(ImageDecodeError, match="corrupt"):
        decode_compressed(b"not an image at all", "jpeg")
    with pytest.raises(ImageDecodeError, match="empty"):
        decode_compressed(b"", "jpeg")
