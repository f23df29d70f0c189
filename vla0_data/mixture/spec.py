"""The mixture spec: which shard folders train together, with which weights and epoch.

A frozen dataclass tree read from and written to TOML (``schemas/mixture.schema.json``);
``MixtureSpec.from_dict(spec.to_dict()) == spec`` for every spec. Member locations are strings
(a path or a URI) and are opened only by :mod:`vla0_data.mixture.members`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

import tomli_w

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_toml
from vla0_data.io.schemas import validate

MIXTURE_SPEC_VERSION = 1
Sampling = Literal["weight", "size", "temperature"]


@dataclass(frozen=True)
class MemberSpec:
    """One shard folder of the mixture."""

    name: str
    shards: str  # a path or a URI, as load_shards takes it
    weight: float = 1.0  # used by sampling = "weight"
    robot: str = ""  # empty: the member's name
    task_prefix: str = ""
    split: str = "train"

    @property
    def robot_name(self) -> str:
        return self.robot or self.name

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "shards": self.shards, "weight": self.weight}
        if self.robot:
            d["robot"] = self.robot
        if self.task_prefix:
            d["task_prefix"] = self.task_prefix
        d["split"] = self.split
        return d


@dataclass(frozen=True)
class MixtureSpec:
    members: tuple[MemberSpec, ...]
    name: str = "mixture"
    sampling: Sampling = "weight"
    temperature: float = 1.0
    seed: int = 0
    epoch: Literal["largest"] | int = "largest"  # or a fixed number of rows
    version: int = MIXTURE_SPEC_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "name": self.name,
            "sampling": self.sampling,
            "temperature": self.temperature,
            "seed": self.seed,
            "epoch": self.epoch,
            "members": [m.to_dict() for m in self.members],
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any], where: str = "mixture") -> MixtureSpec:
        check_members(doc, where)
        validate(doc, "mixture", where)
        members = tuple(MemberSpec(**m) for m in doc["members"])
        top = {k: v for k, v in doc.items() if k != "members"}
        return cls(members=members, **top)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MixtureSpec:
        """A mixture file; relative member paths are made relative to the file's folder."""
        path = Path(path)
        doc = read_toml(path, "mixture file")
        spec = cls.from_dict(doc, str(path))
        return spec.relative_to(path.parent)

    def relative_to(self, folder: Path) -> MixtureSpec:
        members = tuple(
            m if is_uri(m.shards) or os.path.isabs(m.shards) else _with(m, str((folder / m.shards).resolve()))
            for m in self.members
        )
        return MixtureSpec(members, self.name, self.sampling, self.temperature, self.seed, self.epoch)

    def dumps(self) -> str:
        return tomli_w.dumps(self.to_dict())


def _with(m: MemberSpec, shards: str) -> MemberSpec:
    return MemberSpec(m.name, shards, m.weight, m.robot, m.task_prefix, m.split)


def is_uri(location: str) -> bool:
    return "://" in location


def check_members(doc: dict[str, Any], where: str) -> None:
    """The checks whose message must name a member (the schema's would name an index): an
    empty mixture, names given twice, a weight that is not a finite number above 0."""
    members = doc.get("members")
    if not isinstance(members, list) or not members:
        raise Vla0Error(f"{where}: field 'members': the mixture has no members (add [[members]] tables)")
    seen: set[str] = set()
    for k, m in enumerate(members):
        if not isinstance(m, dict):
            raise Vla0Error(f"{where}: field 'members/{k}': a member is a table (name, shards, weight)")
        name = m.get("name")
        label = f"member {name!r}" if isinstance(name, str) else f"member {k}"
        if not isinstance(name, str) or not name:
            others = [key for key in m if key not in {f.name for f in fields(MemberSpec)}]
            hint = f" ({', '.join(map(repr, others))}: no field of a member, misspelt?)" if others else ""
            raise Vla0Error(f"{where}: {label}: field 'name' is missing or empty{hint}")
        if name in seen:
            raise Vla0Error(f"{where}: {label}: field 'name' is given to two members; names must be unique")
        seen.add(name)
        w = m.get("weight", 1.0)
        if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w <= 0:
            raise Vla0Error(f"{where}: {label}: field 'weight' must be a finite number above 0, got {w!r}")
