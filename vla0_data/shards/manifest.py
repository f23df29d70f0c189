"""The manifest: written last, atomically; its presence means the conversion is complete.

:class:`Manifest` is the one place that knows its keys: everything else reads typed fields.

It is bound to its shards. Everything a decoder depends on (stats, H, D, B, dimension names,
system prompt, image layout) is hashed into ``binding_sha256``, which every shard also carries
in its parquet metadata; the whole document (every field but those in ``UNBOUND``: the shard
list with each shard's sha256 and size, the splits' episodes, the config, the sources and their
fingerprints) is hashed into ``manifest_sha256``. Every hash is recomputed when the manifest is
read: an edited manifest, or shards from another conversion beside it, is refused instead of
decoding wrong. What re-hashing could forge, the rows themselves show (``shards.verify``).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.io.folders import MANIFEST, WORK
from vla0_data.io.jsonfile import read_json, write_json_atomic

if TYPE_CHECKING:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.core.codec import ActionCodec
    from vla0_data.core.stats import ActionStats

RUN_MANIFEST = "vla0_manifest.json"  # the verified copy a training run keeps beside its weights
FORMAT = "vla0-data/manifest"
VERSION = 2
STATS_KEY = b"vla0_data.stats_sha256"
BINDING_KEY = b"vla0_data.binding_sha256"
DIGEST = "manifest_sha256"
UNBOUND = (DIGEST, "usage")  # the fields manifest_sha256 does not cover: itself, and advice to readers

USAGE = (
    "Read with vla0_data.load_shards(DIR, split=...) (masking on the fly, shards verified) or "
    "plain datasets.load_dataset('parquet', data_files=<the split's shard paths>, streaming=True). "
    "Under the Hugging Face Trainer / Accelerate >= 1.8, pass the streaming dataset as it is: "
    "Accelerate already gives each process its own shards when n_shards >= num_processes, and "
    "calling datasets.distributed.split_dataset_by_node as well drops data. The shard count "
    "divides evenly by 1, 2, 4, 8 and 16 (and, from 48 shards, by 3, 6, 12, 24) "
    "processes x dataloader workers, with equal rows per shard (+-1)."
)


def canonical_sha256(doc: Any) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def manifest_digest(doc: Mapping[str, Any]) -> str:
    """``manifest_sha256``: the canonical sha256 of the document less its ``UNBOUND`` fields."""
    return canonical_sha256({k: v for k, v in doc.items() if k not in UNBOUND})


def sha256_of(path: str | os.PathLike[str]) -> str:
    """A whole file's sha256, read in blocks."""
    from vla0_data.storage.rpath import path_of

    h = hashlib.sha256()
    with path_of(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def source_fingerprint(path: str | os.PathLike[str]) -> str:
    """sha256 over every file's relative path, size and first and last MiB: cheap on big bags,
    and it changes when a recording is replaced, extended or cut. Where the recording lies does
    not enter it: a recording in object storage has the fingerprint of its local copy."""
    from vla0_data.storage.rpath import one_look, path_of

    root = path_of(path)
    with one_look():  # in storage: each object looked up once, by the listing that finds it
        files = sorted(p for p in root.rglob("*") if p.is_file()) if root.is_dir() else [root]
    h = hashlib.sha256()
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.relative_to(root) if root.is_dir() else f.name}\0{size}\0".encode())
        with f.open("rb") as fh:
            h.update(fh.read(1 << 20))
            if size > 2 << 20:
                fh.seek(-(1 << 20), os.SEEK_END)
                h.update(fh.read(1 << 20))
    return h.hexdigest()


