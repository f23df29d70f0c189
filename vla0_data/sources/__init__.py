"""Recording sources: one facade over every registered recording format.

``open_recording(path)`` detects the format and returns a :class:`~vla0_data.sources.model.Recording`:
``streams()`` (what is in it) and ``episodes(spec)`` (lazily read, aligned episodes).

The formats are registered in ``registry`` (the built-in ones in ``formats``): message recordings
(``messages``) read any :class:`~vla0_data.sources.backend.Backend`, ``rosbags_backend`` (ROS 1/ROS 2
bags) or ``mcap_backend`` (non-ROS MCAP); LeRobot datasets have their own reader (``lerobot/``).

Importing this package loads no reader: the names below load on first use, so the command line
and a bag's conversion import only what they read.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from vla0_data.errors import Vla0Error
from vla0_data.io.folders import MANIFEST, WORK
from vla0_data.io.paths import check_recording_path
from vla0_data.sources import registry
from vla0_data.storage.rpath import list_in_look, one_look, path_of
from vla0_data.storage.uri import display

if TYPE_CHECKING:
    from vla0_data.sources.backend import RecordingError
    from vla0_data.sources.lerobot import LeRobotRecording
    from vla0_data.sources.messages import MessageRecording
    from vla0_data.sources.model import Drops, Episode, Frame, Recording, StreamInfo

_LAZY = {
    "Drops": "vla0_data.sources.model",
    "Episode": "vla0_data.sources.model",
    "Frame": "vla0_data.sources.model",
    "Recording": "vla0_data.sources.model",
    "StreamInfo": "vla0_data.sources.model",
    "RecordingError": "vla0_data.sources.backend",
    "MessageRecording": "vla0_data.sources.messages",
    "LeRobotRecording": "vla0_data.sources.lerobot",
}


def __getattr__(name: str) -> Any:
    """The model and the readers load on first use (numpy, a bag library, pyarrow)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@contextmanager
def naming(path: str | os.PathLike[str]) -> Iterator[None]:
    """Every error raised while reading recording ``path`` names it (readers name the topic,
    message or field; this adds the file where they did not)."""
    try:
        yield
    except Vla0Error as e:
        shown = display(str(path))  # a URI as errors name it: without the options it travels with
        if str(path) in str(e) or shown in str(e):
            raise
        raise type(e)(f"{shown}: {e}") from None  # the same kind of error (a refusal stays one)


def detect_format(path: str | os.PathLike[str]) -> str:
    """The registered format that claims ``path`` (``lerobot``, ``rosbag``, ``mcap`` (non-ROS
    MCAP), ...), from the path and file header; a shards folder is refused by name. A URI
    (``s3://...``) is looked at in its storage: one lookup of the path, one listing of a folder."""
    p = path_of(path)
    with one_look():
        check_recording_path(p)  # present, and no FIFO, NUL byte or symlink loop (a URI: in its storage)
        if p.is_dir():
            list_in_look(p)  # in storage: it answers the lookups below, and the formats' own
            if (p / MANIFEST).exists():
                raise Vla0Error(f"{p}: a vla0-data shards folder ({MANIFEST}), not a recording")
            if (p / WORK).is_dir():
                raise Vla0Error(f"{p}: conversion not finished: no {MANIFEST}; rerun convert (it resumes)")
        elif p.stat().st_size == 0:
            raise Vla0Error(f"{p}: empty file")
        return registry.detect(p)


def open_recording(
    path: str | os.PathLike[str], fmt: str = "auto", msg_files: Sequence[str] = ()
) -> Recording:
    """The recording at ``path``, read by the format ``fmt`` names (detected when ``auto``); a
    format that cannot read what the path is, is refused naming both. In object storage, every
    object is looked up once for the whole opening (``one_look``)."""
    with one_look():
        return _open_recording(path, fmt, msg_files)


def _open_recording(path: str | os.PathLike[str], fmt: str, msg_files: Sequence[str]) -> Recording:
    check_recording_path(path)
    if fmt == registry.AUTO:
        return registry.get(detect_format(path)).open(path, tuple(msg_files))
    asked = registry.get(fmt)
    if path_of(path).exists() and not asked.claims(path_of(path)):
        try:
            found = detect_format(path)
        except Vla0Error:  # nothing else claims it either: let the reader asked for try
            found = fmt
        if found != fmt:
            raise Vla0Error(
                f"{path}: the pipeline spec asks for format {fmt!r} ({asked.label}), but this is "
                f'{found!r} ({registry.get(found).label}); set format = {found!r} (or "auto") in the '
                "spec, or use a spec written for it"
            )
    return asked.open(path, tuple(msg_files))


__all__ = [
    "Drops",
    "Episode",
    "Frame",
    "LeRobotRecording",
    "MessageRecording",
    "Recording",
    "RecordingError",
    "StreamInfo",
    "detect_format",
    "naming",
    "open_recording",
]
