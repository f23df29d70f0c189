import io

import numpy as np
import pytest
from PIL import Image

from vla0_data.sources.images import ImageDecodeError, decode_compressed, decode_raw


@pytest.fixture
def rgb():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(6, 5, 3), dtype=np.uint8)


def _rows(arr, pad):
    """The image's rows as bytes, each followed by ``pad`` junk bytes; and the step."""
    rows = arr.reshape(arr.shape[0], -1).view(np.uint8)
    padded = np.concatenate([rows, np.full((rows.shape[0], pad), 9, np.uint8)], axis=1)
    return padded.tobytes(), rows.shape[1] + pad


@pytest.mark.parametrize("pad", [0, 3])
def test_raw_encodings_with_row_padding(rgb, pad):
    h, w, _ = rgb.shape
    for enc, arr, expect in [
        ("rgb8", rgb, rgb),
        ("bgr8", rgb[..., ::-1], rgb),
        ("rgba8", np.concatenate([rgb, np.zeros((h, w, 1), np.uint8)], 2), rgb),
        ("bgra8", np.concatenate([rgb[..., ::-1], np.zeros((h, w, 1), np.uint8)], 2), rgb),
        ("mono8", rgb[..., :1], np.repeat(rgb[..., :1], 3, 2)),
    ]:
        data, step = _rows(np.ascontiguousarray(arr), pad)
        assert np.array_equal(decode_raw(data, w, h, enc, step), expect), enc


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_byte_order(bigendian):
    v = np.array([[0, 256, 65535], [4660, 1, 32768]], dtype=np.uint16)
    data = v.astype(">u2" if bigendian else "<u2").tobytes()
    out = decode_raw(data + b"\0\0", 3, 2, "mono16", step=6, is_bigendian=bigendian)
    assert np.array_equal(out[..., 0], (v >> 8).astype(np.uint8))


def test_raw_errors_are_named():
    with pytest.raises(ImageDecodeError, match="unsupported raw image encoding '32FC1'"):
        decode_raw(b"\0" * 100, 5, 5, "32FC1")
    with pytest.raises(ImageDecodeError, match="truncated raw image"):
        decode_raw(b"\0" * 10, 5, 5, "rgb8")
    with pytest.raises(ImageDecodeError, match="step 4 is smaller"):
        decode_raw(b"\0" * 100, 5, 5, "rgb8", step=4)


TILES = ("rggb", "bggr", "gbrg", "grbg")


