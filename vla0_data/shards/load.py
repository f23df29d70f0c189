"""``load_shards``: a ``datasets`` dataset over a conversion's shards, checked against its manifest.

Masked action augmentation is applied when rows are read, never stored: each row gets the
character positions to mask (``mask_positions``), drawn from (seed, epoch, sample key) so the
same row masks the same way whatever the worker layout. The clean ``action_text`` is kept.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from importlib import import_module
from typing import Any

import numpy as np

from vla0_data.core.codec import ActionCodec
from vla0_data.core.masking import MaskingConfig, mask_positions, masking_rng
from vla0_data.core.stats import ActionStats
from vla0_data.errors import Vla0Error
from vla0_data.shards import remote
from vla0_data.shards.manifest import Manifest, read_manifest, sha256_of
from vla0_data.storage.rpath import RemotePath, path_of
from vla0_data.storage.uri import is_uri

DEFAULT_MASKING = MaskingConfig()
MIXTURE = "mixture.json"  # what ``vla0-data mix`` writes (vla0_data.mixture.manifest.MIXTURE)


def sample_key(episode: int, frame: int) -> int:
    """A row's identity for seeding, stable under any sharding: episode and frame index."""
    return int(episode) * (1 << 32) + int(frame)


def _stats_equal(a: ActionStats, b: ActionStats) -> bool:
    return a.names == b.names and np.array_equal(a.min, b.min) and np.array_equal(a.max, b.max)


def shard_paths(
    path: str | os.PathLike[str], split: str = "train", verify: bool = True, manifest: Manifest | None = None
) -> list[str]:
    """The split's shard files. The manifest is checked against itself and the shards' footers
    (binding, rows) on reading; ``verify`` also hashes every shard against its sha256 and checks
    its rows (``shards.verify``: action text, episodes, order). For a URI
    (``s3://bucket/shards``) the shards are URIs too. ``manifest``: the folder's, read so already
    (a mixture's member), not read again."""
    return _split_files(path_of(path), manifest or _manifest(path, verify), split, verify)


def _manifest(path: str | os.PathLike[str], verify: bool) -> Manifest:
    """The manifest, checked; in object storage, a verifying read checks the shards' footers
    in the same fetch as their hashes and rows."""
    return read_manifest(path, check_shards=not (verify and is_uri(str(path))))


def _split_files(root: Any, m: Manifest, split: str, verify: bool) -> list[str]:
    from vla0_data.shards.verify import verify_rows

    if verify and isinstance(root, RemotePath):
        return remote.verified_split(root, m, split)
    out = []
    for sh in m.split(split, root).shards:
        p = root / sh.path
        if not p.exists():
            raise Vla0Error(f"{p}: shard listed in the manifest is missing")
        if verify and sha256_of(p) != sh.sha256:
            raise Vla0Error(f"{p}: sha256 does not match the manifest (the shard was changed or is corrupt)")
        out.append(p.uri if isinstance(p, RemotePath) else str(p))
    if verify:
        verify_rows(root, m, [split])
    return out


def manifest_codec(path: str | os.PathLike[str]) -> ActionCodec:
    """The codec the shards' action strings were written with (to decode model output)."""
    return read_manifest(path).codec()


def load_shards(
    path: str | os.PathLike[str],
    split: str = "train",
    streaming: bool = True,
    masking: MaskingConfig | None = DEFAULT_MASKING,
    seed: int = 0,
    epoch: int = 0,
    stats: ActionStats | None = None,
    verify: bool = True,
) -> Any:
    """A ``datasets.IterableDataset`` (``streaming``) or ``Dataset`` over the split's shards.

    ``stats``: the stats a model was trained with; shards encoded with others are refused.
    ``masking=None`` adds no ``mask_positions`` column.

    A folder written by ``vla0-data mix`` streams its members interleaved
    (:mod:`vla0_data.mixture.stream`), epoch ``epoch`` of the mixture, each row with its member.
    """
    import datasets

    if os.path.isfile(os.path.join(os.fspath(path), MIXTURE)):  # a local mixture folder
        if not streaming or stats is not None or split != "train":
            raise Vla0Error(
                f"{path}: a mixture streams its members' own splits, each with its own stats: "
                "load it with streaming=True, split='train' and no stats"
            )
        # the mixture layer sits above the shard format: named here, imported when asked for
        load_mixture = import_module("vla0_data.mixture.stream").load_mixture
        return load_mixture(path, masking, seed, epoch, verify=verify)
    m = _manifest(path, verify)
    if stats is not None and not _stats_equal(stats, m.action_stats()):
        raise Vla0Error(f"{path}: the shards were encoded with other stats than the ones given")
    files = _split_files(path_of(path), m, split, verify)
    if is_uri(str(path)):
        shas = [sh.sha256 for sh in m.split(split, path_of(path)).shards]
        ds = remote.dataset(files, streaming, shas)
    else:
        ds = datasets.load_dataset("parquet", data_files=files, split="train", streaming=streaming)

    def positions(texts: list[str], episodes: list[int], frames: list[int]) -> list[list[int]]:
        assert masking is not None
        return [
            mask_positions(len(t), masking_rng(seed, epoch, sample_key(e, f)), masking).tolist()
            for t, e, f in zip(texts, episodes, frames, strict=True)
        ]

    if streaming:
        return decoded_once(ds, None if masking is None else positions)
    if masking is None:
        return ds

    def transform(batch: dict[str, list]) -> dict[str, list]:
        batch["mask_positions"] = positions(batch["action_text"], batch["episode"], batch["frame"])
        return batch

    ds.set_transform(transform)
    return ds


def decoded_once(
    ds: Any, positions: Callable[[list[str], list[int], list[int]], list[list[int]]] | None = None
) -> Any:
    """A streaming ``ds`` (shards, or a mixture) with each row's images decoded once, by the
    dataset's own image feature, and its ``mask_positions`` when ``positions`` is given, in one
    batched map.

    datasets 5.2 decodes a list of images twice: it decodes the first element to learn whether
    decoding changes it, then every element (``decode_nested_example``), so a row of one image
    costs two JPEG decodes. Here the list is read undecoded and decoded in a batched map that
    declares the same features: the rows and ``features`` are as before. One map, not one for
    the images and one for the masks: each layer of a streaming dataset turns rows into a batch
    and back, which costs about what a small image's decode does."""
    import datasets

    features = ds.features
    image = getattr(features.get("images"), "feature", None) if features else None
    decoding = image is not None and getattr(image, "decode", False)
    if not decoding and positions is None:
        return ds
    if positions is not None:
        features = features.copy() if features else None
        if features is not None:
            features["mask_positions"] = datasets.List(datasets.Value("int64"))

    def batch_fn(batch: dict[str, list]) -> dict[str, list]:
        out: dict[str, list] = {}
        if decoding:
            out["images"] = [
                [None if c is None else image.decode_example(c) for c in cells] for cells in batch["images"]
            ]
        if positions is not None:
            out["mask_positions"] = positions(batch["action_text"], batch["episode"], batch["frame"])
        return out

    return (ds.decode(False) if decoding else ds).map(batch_fn, batched=True, features=features)