def source_names(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """How the shards name each source: its file or folder name, with as many parent folders as
    it takes to tell the sources apart (``day1/bag``, ``day2/bag``). So the same recordings give
    the same shards from wherever they are converted (a local folder or a bucket), as long as
    they keep their names."""
    from vla0_data.storage.uri import display, is_uri

    parts = [
        tuple(display(p).split("://", 1)[1].split("/")) if is_uri(p) else Path(os.path.abspath(p)).parts
        for p in paths
    ]
    longest = max((len(p) for p in parts), default=1)
    names: list[str] = []
    for k in range(1, longest + 1):
        names = ["/".join(p[-k:]) for p in parts]
        if len(set(names)) == len(names):
            break
    return names


def is_shards_folder(path: str | os.PathLike[str]) -> bool:
    """A conversion's output folder, finished or not (whose reader then says which)."""
    from vla0_data.storage.rpath import path_of

    p = path_of(path)
    return (p / MANIFEST).is_file() or (p / WORK).is_dir()


@dataclass(frozen=True)
class ActionLayout:
    """How the action text is written: H steps of D dimensions, each an integer 0..B."""

    horizon: int
    dims: int
    bins: int
    names: tuple[str, ...]
    system_prompt: str
    state_names: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "horizon": self.horizon,
            "dims": self.dims,
            "bins": self.bins,
            "names": list(self.names),
            "state_names": list(self.state_names),
            "system_prompt": self.system_prompt,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ActionLayout:
        return cls(
            int(d["horizon"]),
            int(d["dims"]),
            int(d["bins"]),
            tuple(d["names"]),
            d["system_prompt"],
            tuple(d.get("state_names", ())),
        )


@dataclass(frozen=True)
class ImageLayout:
    """The model's one input image: the cameras resized and tiled left to right."""

    cameras: tuple[str, ...]
    width: int
    height: int
    format: str
    layout: str = "tiled-horizontal"

    def to_dict(self) -> dict[str, Any]:
        return {
            "cameras": list(self.cameras),
            "width": self.width,
            "height": self.height,
            "format": self.format,
            "layout": self.layout,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ImageLayout:
        return cls(tuple(d["cameras"]), int(d["width"]), int(d["height"]), d["format"], d["layout"])


@dataclass(frozen=True)
class Decoding:
    """Everything decoding a shard's action text depends on; its hash binds shards and manifest."""

    action: ActionLayout
    image: ImageLayout
    stats: Mapping[str, Any]  # the stats document (``schemas/stats.schema.json``)

    @property
    def stats_sha256(self) -> str:
        return canonical_sha256(self.stats)

    def binding(self) -> dict[str, Any]:
        a = self.action
        return {
            "stats_sha256": self.stats_sha256,
            "horizon": a.horizon,
            "dims": a.dims,
            "bins": a.bins,
            "names": list(a.names),
            "system_prompt": a.system_prompt,
            "image": self.image.to_dict(),
        }

    @property
    def binding_sha256(self) -> str:
        return canonical_sha256(self.binding())

    def action_stats(self) -> ActionStats:
        from vla0_data.core.stats import ActionStats

        return ActionStats.from_dict(self.stats)

    def codec(self) -> ActionCodec:
        from vla0_data.core.codec import ActionCodec

        return ActionCodec(self.action_stats(), self.action.horizon, self.action.bins)


@dataclass(frozen=True)
class ShardEntry:
    path: str  # relative to the output folder
    rows: int
    bytes: int
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "rows": self.rows, "bytes": self.bytes, "sha256": self.sha256}


@dataclass(frozen=True)
class Split:
    episodes: tuple[int, ...]
    shards: tuple[ShardEntry, ...]

    @property
    def rows(self) -> int:
        return sum(s.rows for s in self.shards)

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": list(self.episodes), "shards": [s.to_dict() for s in self.shards]}


@dataclass(frozen=True)
class SourceEntry:
    name: str  # what the shards' source column holds
    path: str  # absolute, where it was converted from
    format: str
    fingerprint: str
    episodes: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "path": self.path,
            "format": self.format,
            "fingerprint": self.fingerprint,
            "episodes": self.episodes,
        }


@dataclass(frozen=True)
class Counts:
    """Per split: episodes, frames and clipped values per dimension; per stream: what was
    dropped (by reason) and how many frames repeated the previous message."""

    episodes: Mapping[str, int]
    frames: Mapping[str, int]
    dropped: Mapping[str, Mapping[str, int]]
    clipped: Mapping[str, list[int]]
    repeated: Mapping[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "episodes": dict(self.episodes),
            "frames": dict(self.frames),
            "dropped": {k: dict(v) for k, v in self.dropped.items()},
            "repeated": dict(self.repeated),
            "clipped": {k: list(v) for k, v in self.clipped.items()},
        }


