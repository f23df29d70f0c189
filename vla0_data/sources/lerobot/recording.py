"""A LeRobot dataset (v2.0/v2.1 and v3.0) read from disk with pyarrow; lerobot itself is not
needed.

Real datasets often disagree with their own ``meta/info.json``: missing videos, float64 columns
declared float32, episode and frame counts that do not add up. :meth:`LeRobotRecording.problems`
names every mismatch; an episode whose selected features are affected is refused (``strict``)
or skipped and counted.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.config.pipeline import ActionSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.errors import Vla0Error
from vla0_data.io.jsonfile import read_json
from vla0_data.io.paths import check_readable
from vla0_data.sources.images import Size
from vla0_data.sources.lerobot import layout, meta_v2, meta_v3
from vla0_data.sources.lerobot.episode import LeRobotEpisode
from vla0_data.sources.lerobot.meta import EpisodeMeta
from vla0_data.sources.lerobot.parquet import guarded, parquet_file
from vla0_data.sources.model import Drops, StreamInfo
from vla0_data.storage.rpath import path_of

if TYPE_CHECKING:
    from vla0_data.sources.suggest import Suggestion

_NUMPY_OF = {"float32": "float", "float64": "double", "int64": "int64", "int32": "int32", "bool": "bool"}
_LEROBOT_DTYPES = {*_NUMPY_OF, "video", "image", "string", "float16", "int8", "int16", "uint8"}


class LeRobotRecording:
    format = "lerobot"

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = path_of(root)  # a Path, or for a URI a RemotePath (ranged reads)
        self.path = str(root)
        info_path = self.root / layout.INFO
        if not check_readable(info_path, "LeRobot info.json"):
            raise Vla0Error(f"{self.root}: not a LeRobot dataset (no {layout.INFO})")
        self.info = read_json(info_path, what="LeRobot info.json")
        self.info_path = info_path
        odd = layout.check_info(self.info, str(info_path))
        self.version = str(self.info["codebase_version"])
        if not self.version.startswith(("v2", "v3")):
            raise Vla0Error(f"{info_path}: codebase_version {self.version!r} is not supported (v2.x or v3.0)")
        self.v3 = self.version.startswith("v3")
        self.fps = float(self.info["fps"])
        self.features: dict[str, dict[str, Any]] = self.info["features"]
        self._problems: list[str] = odd
        self._video_hint = ""
        self.told_rate = False  # whether an episode said its timestamps disagree with fps
        self.tasks = self._load_tasks()
        self.meta = self._load_episodes()
        self._relocate_videos()
        self._check()

    # -- metadata ---------------------------------------------------------------------------------

    def _load_tasks(self) -> dict[int, str]:
        return (meta_v3 if self.v3 else meta_v2).load_tasks(self.root, self._problems)

    def _video_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f.get("dtype") == "video"]

    def _load_episodes(self) -> list[EpisodeMeta]:
        paths = layout.Templates.of(self.root, self.info, self.v3, str(self.info_path))
        if self.v3:
            out = meta_v3.load_episodes(self.root, paths, self._video_keys())
        else:
            out = meta_v2.load_episodes(
                self.root, paths, self._video_keys(), int(self.info.get("chunks_size") or 1000)
            )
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
            if not check_readable(ep.data_file, "data file"):  # a FIFO or a loop: refused
                ep.problems.append(
                    f"episode {ep.index}: data file {ep.data_file.relative_to(self.root)} is missing"
                )
                continue
            if ep.data_file not in schemas:
                try:
                    pf = parquet_file(ep.data_file, "data file")
                except Vla0Error as e:
                    ep.problems.append(f"episode {ep.index}: {e}")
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
                    if path is not None and not check_readable(path, "video"):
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
        first = {}
        if present:
            head = guarded(path, "data file", lambda: pf.read_row_group(0, columns=present).slice(0, 1))
            first = head.to_pylist()[0]
        self._check_rate(pf, path)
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

    def _check_rate(self, pf: pq.ParquetFile, path: Path) -> None:
        """info.json's fps against the rate the first episode's timestamps advance at."""
        from vla0_data.sources.lerobot.episode import rate_disagrees

        cols = [c for c in ("timestamp", "episode_index") if c in pf.schema_arrow.names]
        if "timestamp" not in cols:
            return
        head = guarded(path, "data file", lambda: pf.read_row_group(0, columns=cols))
        ts = head.column("timestamp").to_numpy().astype(np.float64).ravel()
        if "episode_index" in cols:
            ep = head.column("episode_index").to_numpy()
            ts = ts[ep == ep[0]]
        rate = rate_disagrees(np.sort(ts), self.fps)
        if rate is not None:
            self._note_once(
                f"{path.relative_to(self.root)}: the first episode's timestamps advance at {rate:.4g} Hz, "
                f"info.json declares fps {self.fps:g} (its rows are read as frames at {self.fps:g} fps)"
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
                        + "; pass --skip-bad-episodes (the spec's strict = false) to skip such episodes"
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

    def describe(self) -> dict[str, Any]:
        return {"episodes": len(self.meta), "fps": self.fps, "problems": self.problems()}

    def suggest(self) -> Suggestion:
        from vla0_data.sources.lerobot.suggest import suggest

        return suggest(self)

    def message_times(self, streams: Sequence[str]) -> dict[str, np.ndarray]:
        return {}  # rows at the dataset's fps, no messages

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
        readable = pa.types.is_struct(t) or pa.types.is_binary(t) or pa.types.is_large_binary(t)
        return None if readable else f"declared image, stored as {t}"
    want = _NUMPY_OF.get(str(declared))
    if want and str(inner) != want:
        return f"declared {declared}, stored as {inner}"
    shape = feat.get("shape") or []
    if size is not None and shape and int(np.prod(shape)) != size:
        return f"declared shape {shape}, stored with {size} values"
    return None
