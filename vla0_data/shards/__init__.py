"""The shard format: what ``convert`` writes and everything else reads.

``manifest`` (the one place that knows the manifest's keys: read, write, verify), ``schema``
(the row schema), ``tiling`` (the model's input image: the cameras tiled), ``load``
(``load_shards``: a ``datasets`` dataset with masking applied on the fly), ``remote`` (the
same reads in object storage: few requests, Arrow tables), ``verify`` (the rows checked against
the manifest), ``inspect`` and ``preview`` (looking at a conversion). Names load on first use,
so writing shards does not import ``datasets``.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

_WHERE = {
    "Manifest": "vla0_data.shards.manifest",
    "read_manifest": "vla0_data.shards.manifest",
    "load_shards": "vla0_data.shards.load",
    "manifest_codec": "vla0_data.shards.load",
    "sample_key": "vla0_data.shards.load",
}
__all__ = ["Manifest", "load_shards", "manifest_codec", "read_manifest", "sample_key"]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'vla0_data.shards' has no attribute {name!r}")
    return getattr(import_module(_WHERE[name]), name)


if TYPE_CHECKING:
    from vla0_data.shards.load import load_shards, manifest_codec, sample_key
    from vla0_data.shards.manifest import Manifest, read_manifest
