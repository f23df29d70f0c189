"""What a LeRobot dataset's metadata says of one episode, whatever the version wrote it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def flat_names(names: Any) -> list[str]:
    if names is None:
        return []
    if isinstance(names, dict):  # {"motors": [...]} in older datasets
        return [str(n) for v in names.values() for n in flat_names(v)]
    if isinstance(names, list):
        return [str(n) for v in names for n in (flat_names(v) if isinstance(v, list | dict) else [v])]
    return [str(names)]


@dataclass
class EpisodeMeta:
    index: int
    length: int
    tasks: list[str]
    data_file: Path
    from_index: int | None = None  # v3: global row range in the data file
    to_index: int | None = None
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)  # key -> (file, from_timestamp)
    video_ends: dict[str, float] = field(default_factory=dict)  # v3: key -> to_timestamp
    problems: list[str] = field(default_factory=list)
