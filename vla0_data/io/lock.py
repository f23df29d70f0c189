"""One writer per output folder: an advisory ``flock`` on ``DIR/.lock``, which says who holds it.

The kernel releases a ``flock`` when its holder dies, however it dies, so a lock left by a killed
run is simply taken over by the next one; a live holder makes the second run fail at once, in
one line naming the folder and the holder: what it is (a conversion, an export), its pid and
host, when it started and its command line. The file holds that as one JSON object
(``schemas/lock.schema.json``); a file holding a bare pid is read too.
"""

from __future__ import annotations

import fcntl
import json
import os
import shlex
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from vla0_data.errors import Vla0Error

LOCK = ".lock"


@dataclass(frozen=True)
class Holder:
    """Who holds (or last held) a folder's lock, as its file says."""

    pid: int
    what: str = ""  # conversion, export
    host: str = ""
    started: str = ""  # UTC, "YYYY-MM-DD HH:MM:SS UTC"
    command: str = ""

    @classmethod
    def me(cls, what: str) -> Holder:
        program = os.path.basename(sys.argv[0]) if sys.argv else ""
        program = "vla0-data" if program in ("__main__.py", "vla0_data") else program or "python"
        argv = [program, *sys.argv[1:]]
        started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        return cls(os.getpid(), what, socket.gethostname(), started, shlex.join(argv)[:300])

    def to_json(self) -> str:
        return json.dumps(self.__dict__)

    @classmethod
    def parse(cls, text: str) -> Holder | None:
        text = text.strip()
        if text.isdigit():  # a bare pid
            return cls(int(text))
        try:
            d = json.loads(text)
            return cls(int(d["pid"]), str(d["what"]), str(d["host"]), str(d["started"]), str(d["command"]))
        except (ValueError, KeyError, TypeError):
            return None

    def describe(self) -> str:
        """``a conversion (pid 12, host h, started 2026-01-01 10:00:00 UTC: vla0-data convert ...)``"""
        facts = [f"pid {self.pid}"] + [
            f"{k} {v}" for k, v in (("host", self.host), ("started", self.started)) if v
        ]
        command = f": {self.command}" if self.command else ""
        return f"{'a ' + self.what if self.what else 'another process'} ({', '.join(facts)}{command})"


class FolderLock:
    """``with FolderLock(out):`` for the duration of a run. ``stale_pid``: the pid a killed run
    left in the lock file that this one took over (None when the file was new or clean)."""

    def __init__(self, folder: str | os.PathLike[str], what: str = "conversion") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK
        self.what = what
        self.stale_pid: int | None = None
        self._fd: int | None = None

    def __enter__(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _wait_for_holder(fd)
                os.close(fd)
                who = holder.describe() if holder else "another process"
                raise Vla0Error(
                    f"{self.folder}: {who} is writing into this folder; wait for it to finish or "
                    f"choose another --out for this {self.what}"
                ) from None
            try:  # the last holder may have removed the file between our open and our flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read_holder(fd)
        self.stale_pid = previous.pid if previous and previous.pid != os.getpid() else None
        mine = f"{Holder.me(self.what).to_json()}\n".encode()
        os.pwrite(fd, mine, 0)  # written before truncating, so a reader never sees it empty
        os.ftruncate(fd, len(mine))
        self._fd = fd
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # still holding it: a waiter re-checks the inode
        finally:
            os.close(self._fd)
            self._fd = None


def _read_holder(fd: int) -> Holder | None:
    return Holder.parse(os.pread(fd, 4096, 0).decode(errors="replace"))


def _wait_for_holder(fd: int, patience_s: float = 1.0) -> Holder | None:
    """The holder writes who it is just after taking the lock, so a run that loses the race by
    microseconds may find the file still empty: it waits a moment for the name."""
    deadline = time.monotonic() + patience_s
    while (holder := _read_holder(fd)) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return holder
