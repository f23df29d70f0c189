"""A mixture's members opened and checked: each manifest read and verified (through
``read_manifest``, the function ``load_shards`` opens a shard folder with), its split's rows, its
digest, and whether the members' images and prompts can share one model."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.mixture.spec import MemberSpec, is_uri
from vla0_data.shards.manifest import Manifest, canonical_sha256


@dataclass(frozen=True)
class Member:
    spec: MemberSpec
    manifest: Manifest

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def rows(self) -> int:
        return self.manifest.split(self.spec.split).rows

    @property
    def digest(self) -> str:
        return manifest_digest(self.manifest)


def manifest_digest(m: Manifest) -> str:
    """What binds a mixture to a member: its source fingerprint, decoder binding (stats, H, D, B,
    names, prompt, image), counts and every shard's sha256. Where the member lies and which
    tool version wrote it do not enter it."""
    return canonical_sha256(
        {
            "fingerprint": m.fingerprint,
            "binding_sha256": m.binding_sha256,
            "counts": m.counts.to_dict(),
            "splits": {k: v.to_dict() for k, v in m.splits.items()},
        }
    )


def open_member(spec: MemberSpec, verify: bool = True) -> Member:
    """The member's manifest, read and checked like ``load_shards`` checks it; ``verify`` also
    hashes its split's shards."""
    from vla0_data.shards.load import shard_paths
    from vla0_data.shards.manifest import read_manifest

    where = f"member {spec.name!r}"
    if not is_uri(spec.shards) and not Path(spec.shards).exists():
        raise Vla0Error(f"{where}: field 'shards': {spec.shards} does not exist")
    try:
        m = read_manifest(spec.shards)
        rows = m.split(spec.split, spec.shards).rows
        if verify:
            shard_paths(spec.shards, spec.split, verify=True)
    except Vla0Error as e:
        raise Vla0Error(f"{where}: field 'shards': {e}") from None
    if not rows:
        raise Vla0Error(f"{where}: field 'split': split {spec.split!r} of {spec.shards} has no rows")
    return Member(spec, m)


def open_members(specs: Sequence[MemberSpec], verify: bool = True) -> list[Member]:
    members = [open_member(s, verify) for s in specs]
    check_images(members)
    return members


def _layout(m: Member) -> tuple[int, int, int, str]:
    im = m.manifest.image
    w, h = m.manifest.tile
    return w, h, len(im.cameras), im.layout


def check_images(members: Sequence[Member]) -> None:
    """One model input for every row: the same tile size, number of cameras and tiling."""
    first = members[0]
    fw, fh, fc, fl = _layout(first)
    for m in members[1:]:
        w, h, c, lay = _layout(m)
        if (w, h) != (fw, fh):
            raise Vla0Error(
                f"member {m.name!r}: field 'image': {w}x{h} per camera, member {first.name!r} has "
                f"{fw}x{fh}; one model input needs one size: re-convert {m.spec.shards} with "
                f"--image-size {fw}x{fh}"
            )
        if c != fc or lay != fl:
            raise Vla0Error(
                f"member {m.name!r}: field 'image': {c} camera(s) tiled {lay}, member {first.name!r} "
                f"has {fc} tiled {fl}; re-convert with the same number of cameras (--camera) and "
                f"--image-size {fw}x{fh}"
            )


def prompt_notes(members: Sequence[Member]) -> list[str]:
    """Members the model can tell apart by image only: the same system prompt (H, D, B), the same
    task prefix, different stats. Not an error (cameras and instructions may differ), but said."""
    notes = []
    groups: dict[tuple[str, str], list[Member]] = {}
    for m in members:
        groups.setdefault((m.manifest.action.system_prompt, m.spec.task_prefix), []).append(m)
    for group in groups.values():
        if len({m.manifest.decoding.stats_sha256 for m in group}) > 1:
            names = ", ".join(m.name for m in group)
            notes.append(
                f"members {names} share a prompt (H, D, B) and task prefix but not their stats: if "
                "their instructions can be the same, give each a task_prefix"
            )
    return notes


def member_summary(m: Member) -> dict[str, Any]:
    a = m.manifest.action
    return {
        "name": m.name,
        "shards": m.spec.shards,
        "robot": m.spec.robot_name,
        "split": m.spec.split,
        "task_prefix": m.spec.task_prefix,
        "weight": m.spec.weight,
        "horizon": a.horizon,
        "dims": a.dims,
        "bins": a.bins,
        "names": list(a.names),
        "fps": m.manifest.fps,
        "rows": m.rows,
        "manifest_digest": m.digest,
        "binding_sha256": m.manifest.binding_sha256,
    }
