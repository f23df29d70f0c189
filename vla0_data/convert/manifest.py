"""The manifest: written last, atomically; its presence means the conversion is complete."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_json, write_json_atomic

MANIFEST = "manifest.json"
FORMAT = "vla0-data/manifest"

USAGE = (
    "Read with vla0_data.load_shards(DIR, split=...) (masking on the fly, shards verified) or plain "
    "datasets.load_dataset('parquet', data_files=<the split's shard paths>, streaming=True). "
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
    and it changes when a recording is replaced, extended or cut."""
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


def write_manifest(out_dir: Path, doc: dict[str, Any]) -> Path:
    from vla0_data.io.schemas import validate

    validate(doc, "manifest", str(out_dir / MANIFEST))
    return write_json_atomic(out_dir / MANIFEST, doc)


def read_manifest(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(out_dir) / MANIFEST
    if not path.exists():
        raise Vla0Error(f"{out_dir}: no {MANIFEST}: not a finished vla0-data conversion")
    return read_json(path, schema="manifest")
