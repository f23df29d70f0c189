"""The check every input path passes before it is opened: opening a FIFO blocks until a writer
comes (forever, for a stray one), a NUL byte or a symlink loop makes the OS call itself fail.
Each is one :class:`Vla0Error` naming the path instead."""

from __future__ import annotations

import errno
import os
import stat

from vla0_data.errors import Vla0Error

_KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFSOCK: "a socket",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
}


def check_readable(path: str | os.PathLike[str], what: str = "file", folder_ok: bool = False) -> bool:
    """True where ``path`` is a regular file (or, with ``folder_ok``, a folder), False where
    nothing is there (the caller says what it missed); anything else raises. An object in
    storage (a :class:`~vla0_data.storage.rpath.RemotePath`) is there or not."""
    from vla0_data.storage.rpath import RemotePath

    if isinstance(path, RemotePath):
        return path.is_file() or (folder_ok and path.is_dir())
    try:
        st = os.stat(path)
    except ValueError:  # the one thing os.stat raises ValueError for
        raise Vla0Error(f"{os.fspath(path)!r}: a NUL byte in the path of a {what}") from None
    except FileNotFoundError:
        return False
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise Vla0Error(f"{path}: a symlink loop (path of a {what})") from None
        raise Vla0Error(f"{path}: cannot read {what}: {e.strerror}") from None
    if stat.S_ISREG(st.st_mode) or (folder_ok and stat.S_ISDIR(st.st_mode)):
        return True
    kind = "a folder" if stat.S_ISDIR(st.st_mode) else _KINDS.get(stat.S_IFMT(st.st_mode), "not a file")
    raise Vla0Error(f"{path}: {kind}, not a regular file; refused as a {what} (reading it could block)")


def check_recording_path(path: str | os.PathLike[str]) -> None:
    """A recording's path, and for a folder the files in it that a bag reader opens
    (``metadata.yaml``, ``.db3``, ``.mcap``): present, and each a regular file. A LeRobot
    dataset's files are checked as they are opened."""
    from vla0_data.storage.uri import is_uri

    if is_uri(str(path)):  # an object or prefix in storage: there, or one line saying what is not
        from vla0_data.storage.errors import not_found
        from vla0_data.storage.rpath import RemotePath

        p = path if isinstance(path, RemotePath) else RemotePath(str(path))
        if not p.exists():
            raise not_found(p.uri)
        return
    if not check_readable(path, "recording", folder_ok=True):
        raise Vla0Error(f"{path}: no such file or folder")
    if os.path.isdir(path):
        for entry in sorted(os.scandir(path), key=lambda e: e.name):
            if entry.name == "metadata.yaml" or entry.name.endswith((".db3", ".mcap")):
                check_readable(entry.path, "bag file")
