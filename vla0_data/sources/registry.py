"""The recording formats: one registration each, consulted by everything that names, detects or
opens a recording (``detect_format``, ``open_recording``, spec resolution, ``inspect``,
``suggest``, ``stats`` and the commands' help).

A format is a :class:`RecordingFormat`: its name (the pipeline spec's ``format``), how it
recognises a file or a folder, and how it opens one into a
:class:`~vla0_data.sources.model.Recording`. The built-in ones (``lerobot``, ``rosbag``,
``mcap``) are registered by :mod:`vla0_data.sources.formats`; another is one module with its
reader and one :func:`register` call. Detection asks the formats in registration order.

This module and the built-in entries import no reader: the command line builds its help from
them without the cost of numpy or a bag library.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vla0_data.errors import Vla0Error

if TYPE_CHECKING:
    from vla0_data.sources.model import Recording

AUTO = "auto"  # the spec's format when it is detected from the path


@dataclass(frozen=True)
class RecordingFormat:
    """One recording format: its name, how a path is recognised as one, how it opens."""

    name: str  # the pipeline spec's ``format`` (lower case, no spaces)
    label: str  # what its recordings are called in messages and help: "LeRobot datasets"
    open: Callable[[str | os.PathLike[str], tuple[str, ...]], Recording]  # (path, msg_files)
    claims_file: Callable[[Path], bool] | None = None  # a (non-empty) file of this format?
    claims_folder: Callable[[Path], bool] | None = None  # a folder of this format?
    suffixes: tuple[str, ...] = ()  # the file suffixes it reads, lower case, with the dot
    folder: str = ""  # what marks a folder of it, for messages: "a LeRobot dataset (meta/info.json)"
    own_spec: bool = False  # it carries a pipeline spec of its own (Recording.default_spec)
    # Whether cameras decide which ticks survive (a bag's camera message times do): when not, the
    # stats scan reads its recordings without cameras, and a missing video does not stop it.
    cameras_decide_frames: bool = True
    # Whether it opens into a message recording (planning.read_streams), whose scan several
    # workers can share, each reading one log-time window.
    scans_in_windows: bool = False

    def claims(self, p: Path) -> bool:
        """Whether this format reads ``p`` (an existing path)."""
        test = self.claims_folder if p.is_dir() else self.claims_file
        return test is not None and test(p)


FORMATS: dict[str, RecordingFormat] = {}


def register(fmt: RecordingFormat) -> RecordingFormat:
    """Add ``fmt``: from now on it is detected, opened and offered like the built-in ones."""
    if fmt.name == AUTO or not fmt.name.isidentifier() or fmt.name != fmt.name.lower():
        raise ValueError(f"a format name is a lower-case identifier other than {AUTO!r}, got {fmt.name!r}")
    if fmt.name in FORMATS:
        raise ValueError(f"format {fmt.name!r} is already registered")
    FORMATS[fmt.name] = fmt
    return fmt


def unregister(name: str) -> None:
    """Remove a registered format (a test's own, when it is done)."""
    FORMATS.pop(name, None)


def names() -> list[str]:
    """Every format name, in registration order."""
    return list(FORMATS)


def get(name: str) -> RecordingFormat:
    """The format registered as ``name``, or a refusal listing those that are."""
    try:
        return FORMATS[name]
    except KeyError:
        raise Vla0Error(f"unknown recording format {name!r}; use {_or([AUTO, *FORMATS])}") from None


def check_name(name: str) -> None:
    """Refuse a spec ``format`` that is neither ``auto`` nor a registered format."""
    if name != AUTO:
        get(name)


def suffixes() -> list[str]:
    """Every file suffix some format reads, in registration order, each once."""
    return list(dict.fromkeys(s for f in FORMATS.values() for s in f.suffixes))


def folders() -> list[str]:
    """What marks a folder of each format that reads folders."""
    return [f.folder for f in FORMATS.values() if f.claims_folder is not None and f.folder]


def labels() -> str:
    """The registered formats for a help text: ``ROS bags (.bag, .db3, bag folder), ...``."""
    return ", ".join(f.label for f in FORMATS.values())


def without_own_spec() -> str:
    """The formats that need a pipeline spec, for a message: ``ROS bags and MCAP files``."""
    return _or([f.label for f in FORMATS.values() if not f.own_spec], " and ")


def detect(p: Path) -> str:
    """The name of the first format that claims ``p`` (an existing, non-empty path)."""
    if p.is_dir():
        for f in FORMATS.values():
            if f.claims_folder is not None and f.claims_folder(p):
                return f.name
        raise Vla0Error(f"{p}: not {' nor '.join(folders()) or 'a recording folder'}")
    suffix = p.suffix.lower()
    for f in FORMATS.values():
        if f.claims_file is not None and f.claims_file(p):
            return f.name
    raise Vla0Error(
        f"{p}: unknown recording type {suffix or '(no suffix)'}; expected {', '.join(suffixes())} or a folder"
    )


def _or(items: Sequence[str], last: str = " or ") -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + last + items[-1]


from vla0_data.sources import formats as _builtin  # noqa: E402,F401  (the built-in formats register)
