"""A read-only, ``pathlib``-like view of an object or prefix in object storage.

Readers written against paths take it where they would take a ``Path``: rosbags' readers
(whose ``RPath`` protocol it implements: ROS 1 bags, ROS 2 MCAP storage, and ROS 2 sqlite3
storage through its apsw VFS), the MCAP reader, the LeRobot reader's metadata, parquet and
video access. ``open()`` gives a buffered, seekable file whose reads are ranged GETs of whole
blocks, kept in the process's block cache (``storage.blocks``): nothing is downloaded whole.
"""

from __future__ import annotations

import fnmatch
import io
import posixpath
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from vla0_data.storage import uri as _uri
from vla0_data.storage.errors import storage_errors

READ_BUFFER = 64 << 10  # small reads are served from this much, copied out of a cached block


@dataclass(frozen=True)
class Stat:
    st_size: int
    st_mtime_ns: int
    st_ino: int = 0


class RemotePath:
    def __init__(self, location: str) -> None:
        self.uri = location
        self._scheme, self._key, self._opts = _uri.split(location)
        # its FileInfo, from the listing that found it or the first look: one object, one HEAD
        # request per RemotePath (readers ask exists/is_dir/stat/open of the same path in turn)
        self._listed: Any = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_listed": None}

    # --- names -------------------------------------------------------------------------------
    def __str__(self) -> str:
        return _uri.display(self.uri)

    def __repr__(self) -> str:
        return f"RemotePath({str(self)!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RemotePath) and other.uri == self.uri

    def __hash__(self) -> int:
        return hash(self.uri)

    def __lt__(self, other: RemotePath) -> bool:
        return self._key < other._key

    def _at(self, key: str) -> RemotePath:
        return RemotePath(_uri.join(self._scheme, key, self._opts))

    def __truediv__(self, name: Any) -> RemotePath:
        return self.joinpath(name)

    def joinpath(self, *names: Any) -> RemotePath:
        key = "/".join([self._key, *(str(n).strip("/") for n in names if str(n))])
        return self._at(key)

    @property
    def name(self) -> str:
        return self._key.rsplit("/", 1)[-1]

    @property
    def suffix(self) -> str:
        return PurePosixPath(self.name).suffix

    @property
    def stem(self) -> str:
        return PurePosixPath(self.name).stem

    @property
    def parts(self) -> tuple[str, ...]:
        return (f"{self._scheme}://", *self._key.split("/"))

    @property
    def parent(self) -> RemotePath:
        return self._at(self._key.rsplit("/", 1)[0]) if "/" in self._key else self

    @property
    def parents(self) -> list[RemotePath]:
        out, p = [], self
        while p.parent != p:
            p = p.parent
            out.append(p)
        return out

    def with_suffix(self, suffix: str) -> RemotePath:
        return self.parent / f"{self.stem}{suffix}"

    def resolve(self) -> RemotePath:
        return self._at(posixpath.normpath(self._key))

    def relative_to(self, other: RemotePath) -> PurePosixPath:
        if not self._key.startswith(other._key + "/") and self._key != other._key:
            raise ValueError(f"{self} is not under {other}")
        return PurePosixPath(self._key[len(other._key) :].lstrip("/") or ".")

    # --- the store ---------------------------------------------------------------------------
    def arrow(self) -> tuple[Any, str]:
        """(pyarrow filesystem, path in it), for pyarrow's readers."""
        from vla0_data.storage.registry import filesystem

        return filesystem(self.uri)

    def _memo(self) -> dict[Any, Any] | None:
        """Where this path's lookups are kept: the run's, for a path under a source it holds
        (:func:`sources_held`), else the current look's (None outside one)."""
        held = _HELD.get()
        if held is not None and any(
            self._scheme == scheme
            and self._opts == opts
            and (self._key == key or self._key.startswith(key + "/"))
            for scheme, key, opts in held[0]
        ):
            return held[1]
        return _LOOK.get()

    def _info(self) -> Any:
        if self._listed is None:
            memo = self._memo()
            self._listed = None if memo is None else self._looked_up(memo)
            if self._listed is None:
                fs, path = self.arrow()
                with storage_errors(self.uri):
                    self._listed = fs.get_file_info(path)
                if memo is not None:
                    memo[self.uri] = self._listed
        return self._listed

    def exists(self) -> bool:
        from pyarrow.fs import FileType

        return self._info().type != FileType.NotFound

    def is_dir(self) -> bool:
        from pyarrow.fs import FileType

        return self._info().type == FileType.Directory

    def is_file(self) -> bool:
        from pyarrow.fs import FileType

        return self._info().type == FileType.File

    def stat(self, *, follow_symlinks: bool = True) -> Stat:
        from pyarrow.fs import FileType

        info = self._info()
        if info.type == FileType.NotFound:
            raise FileNotFoundError(f"{self}: no such object")
        return Stat(int(info.size or 0), int(info.mtime_ns or 0))

    def open(self, mode: str = "rb", *args: Any, **kwargs: Any) -> io.BufferedReader:
        from vla0_data.storage import written
        from vla0_data.storage.blocks import BlockFile

        if mode not in ("r", "rb"):
            raise PermissionError(f"{self}: opened read-only")
        kept = written.written(self.uri)
        if kept is not None:
            buffered = io.BufferedReader(io.BytesIO(kept))  # type: ignore[arg-type]
            return io.TextIOWrapper(buffered) if mode == "r" else buffered  # type: ignore[return-value]
        with storage_errors(self.uri):
            st = self.stat()
        fs, path = self.arrow()
        name = _uri.display(self.uri)
        blocks = BlockFile(lambda: fs.open_input_file(path), name, st.st_size, st.st_mtime_ns)
        buffered = io.BufferedReader(blocks, READ_BUFFER)
        return io.TextIOWrapper(buffered) if mode == "r" else buffered  # type: ignore[return-value]

    def read_bytes(self) -> bytes:
        with self.open() as f:
            return f.read()

    def read_text(self, encoding: str | None = None) -> str:
        return self.read_bytes().decode(encoding or "utf-8")

    def _looked_up(self, memo: dict[Any, Any]) -> Any:
        """This path's FileInfo as the current look knows it, or None: its own lookup, or a
        listing of a folder above it (what a listing does not hold is not there)."""
        from pyarrow.fs import FileInfo, FileType

        hit = memo.get(self.uri)
        if hit is not None:
            return hit
        child = self
        for folder in self.parents:  # the nearest first
            listing = memo.get(("ls", folder.uri))
            if listing is not None:
                entry = listing.get(child.name)
                if entry is not None and child is self:
                    return entry
                if entry is not None and entry.type == FileType.Directory:
                    return None  # in a folder this look has not listed
                return FileInfo(self.arrow()[1], FileType.NotFound)
            known = memo.get(folder.uri)
            if known is not None and known.type in (FileType.NotFound, FileType.File):
                return FileInfo(self.arrow()[1], FileType.NotFound)
            child = folder
        return None

    def _list(self, recursive: bool) -> list[Any]:
        from pyarrow.fs import FileSelector, FileType

        memo = self._memo()
        if memo is not None:
            flat = memo.get(("ls", self.uri))
            nested = flat is not None and any(i.type == FileType.Directory for i in flat.values())
            if flat is not None and not (recursive and nested):
                return list(flat.values())  # a folder with no folders in it: its listing is its tree
            if recursive and ("tree", self.uri) in memo:
                return memo[("tree", self.uri)]
        fs, path = self.arrow()
        with storage_errors(self.uri):
            infos = fs.get_file_info(FileSelector(path, recursive=recursive, allow_not_found=True))
        if memo is not None:
            memo[("tree", self.uri) if recursive else ("ls", self.uri)] = (
                infos if recursive else {i.base_name: i for i in infos}
            )
            for info in infos:
                memo.setdefault(self._at(info.path).uri, info)
        return infos

    def _found(self, info: Any) -> RemotePath:
        p = self._at(info.path)
        p._listed = info
        return p

    def iterdir(self) -> Iterator[RemotePath]:
        return iter(sorted(self._found(i) for i in self._list(False)))

    def glob(self, pattern: str) -> Iterator[RemotePath]:
        """Matches of a relative pattern, one path part per pattern part."""
        depth = pattern.count("/") + 1
        hits = []
        for info in self._list(depth > 1):
            rel = info.path[len(self._key) :].lstrip("/")
            if rel.count("/") == depth - 1 and all(
                fnmatch.fnmatchcase(a, b) for a, b in zip(rel.split("/"), pattern.split("/"), strict=True)
            ):
                hits.append(self._found(info))
        return iter(sorted(hits))

    def rglob(self, pattern: str) -> Iterator[RemotePath]:
        return iter(
            sorted(self._found(i) for i in self._list(True) if fnmatch.fnmatchcase(i.base_name, pattern))
        )