def _mosaic(rgb, tile):
    """Each pixel keeps its tile position's colour alone (top-left, top-right, bottom-left,
    bottom-right)."""
    out = np.empty(rgb.shape[:2], rgb.dtype)
    for k, c in enumerate(tile):
        out[k // 2 :: 2, k % 2 :: 2] = rgb[k // 2 :: 2, k % 2 :: 2, "rgb".index(c)]
    return out


@pytest.mark.parametrize("tile", TILES)
@pytest.mark.parametrize("bits", [8, 16])
def test_bayer_keeps_every_sample_and_fills_a_flat_colour_and_a_gradient(tile, bits):
    h, w = 7, 10  # an odd height: the last row's tiles are cut
    yy, xx = np.mgrid[0:h, 0:w]
    gradient = np.stack([xx * 20, yy * 30, 200 - xx * 10 - yy * 5], axis=-1).astype(np.uint8)
    for rgb in (np.full((h, w, 3), (200, 90, 30), np.uint8), gradient):
        mosaic = _mosaic(rgb, tile)
        raw = mosaic if bits == 8 else mosaic.astype(">u2") * 257
        data, step = _rows(np.ascontiguousarray(raw), 3)
        out = decode_raw(data, w, h, f"bayer_{tile}{bits}", step, is_bigendian=bits == 16)
        assert out.shape == (h, w, 3)
        assert np.array_equal(_mosaic(out, tile), mosaic)  # every sample as recorded
        err = np.abs(out.astype(int) - rgb)
        # bilinear interpolation is exact on a linear image inside it; at the border a missing
        # neighbour leaves the nearest sample, a step of the slope (30 a row here) away
        assert err[1:-1, 1:-1].max() <= 1 and err.max() <= 30


@pytest.mark.parametrize("tile", TILES)
def test_bayer_decodes_at_half_size_only_where_that_still_covers_the_size_asked(tile):
    rgb = np.random.default_rng(2).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    mosaic = _mosaic(rgb, tile)
    half = decode_raw(mosaic.tobytes(), 8, 6, f"bayer_{tile}8", min_size=(4, 3))
    tiles = {tile[k]: mosaic[k // 2 :: 2, k % 2 :: 2].astype(int) for k in (0, 1, 2, 3) if tile[k] != "g"}
    greens = [mosaic[k // 2 :: 2, k % 2 :: 2].astype(int) for k in range(4) if tile[k] == "g"]
    want = np.stack([tiles["r"], (greens[0] + greens[1] + 1) // 2, tiles["b"]], axis=-1)
    assert np.array_equal(half, want)
    assert decode_raw(mosaic.tobytes(), 8, 6, f"bayer_{tile}8", min_size=(5, 3)).shape == (6, 8, 3)


# Studio-range BT.601 (Y, Cb, Cr) of black, white, red, green and blue, from ITU-R BT.601's
# forward transform, rounded: what a camera driver writes for these colours.
YUV_OF = {
    (0, 0, 0): (16, 128, 128),
    (255, 255, 255): (235, 128, 128),
    (255, 0, 0): (81, 90, 240),
    (0, 255, 0): (145, 54, 34),
    (0, 0, 255): (41, 240, 110),
}


@pytest.mark.parametrize("encoding", ["yuv422", "uyvy", "yuv422_yuy2", "yuyv"])
def test_yuv422_pairs_decode_to_their_colours(encoding):
    """Each pixel pair shares its chroma; ROS's ``yuv422`` is UYVY."""
    colours = list(YUV_OF)
    quads = []
    for rgb in colours:
        y, u, v = YUV_OF[rgb]
        quads.append((u, y, v, y) if encoding in ("yuv422", "uyvy") else (y, u, y, v))
    line = np.array(quads, np.uint8).reshape(1, -1)
    data, step = _rows(np.repeat(line, 2, axis=0), 2)
    out = decode_raw(data, 2 * len(colours), 2, encoding, step)
    want = np.repeat(np.array(colours), 2, axis=0)
    assert np.abs(out.astype(int) - want[None]).max() <= 2
    with pytest.raises(ImageDecodeError, match="width must be even"):
        decode_raw(data, 2 * len(colours) - 1, 2, encoding, step)


@pytest.mark.parametrize("encoding", ["nv12", "nv21"])
def test_nv12_and_nv21_decode_a_luma_plane_and_its_half_size_chroma(encoding):
    colours = list(YUV_OF)
    w, h = 2 * len(colours), 4
    y = np.repeat(np.array([[YUV_OF[c][0] for c in colours]], np.uint8), 2, axis=1).repeat(h, axis=0)
    chroma = [(YUV_OF[c][1], YUV_OF[c][2]) if encoding == "nv12" else YUV_OF[c][2:0:-1] for c in colours]
    uv = np.array(chroma, np.uint8).reshape(1, -1).repeat(h // 2, axis=0)
    data = np.concatenate([y, uv]).tobytes()
    out = decode_raw(data, w, h, encoding)
    want = np.repeat(np.array(colours), 2, axis=0)
    assert np.abs(out.astype(int) - want[None]).max() <= 2
    with pytest.raises(ImageDecodeError, match="truncated raw image"):
        decode_raw(y.tobytes(), w, h, encoding)  # the chroma plane missing
    with pytest.raises(ImageDecodeError, match="width and height must be even"):
        decode_raw(data, w, h - 1, encoding)


@pytest.mark.parametrize("bigendian", [False, True])
def test_16_bit_colour_keeps_the_high_byte_in_either_byte_order(rgb, bigendian):
    h, w, _ = rgb.shape
    wide = rgb.astype(np.uint16) * 256 + 77  # the low byte must not leak into the result
    for enc, arr in (("rgb16", wide), ("bgra16", np.concatenate([wide[..., ::-1], wide[..., :1]], 2))):
        data = np.ascontiguousarray(arr).astype(">u2" if bigendian else "<u2").tobytes()
        assert np.array_equal(decode_raw(data, w, h, enc, is_bigendian=bigendian), rgb), enc


def test_a_mosaic_smaller_than_a_tile_is_named():
    with pytest.raises(ImageDecodeError, match="a mosaic needs 2x2 or more"):
        decode_raw(b"\0" * 8, 8, 1, "bayer_rggb8")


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


def test_a_camera_asked_for_a_smaller_size_decodes_its_mosaic_at_half_size():
    from vla0_data.sources.camera import CameraDecoder

    mosaic = np.random.default_rng(3).integers(0, 256, (480, 640), dtype=np.uint8)
    msg = {"data": mosaic.tobytes(), "width": 640, "height": 480, "encoding": "bayer_rggb8", "step": 640}
    assert CameraDecoder("sensor_msgs/msg/Image", min_size=(224, 224)).decode(msg).shape == (240, 320, 3)
    assert CameraDecoder("sensor_msgs/msg/Image").decode(msg).shape == (480, 640, 3)
