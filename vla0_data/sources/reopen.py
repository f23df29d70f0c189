"""The recording this process last reopened, kept for the next part of the same file.

A long episode is written in parts, and each part's task reopens its file in whichever worker
runs it: for a ROS 2 bag that is its metadata read and its message definitions parsed again, a
fortieth of a second each time. A worker usually gets the next part of the same file, so it keeps
the last one open. It is handed out again only while the file (every file of a bag folder) has
the same size, modification time and inode: a bag rewritten in place, between two conversions
in a long-lived pool, is read afresh. Nothing is closed here; a recording still held by an
episode stays usable after another one replaces it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

_Identity = tuple[tuple[str, int, int, int], ...]
_LAST: dict[tuple[str, str, tuple[str, ...]], tuple[_Identity, Any]] = {}


def _identity(path: str) -> _Identity | None:
    from vla0_data.storage.uri import is_uri

    if is_uri(path):
        return _remote_identity(path)
    p = Path(path)
    try:
        entries = [p, *sorted(p.iterdir())] if p.is_dir() else [p]
        return tuple((str(e), *_stamp(e.stat())) for e in entries)
    except OSError:  # gone, or unreadable: opening it reports why
        return None


def _remote_identity(uri: str) -> _Identity | None:
    """An object's (a prefix's objects') size and modification time: what a rewrite changes."""
    from vla0_data.errors import Vla0Error
    from vla0_data.storage.rpath import RemotePath

    try:
        p = RemotePath(uri)
        # a folder (a ROS 2 bag) is one listing; an object, that empty listing and a HEAD
        entries = [e for e in p.rglob("*") if not e.is_dir()] or [p]
        return tuple((str(e), *_stamp(e.stat())) for e in entries)
    except (OSError, Vla0Error):
        return None


def _stamp(st: Any) -> tuple[int, int, int]:
    return st.st_size, st.st_mtime_ns, st.st_ino


def reopen_recording(path: str, fmt: str, msg_files: Sequence[str]) -> Any:
    """:func:`vla0_data.sources.open_recording`, or the recording it last gave for these
    arguments while the file is unchanged."""
    from vla0_data.sources import open_recording

    key = (str(path), fmt, tuple(msg_files))
    ident = _identity(key[0])
    last = _LAST.get(key)
    if ident is not None and last is not None and last[0] == ident:
        return last[1]
    rec = open_recording(path, fmt, msg_files)
    _LAST.clear()
    if ident is not None:
        _LAST[key] = (ident, rec)
    return rec
