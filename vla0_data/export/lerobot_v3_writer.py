"""The LeRobot v3.0 writer: a dataset filled episode by episode in dataset order, for
:class:`vla0_data.export.lerobot_v3.LeRobotV3`'s ``begin``.

What lerobot (0.4 and later) reads: ``meta/info.json`` (features, fps, path templates, totals),
``meta/tasks.parquet`` (pandas-indexed by the task string), ``meta/episodes/chunk-XXX/file-YYY.parquet``
(lengths, index ranges, where each episode's rows and video lie, per-episode stats),
``meta/stats.json``, ``data/chunk-XXX/file-YYY.parquet`` holding many episodes, and
``videos/{key}/chunk-XXX/file-YYY.mp4`` holding many episodes back to back. Data and video files
roll over by size as LeRobot's writer does; chunks hold ``chunks_size`` files.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.core import feature_stats as fs
from vla0_data.export.lerobot_v3 import CODEBASE_VERSION, STATS
from vla0_data.export.target import ExportedEpisode, TargetReport
from vla0_data.export.video import VideoAppender, VideoSettings
from vla0_data.io.arrow import table
from vla0_data.io.durable import replace_durably, temp_path, written
from vla0_data.sources.lerobot.layout import INFO, V3_DATA, V3_EPISODES, V3_TASKS, V3_VIDEO

INDEX_FEATURES = ("frame_index", "episode_index", "index", "task_index")
IMAGE_STRUCT = pa.struct([("bytes", pa.binary()), ("path", pa.string())])


@dataclass(frozen=True)
class Layout:
    """The dataset's shape: which features it has, at what rate, how its files roll over."""

    fps: int
    action_names: tuple[str, ...]
    state_names: tuple[str, ...] | None  # None: no observation.state
    cameras: tuple[tuple[str, int, int], ...]  # (feature key, width, height)
    video: VideoSettings | None  # None: images stored as PNG in the parquet
    robot_type: str = "unknown"
    chunks_size: int = 1000
    data_files_size_in_mb: float = 100
    video_files_size_in_mb: float = 200

    def features(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {
            "action": {
                "dtype": "float32",
                "shape": [len(self.action_names)],
                "names": list(self.action_names),
            }
        }
        if self.state_names is not None:
            out["observation.state"] = {
                "dtype": "float32",
                "shape": [len(self.state_names)],
                "names": list(self.state_names),
            }
        for key, w, h in self.cameras:
            out[key] = {
                "dtype": "video" if self.video else "image",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
            }
            if self.video:
                out[key]["info"] = self.video.info(w, h, self.fps)
        out["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
        for k in INDEX_FEATURES:
            out[k] = {"dtype": "int64", "shape": [1], "names": None}
        return out

    def data_schema(self) -> pa.Schema:
        cols = [pa.field("action", pa.list_(pa.float32(), len(self.action_names)))]
        if self.state_names is not None:
            cols.append(pa.field("observation.state", pa.list_(pa.float32(), len(self.state_names))))
        if not self.video:
            cols += [pa.field(key, IMAGE_STRUCT) for key, _, _ in self.cameras]
        cols.append(pa.field("timestamp", pa.float32()))
        cols += [pa.field(k, pa.int64()) for k in INDEX_FEATURES]
        return pa.schema(cols)


@dataclass
class _Rolling:
    """Which (chunk, file) is being filled, and how many bytes it holds."""

    chunks_size: int
    limit_bytes: float
    chunk: int = 0
    file: int = 0
    size: int = 0
    used: bool = False

    def place(self, nbytes: int) -> bool:
        """Account ``nbytes`` more; True when they start a new file."""
        new = self.used and self.size + nbytes >= self.limit_bytes
        if new:
            self.file += 1
            if self.file >= self.chunks_size:
                self.chunk, self.file = self.chunk + 1, 0
            self.size = 0
        self.size += nbytes
        self.used = True
        return new


@dataclass
class DatasetWriter:
    """Append episodes (their rows as an Arrow table, their videos as mp4 files) in order."""

    root: Path
    layout: Layout
    _episodes: list[dict[str, Any]] = field(default_factory=list)
    _tasks: dict[str, int] = field(default_factory=dict)
    _vectors: dict[str, list[np.ndarray]] = field(default_factory=dict)
    _histograms: dict[str, np.ndarray] = field(default_factory=dict)
    _frames: int = 0

    def __post_init__(self) -> None:
        lay = self.layout
        self._data = _Rolling(lay.chunks_size, lay.data_files_size_in_mb * 1e6)
        self._writer: pq.ParquetWriter | None = None
        self._writing: Path | None = None  # the data file the writer fills (under a temporary name)
        self._videos = {
            k: _Rolling(lay.chunks_size, lay.video_files_size_in_mb * 1e6) for k, _, _ in lay.cameras
        }
        self._appenders: dict[str, VideoAppender] = {}
        self._video_ends: dict[str, float] = {k: 0.0 for k, _, _ in lay.cameras}

    def add(
        self,
        task: str,
        ticks: np.ndarray,
        action: np.ndarray,
        state: np.ndarray | None,
        images: Sequence[pa.Array] = (),
        videos: Sequence[Path] = (),
        histograms: Sequence[np.ndarray] = (),
        nbytes: int = 0,
    ) -> None:
        """One episode of ``len(ticks)`` rows; ``ticks`` count 1/fps periods from its first row
        (gaps where ticks were dropped). ``images``: PNG cells per camera when not video;
        ``histograms``: per camera, (3, 256) pixel counts of its sampled frames.
        ``nbytes``: its rows' size on disk, for rolling data files over."""
        lay = self.layout
        n = len(ticks)
        ep = len(self._episodes)
        task_index = self._tasks.setdefault(task, len(self._tasks))
        ts = (np.asarray(ticks, dtype=np.float64) / lay.fps).astype(np.float32)
        first = self._frames
        values: dict[str, np.ndarray] = {"action": np.asarray(action, dtype=np.float32)}
        if lay.state_names is not None:
            assert state is not None
            values["observation.state"] = np.asarray(state, dtype=np.float32)
        values |= {
            "timestamp": ts,
            "frame_index": np.arange(n),
            "episode_index": np.full(n, ep),
            "index": first + np.arange(n),
            "task_index": np.full(n, task_index),
        }
        columns: dict[str, Any] = dict(values)
        if not lay.video:
            columns |= {key: cells for (key, _, _), cells in zip(lay.cameras, images, strict=True)}
        if self._data.place(nbytes) and self._writer is not None:
            self._finish_data_file()
        if self._writer is None:
            path = self.root / V3_DATA.format(chunk_index=self._data.chunk, file_index=self._data.file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(temp_path(path), lay.data_schema(), compression="snappy")
            self._writing = path
        self._writer.write_table(table(columns, lay.data_schema()), row_group_size=max(n, 1))
        row: dict[str, Any] = {
            "episode_index": ep,
            "tasks": [task],
            "length": n,
            "data/chunk_index": self._data.chunk,
            "data/file_index": self._data.file,
            "dataset_from_index": first,
            "dataset_to_index": first + n,
        }
        duration = (float(ticks[-1]) + 1) / lay.fps if n else 0.0
        for (key, _, _), mp4 in zip(lay.cameras, videos, strict=False):
            roll = self._videos[key]
            if roll.place(mp4.stat().st_size) and key in self._appenders:
                self._appenders.pop(key).close()
                self._video_ends[key] = 0.0
            if key not in self._appenders:
                path = self.root / V3_VIDEO.format(
                    video_key=key, chunk_index=roll.chunk, file_index=roll.file
                )
                self._appenders[key] = VideoAppender(path)
            start = self._video_ends[key]
            self._appenders[key].append(mp4, start)
            self._video_ends[key] = start + duration
            row |= {
                f"videos/{key}/chunk_index": roll.chunk,
                f"videos/{key}/file_index": roll.file,
                f"videos/{key}/from_timestamp": start,
                f"videos/{key}/to_timestamp": start + duration,
            }
        ep_stats = {k: fs.vector_stats(v) for k, v in values.items()}
        for k, v in values.items():
            self._vectors.setdefault(k, []).append(v)
        for (key, _, _), hist in zip(lay.cameras, histograms, strict=False):
            self._histograms[key] = self._histograms.get(key, 0) + hist
            ep_stats[key] = fs.histogram_stats(hist, n)
        row |= {f"stats/{k}/{s}": np.asarray(v).tolist() for k, d in ep_stats.items() for s, v in d.items()}
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        self._episodes.append(row)
        self._frames += n

    def _finish_data_file(self) -> None:
        assert self._writer is not None and self._writing is not None
        self._writer.close()
        replace_durably(temp_path(self._writing), self._writing)
        self._writer = self._writing = None

    def abort(self) -> None:
        """Stop after a failure: the files being filled are removed, not left half-written."""
        if self._writer is not None and self._writing is not None:
            try:
                self._writer.close()
            finally:
                temp_path(self._writing).unlink(missing_ok=True)
                self._writer = self._writing = None
        while self._appenders:
            self._appenders.popitem()[1].discard()

    def add_episode(self, episode: ExportedEpisode) -> None:
        e = episode
        self.add(e.task, e.ticks, e.action, e.state, e.images, e.videos, e.histograms, e.nbytes)

    def finish(self) -> TargetReport:
        info = self.close()
        return TargetReport(info["total_episodes"], info["total_frames"])

    def close(self) -> dict[str, Any]:
        """Finish every file and write the metadata; returns ``info.json``'s document. Every
        file is written under a temporary name and takes its own once whole."""
        if self._writer is not None:
            self._finish_data_file()
        while self._appenders:
            self._appenders.popitem()[1].close()
        if not self._episodes:
            raise ValueError("no episode to write")
        meta = self.root / V3_EPISODES / "chunk-000" / "file-000.parquet"
        meta.parent.mkdir(parents=True, exist_ok=True)
        with written(meta) as tmp:
            pq.write_table(_rows_table(self._episodes), tmp)
        _write_tasks(self.root / V3_TASKS, list(self._tasks))
        stats = {k: fs.vector_stats(np.concatenate(v)) for k, v in self._vectors.items()}
        stats |= {k: fs.histogram_stats(h, self._frames) for k, h in self._histograms.items()}
        _write_text(self.root / STATS, json.dumps({k: fs.to_lists(v) for k, v in stats.items()}, indent=4))
        lay = self.layout
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": lay.robot_type,
            "total_episodes": len(self._episodes),
            "total_frames": self._frames,
            "total_tasks": len(self._tasks),
            "chunks_size": lay.chunks_size,
            "data_files_size_in_mb": lay.data_files_size_in_mb,
            "video_files_size_in_mb": lay.video_files_size_in_mb,
            "fps": lay.fps,
            "splits": {"train": f"0:{len(self._episodes)}"},
            "data_path": V3_DATA,
            "video_path": V3_VIDEO if lay.video and lay.cameras else None,
            "features": lay.features(),
        }
        _write_text(self.root / INFO, json.dumps(info, indent=4))
        return info


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with written(path) as tmp:
        tmp.write_text(text)


def _rows_table(rows: list[dict[str, Any]]) -> pa.Table:
    """The episodes' metadata rows as a table, each column typed by its first value (ints,
    floats, strings, nested lists of them): what ``pa.Table.from_pylist`` infers, without
    importing pandas."""
    schema = pa.schema([pa.field(k, _type_of(v)) for k, v in rows[0].items()])
    return table({f.name: [r[f.name] for r in rows] for f in schema}, schema)


def _type_of(value: Any) -> pa.DataType:
    if isinstance(value, list):
        return pa.list_(_type_of(value[0]))
    if isinstance(value, str):
        return pa.string()
    if isinstance(value, bool):
        return pa.bool_()
    return pa.int64() if isinstance(value, int) else pa.float64()


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """``tasks.parquet`` as pandas writes a frame indexed by ``task``: lerobot reads it with
    ``pandas.read_parquet`` and takes the task strings from the index, which only the pandas
    metadata restores (without it every task reads back as its number)."""
    schema = pa.schema([pa.field("task_index", pa.int64()), pa.field("task", pa.string())])
    tasks_table = table({"task_index": np.arange(len(tasks)), "task": tasks}, schema)
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    tasks_table = tasks_table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    path.parent.mkdir(parents=True, exist_ok=True)
    with written(path) as tmp:
        pq.write_table(tasks_table, tmp)