@dataclass(frozen=True)
class Manifest:
    """A finished conversion: its config, decoder settings, counts, splits and sources.

    The hashes are not fields: ``to_dict`` computes them and ``from_dict`` checks them, so a
    ``Manifest`` in memory is always self-consistent."""

    fingerprint: str  # what a rerun must match to be up to date
    config: Mapping[str, Any]  # the resolved pipeline spec's document
    decoding: Decoding
    counts: Counts
    splits: Mapping[str, Split]
    sources: tuple[SourceEntry, ...]
    tool_version: str  # the vla0-data that wrote it (the package sits above this module)
    stats_source: str = "computed"  # or "given"

    @property
    def action(self) -> ActionLayout:
        return self.decoding.action

    @property
    def image(self) -> ImageLayout:
        return self.decoding.image

    @property
    def stats(self) -> Mapping[str, Any]:
        return self.decoding.stats

    @property
    def binding_sha256(self) -> str:
        return self.decoding.binding_sha256

    def codec(self) -> ActionCodec:
        return self.decoding.codec()

    def action_stats(self) -> ActionStats:
        return self.decoding.action_stats()

    def spec(self, where: str = MANIFEST) -> PipelineSpec:
        from vla0_data.config.pipeline import PipelineSpec

        return PipelineSpec.from_dict(dict(self.config), f"{where} config")

    @property
    def fps(self) -> float:
        return float(self.config["fps"])

    @property
    def tile(self) -> tuple[int, int]:
        """One camera's (width, height) in the tiled image."""
        out = self.config.get("output", {})
        return int(out.get("image_width", 224)), int(out.get("image_height", 224))

    def split(self, name: str, where: str | os.PathLike[str] = "") -> Split:
        if name not in self.splits:
            have = ", ".join(sorted(self.splits)) or "none"
            raise Vla0Error(f"{where or MANIFEST}: no split {name!r}; it has {have}")
        return self.splits[name]

    def split_of_episode(self) -> dict[int, str]:
        return {e: name for name, s in self.splits.items() for e in s.episodes}

    def to_dict(self) -> dict[str, Any]:
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "tool_version": self.tool_version,
            "fingerprint": self.fingerprint,
            "config": self.config,
            "action": self.action.to_dict(),
            "image": self.image.to_dict(),
            "stats": self.stats,
            "stats_sha256": self.decoding.stats_sha256,
            "binding_sha256": self.binding_sha256,
            "stats_source": self.stats_source,
            "counts": self.counts.to_dict(),
            "splits": {k: v.to_dict() for k, v in self.splits.items()},
            "sources": [s.to_dict() for s in self.sources],
            "usage": USAGE,
        }
        return {**doc, DIGEST: manifest_digest(doc)}

    @classmethod
    def from_dict(cls, m: Mapping[str, Any], where: str) -> Manifest:
        """A manifest document, every hash recomputed and every field a decoder uses
        cross-checked; the error names the first that disagrees."""
        _verify(m, where)
        c = m["counts"]
        return cls(
            fingerprint=m["fingerprint"],
            config=m["config"],
            decoding=Decoding(
                ActionLayout.from_dict(m["action"]), ImageLayout.from_dict(m["image"]), m["stats"]
            ),
            counts=Counts(c["episodes"], c["frames"], c["dropped"], c["clipped"], c.get("repeated", {})),
            splits={
                k: Split(tuple(v["episodes"]), tuple(ShardEntry(**s) for s in v["shards"]))
                for k, v in m["splits"].items()
            },
            sources=tuple(SourceEntry(**s) for s in m["sources"]),
            stats_source=m.get("stats_source", "computed"),
            tool_version=m["tool_version"],
        )

    @classmethod
    def read(cls, out_dir: str | os.PathLike[str], check_shards: bool = True) -> Manifest:
        """The manifest of a finished conversion, checked against itself and (``check_shards``)
        the footers of its shards: row counts and binding. Shard contents are hashed by
        ``shard_paths``. ``out_dir`` may be a URI (``s3://bucket/shards``)."""
        from vla0_data.storage.rpath import path_of

        root = path_of(out_dir)
        path = root / MANIFEST
        if not path.exists():
            if not root.exists():
                raise Vla0Error(f"{root}: no such folder")
            if (root / WORK).is_dir():
                raise Vla0Error(f"{root}: conversion not finished: no {MANIFEST}; rerun convert (it resumes)")
            raise Vla0Error(f"{root}: no {MANIFEST}: not a finished vla0-data conversion")
        m = cls.read_file(path)
        if check_shards:
            m._check_shards(root)
        return m

    @classmethod
    def read_file(cls, path: str | os.PathLike[str]) -> Manifest:
        """A manifest file (a conversion's, or the copy in a training run), schema- and self-checked."""
        return cls.from_dict(read_json(path, schema="manifest"), str(path))

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Atomically, schema-checked; ``path`` is a file, or a folder to write ``manifest.json`` in."""
        from vla0_data.io.schemas import validate

        path = Path(path)
        path = path / MANIFEST if path.is_dir() else path
        doc = self.to_dict()
        validate(doc, "manifest", str(path))
        return write_json_atomic(path, doc)

    def _check_shards(self, root: Any) -> None:
        from vla0_data.shards.remote import IN_FLIGHT, concurrently
        from vla0_data.storage.rpath import RemotePath

        entries = [sh for info in self.splits.values() for sh in info.shards]
        paths = [root / sh.path for sh in entries]
        # in object storage each footer is a request or two: several in flight at once
        in_flight = IN_FLIGHT if isinstance(root, RemotePath) else 1
        for p, sh, meta in zip(paths, entries, concurrently(_footer, paths, in_flight), strict=True):
            self.check_footer(p, sh, meta, root)

    def check_footer(self, shard: Any, entry: ShardEntry, meta: Any, root: Any) -> None:
        """``shard``'s parquet metadata against its entry here: the binding and the row count."""
        kv = meta.metadata or {}
        if kv.get(BINDING_KEY, b"").decode() != self.binding_sha256:
            raise Vla0Error(
                f"{shard}: was written for other decoder settings than {root / MANIFEST} states "
                "(stats, H, D, B, names, prompt or image); the manifest was edited or the shard "
                "comes from another conversion"
            )
        if meta.num_rows != entry.rows:
            raise Vla0Error(f"{shard}: holds {meta.num_rows} rows, {root / MANIFEST} says {entry.rows}")


