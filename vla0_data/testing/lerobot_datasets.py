"""Write LeRobot v3.0 datasets (the on-disk format lerobot 0.4+ writes) with pyarrow and PyAV.

lerobot itself needs Python >= 3.12, so tests and the embedded sample write the format
directly: ``meta/info.json``, ``meta/tasks.parquet``, ``meta/episodes/...``, one data file with
every episode, and one mp4 per camera holding every episode back to back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


@dataclass(frozen=True)
class EpisodeData:
    actions: np.ndarray  # (T, D)
    states: np.ndarray  # (T, S)
    images: dict[str, np.ndarray]  # camera key -> (T, H, W, 3) uint8
    task: str


def _list_column(x: np.ndarray) -> pa.Array:
    x = np.asarray(x, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(x.ravel(), pa.float32()), x.shape[1])


def write_lerobot_v3(
    root: str | os.PathLike[str],
    episodes: Sequence[EpisodeData],
    fps: int = 30,
    action_names: Sequence[str] = (),
    state_names: Sequence[str] = (),
    codec: str = "h264",
    image_mode: str = "video",  # video | image (PNG bytes in the parquet)
    robot_type: str = "so100_follower",
) -> Path:
    import av

    root = Path(root)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    tasks = sorted({e.task for e in episodes})
    cams = sorted(episodes[0].images) if episodes else []
    d, s = episodes[0].actions.shape[1], episodes[0].states.shape[1]
    features: dict[str, dict] = {
        "action": {
            "dtype": "float32",
            "shape": [d],
            "names": list(action_names) or [f"a{i}" for i in range(d)],
        },
        "observation.state": {
            "dtype": "float32",
            "shape": [s],
            "names": list(state_names) or [f"s{i}" for i in range(s)],
        },
    }
    h, w = episodes[0].images[cams[0]].shape[1:3] if cams else (0, 0)
    for c in cams:
        if image_mode == "video":
            features[c] = {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": codec,
                    "video.pix_fmt": "yuv420p",
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            }
        else:
            features[c] = {"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
    for k in ("timestamp",):
        features[k] = {"dtype": "float32", "shape": [1], "names": None}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        features[k] = {"dtype": "int64", "shape": [1], "names": None}

    cols: dict[str, list] = {
        k: []
        for k in (
            "action",
            "observation.state",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        )
    }
    img_cols: dict[str, list] = {c: [] for c in cams} if image_mode == "image" else {}
    meta_rows = []
    start = 0
    video_t = 0.0
    writers = {}
    if image_mode == "video":
        for c in cams:
            path = root / "videos" / c / "chunk-000" / "file-000.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            out = av.open(str(path), "w")
            st = out.add_stream({"h264": "libx264", "av1": "libsvtav1", "mpeg4": "mpeg4"}[codec], rate=fps)
            st.width, st.height, st.pix_fmt = w, h, "yuv420p"
            if codec == "h264":
                st.options = {"crf": "18", "bf": "0"}
            elif codec == "av1":
                st.options = {"crf": "20", "svtav1-params": "log-level=1"}
            else:
                st.bit_rate = 4_000_000
            writers[c] = (out, st)
    frame_no = 0
    for ei, ep in enumerate(episodes):
        n = len(ep.actions)
        ts = np.arange(n) / fps
        cols["action"].append(ep.actions)
        cols["observation.state"].append(ep.states)
        cols["timestamp"].append(ts.astype(np.float32))
        cols["frame_index"].append(np.arange(n))
        cols["episode_index"].append(np.full(n, ei))
        cols["index"].append(start + np.arange(n))
        cols["task_index"].append(np.full(n, tasks.index(ep.task)))
        row = {
            "episode_index": ei,
            "tasks": [ep.task],
            "length": n,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
        }
        for c in cams:
            if image_mode == "video":
                out, st = writers[c]
                for i, img in enumerate(ep.images[c]):
                    frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
                    frame.pts = frame_no + i
                    for p in st.encode(frame):
                        out.mux(p)
                row |= {
                    f"videos/{c}/chunk_index": 0,
                    f"videos/{c}/file_index": 0,
                    f"videos/{c}/from_timestamp": video_t,
                    f"videos/{c}/to_timestamp": video_t + n / fps,
                }
            else:
                from io import BytesIO

                from PIL import Image

                for img in ep.images[c]:
                    buf = BytesIO()
                    Image.fromarray(img).save(buf, format="PNG")
                    img_cols[c].append({"bytes": buf.getvalue(), "path": None})
        frame_no += n
        video_t += n / fps
        meta_rows.append(row)
        start += n
    for out, st in writers.values():
        for p in st.encode(None):
            out.mux(p)
        out.close()

    table = {
        "action": _list_column(np.concatenate(cols["action"])),
        "observation.state": _list_column(np.concatenate(cols["observation.state"])),
        "timestamp": pa.array(np.concatenate(cols["timestamp"]), pa.float32()),
        **{
            k: pa.array(np.concatenate(cols[k]), pa.int64())
            for k in ("frame_index", "episode_index", "index", "task_index")
        },
    }
    for c, cells in img_cols.items():
        table[c] = pa.array(cells, pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    pq.write_table(pa.table(table), root / "data" / "chunk-000" / "file-000.parquet")
    pq.write_table(
        pa.Table.from_pylist(meta_rows), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    )
    pq.write_table(
        pa.table(
            {"task_index": pa.array(range(len(tasks)), pa.int64()), "__index_level_0__": pa.array(tasks)}
        ),
        root / "meta" / "tasks.parquet",
    )
    info = {
        "codebase_version": "v3.0",
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": start,
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
        if cams
        else None,
        "features": features,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return root
