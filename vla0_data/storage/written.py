"""Objects this process wrote, kept to be read back without a request, within a session.

A conversion's shard task reads the parts its part tasks PUT moments before, often in the same
process; a part is read once for each shard it feeds. Inside :func:`session` (a conversion run
by this process), each object PUT whole (up to ``LARGEST`` bytes) is kept here, within
``CAPACITY`` (least recently used dropped first; one whose PUT is still being made is never
dropped), and forgotten when it is deleted or rewritten by a copy that is not kept. Only this
process's own writes of this session are here, so what it serves is what the store holds: an
output prefix has one writer at a time (its lock), and nothing outlives the session, so a worker
that lives on (a pool's, a Ray cluster's) never serves a part another run has rewritten since.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from vla0_data.storage.blocks import BlockCache
from vla0_data.storage.uri import display

CAPACITY = 4 << 20
LARGEST = 4 << 20
_KEPT = BlockCache(CAPACITY)
_PENDING: dict[str, bytes] = {}  # PUTs still being made (``commit.puts_behind``): never dropped
_LOCK = threading.Lock()
_sessions = 0  # sessions open in this process: writes are kept while there is one


@contextmanager
def session() -> Iterator[None]:
    """Keep this process's writes for the block; all are forgotten when the outermost ends."""
    global _sessions
    with _LOCK:
        _sessions += 1
    try:
        yield
    finally:
        with _LOCK:
            _sessions -= 1
            last = _sessions == 0
        if last:
            clear()


def wrote(location: str, data: bytes) -> None:
    if not _sessions:
        return
    if len(data) <= LARGEST:
        _KEPT.put((display(location),), data, replace=True)
    else:
        forget(location)


def pending(location: str, data: bytes) -> None:
    """``data`` is being PUT to ``location``: read back from here until it is in the store."""
    name = display(location)
    with _LOCK:
        _KEPT.drop(lambda key: key[0] == name)
        _PENDING[name] = data


def made(location: str, data: bytes) -> None:
    """The PUT of ``data`` is done: kept as any other write, unless a later one replaced it."""
    name = display(location)
    with _LOCK:
        if _PENDING.get(name) is data:
            del _PENDING[name]
            if _sessions:
                _KEPT.put((name,), data, replace=True)


def written(location: str) -> bytes | None:
    name = display(location)
    with _LOCK:
        data = _PENDING.get(name)
    return data if data is not None else _KEPT.get((name,))


def forget(location: str) -> None:
    """``location`` and, for a prefix, every object under it."""
    name = display(location)

    def under(key: str) -> bool:
        return key == name or key.startswith(name + "/")

    with _LOCK:
        for key in [k for k in _PENDING if under(k)]:
            del _PENDING[key]
        _KEPT.drop(lambda key: under(key[0]))


def clear() -> None:
    with _LOCK:
        _PENDING.clear()
        _KEPT.clear()
