"""Episode ids as doctor lists them and ``[filter] keep`` and task maps name them: ``ep3`` (the
fourth episode of the only source), or ``SOURCE/ep3`` where SOURCE is the source's name in the
shards (its file or folder name, with parents where two would clash)."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence

from vla0_data.errors import CurationError

_EP = re.compile(r"^(?:(?P<source>.+)/)?ep(?P<index>\d+)$")


def episode_id(source_name: str, local: int, single: bool) -> str:
    return f"ep{local}" if single else f"{source_name}/ep{local}"


def source_of(key: str, names: Sequence[str], paths: Sequence[str]) -> int | None:
    """The source a key names whole (its name, or its path as given or absolute)."""
    for k, (n, p) in enumerate(zip(names, paths, strict=True)):
        if key in (n, p, os.path.abspath(p)):
            return k
    return None


def parse_episode(key: str, names: Sequence[str]) -> tuple[int, int] | None:
    """(source, local index) of an episode id, or None when ``key`` is not one."""
    m = _EP.match(key)
    if m is None:
        return None
    src = m.group("source")
    if src is None:
        return (0, int(m.group("index"))) if len(names) == 1 else None
    return (names.index(src), int(m.group("index"))) if src in names else None


def check_keys(
    keys: Sequence[str], names: Sequence[str], paths: Sequence[str], what: str, sources_ok: bool
) -> None:
    """Refuse, before anything is read, a key that names no source (nor an episode id of one)."""
    for key in keys:
        if parse_episode(key, names) is not None or (sources_ok and source_of(key, names, paths) is not None):
            continue
        hint = " (with several sources, name an episode SOURCE/epN)" if len(names) > 1 else ""
        known = ", ".join(names)
        raise CurationError(f"{what}: {key!r} names no episode id or source{hint}; the sources are {known}")


def check_episodes(keys: Sequence[str], names: Sequence[str], counts: Sequence[int], what: str) -> None:
    """Refuse, once every source is read, an episode id past its source's episodes."""
    for key in keys:
        parsed = parse_episode(key, names)
        if parsed is not None and parsed[1] >= counts[parsed[0]]:
            raise CurationError(
                f"{what}: episode {key!r} does not exist: "
                f"{names[parsed[0]]} has {counts[parsed[0]]} episode(s)"
            )
