"""``convert --out s3://...``: a conversion into object storage.

The prefix is locked (:class:`~vla0_data.storage.lock.PrefixLock`), the shards are built in a
local staging folder by the local conversion (so they are the bytes a local ``--out`` gives),
then published: shards under their final names, stale objects removed, ``manifest.json`` last
(:mod:`vla0_data.storage.commit`). ``PREFIX/.work/fingerprint`` marks an unfinished conversion
while it runs, as ``DIR/.work`` does locally, so a rerun with another config is refused instead
of mixing two conversions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_json
from vla0_data.shards.card import CARD
from vla0_data.shards.manifest import MANIFEST, WORK, read_manifest
from vla0_data.storage import commit
from vla0_data.storage.uri import child, display

if TYPE_CHECKING:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.convert.engine import Engine
    from vla0_data.convert.run import ConvertResult, Progress
    from vla0_data.core.stats import ActionStats

MARKER = f"{WORK}/fingerprint"


def convert_to_store(
    srcs: Sequence[str],
    spec: PipelineSpec,
    location: str,
    workers: int,
    engine: Engine,
    stats: ActionStats | None,
    overwrite: bool,
    progress: Progress | None,
    ray_address: str | None = None,
    allow_empty_task: bool = False,
) -> ConvertResult:
    from vla0_data.convert.run import ConvertResult, convert, fingerprints_of

    fingerprint = fingerprints_of(srcs, spec, stats)[2]
    with commit.staged(location, "conversion") as (folder, lock):
        if _prepare(location, fingerprint, overwrite):
            return ConvertResult(location, read_manifest(location), 0, True)
        local = convert(
            srcs, spec, folder, workers, engine, stats, overwrite, progress, ray_address, allow_empty_task
        )
        commit.publish(folder, location, MANIFEST, lock, keep=lambda rel: rel.startswith(f"{WORK}/"))
        commit.delete_object(child(location, MARKER))
    return ConvertResult(location, local.manifest, local.resumed_parts, False)


def _prepare(location: str, fingerprint: str, overwrite: bool) -> bool:
    """True when the prefix already holds this exact conversion; else leaves it ready for this one."""
    there = commit.remote_files(location)
    out = display(location)
    if MANIFEST in there:
        if read_json(child(location, MANIFEST)).get("fingerprint") == fingerprint and not overwrite:
            return True
        if not overwrite:
            raise Vla0Error(
                f"{out} already holds a conversion with a different config or different sources; "
                "choose another --out or pass --overwrite"
            )
        commit.delete_object(child(location, MANIFEST))  # uncommitted first: no reader sees a mix
    marker = _text(location, there)
    if marker is not None and marker != fingerprint and not overwrite:
        raise Vla0Error(
            f"{out} holds an unfinished conversion with a different config; pass --overwrite to discard it"
        )
    foreign = [r for r in there if r not in (MANIFEST, CARD) and not r.startswith(("data/", f"{WORK}/", "."))]
    if foreign:
        raise Vla0Error(
            f"{out} is not empty and holds no vla0-data conversion ({foreign[0]}); choose an empty prefix"
        )
    if marker != fingerprint:
        commit.put_bytes(fingerprint.encode(), child(location, MARKER))
    return False


def _text(location: str, there: dict[str, Any]) -> str | None:
    if MARKER not in there:
        return None
    from vla0_data.storage.rpath import RemotePath

    return RemotePath(child(location, MARKER)).read_text().strip()
