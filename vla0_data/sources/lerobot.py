"""LeRobot datasets (v2.0/v2.1 and v3.0) read from disk with pyarrow and PyAV; lerobot itself
is not needed.

Real datasets often disagree with their own ``meta/info.json``: missing videos, float64 columns
declared float32, episode and frame counts that do not add up. :meth:`LeRobotRecording.problems`
names every mismatch; an episode whose selected features are affected is refused (``strict``)
or skipped and counted.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.config.pipeline import ActionSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.core import align as al
from vla0_data.errors import Vla0Error, Vla0Warning
from vla0_data.sources import lerobot_layout as layout
from vla0_data.sources.images import ImageDecodeError, Size, decode_compressed
from vla0_data.sources.model import Drops, Episode, Frame, StreamInfo

_NUMPY_OF = {"float32": "float", "float64": "double", "int64": "int64", "int32": "int32", "bool": "bool"}
_LEROBOT_DTYPES = {*_NUMPY_OF, "video", "image", "string", "float16", "int8", "int16", "uint8"}


def _flat_names(names: Any) -> list[str]:
    if names is None:
        return []
    if isinstance(names, dict):  # {"motors": [...]} in older datasets
        return [str(n) for v in names.values() for n in _flat_names(v)]
    if isinstance(names, list):
        return [str(n) for v in names for n in (_flat_names(v) if isinstance(v, list | dict) else [v])]
    return [str(names)]


@dataclass
class _EpisodeMeta:
    index: int
    length: int
    tasks: list[str]
    data_file: Path
    from_index: int | None = None  # v3: global row range in the data file
    to_index: int | None = None
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)  # key -> (file, from_timestamp)
    video_ends: dict[str, float] = field(default_factory=dict)  # v3: key -> to_timestamp
    problems: list[str] = field(default_factory=list)


class LeRobotRecording:
    format = "lerobot"

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.path = str(root)
        info_path = self.root / "meta" / "info.json"
        try:
            self.info = json.loads(info_path.read_text())
        except FileNotFoundError:
            raise Vla0Error(f"{self.root}: not a LeRobot dataset (no meta/info.json)") from None
        except json.JSONDecodeError as e:
            raise Vla0Error(f"{info_path}: not valid JSON: {e.msg} at line {e.lineno}") from None
        self.info_path = info_path
        odd = layout.check_info(self.info, str(info_path))
        self.version = str(self.info["codebase_version"])
        if not self.version.startswith(("v2", "v3")):
            raise Vla0Error(f"{info_path}: codebase_version {self.version!r} is not supported (v2.x or v3.0)")
        self.fps = float(self.info["fps"])
        self.features: dict[str, dict[str, Any]] = self.info["features"]
        self._problems: list[str] = odd
        self._video_hint = ""
        self.tasks = self._load_tasks()
        self.meta = self._load_episodes()
        self._relocate_videos()
        self._check()

    # -- metadata ---------------------------------------------------------------------------------

    def _load_tasks(self) -> dict[int, str]:
        if self.version.startswith("v3"):
            p = self.root / "meta" / "tasks.parquet"
            if not p.exists():
                self._problems.append("meta/tasks.parquet is missing")
                return {}
            t = pq.read_table(p).to_pylist()
            out = {}
            for row in t:
                text = row.get("task") or row.get("__index_level_0__")
                out[int(row["task_index"])] = str(text)
            return out
        p = self.root / "meta" / "tasks.jsonl"
        if not p.exists():
            self._problems.append("meta/tasks.jsonl is missing")
            return {}
        return {
            int(d["task_index"]): str(d["task"]) for d in map(json.loads, p.read_text().splitlines()) if d
        }

    def _video_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f.get("dtype") == "video"]

    def _load_episodes(self) -> list[_EpisodeMeta]:
        chunks_size = int(self.info.get("chunks_size") or 1000)
        where = str(self.info_path)
        v3 = self.version.startswith("v3")
        data_tpl = layout.check_template(
            self.info.get("data_path") or (layout.V3_DATA if v3 else layout.V2_DATA), "data_path", where
        )
        video_tpl = layout.check_template(
            self.info.get("video_path") or (layout.V3_VIDEO if v3 else layout.V2_VIDEO), "video_path", where
        )

        def path(tpl: str, key: str, values: dict[str, int | str]) -> Path:
            return layout.fill(self.root, tpl, values, key, where)

        out: list[_EpisodeMeta] = []
        if v3:
            files = sorted((self.root / layout.V3_EPISODES).glob("chunk-*/file-*.parquet"))
            if not files:
                raise Vla0Error(f"{self.root}: no episode metadata under {layout.V3_EPISODES}/")
            for f in files:
                cols = [c for c in pq.read_schema(f).names if not c.startswith("stats/")]
                for k, row in enumerate(pq.read_table(f, columns=cols).to_pylist()):
                    at = f"{f} row {k}"
                    try:
                        i = layout.index(row["episode_index"], "episode_index", at)
                        chunk = layout.index(row["data/chunk_index"], "data/chunk_index", at)
                        file = layout.index(row["data/file_index"], "data/file_index", at)
                        ep = _EpisodeMeta(
                            index=i,
                            length=layout.index(row["length"], "length", at),
                            tasks=[str(t) for t in row.get("tasks") or []],
                            data_file=path(data_tpl, "data_path", layout.fields(chunk, file, i)),
                            from_index=layout.index(row["dataset_from_index"], "dataset_from_index", at),
                            to_index=layout.index(row["dataset_to_index"], "dataset_to_index", at),
                        )
                    except KeyError as e:
                        raise Vla0Error(f"{at}: column {e.args[0]!r} is missing") from None
                    for key in self._video_keys():
                        c, fi = row.get(f"videos/{key}/chunk_index"), row.get(f"videos/{key}/file_index")
                        if c is None or fi is None:
                            ep.problems.append(
                                f"episode {ep.index}: no video location for {key!r} in meta/episodes"
                            )
                            continue
                        values = layout.fields(
                            layout.index(c, f"videos/{key}/chunk_index", at),
                            layout.index(fi, f"videos/{key}/file_index", at),
                            i,
                            key,
                        )
                        start = float(row.get(f"videos/{key}/from_timestamp") or 0.0)
                        ep.videos[key] = (path(video_tpl, "video_path", values), start)
                        end = row.get(f"videos/{key}/to_timestamp")
                        if end is not None:
                            ep.video_ends[key] = float(end)
                    out.append(ep)
        else:
            p = self.root / "meta" / "episodes.jsonl"
            if not p.exists():
                raise Vla0Error(f"{self.root}: meta/episodes.jsonl is missing")
            for n, line in enumerate(p.read_text().splitlines(), 1):
                if not line.strip():
                    continue
                at = f"{p} line {n}"
                try:
                    d = json.loads(line)
                    i = layout.index(d["episode_index"], "episode_index", at)
                    length = layout.index(d["length"], "length", at)
                except json.JSONDecodeError as e:
                    raise Vla0Error(f"{at}: not valid JSON: {e.msg}") from None
                except (KeyError, TypeError) as e:
                    raise Vla0Error(f"{at}: field {e.args[0]!r} is missing") from None
                values = layout.fields(i // chunks_size, i, i)
                ep = _EpisodeMeta(
                    index=i,
                    length=length,
                    tasks=[str(t) for t in d.get("tasks") or []],
                    data_file=path(data_tpl, "data_path", values),
                )
                for key in self._video_keys():
                    ep.videos[key] = (path(video_tpl, "video_path", {**values, "video_key": key}), 0.0)
                out.append(ep)
        return sorted(out, key=lambda e: e.index)

    def _relocate_videos(self) -> None:
        """Videos missing where ``video_path`` puts them but all present, with the same layout,
        under another top-level folder (``video/`` beside the declared ``videos/``): read them
        from there, and say so."""
        missing = [(ep, k, p) for ep in self.meta for k, (p, _) in ep.videos.items() if not p.exists()]
        if not missing:
            return
        declared = missing[0][2].relative_to(self.root).parts[0]
        for folder in sorted(d for d in self.root.iterdir() if d.is_dir()):
            if folder.name in (declared, "data", "meta"):
                continue

            def moved(p: Path, folder: Path = folder) -> Path:
                return folder.joinpath(*p.relative_to(self.root).parts[1:])

            if all(moved(p).is_file() for _, _, p in missing):
                for ep, key, p in missing:
                    ep.videos[key] = (moved(p), ep.videos[key][1])
                self._problems.append(
                    f"info.json's video_path puts videos under {declared}/, but {len(missing)} of them are "
                    f"under {folder.name}/ (same layout): read from there"
                )
                return
        self._video_hint = next(
            (
                f"; the dataset has .mp4 files under {d.name}/, not laid out as video_path says"
                for d in sorted(self.root.iterdir())
                if d.is_dir() and d.name != declared and next(d.rglob("*.mp4"), None) is not None
            ),
            "",
        )

    def _check(self) -> None:
        """Collect every mismatch between info.json, the episode metadata and the files."""
        declared = self.info.get("total_episodes")
        if declared is not None and int(declared) != len(self.meta):
            self._problems.append(
                f"info.json declares total_episodes={declared}, meta lists {len(self.meta)} episodes"
            )
        schemas: dict[Path, pa.Schema] = {}
        rows_total = 0
        checked_files: set[Path] = set()
        for ep in self.meta:
            if not ep.data_file.exists():
                ep.problems.append(
                    f"episode {ep.index}: data file {ep.data_file.relative_to(self.root)} is missing"
                )
                continue
            if ep.data_file not in schemas:
                try:
                    pf = pq.ParquetFile(ep.data_file)
                except (pa.ArrowException, OSError) as e:
                    ep.problems.append(
                        f"episode {ep.index}: data file {ep.data_file.relative_to(self.root)} "
                        f"is unreadable: {e}"
                    )
                    continue
                schemas[ep.data_file] = pf.schema_arrow
                if not checked_files:
                    self._check_values(pf, ep.data_file)
                if ep.data_file not in checked_files:
                    rows_total += pf.metadata.num_rows
                    checked_files.add(ep.data_file)
                    if ep.from_index is None and pf.metadata.num_rows != ep.length:
                        ep.problems.append(
                            f"episode {ep.index}: meta says length {ep.length}, "
                            f"{ep.data_file.relative_to(self.root)} has {pf.metadata.num_rows} rows"
                        )
            schema = schemas[ep.data_file]
            for name, feat in self.features.items():
                if feat.get("dtype") == "video":
                    path = ep.videos.get(name, (None, 0.0))[0]
                    if path is not None and not path.exists():
                        ep.problems.append(
                            f"episode {ep.index}: video for {name!r} is missing "
                            f"({path.relative_to(self.root)}){self._video_hint}"
                        )
                    continue
                if name not in schema.names:
                    ep.problems.append(
                        f"episode {ep.index}: feature {name!r} declared in info.json is not a column of "
                        f"{ep.data_file.relative_to(self.root)}"
                    )
                    continue
                problem = _dtype_problem(feat, schema.field(name).type)
                if problem:
                    self._note_once(f"feature {name!r}: {problem} in {ep.data_file.relative_to(self.root)}")
        self._data_rows = rows_total
        declared_frames = self.info.get("total_frames")
        if declared_frames is not None and checked_files and rows_total != int(declared_frames):
            self._problems.append(
                f"info.json declares total_frames={declared_frames}, the data files hold {rows_total} rows"
            )

    def _check_values(self, pf: pq.ParquetFile, path: Path) -> None:
        """Declared dtypes and shapes against the first data file's first row (variable-size
        list columns say their length only in the data)."""
        rel = path.relative_to(self.root)
        if not pf.metadata.num_rows:
            return
        names = [n for n, f in self.features.items() if f.get("dtype") not in ("video", "image")]
        present = [n for n in names if n in pf.schema_arrow.names]
        first = pf.read_row_group(0, columns=present).slice(0, 1).to_pylist()[0] if present else {}
        for name in names:
            feat = self.features[name]
            if str(feat.get("dtype")) not in _LEROBOT_DTYPES:
                self._note_once(
                    f"feature {name!r}: dtype {feat.get('dtype')!r} is not one LeRobot writes "
                    f"({', '.join(sorted(_LEROBOT_DTYPES))})"
                )
            if name not in first:
                continue
            value, shape = first[name], feat.get("shape") or []
            size = len(value) if isinstance(value, list) else 1
            want = int(np.prod(shape)) if shape else 1
            if size != want:
                self._note_once(
                    f"feature {name!r}: info.json declares shape {shape} ({want} values), {rel} holds {size}"
                )

    def _note_once(self, text: str) -> None:
        if text not in self._problems:
            self._problems.append(text)

    def problems(self) -> list[str]:
        """Every dataset-level and episode-level mismatch, each naming what and where."""
        return self._problems + [p for ep in self.meta for p in ep.problems]

    # -- model -------------------------------------------------------------------------------------

    def streams(self) -> list[StreamInfo]:
        """Counts and spans from the data (the episode lengths), never from info.json's totals,
        which other tools leave stale: mismatches are listed in :meth:`problems`."""
        total = self._data_rows
        span = int(total / self.fps * 1e9) if self.fps else 0
        out = []
        for name, f in self.features.items():
            dtype = f.get("dtype", "")
            role = (
                "camera"
                if dtype in ("video", "image")
                else ("joints" if name in ("action", "observation.state") else "numeric")
            )
            out.append(StreamInfo(name, f"{dtype}{list(f.get('shape', []))}", total, self.fps, 0, span, role))
        return out

    def default_spec(self, action: str | None = None, check: bool = True) -> PipelineSpec:
        """The spec LeRobot's own conventions give: ``action`` (or ``actions``) as the action,
        ``observation.state`` as the state, every video or image feature as a camera."""
        state = "observation.state" if "observation.state" in self.features else None
        if action is None:
            action = next((k for k in ("action", "actions") if k in self.features), None)
        if action is None or (check and action not in self.features):
            raise Vla0Error(
                f"{self.root}: no 'action' feature; name the action feature in a pipeline spec "
                "(vla0-data inspect --suggest-pipeline writes one to edit)"
            )
        cams = tuple(
            CameraSpec(k.removeprefix("observation.images.").removeprefix("observation."), k)
            for k, f in self.features.items()
            if f.get("dtype") in ("video", "image")
        )
        return PipelineSpec(
            name=f"lerobot-{self.root.name}",
            format="lerobot",
            fps=self.fps,
            cameras=cams,
            state=VectorSpec(state) if state else None,
            action=ActionSpec("topic", VectorSpec(action)),
        )

    def episodes(
        self, spec: PipelineSpec | None = None, decode_size: Size | None = None
    ) -> list[LeRobotEpisode]:
        spec = spec or self.default_spec()
        if spec.action.source != "topic" and spec.state is None:
            raise Vla0Error(f"{self.root}: action source {spec.action.source!r} needs a state feature")
        wanted = [c.topic for c in spec.cameras]
        if spec.state is not None:
            wanted.append(spec.state.topic)
        if spec.action.source == "topic":
            if spec.action.vector is None:
                raise Vla0Error("action source 'topic' needs [action.vector] naming the feature")
            wanted.append(spec.action.vector.topic)
        missing = [w for w in wanted if w not in self.features]
        if missing:
            raise Vla0Error(
                f"{self.root}: feature(s) {missing} not in info.json; it has {sorted(self.features)}"
            )
        skipped = Drops()
        eps = []
        for meta in self.meta:
            relevant = [p for p in meta.problems if any(f"{w!r}" in p for w in wanted) or "data file" in p]
            if relevant:
                if spec.strict:
                    raise Vla0Error(
                        f"{self.root}: {relevant[0]}"
                        + (f" (and {len(relevant) - 1} more problem(s))" if len(relevant) > 1 else "")
                        + "; set strict = false to skip such episodes"
                    )
                skipped.add("episode", "skipped_problem")
                continue
            eps.append(LeRobotEpisode(self, meta, spec, decode_size))
        if eps:
            eps[0].drops.update(skipped)
        elif skipped.total:
            first = next(p for m in self.meta for p in m.problems)
            raise Vla0Error(f"{self.root}: every episode has problems; the first: {first}")
        return eps

    def close(self) -> None:
        pass


def _dtype_problem(feat: dict[str, Any], t: pa.DataType) -> str | None:
    declared = feat.get("dtype")
    inner = t
    size = None
    if pa.types.is_fixed_size_list(t):
        inner, size = t.value_type, t.list_size
    elif pa.types.is_list(t) or pa.types.is_large_list(t):
        inner = t.value_type
    if declared == "image":
        return None if pa.types.is_struct(t) else f"declared image, stored as {t}"
    want = _NUMPY_OF.get(str(declared))
    if want and str(inner) != want:
        return f"declared {declared}, stored as {inner}"
    shape = feat.get("shape") or []
    if size is not None and shape and int(np.prod(shape)) != size:
        return f"declared shape {shape}, stored with {size} values"
    return None


class LeRobotEpisode(Episode):
    def __init__(
        self, rec: LeRobotRecording, meta: _EpisodeMeta, spec: PipelineSpec, decode_size: Size | None
    ) -> None:
        self.rec = rec
        self.meta = meta
        self.spec = spec
        self.source = rec.path
        self.index = meta.index
        self.fps = spec.fps
        self.task = spec.task or (meta.tasks[0] if meta.tasks else "")
        self.camera_names = tuple(c.name for c in spec.cameras)
        st = spec.state.topic if spec.state else None
        act = spec.action.vector.topic if spec.action.source == "topic" and spec.action.vector else None
        self._state_key, self._action_key = st, act
        self.state_names = tuple(spec.state.names or _flat_names(rec.features[st].get("names"))) if st else ()
        base = _flat_names(rec.features[act].get("names")) if act else list(self.state_names)
        self.action_names = tuple(
            (spec.action.vector.names if act and spec.action.vector and spec.action.vector.names else base)
            if spec.action.source != "delta"
            else [f"d_{n}" for n in base]
        )
        self.drops = Drops()
        self._decode_size = decode_size
        self._table: pa.Table | None = None
        self._arrays: tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray] | None = None

    def _read(self) -> pa.Table:
        cols = {"timestamp", "frame_index", "episode_index"}
        cols |= {k for k in (self._state_key, self._action_key) if k}
        cols |= {c.topic for c in self.spec.cameras if self.rec.features[c.topic].get("dtype") == "image"}
        path = self.meta.data_file
        try:
            schema = pq.read_schema(path)
            have = [c for c in cols if c in schema.names]
            if self.meta.from_index is not None:
                t = pq.read_table(path, columns=have, filters=[("episode_index", "=", self.meta.index)])
            else:
                t = pq.read_table(path, columns=have)
        except (pa.ArrowException, OSError) as e:
            raise Vla0Error(f"{path}: cannot read episode {self.meta.index}: {e}") from None
        if "frame_index" in t.column_names:
            t = t.sort_by("frame_index")
        return t

    def _vectors(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """(timestamps s, state, action, keep mask) for the episode's rows."""
        if self._arrays is None:
            t = self._read()
            n = t.num_rows
            self._frame_index = (
                t.column("frame_index").to_numpy() if "frame_index" in t.column_names else np.arange(n)
            )
            ts = (
                t.column("timestamp").to_numpy().astype(np.float64).ravel()
                if "timestamp" in t.column_names
                else np.arange(n) / self.rec.fps
            )
            state = _matrix(t, self._state_key, self.meta.data_file) if self._state_key else None
            if self._action_key:
                action = _matrix(t, self._action_key, self.meta.data_file)
            else:
                assert state is not None
                nxt = np.vstack([state[1:], np.full((1, state.shape[1]), np.nan)])
                action = nxt if self.spec.action.source == "next_state" else nxt - state
            keep = np.isfinite(action).all(axis=1)
            if self._action_key is None:
                self.drops.add("action", "no_next_state", int((~keep[-1:]).sum()))
                bad_state = ~np.isfinite(state).all(axis=1)
                self.drops.add("state", "non_finite", int(bad_state.sum()))
                keep &= ~bad_state
            else:
                self.drops.add("action", "non_finite", int((~keep).sum()))
                if state is not None:
                    bad_state = ~np.isfinite(state).all(axis=1) & keep
                    self.drops.add("state", "non_finite", int(bad_state.sum()))
                    keep &= ~bad_state
            if len(ts) != self.meta.length:
                self.drops.add("episode", "length_mismatch")
            self._rows = np.arange(len(ts))
            self._row_ts = ts
            if abs(self.spec.fps - self.rec.fps) > 1e-9 and len(ts):
                ts, state, action, keep = self._resample(ts, state, action, keep)
            self._arrays = (ts, state, action, keep)
        return self._arrays

    def _resample(
        self, ts: np.ndarray, state: np.ndarray | None, action: np.ndarray, keep: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """The rows onto a ``spec.fps`` timeline, each stream by its own alignment policy, as a
        bag's messages are: a 30 Hz dataset converted at 15 Hz gives frames 1/15 s apart.
        ``self._rows`` maps each tick to the row whose images it shows."""
        spec = self.spec
        # LeRobot stores timestamps as float32 (off the frame grid by up to ~0.1 ms an hour in);
        # on the grid within 1 ms they are taken as on it, and a row 1 us after a tick as at it,
        # so that a 30 Hz row at exactly a 15 Hz tick serves that tick.
        grid = np.round(ts * self.rec.fps) / self.rec.fps
        on_grid = np.where(np.abs(ts - grid) < 1e-3, grid, ts)
        exact = np.round(on_grid * 1e9).astype(np.int64)
        ticks = al.make_ticks(int(exact[0]), int(exact[-1]), spec.fps)
        t_ns = exact - 1_000
        ok = np.ones(len(ticks), dtype=bool)

        def account(stream: str, reason: np.ndarray) -> None:
            nonlocal ok
            for code, name in al.REASONS.items():
                self.drops.add(stream, name, int(((reason == code) & ok).sum()))
            ok &= reason == al.OK

        def sampled(stream: str, values: np.ndarray, policy: al.AlignPolicy) -> np.ndarray:
            good = np.isfinite(values).all(axis=1)
            out, reason = al.sample(ticks, t_ns[good], values[good], policy)
            account(stream, reason)
            return out

        new_state = sampled("state", state, spec.state.align.policy()) if state is not None else None
        if self._action_key:
            assert spec.action.vector is not None
            new_action = sampled("action", action, spec.action.vector.align.policy())
        else:
            assert new_state is not None
            nxt = np.vstack([new_state[1:], np.full((1, new_state.shape[1]), np.nan)])
            new_action = nxt if spec.action.source == "next_state" else nxt - new_state
            valid_next = np.append(ok[1:], False)
            self.drops.add("action", "no_next_state", int((~valid_next & ok).sum()))
            ok &= valid_next
        rows = np.zeros(len(ticks), dtype=np.int64)
        for c in spec.cameras:
            idx, reason = al.align_indices(ticks, t_ns, c.align.policy())
            account(f"camera:{c.name}", reason)
            rows = np.where(idx >= 0, idx, rows)
        if not spec.cameras:
            rows, _ = al.align_indices(ticks, t_ns, al.AlignPolicy("nearest", 0, 1 << 62, 0))
        kept_rows = rows[ok]
        if spec.fps > self.rec.fps * 1.05 and len(kept_rows) > 1:
            self.repeated = {
                "state" if state is not None else "action": int((kept_rows[1:] == kept_rows[:-1]).sum())
            }
        self._rows = rows
        return ticks / 1e9, new_state, new_action, ok

    @property
    def n_frames(self) -> int:
        return int(self._vectors()[3].sum())

    def actions(self) -> np.ndarray:
        _, _, action, keep = self._vectors()
        return action[keep]

    def states(self) -> np.ndarray | None:
        _, state, _, keep = self._vectors()
        return state[keep] if state is not None else None

    def ticks(self) -> np.ndarray:
        return np.flatnonzero(self._vectors()[3])

    def _video_times(self, key: str, ts: np.ndarray) -> np.ndarray:
        """Where in the episode's video each row's frame is: its timestamp, or, when the
        timestamps drift from ``frame_index / fps`` by more than half a frame while the video
        holds exactly one frame per row, ``frame_index / fps`` (frames mapped by index, the drift
        reported)."""
        by_index = self._frame_index.astype(np.float64) / self.rec.fps  # read once, in _vectors
        drift = float(np.abs(ts - by_index).max()) if len(ts) else 0.0
        if drift <= 0.5 / self.rec.fps:
            return ts
        path, start = self.meta.videos[key]
        end = self.meta.video_ends.get(key)
        frames = round((end - start) * self.rec.fps) if end is not None else _video_frame_count(path)
        if frames != len(ts):
            return ts
        import warnings

        warnings.warn(
            f"{self.meta.data_file}: episode {self.index}: timestamps drift up to {drift:.3f} s from "
            f"frame_index / fps, while {path.name} holds exactly its {len(ts)} frames: mapped by index",
            Vla0Warning,
            stacklevel=2,
        )
        return by_index

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Video is decoded from the episode's start whatever the range (frame_ranges keeps an
        episode whole), so a range only selects which planned frames come out."""
        ts, state, action, keep = self._vectors()
        rows = self._rows  # the row whose images each tick shows (itself, unless resampled)
        cams: dict[str, Iterator[np.ndarray | None]] = {}
        image_cols: dict[str, list[Any]] = {}
        for c in self.spec.cameras:
            feat = self.rec.features[c.topic]
            if feat.get("dtype") == "video":
                path, offset = self.meta.videos[c.topic]
                row_times = self._video_times(c.topic, self._row_ts)
                cams[c.name] = _video_frames(path, row_times[rows] + offset, self.rec.fps)
            else:
                image_cols[c.name] = self._read().column(c.topic).to_pylist()
        planned = np.cumsum(keep) - 1  # position among the kept ticks, as actions() and ticks() count
        stop = len(ts) if stop is None else stop
        for i in range(len(ts)):
            if not start <= planned[i] < stop:
                if keep[i] and planned[i] >= stop:
                    break
                if cams:
                    for it in cams.values():
                        next(it)  # the videos advance frame by frame whichever frames are kept
                continue
            images: dict[str, np.ndarray] = {}
            bad = []
            for name, it in cams.items():
                img = next(it)
                if img is None:
                    bad.append((name, "missing_video_frame"))
                else:
                    images[name] = img
            for name, col in image_cols.items():
                cell = col[rows[i]]
                try:
                    images[name] = decode_compressed(
                        (cell or {}).get("bytes") or b"", "png", self._decode_size
                    )
                except ImageDecodeError:
                    bad.append((name, "decode_error"))
            if not keep[i]:
                continue
            if bad:
                for name, reason in bad:
                    self.drops.add(f"camera:{name}", reason)
                continue
            yield Frame(
                index=int(planned[i]),
                tick=i,
                timestamp_ns=round(ts[i] * 1e9),
                images=images,
                state=state[i] if state is not None else None,
                action=action[i],
            )


def _video_frame_count(path: Path) -> int | None:
    """Frames the container says its video stream holds (None when it does not say)."""
    import av

    try:
        with av.open(str(path)) as c:
            return int(c.streams.video[0].frames) or None
    except Exception:  # unreadable: the frames themselves will say so, one by one
        return None


def _matrix(t: pa.Table, key: str, path: Path) -> np.ndarray:
    if key not in t.column_names:
        raise Vla0Error(f"{path}: column {key!r} is missing")
    col = t.column(key).combine_chunks()
    if (
        pa.types.is_list(col.type)
        or pa.types.is_fixed_size_list(col.type)
        or pa.types.is_large_list(col.type)
    ):
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        return flat.reshape(len(col), -1) if len(col) else np.zeros((0, 0))
    return col.to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(col), -1)


def _video_frames(path: Path, times_s: np.ndarray, fps: float) -> Iterator[np.ndarray | None]:
    """The frame of ``path`` at each time (within half a frame), decoded sequentially; None when
    the video has no frame there."""
    import av

    tol = 0.5 / fps + 1e-6
    try:
        container = av.open(str(path))
    except Exception as e:
        raise Vla0Error(f"{path}: cannot open video: {e}") from None
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if len(times_s) and times_s[0] > tol:
            container.seek(int(max(times_s[0] - 1.0, 0) / stream.time_base), stream=stream, backward=True)
        decoded = container.decode(stream)
        current = None
        cur_t = -np.inf
        for t in times_s:
            while cur_t < t - tol:
                try:
                    current = next(decoded)
                except StopIteration:
                    current = None
                    cur_t = np.inf
                    break
                except Exception as e:
                    raise Vla0Error(f"{path}: corrupt video data: {e}") from None
                cur_t = float(current.time) if current.time is not None else cur_t
            if current is not None and abs(cur_t - t) <= tol:
                yield current.to_ndarray(format="rgb24")
            else:
                yield None
