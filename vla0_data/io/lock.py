"""One writer per output folder: an advisory ``flock`` on ``DIR/.lock`` holding the owner's pid.

The kernel releases a ``flock`` when its holder dies, however it dies, so a lock left by a killed
run is simply taken over by the next one; a live holder makes the second run fail at once, in
one line naming the folder and the holder's pid.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from types import TracebackType

from vla0_data.errors import Vla0Error

LOCK = ".lock"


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
                holder = _read_pid(fd)
                os.close(fd)
                who = f"pid {holder}" if holder else "another process"
                raise Vla0Error(
                    f"{self.folder}: another {self.what} is writing into this folder ({who}); "
                    "wait for it to finish or choose another --out"
                ) from None
            try:  # the last holder may have removed the file between our open and our flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read_pid(fd)
        self.stale_pid = previous if previous and previous != os.getpid() else None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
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


def _read_pid(fd: int) -> int | None:
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None