_LOOK: ContextVar[dict[str, Any] | None] = ContextVar("vla0_data_one_look", default=None)


@contextmanager
def one_look() -> Iterator[None]:
    """Within the block, the paths of one URI share one lookup: opening a recording asks after
    the same objects through fresh paths (the format's sniff, the reader's checks, the reader
    itself), and each would be a request. A folder listed in the block answers for what is in it
    (anything its listing does not hold is not there), so a listing replaces the lookups of the
    objects in it (two requests each for one that is missing). For a short, read-only look only:
    what changes in the store meanwhile is not seen."""
    token = _LOOK.set({}) if _LOOK.get() is None else None
    try:
        yield
    finally:
        if token is not None:
            _LOOK.reset(token)


_HELD: ContextVar[tuple[tuple[tuple[str, str, dict[str, str]], ...], dict[Any, Any]] | None] = ContextVar(
    "vla0_data_sources_held", default=None
)


@contextmanager
def sources_held(locations: Sequence[Any]) -> Iterator[None]:
    """Within the block, every object and folder under ``locations`` (a run's sources) is looked
    up in storage once, whatever looks come and go: the run checks its sources, then scans and
    reads each recording, and each phase opens it afresh (a lookup of the recording, a listing
    of its folder, a lookup of each file the reader opens: five requests a recording a phase).
    For inputs a run only reads: a run never writes under its sources (its output may not lie in
    one), and what changes there meanwhile is not seen. Local paths are not held."""
    held = tuple(
        (p._scheme, p._key.rstrip("/"), p._opts)
        for p in (path_of(loc) for loc in locations)
        if isinstance(p, RemotePath)
    )
    token = _HELD.set((held, {})) if held else None
    try:
        yield
    finally:
        if token is not None:
            _HELD.reset(token)


