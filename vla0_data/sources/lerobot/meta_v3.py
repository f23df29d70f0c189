"""LeRobot v3.0 metadata: ``meta/tasks.parquet`` and ``meta/episodes/chunk-*/file-*.parquet``,
several episodes per data and video file (row and timestamp ranges into them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.sources.lerobot import layout
from vla0_data.sources.lerobot.meta import EpisodeMeta
from vla0_data.sources.lerobot.parquet import read_schema, read_table


def load_tasks(root: Path, problems: list[str]) -> dict[int, str]:
    p = root / layout.V3_TASKS
    if not p.exists():
        problems.append(f"{layout.V3_TASKS} is missing")
        return {}
    out = {}
    rows = read_table(p, "task table").to_pylist()
    for k, row in enumerate(rows):
        # pandas-written files keep the task text as the index column
        text = row.get("task") or row.get("__index_level_0__")
        try:
            out[layout.index(row["task_index"], "task_index", f"{p} row {k}")] = str(text)
        except KeyError:
            raise Vla0Error(f"{p}: column 'task_index' is missing") from None
    return out


def load_episodes(root: Path, paths: layout.Templates, video_keys: list[str]) -> list[EpisodeMeta]:
    files = sorted((root / layout.V3_EPISODES).glob("chunk-*/file-*.parquet"))
    if not files:
        raise Vla0Error(f"{root}: no episode metadata under {layout.V3_EPISODES}/")
    out: list[EpisodeMeta] = []
    for f in files:
        cols = [c for c in read_schema(f, "episode table").names if not c.startswith("stats/")]
        for k, row in enumerate(read_table(f, "episode table", columns=cols).to_pylist()):
            out.append(_episode(row, f"{f} row {k}", paths, video_keys))
    return out


def _episode(row: dict[str, Any], at: str, paths: layout.Templates, video_keys: list[str]) -> EpisodeMeta:
    try:
        i = layout.index(row["episode_index"], "episode_index", at)
        chunk = layout.index(row["data/chunk_index"], "data/chunk_index", at)
        file = layout.index(row["data/file_index"], "data/file_index", at)
        ep = EpisodeMeta(
            index=i,
            length=layout.index(row["length"], "length", at),
            tasks=[str(t) for t in row.get("tasks") or []],
            data_file=paths.data(layout.fields(chunk, file, i)),
            from_index=layout.index(row["dataset_from_index"], "dataset_from_index", at),
            to_index=layout.index(row["dataset_to_index"], "dataset_to_index", at),
        )
    except KeyError as e:
        raise Vla0Error(f"{at}: column {e.args[0]!r} is missing") from None
    for key in video_keys:
        c, fi = row.get(f"videos/{key}/chunk_index"), row.get(f"videos/{key}/file_index")
        if c is None or fi is None:
            ep.problems.append(f"episode {ep.index}: no video location for {key!r} in meta/episodes")
            continue
        values = layout.fields(
            layout.index(c, f"videos/{key}/chunk_index", at),
            layout.index(fi, f"videos/{key}/file_index", at),
            i,
            key,
        )
        start = float(row.get(f"videos/{key}/from_timestamp") or 0.0)
        ep.videos[key] = (paths.video(values), start)
        end = row.get(f"videos/{key}/to_timestamp")
        if end is not None:
            ep.video_ends[key] = float(end)
    return ep
