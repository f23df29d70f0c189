"""Qwen2-VL image preprocessing for a batch of same-size uint8 images, bit-identical to the stock one.

The stock PIL image processor rescales, normalises and patchifies one image at a time in float64
and float32 passes (about 2 ms for a 224x224 image). With uint8 input every output value depends
on one byte and its channel only, so rescale + normalise is a 256-entry table per channel built
with the stock arithmetic (hence bit-identical), and patchify is one strided copy. Anything
else (mixed sizes, a resize that changes the size, float input) takes the stock path unchanged.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np


def image_processor(min_pixels: int, max_pixels: int, batched: bool = True) -> Any:
    """The Qwen2-VL image processor (PIL backend, no torchvision), with the fast path if ``batched``."""
    try:
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil
    except ImportError:  # older transformers: the slow processor is PIL/numpy based already
        from transformers import Qwen2VLImageProcessor

        return Qwen2VLImageProcessor(min_pixels=min_pixels, max_pixels=max_pixels)
    cls = _fast_class(Qwen2VLImageProcessorPil) if batched else Qwen2VLImageProcessorPil
    return cls(min_pixels=min_pixels, max_pixels=max_pixels)


def channel_tables(
    channels: int,
    do_rescale: bool,
    rescale_factor: float,
    do_normalize: bool,
    mean: Any,
    std: Any,
) -> np.ndarray:
    """(channels, 256) float32: what the stock rescale, normalise and float32 cast make of each byte."""
    x = np.broadcast_to(np.arange(256, dtype=np.uint8), (channels, 256))
    if do_rescale:  # stock: upcast to float64, scale, cast to float32
        x = (x.astype(np.float64) * rescale_factor).astype(np.float32)
    if do_normalize:  # stock: float32 (x - mean) / std per channel
        x = x.astype(np.float32)
        m = np.array(mean if np.ndim(mean) else [mean] * channels, dtype=np.float32)[:, None]
        s = np.array(std if np.ndim(std) else [std] * channels, dtype=np.float32)[:, None]
        x = (x - m) / s
    return np.ascontiguousarray(x, dtype=np.float32)


def patchify_batch(
    images: list[np.ndarray], tables: np.ndarray, patch: int, merge: int, temporal: int
) -> tuple[np.ndarray, np.ndarray]:
    """Same-shape (C, H, W) uint8 images -> (pixel_values, image_grid_thw) as the stock processor.

    Each image goes through the tables (one gather per channel), then one strided copy puts it in
    patch order, (grid_h/m, grid_w/m, m, m, C, T, p, p), the temporal copies by broadcasting.
    """
    c, h, w = images[0].shape
    gh, gw = h // patch, w // patch
    n = gh * gw
    out = np.empty((len(images) * n, c * temporal * patch * patch), dtype=np.float32)
    values = np.empty((c, h, w), dtype=np.float32)
    for k, img in enumerate(images):
        for ch in range(c):
            np.take(tables[ch], img[ch], out=values[ch])
        src = values.reshape(c, gh // merge, merge, patch, gw // merge, merge, patch)
        dst = out[k * n : (k + 1) * n].reshape(
            gh // merge, gw // merge, merge, merge, c, temporal, patch, patch
        )
        dst[...] = np.transpose(src, (1, 4, 2, 5, 0, 3, 6))[:, :, :, :, :, None]
    grid = np.tile(np.array([[1, gh, gw]], dtype=np.int64), (len(images), 1))
    return out, grid


@functools.cache
def _fast_class(base: type) -> type:
    from transformers.image_processing_utils import BatchFeature

    class Qwen2VLImageProcessorBatched(base):  # type: ignore[misc, valid-type]
        """``Qwen2VLImageProcessorPil`` whose common case (one size, uint8, no resize) is batched."""

        def _preprocess(self, images, do_resize, size, resample, do_rescale, rescale_factor, do_normalize,
                        image_mean, image_std, patch_size, temporal_patch_size, merge_size, return_tensors,
                        **kwargs):  # fmt: skip
            if _fast_ok(images, do_resize, size, patch_size * merge_size):
                tables = channel_tables(
                    images[0].shape[0], do_rescale, rescale_factor, do_normalize, image_mean, image_std
                )
                pixels, grid = patchify_batch(images, tables, patch_size, merge_size, temporal_patch_size)
                if str(return_tensors) in ("pt", "TensorType.PYTORCH"):
                    import torch  # the arrays are fresh: share them (BatchFeature would copy them)

                    return BatchFeature(
                        data={
                            "pixel_values": torch.from_numpy(pixels),
                            "image_grid_thw": torch.from_numpy(grid),
                        }
                    )
                return BatchFeature(
                    data={"pixel_values": pixels, "image_grid_thw": grid}, tensor_type=return_tensors
                )
            return super()._preprocess(
                images, do_resize, size, resample, do_rescale, rescale_factor, do_normalize, image_mean,
                image_std, patch_size, temporal_patch_size, merge_size, return_tensors, **kwargs,
            )  # fmt: skip

    return Qwen2VLImageProcessorBatched


def _fast_ok(images: list[Any], do_resize: bool, size: Any, factor: int) -> bool:
    if not images or not all(isinstance(im, np.ndarray) and im.dtype == np.uint8 for im in images):
        return False
    shape = images[0].shape
    if len(shape) != 3 or any(im.shape != shape for im in images):
        return False
    _, h, w = shape
    if h % factor or w % factor:
        return False
    if do_resize:  # a resize to the same size is a copy (PIL), so only a real resize leaves
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import smart_resize

        return tuple(smart_resize(h, w, factor, size.shortest_edge, size.longest_edge)) == (h, w)
    return True