def list_in_look(path: Any) -> None:
    """Within :func:`one_look` (or under a source :func:`sources_held` holds), list the folder
    ``path`` in storage now: one request answers the lookups of every object in it that follow.
    Elsewhere (a local path, no look), nothing."""
    if isinstance(path, RemotePath) and path._memo() is not None:
        path._list(False)


def path_of(location: Any) -> Any:
    """A ``Path`` for a local location, a :class:`RemotePath` for a URI (one already is as it is)."""
    from pathlib import Path

    if isinstance(location, RemotePath):
        return location
    return RemotePath(location) if _uri.is_uri(location) else Path(location)


def arrow_source(path: Any) -> tuple[Any, Any]:
    """(source, filesystem) for pyarrow's readers: a local path with no filesystem (as before),
    a remote one (a :class:`RemotePath` or a URI string) as its path in its filesystem."""
    if isinstance(path, str) and _uri.is_uri(path):
        path = RemotePath(path)
    if isinstance(path, RemotePath):
        fs, key = path.arrow()
        return key, fs
    return path, None


WHOLE = 16 << 20  # a parquet object up to this size is read in one request


def open_parquet(path: Any) -> Any:
    """A ``pyarrow.parquet.ParquetFile`` on a local path, or on an object: one up to ``WHOLE``
    bytes fetched in one request (its footer and column chunks would each cost one), a larger
    one read with its row groups' column chunks coalesced into few requests (``pre_buffer``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vla0_data.storage import written

    source, fs = arrow_source(path)
    if fs is None:
        return pq.ParquetFile(source)
    uri = path.uri if isinstance(path, RemotePath) else str(path)
    kept = written.written(uri)
    if kept is not None:
        return pq.ParquetFile(pa.BufferReader(kept))
    with storage_errors(uri):
        raw = fs.open_input_file(source)
        if raw.size() <= WHOLE:
            with raw:
                return pq.ParquetFile(pa.BufferReader(raw.readall()))
        return pq.ParquetFile(raw, pre_buffer=True)


def binary_source(path: Any) -> Any:
    """What PyAV and other file-taking readers open: a local path as a string, a remote one as a
    buffered seekable file."""
    return path.open("rb") if isinstance(path, RemotePath) else str(path)
