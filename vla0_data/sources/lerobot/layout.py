"""Where a LeRobot dataset keeps its files, and how ``info.json`` describes them.

``data_path`` / ``video_path`` are format templates written by whichever LeRobot version made
the dataset, so their field names vary. They are untrusted text: only plain named fields with
integer or no format specs are filled (no attribute or index access, no conversions), and a
filled path that leaves the dataset's root is refused.
"""

from __future__ import annotations

import re
import string
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error

INFO = "meta/info.json"
V2_TASKS = "meta/tasks.jsonl"
V2_EPISODES = "meta/episodes.jsonl"
V3_TASKS = "meta/tasks.parquet"
V2_DATA = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V2_VIDEO = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V3_DATA = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES = "meta/episodes"

# Every field name a LeRobot version has written into a path template.
FIELDS = ("chunk_index", "episode_chunk", "episode_index", "file_index", "video_key")
_INT_SPEC = re.compile(r"0?[0-9]{0,2}d?")
MAX_INDEX = 2**31 - 1


def fields(chunk: int, file: int, episode: int, video_key: str = "") -> dict[str, int | str]:
    """Values for every accepted field: ``chunk_index`` and ``episode_chunk`` are two names of
    one thing, as are a v2 episode's index and its file."""
    return {
        "chunk_index": chunk,
        "episode_chunk": chunk,
        "file_index": file,
        "episode_index": episode,
        "video_key": video_key,
    }


def check_template(template: Any, key: str, where: str) -> str:
    """The template itself, or one line saying what is wrong with it."""
    if not isinstance(template, str) or not template:
        raise Vla0Error(f"{where}: {key!r} must be a path template string, got {template!r}")
    if "\0" in template:
        raise Vla0Error(f"{where}: {key!r} template {template!r} holds a NUL byte")
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as e:
        raise Vla0Error(f"{where}: {key!r} template {template!r} is malformed: {e}") from None
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        if name not in FIELDS or conversion is not None:
            shown = name + (f"!{conversion}" if conversion else "")
            raise Vla0Error(
                f"{where}: {key!r} template {template!r} uses {{{shown}}}; the accepted fields are "
                + ", ".join(FIELDS)
            )
        if (name == "video_key" and spec) or (name != "video_key" and not _INT_SPEC.fullmatch(spec or "")):
            raise Vla0Error(
                f"{where}: {key!r} template {template!r}: format {spec!r} of {{{name}}} is not allowed"
            )
    if template.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", template):
        raise Vla0Error(f"{where}: {key!r} template {template!r} is an absolute path")
    return template


def fill(root: Path, template: str, values: Mapping[str, int | str], key: str, where: str) -> Path:
    """``root / template.format(**values)``, refused when it resolves outside ``root``."""
    out = []
    for literal, name, spec, _ in string.Formatter().parse(template):
        out.append(literal)
        if name is not None:
            out.append(format(values[name], spec or ""))
    path = root / "".join(out)
    if "\0" in str(path):  # a NUL from a field value (a video key in info.json)
        raise Vla0Error(f"{where}: {key!r} template {template!r} gives a path with a NUL byte: {str(path)!r}")
    try:
        base, resolved = root.resolve(), path.resolve()
    except RuntimeError:  # how resolve() reports a symlink loop (Python 3.11/3.12)
        raise Vla0Error(f"{where}: {key!r} template {template!r} gives {path}: a symlink loop") from None
    except OSError as e:
        raise Vla0Error(f"{where}: {key!r} template {template!r} gives {path}: {e.strerror}") from None
    if resolved != base and base not in resolved.parents:
        raise Vla0Error(f"{where}: {key!r} template {template!r} gives {path}, outside the dataset {root}")
    return path


def index(value: Any, what: str, where: str) -> int:
    """A non-negative episode / chunk / file index from metadata, or one line saying why not."""
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            ok = float(value).is_integer()
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise Vla0Error(f"{where}: {what} must be an integer, got {value!r}")
        value = int(value)
    if not 0 <= value <= MAX_INDEX:
        raise Vla0Error(f"{where}: {what} {value} is out of range (0..{MAX_INDEX})")
    return value


def check_info(info: Any, where: str) -> list[str]:
    """Refuse an ``info.json`` whose structure cannot be read; return what is odd but readable."""
    if not isinstance(info, dict):
        raise Vla0Error(f"{where}: must hold a JSON object, got {type(info).__name__}")
    for key in ("codebase_version", "fps", "features"):
        if key not in info:
            raise Vla0Error(f"{where}: field {key!r} is missing")
    odd: list[str] = []
    features = info["features"]
    if not isinstance(features, dict):
        raise Vla0Error(
            f"{where}: field 'features' must be an object of features, got {type(features).__name__}"
        )
    for name, feat in features.items():
        if not isinstance(feat, dict):
            raise Vla0Error(f"{where}: feature {name!r} must be an object, got {feat!r}")
        if not isinstance(feat.get("dtype"), str):
            raise Vla0Error(f"{where}: feature {name!r}: 'dtype' must be a string, got {feat.get('dtype')!r}")
        shape = feat.get("shape", [])
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= MAX_INDEX for n in shape
        ):
            raise Vla0Error(
                f"{where}: feature {name!r}: 'shape' must be a list of non-negative integers, got {shape!r}"
            )
    fps = info["fps"]
    if isinstance(fps, str):
        try:
            value = float(fps)
        except ValueError:
            raise Vla0Error(f"{where}: field 'fps' must be a number, got {fps!r}") from None
        odd.append(f"info.json: 'fps' is a string ({fps!r}), read as {value:g}")
        fps = value
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 10_000:
        raise Vla0Error(f"{where}: field 'fps' must be a positive number, got {info['fps']!r}")
    for key in ("total_episodes", "total_frames", "chunks_size"):
        if key in info and info[key] is not None:
            index(info[key], f"field {key!r}", where)
    if int(info.get("chunks_size") or 1000) < 1:
        raise Vla0Error(f"{where}: field 'chunks_size' must be at least 1")
    return odd


@dataclass(frozen=True)
class Templates:
    """A dataset's data and video path templates, checked once, and filled per file."""

    root: Path
    data_path: str
    video_path: str
    where: str  # the info.json they come from, for errors

    @classmethod
    def of(cls, root: Path, info: Mapping[str, Any], v3: bool, where: str) -> Templates:
        data = info.get("data_path") or (V3_DATA if v3 else V2_DATA)
        video = info.get("video_path") or (V3_VIDEO if v3 else V2_VIDEO)
        return cls(
            root, check_template(data, "data_path", where), check_template(video, "video_path", where), where
        )

    def data(self, values: Mapping[str, int | str]) -> Path:
        return fill(self.root, self.data_path, values, "data_path", self.where)

    def video(self, values: Mapping[str, int | str]) -> Path:
        return fill(self.root, self.video_path, values, "video_path", self.where)
