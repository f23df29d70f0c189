"""``convert --out s3://...``: a conversion whose work folder and output lie in object storage.

The steps are those of a local conversion (:mod:`vla0_data.convert.run`) with ``PREFIX/.work``
in the store as the work folder: each part task PUTs its part, then the part's metadata (one
PUT is atomic, so the metadata's presence means the part is whole); each shard task reads its
parts from the store and PUTs its shard. Tasks carry URIs, never paths of this process's
disk, so they run on any machine that reaches the store (Ray workers of other nodes), and no
frame passes through this process. The shards are the bytes a local ``--out`` gives: the same
code writes them, to a temporary file of the task's machine, before they are PUT.

This module holds what only the store needs: one writer per prefix (:func:`locked`), the
checks before a run (:func:`prepare`: ``PREFIX/.work/fingerprint`` marks an unfinished
conversion, so a rerun with another config is refused instead of mixing two), and the commit
(:func:`commit`: the card, stale objects removed, the lock checked, ``manifest.json`` last, the
work folder removed).
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import json_text, read_json
from vla0_data.shards.card import CARD, shards_card
from vla0_data.shards.manifest import MANIFEST, WORK
from vla0_data.storage import commit as store
from vla0_data.storage.uri import child, display

if TYPE_CHECKING:
    from vla0_data.shards.manifest import Manifest
    from vla0_data.storage.lock import PrefixLock

MARKER = f"{WORK}/fingerprint"


def locked(location: str) -> AbstractContextManager[PrefixLock]:
    """The prefix's lease lock, held for the run."""
    from vla0_data.storage.lock import PrefixLock

    return PrefixLock(location, "conversion")


def prepare(location: str, fingerprint: str, overwrite: bool) -> bool | None:
    """None: the prefix already holds this exact conversion. Otherwise True when resuming (the
    work folder holds this conversion's parts), and the prefix is ready for this run: a work
    folder of any other conversion is discarded, once every check has passed."""
    there = store.remote_files(location)
    out = display(location)
    if MANIFEST in there:
        if read_json(child(location, MANIFEST)).get("fingerprint") == fingerprint and not overwrite:
            if any(r.startswith(f"{WORK}/") for r in there):  # killed after its manifest, cleaning up
                discard_work(location)
            return None
        if not overwrite:
            raise Vla0Error(
                f"{out} already holds a conversion with a different config or different sources; "
                "choose another --out or pass --overwrite"
            )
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
    if MANIFEST in there:
        store.delete_object(child(location, MANIFEST))  # uncommitted first: no reader sees a mix
    if marker == fingerprint:
        return True
    if any(r.startswith(f"{WORK}/") for r in there):  # parts of another conversion
        discard_work(location)
    store.put_bytes(fingerprint.encode(), child(location, MARKER))
    return False


def commit(location: str, manifest: Manifest, lock: PrefixLock) -> None:
    """Make the written shards the prefix's output: the card, then every object the output does
    not hold deleted (shards of an interrupted run with another config), the lock checked to be
    still this run's, ``manifest.json`` last (the commit point: readers refuse a prefix without
    it), and the work folder removed."""
    from vla0_data.io.schemas import validate

    doc = manifest.to_dict()
    validate(doc, "manifest", display(child(location, MANIFEST)))
    store.put_bytes(shards_card(manifest).encode(), child(location, CARD))
    keep = {MANIFEST, CARD, *(s.path for split in manifest.splits.values() for s in split.shards)}
    store.delete_objects(location, lambda rel: rel not in keep and not rel.startswith(f"{WORK}/"))
    lock.check()
    store.put_bytes(json_text(doc).encode(), child(location, MANIFEST))
    discard_work(location)


def discard_work(location: str) -> None:
    """The work folder's objects (parts, their metadata, the marker), all of them."""
    store.delete_prefix(child(location, WORK))


def _text(location: str, there: dict[str, Any]) -> str | None:
    if MARKER not in there:
        return None
    from vla0_data.storage.rpath import RemotePath

    return RemotePath(child(location, MARKER)).read_text().strip()
