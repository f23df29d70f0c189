"""LeRobot v2.0/v2.1 metadata: ``meta/tasks.jsonl`` and ``meta/episodes.jsonl``, one data file
and one video per camera for each episode."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import parse_json, read_text
from vla0_data.sources.lerobot import layout
from vla0_data.sources.lerobot.meta import EpisodeMeta


def _records(p: Path, what: str) -> Iterator[tuple[str, dict[str, Any]]]:
    """Each non-blank line of a JSON-lines file as (where, object)."""
    for n, line in enumerate(read_text(p, what).splitlines(), 1):
        if not line.strip():
            continue
        at = f"{p} line {n}"
        d = parse_json(line, at)
        if not isinstance(d, dict):
            raise Vla0Error(f"{at}: not a JSON object")
        yield at, d


def load_tasks(root: Path, problems: list[str]) -> dict[int, str]:
    p = root / layout.V2_TASKS
    if not p.exists():
        problems.append(f"{layout.V2_TASKS} is missing")
        return {}
    out: dict[int, str] = {}
    for at, d in _records(p, "task list"):
        try:
            out[layout.index(d["task_index"], "task_index", at)] = str(d["task"])
        except (KeyError, TypeError) as e:
            raise Vla0Error(f"{at}: field {e.args[0]!r} is missing") from None
    return out


def load_episodes(
    root: Path, paths: layout.Templates, video_keys: list[str], chunks_size: int
) -> list[EpisodeMeta]:
    p = root / layout.V2_EPISODES
    if not p.exists():
        raise Vla0Error(f"{root}: {layout.V2_EPISODES} is missing")
    out: list[EpisodeMeta] = []
    for at, d in _records(p, "episode list"):
        try:
            i = layout.index(d["episode_index"], "episode_index", at)
            length = layout.index(d["length"], "length", at)
        except (KeyError, TypeError) as e:
            raise Vla0Error(f"{at}: field {e.args[0]!r} is missing") from None
        values = layout.fields(i // chunks_size, i, i)
        ep = EpisodeMeta(
            index=i, length=length, tasks=[str(t) for t in d.get("tasks") or []], data_file=paths.data(values)
        )
        for key in video_keys:
            ep.videos[key] = (paths.video({**values, "video_key": key}), 0.0)
        out.append(ep)
    return out
