"""Durable atomic replacement: a file appears whole under its final name, even after power loss.

``os.replace`` alone is atomic against a killed process, not against a crash of the machine:
the rename can reach the disk before the file's data, leaving a complete-looking name over
empty blocks. So the file is flushed before the rename and its folder after it.
``VLA0_FSYNC=0`` turns the flushes off (a scratch folder on tmpfs, or the benchmark baseline).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path


def durable() -> bool:
    return os.environ.get("VLA0_FSYNC", "1") != "0"


def temp_path(path: str | os.PathLike[str]) -> Path:
    """A temporary name beside ``path``, unique to this process on this machine (two writers
    never share one, not even two Ray workers of one pid on two nodes of a shared folder)."""
    p = Path(path)
    return p.with_name(f".{p.name}.{_HOST}.{os.getpid()}.tmp")


_HOST = socket.gethostname().replace(os.sep, "_")


def remove_temps(folder: str | os.PathLike[str]) -> None:
    """Remove what writers that died left under :func:`temp_path` names in ``folder`` (a Ray
    task whose node was lost mid-write; its retry wrote the file whole under another)."""
    for p in Path(folder).glob(".*.tmp"):
        p.unlink(missing_ok=True)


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