def _footer(p: Any) -> Any:
    import pyarrow.parquet as pq

    from vla0_data.storage.rpath import arrow_source

    if not p.is_file():
        raise Vla0Error(f"{p}: shard listed in the manifest is missing")
    try:
        src, fs = arrow_source(p)
        return pq.read_metadata(src, filesystem=fs)
    except (OSError, ValueError) as e:
        raise Vla0Error(f"{p}: not a readable parquet shard: {e}") from None


def read_manifest(out_dir: str | os.PathLike[str], check_shards: bool = True) -> Manifest:
    return Manifest.read(out_dir, check_shards)


def read_manifest_file(path: str | os.PathLike[str]) -> Manifest:
    return Manifest.read_file(path)


def _verify(m: Mapping[str, Any], where: str) -> None:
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
    decoding = Decoding(ActionLayout.from_dict(a), ImageLayout.from_dict(m["image"]), m["stats"])
    if decoding.binding_sha256 != m["binding_sha256"]:
        raise bad("the decoder settings (stats, H, D, B, names, prompt, image) do not match 'binding_sha256'")
    for split, info in m["splits"].items():
        rows = sum(s["rows"] for s in info["shards"])
        if rows != m["counts"]["frames"].get(split):
            raise bad(f"split {split!r}: its shards hold {rows} rows, 'counts.frames' says so otherwise")
        if len(info["episodes"]) != m["counts"]["episodes"].get(split):
            raise bad(f"split {split!r}: {len(info['episodes'])} episodes, 'counts.episodes' says otherwise")
    if manifest_digest(m) != m[DIGEST]:
        bound = ", ".join(sorted(k for k in m if k not in UNBOUND))
        raise bad(f"its fields do not match '{DIGEST}' (which covers {bound})")
