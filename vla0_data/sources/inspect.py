"""``vla0-data inspect`` on a recording: its streams, episodes, cameras and joint topics."""

from __future__ import annotations

import os
import re
from typing import Any

from vla0_data.sources import naming, open_recording
from vla0_data.storage.uri import display


def inspect_recording(path: str | os.PathLike[str]) -> dict[str, Any]:
    """One JSON-ready summary: streams, episodes, detected cameras and joint topics, problems."""
    with naming(path):
        return _inspect(path)


def _inspect(path: str | os.PathLike[str]) -> dict[str, Any]:
    rec = open_recording(path)
    try:
        streams = rec.streams()
        facts = rec.describe()
        return {
            "path": display(str(path)),
            "format": rec.format,
            "streams": [s.to_dict() for s in streams],
            "episodes": facts.pop("episodes", 1),
            "cameras": [s.name for s in streams if s.role == "camera"],
            "joint_topics": [s.name for s in streams if s.role == "joints"],
            **facts,
        }
    finally:
        rec.close()


_QUOTED = re.compile(r"'[^']*'|\([^)]*\)")  # names, and paths or details in brackets
_NUMBER = re.compile(r"\d+")


def problem_classes(problems: list[str]) -> list[tuple[str, int]]:
    """Problems that differ only in names and numbers (one per column, per file, per episode) as
    one class each: (the first instance, how many), in order of first appearance."""
    classes: dict[str, list] = {}
    for p in problems:
        key = _NUMBER.sub("N", _QUOTED.sub("*", p))
        classes.setdefault(key, [p, 0])[1] += 1
    return [(example, n) for example, n in classes.values()]
