"""Writing an output to object storage, where there is no atomic rename.

One PUT is atomic per object: an object is either absent or whole. An output's manifest is
its commit point: readers refuse a prefix without one, so no reader sees a half-written output.
Before the manifest goes up, objects under the prefix that the new output does not hold (shards
of an interrupted run with another config) are deleted, and the lock is checked to be still
this run's.

A conversion writes its parts and shards into the prefix directly, each from the task that
makes it (:func:`put_file`, :func:`put_bytes`; see :mod:`vla0_data.convert.remote`). An export
is built in a local staging folder by the same code that writes local outputs, then published
(:func:`staged`, :func:`publish`): every file PUT under its final name, the manifest last. The
staging folder is kept when a run fails or is killed (``VLA0_STAGING_DIR``, by default
``~/.cache/vla0-data/staging``, one folder per output URI), so the rerun resumes the local build;
objects already published are kept when their size and sha256 match the local file. The staging
folder is removed once the manifest is published.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import queue
import shutil
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vla0_data.storage import uri as _uri
from vla0_data.storage import written
from vla0_data.storage.errors import storage_errors
from vla0_data.storage.lock import LOCK, PrefixLock

BLOCK = 8 << 20


def staging_dir(location: str) -> Path:
    """The local folder an output for ``location`` is built in (the same for every rerun)."""
    base = os.environ.get("VLA0_STAGING_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "vla0-data", "staging"
    )
    key = hashlib.sha256(_uri.display(location).encode()).hexdigest()[:16]
    return Path(base) / f"{_uri.name(location)}-{key}"


@dataclass
class Published:
    uploaded: int = 0
    kept: int = 0  # already there with the same size and sha256 (a resumed run)
    deleted: int = 0  # stale objects of another output under the prefix


def _sha256_local(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(BLOCK), b""):
            h.update(block)
    return h.hexdigest()


def sha256_of_object(fs: Any, key: str) -> str:
    """An object's sha256, read as a stream in blocks (memory holds one block)."""
    h = hashlib.sha256()
    with fs.open_input_stream(key) as f:
        while block := f.read(BLOCK):
            h.update(block)
    return h.hexdigest()


def put_file(local: Path, location: str) -> None:
    """One file as one object (whole or absent); a small one kept for reading back."""
    from pyarrow.fs import LocalFileSystem, copy_files

    from vla0_data.storage.registry import filesystem

    if local.stat().st_size <= written.LARGEST:
        put_bytes(local.read_bytes(), location)
        return
    fs, key = filesystem(location)
    written.forget(location)
    with storage_errors(location):
        copy_files(str(local), key, source_filesystem=LocalFileSystem(), destination_filesystem=fs)


def put_bytes(data: bytes, location: str) -> None:
    """A small object, written whole, and kept for reading back (``storage.written``); inside
    :func:`puts_behind`, written by its thread while the caller goes on."""
    behind = _BEHIND.get()
    written.forget(location)
    if behind is None or len(data) > written.LARGEST:
        _put(data, location)
        written.wrote(location, data)
        return
    behind.submit(data, location)


def _put(data: bytes, location: str) -> None:
    from vla0_data.storage.registry import filesystem

    fs, key = filesystem(location)
    with storage_errors(location), fs.open_output_stream(key) as f:
        f.write(data)


class _Behind:
    """One thread making the PUTs in the order they were asked for (a part before the metadata
    that says it is complete), at most ``depth`` waiting (memory: that many small objects).
    After a failure the rest are not made; the first failure is raised at :meth:`close`."""

    def __init__(self, depth: int) -> None:
        self._queue: queue.Queue[tuple[bytes, str] | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="vla0-put-behind", daemon=True)
        self._thread.start()

    def submit(self, data: bytes, location: str) -> None:
        if self._error is not None:
            raise self._error
        written.pending(location, data)  # readable here at once, as if it were in the store
        self._queue.put((data, location))

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            data, location = item
            if self._error is None:
                try:
                    _put(data, location)
                    written.made(location, data)
                    continue
                except BaseException as e:  # raised in the caller's thread, at close
                    self._error = e
            written.forget(location)  # not in the store: not to be read back either

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        if self._error is not None:
            raise self._error


_BEHIND: ContextVar[_Behind | None] = ContextVar("vla0_data_puts_behind", default=None)


