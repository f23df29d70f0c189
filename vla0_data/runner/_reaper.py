"""``python -m vla0_data.runner._reaper OWNER SESSION_DIR``: when process OWNER ends, however it
ends, kill every process that still has a file open in the Ray session folder SESSION_DIR.

A driver that started a local Ray cluster and is then ``kill -9``-ed takes its tasks with it
(Ray's workers share the raylet's fate), but Ray's per-node agents linger for a minute or more
holding the dead driver's stdout. This watcher, started in a session of its own beside the
cluster, ends them; after a normal exit it finds nothing left to end. Linux only (pidfd, /proc).
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys


def holders(folder: str) -> list[int]:
    """Pids of the processes with a file open under ``folder``."""
    prefix = os.path.realpath(folder) + os.sep
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            fds = os.listdir(f"/proc/{entry}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{entry}/fd/{fd}")
            except OSError:
                continue
            if target.startswith(prefix):
                found.append(int(entry))
                break
    return found


def wait_for_exit(pid: int) -> None:
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    while not poller.poll():
        pass


def main(argv: list[str]) -> int:
    owner, session = int(argv[0]), argv[1]
    wait_for_exit(owner)
    for pid in holders(session):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
