"""Durable atomic replacement: a file appears whole under its final name, even after power loss.

``os.replace`` alone is atomic against a killed process, not against a crash of the machine:
the rename can reach the disk before the file's data, leaving a complete-looking name over
empty blocks. So the file is flushed before the rename and its folder after it.
``VLA0_FSYNC=0`` turns the flushes off (a scratch folder on tmpfs, or the benchmark baseline).
"""

from __future__ import annotations

import os
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_TEMP_NAME = re.compile(r"^\..+\.\d+\.tmp$")


def durable() -> bool:
    return os.environ.get("VLA0_FSYNC", "1") != "0"


def temp_path(path: str | os.PathLike[str]) -> Path:
    """A temporary name beside ``path``, unique to this process on this machine (two writers
    never share one, not even two Ray workers of one pid on two nodes of a shared folder)."""
    p = Path(path)
    return p.with_name(f".{p.name}.{_HOST}.{os.getpid()}.tmp")


_HOST = socket.gethostname().replace(os.sep, "_")


def is_temp_name(name: str) -> bool:
    """Whether ``name`` is one :func:`temp_path` gives (``.NAME.HOST.PID.tmp``): a file a writer had not
    finished, which a killed run leaves behind and the next one (holding the folder's lock) removes."""
    return _TEMP_NAME.match(name) is not None


def remove_temps(folder: str | os.PathLike[str]) -> int:
    """Remove every temporary file (:func:`is_temp_name`) under ``folder``, in its subfolders too;
    how many there were. Only where no live writer owns them: a folder this process holds the
    lock of, before it starts writing, or once its writers are done (a Ray task whose node was
    lost mid-write, whose retry wrote the file whole under another name)."""
    root = Path(folder)
    if not root.is_dir():
        return 0
    gone = 0
    for p in root.rglob(".*.tmp"):
        if p.is_file() and is_temp_name(p.name):
            p.unlink(missing_ok=True)
            gone += 1
    return gone


def fsync_dir(folder: str | os.PathLike[str]) -> None:
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_durably(tmp: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    """``os.replace(tmp, dst)`` with ``tmp``'s data and the new name on disk when it returns."""
    if durable():
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    os.replace(tmp, dst)
    if durable():
        fsync_dir(Path(dst).parent)


@contextmanager
def written(path: str | os.PathLike[str]) -> Iterator[Path]:
    """``with written(path) as tmp:`` write ``tmp``; when the block ends it is renamed durably to
    ``path``, and when it fails (a full disk, ``ulimit -f``, an interrupt) it is removed: no
    half-written file is left under either name. A folder at ``path`` is refused before
    anything is written; the folder it goes in is made where it is missing."""
    if Path(path).is_dir():
        from vla0_data.errors import Vla0Error

        raise Vla0Error(f"{path} is a folder; give the name of a file to write")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        yield tmp
        replace_durably(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
