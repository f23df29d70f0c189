"""The mixture manifest (``mixture.json``, ``schemas/mixture_manifest.schema.json``): the spec,
each member's summary bound to its manifest by digest, and the epoch's plan.

Reading it reopens every member and recomputes its digest: a member converted again, edited or
replaced since ``vla0-data mix`` is refused by name, so a run never trains on shards other than
the ones the table showed.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_json, write_json_atomic
from vla0_data.mixture.members import Member, member_summary, open_members, prompt_notes
from vla0_data.mixture.sampling import Plan, plan
from vla0_data.mixture.spec import MixtureSpec

MIXTURE = "mixture.json"  # shards.load names it too, to open a mixture folder
RUN_MIXTURE = "vla0_mixture.json"  # the copy a training run keeps beside its weights
RUN_MEMBERS = "vla0_members"  # and each member's verified manifest, as <name>.json
FORMAT = "vla0-data/mixture"
VERSION = 1


def is_mixture_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` (a folder, or a URI in object storage) holds a mixture written by ``mix``."""
    from vla0_data.storage.rpath import path_of

    return (path_of(path) / MIXTURE).is_file()


@dataclass(frozen=True)
class Mixture:
    """A checked mixture: its spec, its opened members, and the plan of one epoch."""

    spec: MixtureSpec
    members: tuple[Member, ...]
    plan: Plan
    notes: tuple[str, ...] = ()

    def member(self, name: str) -> Member:
        for m in self.members:
            if m.name == name:
                return m
        raise Vla0Error(f"mixture {self.spec.name!r}: no member {name!r}; it has {self.names}")

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.members]

    def to_dict(self) -> dict[str, Any]:
        from vla0_data._version import __version__

        first = self.members[0].manifest
        w, h = first.tile
        return {
            "format": FORMAT,
            "version": VERSION,
            "tool_version": __version__,
            "spec": self.spec.to_dict(),
            "epoch_rows": self.plan.total,
            "image": {"tile_width": w, "tile_height": h, "cameras": len(first.image.cameras)},
            "members": [
                member_summary(m) | {"share": s, "count": c, "repeats": r}
                for m, s, c, r in zip(
                    self.members, self.plan.shares, self.plan.counts, self.plan.repeats, strict=True
                )
            ],
            "notes": list(self.notes),
        }

    def write(self, out_dir: str | os.PathLike[str]) -> Path:
        from vla0_data.io.schemas import validate

        if Path(out_dir).exists() and not Path(out_dir).is_dir():
            raise Vla0Error(f"{out_dir} is a file; give a folder to write {MIXTURE} in")
        if Path(out_dir).is_dir() and any(Path(out_dir).iterdir()) and not (Path(out_dir) / MIXTURE).exists():
            raise Vla0Error(f"{out_dir} is not empty and holds no mixture; choose an empty or new folder")
        path = Path(out_dir) / MIXTURE
        doc = self.to_dict()
        validate(doc, "mixture_manifest", str(path))
        return write_json_atomic(path, doc)


def inspect_mixture(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``vla0-data inspect`` on a mixture folder: its manifest, every member checked."""
    return read_mixture(path).to_dict() | {"path": str(path), "format": "mixture"}


def build_mixture(spec: MixtureSpec, verify: bool = True) -> Mixture:
    """Open and check every member, then plan the epoch."""
    members = tuple(open_members(spec.members, verify))
    return Mixture(spec, members, plan_of(spec, members), tuple(prompt_notes(members)))


def plan_of(spec: MixtureSpec, members: Sequence[Member]) -> Plan:
    return plan(
        spec.sampling,
        [m.spec.weight for m in members],
        [m.rows for m in members],
        spec.temperature,
        spec.epoch,
    )


def read_mixture(path: str | os.PathLike[str], verify: bool = True) -> Mixture:
    """A mixture folder (or a run's copy of its manifest), every member reopened and held to the
    digest the mixture bound it by."""
    p = Path(path)
    file = p / MIXTURE if p.is_dir() else p
    if not file.is_file():
        raise Vla0Error(f"{p}: no {MIXTURE}: not a folder written by vla0-data mix")
    doc = read_json(file, schema="mixture_manifest")
    return check_bound(doc, str(file), verify)


def check_bound(doc: Mapping[str, Any], where: str, verify: bool = True) -> Mixture:
    spec = MixtureSpec.from_dict(dict(doc["spec"]), f"{where} spec")
    mix = build_mixture(spec, verify)
    for m, recorded in zip(mix.members, doc["members"], strict=True):
        if m.digest != recorded["manifest_digest"]:
            raise Vla0Error(
                f"{where}: member {m.name!r}: its shards ({m.spec.shards}) changed since vla0-data mix "
                f"bound them (manifest digest {m.digest[:12]}, bound {recorded['manifest_digest'][:12]}); "
                "rerun vla0-data mix"
            )
    return mix
