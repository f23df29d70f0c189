"""The batched Qwen2-VL image preprocessing against the stock image processor, value for value."""

import numpy as np
import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from PIL import Image

from vla0_data.models.image_batch import channel_tables
from vla0_data.models.qwen import build_processor, load_tokenizer


@pytest.fixture(scope="module")
def processors():
    tok = load_tokenizer()
    return (
        build_processor(tok, 56 * 56, 112 * 112),
        build_processor(tok, 56 * 56, 112 * 112, batched=False),
    )


def _images(shapes, seed=0):
    rng = np.random.default_rng(seed)
    return [Image.fromarray(rng.integers(0, 256, (h, w, 3), dtype=np.uint8)) for h, w in shapes]


@pytest.mark.parametrize(
    "shapes, kwargs, batched",
    [
        ([(56, 56)] * 3, {"do_resize": False}, True),
        ([(56, 112)] * 2, {}, True),  # on the grid: the stock resize is a copy, the fast path takes it
        ([(56, 56), (112, 56)], {}, False),  # mixed sizes: the stock path
        ([(60, 50)], {}, False),  # off the grid: resized by the stock path
    ],
)
def test_pixel_values_and_grid_are_identical(processors, monkeypatch, shapes, kwargs, batched):
    from vla0_data.models import image_batch as patches

    calls = []
    real = patches.patchify_batch
    monkeypatch.setattr(patches, "patchify_batch", lambda *a: calls.append(1) or real(*a))
    fast, stock = processors
    imgs = _images(shapes)
    a = fast.image_processor(imgs, return_tensors="np", **kwargs)
    assert bool(calls) == batched
    b = stock.image_processor(imgs, return_tensors="np", **kwargs)
    assert a["pixel_values"].dtype == b["pixel_values"].dtype == np.float32
    assert np.array_equal(a["pixel_values"], b["pixel_values"])
    assert np.array_equal(a["image_grid_thw"], b["image_grid_thw"])


def test_whole_processor_call_is_identical(processors):
    fast, stock = processors
    text = ["<|vision_start|><|image_pad|><|vision_end|>pick the cube"] * 2
    imgs = _images([(56, 56)] * 2, seed=1)
    a = fast(text=text, images=imgs, return_tensors="np", padding=True)
    b = stock(text=text, images=imgs, return_tensors="np", padding=True)
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_tables_follow_the_stock_arithmetic():
    mean, std = (0.5, 0.25, 0.1), (0.2, 0.3, 0.4)
    t = channel_tables(3, True, 1 / 255, True, mean, std)
    v = np.arange(256, dtype=np.float64)
    scaled = (v * (1 / 255)).astype(np.float32)[None]
    expected = (scaled - np.float32(mean)[:, None]) / np.float32(std)[:, None]
    assert t.dtype == np.float32 and np.array_equal(t, expected)
    assert np.array_equal(channel_tables(1, False, 1.0, False, 0, 1)[0], np.arange(256, dtype=np.float32))
