"""The manifest: written last, atomically; its presence means the conversion is complete.

It is bound to its shards. Everything a decoder depends on (stats, H, D, B, dimension names,
system prompt, image layout) is hashed into ``binding_sha256``, which every shard also carries
in its parquet metadata, and every hash is recomputed when the manifest is read: an edited
manifest, or shards from another conversion beside it, is refused instead of decoding wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_json, write_json_atomic

MANIFEST = "manifest.json"
RUN_MANIFEST = "vla0_manifest.json"  # the verified copy a training run keeps beside its weights
WORK = ".work"  # a conversion's parts while it runs; removed when the manifest is written
FORMAT = "vla0-data/manifest"
VERSION = 2
STATS_KEY = b"vla0_data.stats_sha256"
BINDING_KEY = b"vla0_data.binding_sha256"

USAGE = (
    "Read with vla0_data.data.load_shards(DIR, split=...) (masking on the fly, shards verified) or "
    "plain datasets.load_dataset('parquet', data_files=<the split's shard paths>, streaming=True). "
    "Under the Hugging Face Trainer / Accelerate >= 1.8, pass the streaming dataset as it is: "
    "Accelerate already gives each process its own shards when n_shards >= num_processes, and "
    "calling datasets.distributed.split_dataset_by_node as well drops data. The shard count "
    "divides evenly by 1, 2, 4, 8 and 16 (and, from 48 shards, by 3, 6, 12, 24) "
    "processes x dataloader workers, with equal rows per shard (+-1)."
)


def canonical_sha256(doc: Any) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def source_fingerprint(path: str | os.PathLike[str]) -> str:
    """sha256 over every file's relative path, size and first and last MiB: cheap on big bags,
    and it changes when a recording is replaced, extended or cut. Where the recording lies does
    not enter it."""
    root = Path(path)
    files = sorted(p for p in root.rglob("*") if p.is_file()) if root.is_dir() else [root]
    h = hashlib.sha256()
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.relative_to(root) if root.is_dir() else f.name}\0{size}\0".encode())
        with open(f, "rb") as fh:
            h.update(fh.read(1 << 20))
            if size > 2 << 20:
                fh.seek(-(1 << 20), os.SEEK_END)
                h.update(fh.read(1 << 20))
    return h.hexdigest()


def source_names(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """How the shards name each source: its file or folder name, with as many parent folders as
    it takes to tell the sources apart (``day1/bag``, ``day2/bag``). So the same recordings give
    the same shards from wherever they are converted, as long as they keep their names."""
    parts = [Path(os.path.abspath(p)).parts for p in paths]
    longest = max((len(p) for p in parts), default=1)
    names: list[str] = []
    for k in range(1, longest + 1):
        names = ["/".join(p[-k:]) for p in parts]
        if len(set(names)) == len(names):
            break
    return names


def is_shards_folder(path: str | os.PathLike[str]) -> bool:
    """A conversion's output folder, finished or not (whose reader then says which)."""
    p = Path(path)
    return (p / MANIFEST).is_file() or (p / WORK).is_dir()


def binding(m: dict[str, Any]) -> dict[str, Any]:
    """What decoding a shard's action text depends on, as the manifest states it."""
    a, im = m["action"], m["image"]
    return {
        "stats_sha256": canonical_sha256(m["stats"]),
        "horizon": a["horizon"],
        "dims": a["dims"],
        "bins": a["bins"],
        "names": a["names"],
        "system_prompt": a["system_prompt"],
        "image": {k: im[k] for k in ("cameras", "width", "height", "format", "layout")},
    }


def write_manifest(out_dir: Path, doc: dict[str, Any]) -> Path:
    from vla0_data.io.schemas import validate

    validate(doc, "manifest", str(out_dir / MANIFEST))
    return write_json_atomic(out_dir / MANIFEST, doc)


def read_manifest(out_dir: str | os.PathLike[str], check_shards: bool = True) -> dict[str, Any]:
    """The manifest of a finished conversion, checked against itself and (``check_shards``) the
    footers of its shards: row counts and binding. Shard contents are hashed by ``shard_paths``."""
    root = Path(out_dir)
    path = root / MANIFEST
    if not path.exists():
        if (root / WORK).is_dir():
            raise Vla0Error(f"{root}: conversion not finished: no {MANIFEST}; rerun convert (it resumes)")
        raise Vla0Error(f"{root}: no {MANIFEST}: not a finished vla0-data conversion")
    m = read_manifest_file(path)
    if check_shards:
        _check_shards(root, m)
    return m


def read_manifest_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A manifest file (a conversion's, or the copy in a training run), schema- and self-checked."""
    doc = read_json(path, schema="manifest")
    check_manifest(doc, str(path))
    return doc


def check_manifest(m: dict[str, Any], where: str) -> None:
    """Recompute every hash and cross-check every field a decoder uses; name the first that
    disagrees."""
    from vla0_data.core.prompt import system_prompt

    def bad(what: str) -> Vla0Error:
        return Vla0Error(f"{where}: {what}; the manifest was edited or belongs to other shards")

    a, out = m["action"], m["config"].get("output", {})
    if canonical_sha256(m["stats"]) != m["stats_sha256"]:
        raise bad("'stats' do not match 'stats_sha256'")
    if list(m["stats"]["names"]) != list(a["names"]) or len(a["names"]) != a["dims"]:
        raise bad(f"'action.names' ({len(a['names'])}), 'action.dims' and the stats' names disagree")
    if out.get("horizon", a["horizon"]) != a["horizon"] or out.get("bins", a["bins"]) != a["bins"]:
        raise bad("'action.horizon'/'action.bins' differ from 'config.output'")
    if a["system_prompt"] != system_prompt(a["horizon"], a["dims"], a["bins"]):
        raise bad("'action.system_prompt' is not the prompt for its H, D and B")
    if canonical_sha256(binding(m)) != m["binding_sha256"]:
        raise bad("the decoder settings (stats, H, D, B, names, prompt, image) do not match 'binding_sha256'")
    for split, info in m["splits"].items():
        rows = sum(s["rows"] for s in info["shards"])
        if rows != m["counts"]["frames"].get(split):
            raise bad(f"split {split!r}: its shards hold {rows} rows, 'counts.frames' says so otherwise")
        if len(info["episodes"]) != m["counts"]["episodes"].get(split):
            raise bad(f"split {split!r}: {len(info['episodes'])} episodes, 'counts.episodes' says otherwise")


def _check_shards(root: Path, m: dict[str, Any]) -> None:
    import pyarrow.parquet as pq

    for info in m["splits"].values():
        for sh in info["shards"]:
            p = root / sh["path"]
            if not p.is_file():
                raise Vla0Error(f"{p}: shard listed in the manifest is missing")
            try:
                meta = pq.read_metadata(p)
            except (OSError, ValueError) as e:
                raise Vla0Error(f"{p}: not a readable parquet shard: {e}") from None
            kv = meta.metadata or {}
            if kv.get(BINDING_KEY, b"").decode() != m["binding_sha256"]:
                raise Vla0Error(
                    f"{p}: was written for other decoder settings than {root / MANIFEST} states "
                    "(stats, H, D, B, names, prompt or image); the manifest was edited or the shard "
                    "comes from another conversion"
                )
            if meta.num_rows != sh["rows"]:
                raise Vla0Error(f"{p}: holds {meta.num_rows} rows, {root / MANIFEST} says {sh['rows']}")
