"""Reading an object in aligned blocks, each block one ranged GET, kept in a process-wide cache.

Readers seek: a recording's format is sniffed at its head and tail, its index read from the
end, then its chunks, and every episode of a conversion opens it again. On local disk the page
cache makes those re-reads free; here the block cache does, so an object costs about one GET
per block however often it is read. A block is kept only for an object that has settled (last
written ``SETTLED_S`` ago or more): the cache key is (URI without its options, size,
last-modified time), and an object rewritten after it was read gets a later time, hence another
key. An object written
moments ago (a part, a lock) is read in blocks for this file alone and never served stale.
"""

from __future__ import annotations

import io
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

BLOCK = 1 << 20  # one ranged GET: small reads cost no request each
CACHE_BYTES = 8 << 20  # the process's blocks, least recently used dropped first
SETTLED_S = 5.0  # this much older than now (clock skew allowed for), an object is taken as settled


class BlockCache:
    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._blocks: OrderedDict[tuple[Any, ...], bytes] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._blocks)

    def get(self, key: tuple[Any, ...]) -> bytes | None:
        with self._lock:
            data = self._blocks.get(key)
            if data is not None:
                self._blocks.move_to_end(key)
            return data

    def put(self, key: tuple[Any, ...], data: bytes, replace: bool = False) -> None:
        with self._lock:
            if key in self._blocks:
                if not replace:
                    return
                self._size -= len(self._blocks.pop(key))
            if len(data) > self.capacity:
                return
            self._blocks[key] = data
            self._size += len(data)
            while self._size > self.capacity:
                self._size -= len(self._blocks.popitem(last=False)[1])

    def drop(self, which: Callable[[tuple[Any, ...]], bool]) -> None:
        with self._lock:
            for key in [k for k in self._blocks if which(k)]:
                self._size -= len(self._blocks.pop(key))

    def clear(self) -> None:
        with self._lock:
            self._blocks.clear()
            self._size = 0


CACHE = BlockCache(CACHE_BYTES)


class BlockFile(io.RawIOBase):
    """A read-only, seekable raw file over ``open_raw()`` (a ``pyarrow`` random-access file,
    opened on the first block not in the cache), ``size`` bytes long."""

    def __init__(self, open_raw: Any, uri: str, size: int, mtime_ns: int) -> None:
        super().__init__()
        self._open_raw, self._raw = open_raw, None
        self._size, self._pos = size, 0
        settled = mtime_ns and mtime_ns < (time.time() - SETTLED_S) * 1e9
        self._cache = CACHE if settled else BlockCache(4 * BLOCK)
        self._key = (uri, size, mtime_ns)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def readinto(self, b: Any) -> int:
        out = memoryview(b).cast("B")
        n = max(0, min(len(out), self._size - self._pos))
        done = 0
        while done < n:
            block, at = divmod(self._pos + done, BLOCK)
            data = self._block(block)
            take = min(n - done, len(data) - at)
            out[done : done + take] = data[at : at + take]
            done += take
        self._pos += done
        return done

    def _block(self, i: int) -> bytes:
        from vla0_data.storage.errors import storage_errors

        key = (*self._key, i)
        data = self._cache.get(key)
        if data is None:
            with storage_errors(self._key[0]):
                if self._raw is None:
                    self._raw = self._open_raw()
                data = self._raw.read_at(min(BLOCK, self._size - i * BLOCK), i * BLOCK)
            self._cache.put(key, data)
        return data

    def close(self) -> None:
        if self._raw is not None:
            self._raw.close()
            self._raw = None
        super().close()