@contextmanager
def puts_behind(depth: int = 2) -> Iterator[None]:
    """Within the block, this thread's small PUTs (:func:`put_bytes`, :func:`put_file`) are made
    by a thread of their own, in order, while this one goes on encoding: on one worker, each
    PUT's round trip would otherwise wait in line with the work. Every PUT is made (or has
    failed, and the first failure is raised) when the block ends, so what follows (the parts'
    metadata read back, the manifest) finds them in the store. A killed process loses the PUTs
    still waiting, never their order: a part's metadata is never there without the part."""
    if _BEHIND.get() is not None:
        yield
        return
    behind = _Behind(depth)
    token = _BEHIND.set(behind)
    try:
        yield
    except BaseException:
        with suppress(BaseException):  # what was made before the failure stays made
            behind.close()
        raise
    finally:
        _BEHIND.reset(token)
    behind.close()


def remote_files(location: str) -> dict[str, Any]:
    """Relative name -> FileInfo of every object under the prefix."""
    from pyarrow.fs import FileSelector, FileType

    from vla0_data.storage.registry import filesystem

    fs, base = filesystem(location)
    with storage_errors(location):
        infos = fs.get_file_info(FileSelector(base, recursive=True, allow_not_found=True))
    return {i.path[len(base) :].lstrip("/"): i for i in infos if i.type == FileType.File}


def publish(
    staging: Path, location: str, commit_name: str, lock: PrefixLock | None, keep: Callable[[str], bool]
) -> Published:
    """Upload ``staging`` to ``location``: every file but ``commit_name``, verified or PUT, then
    the stale objects deleted (those for which ``keep`` is false), then ``commit_name`` last."""
    from vla0_data.storage.registry import filesystem

    fs, _ = filesystem(location)
    done = Published()
    there = remote_files(location)
    local = sorted(p for p in staging.rglob("*") if p.is_file() and not p.name.startswith("."))
    names = {p.relative_to(staging).as_posix(): p for p in local}
    for rel, p in names.items():
        if rel == commit_name:
            continue
        info = there.get(rel)
        target = _uri.child(location, rel)
        with storage_errors(target):
            if (
                info is not None
                and info.size == p.stat().st_size
                and sha256_of_object(fs, info.path) == _sha256_local(p)
            ):
                done.kept += 1
                continue
        put_file(p, target)
        done.uploaded += 1
    done.deleted = delete_objects(location, lambda rel: rel not in names and not keep(rel), there)
    if lock is not None:
        lock.check()
    put_file(names[commit_name], _uri.child(location, commit_name))
    done.uploaded += 1
    return done


@contextmanager
def staged(location: str, what: str) -> Iterator[tuple[Path, PrefixLock]]:
    """Hold the prefix's lock and a staging folder for building an output for ``location``; the
    folder is removed on success and kept (for the rerun to resume) on failure, unless it is
    empty: a run refused before it built anything leaves nothing behind."""
    folder = staging_dir(location)
    with PrefixLock(location, what) as lock:
        folder.mkdir(parents=True, exist_ok=True)
        try:
            yield folder, lock
        except BaseException:
            with contextlib.suppress(OSError):  # not empty: kept for the rerun
                folder.rmdir()
            raise
    shutil.rmtree(folder, ignore_errors=True)


def delete_objects(location: str, which: Callable[[str], bool], there: dict[str, Any] | None = None) -> int:
    """Delete every object under the prefix whose relative name ``which`` accepts (never the
    lock); how many. ``there``: the prefix's listing (:func:`remote_files`), when the caller has it."""
    from vla0_data.storage.registry import filesystem

    fs, _ = filesystem(location)
    gone = 0
    for rel, info in (remote_files(location) if there is None else there).items():
        if rel != LOCK and which(rel):
            written.forget(_uri.child(location, rel))
            with storage_errors(_uri.child(location, rel)):
                fs.delete_file(info.path)
            gone += 1
    return gone


def delete_prefix(location: str) -> None:
    """Every object under the prefix, in as few requests as the store allows."""
    from pyarrow.fs import FileType

    from vla0_data.storage.registry import filesystem

    fs, key = filesystem(location)
    written.forget(location)
    with storage_errors(location):
        if fs.get_file_info(key).type == FileType.Directory:
            fs.delete_dir(key)


def delete_object(location: str) -> None:
    from pyarrow.fs import FileType

    from vla0_data.storage.registry import filesystem

    fs, key = filesystem(location)
    written.forget(location)
    with storage_errors(location):
        if fs.get_file_info(key).type == FileType.File:
            fs.delete_file(key)


@contextmanager
def written_to(location: str | os.PathLike[str]) -> Iterator[Path]:
    """A local path to write one file for ``location``: the path itself, or for a URI a temporary
    file that becomes the object (whole) when the block ends without error."""
    import tempfile

    if not _uri.is_uri(str(location)):
        yield Path(location)
        return
    with tempfile.TemporaryDirectory(prefix="vla0-put-") as d:
        local = Path(d) / _uri.name(str(location))
        yield local
        put_file(local, str(location))
