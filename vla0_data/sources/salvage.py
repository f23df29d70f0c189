"""An MCAP file cut short, read from a repaired copy.

A recorder killed before it closed its file (rosbag2 under ``kill -9``, a robot that lost power)
leaves an MCAP without its summary and footer, and the last chunk half-written. rosbags needs
the summary to open it. Every whole record before the cut is sound, so the messages are copied,
in file order, into a new MCAP that ends properly, and that copy is read instead. The copy is
unlinked as soon as its reader has it open: the disk space returns when the reader closes it or
its process ends, however it ends.
"""

from __future__ import annotations

import os
import struct
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Warning
from vla0_data.sources.backend import RecordingError

MAGIC = b"\x89MCAP0\r\n"


def cut_short(path: object) -> bool:
    """Whether ``path`` is a local MCAP file that starts as one but does not end as one."""
    if not isinstance(path, Path) or path.suffix.lower() != ".mcap" or not path.is_file():
        return False
    try:
        with path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC or os.fstat(f.fileno()).st_size < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), os.SEEK_END)
            return f.read(len(MAGIC)) != MAGIC
    except OSError:
        return False  # opening it reports why


def _copy_whole_records(src: Path, into: str) -> tuple[int, int]:
    """Every message of ``src`` before its cut, with its schema and channel, written to ``into``
    as a whole MCAP; (messages, bytes after the last whole message). The chunk the cut falls in
    gives up what precedes the cut in it too (as much as its compression lets be decoded)."""
    from mcap.writer import CompressionType, Writer

    with src.open("rb") as f, open(into, "wb") as out:
        writer = Writer(out, compression=CompressionType.NONE)
        copy = _Copy(writer)
        good = copy.records(f)
        f.seek(good)
        tail = f.read()
        inside = _chunk_prefix(tail)
        if inside:
            import io

            copy.records(io.BytesIO(inside), skip_magic=True)
        if not copy.started:
            writer.start("", "vla0-data")
        writer.finish()
    left = len(tail) if not inside else max(0, len(tail) - copy.chunk_bytes)
    return copy.messages, left


class _Copy:
    """Records of one MCAP into a writer: its header, schemas, channels and messages."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.started = False
        self.messages = 0
        self.chunk_bytes = 0  # the bytes of the cut chunk's records that were copied
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}

    def records(self, f: Any, skip_magic: bool = False) -> int:
        """Copy ``f``'s whole records; the offset after the last one."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Header, Message, Schema
        from mcap.stream_reader import StreamReader

        good = f.tell()
        w = self.writer
        try:
            for r in StreamReader(f, skip_magic=skip_magic, validate_crcs=True).records:
                if isinstance(r, Header):
                    w.start(r.profile, r.library)
                    self.started = True
                elif isinstance(r, Schema):
                    self.schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel):
                    sid = self.schemas.get(r.schema_id, 0)
                    self.channels[r.id] = w.register_channel(r.topic, r.message_encoding, sid, r.metadata)
                elif isinstance(r, Message) and r.channel_id in self.channels:
                    w.add_message(self.channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
                    self.messages += 1
                good = f.tell()
        except (McapError, struct.error, ValueError, EOFError):
            pass  # the cut: what follows the last whole record
        if skip_magic:
            self.chunk_bytes = good
        return good


_CHUNK = 0x06


def _chunk_prefix(tail: bytes) -> bytes:
    """The records a chunk cut short holds before the cut, decompressed as far as its blocks are
    whole (none, zstd or lz4, as MCAP writes them); empty where ``tail`` is no chunk."""
    head = 1 + 8 + 8 + 8 + 8 + 4  # opcode, length, start, end, uncompressed size, crc
    if len(tail) < head + 4 or tail[0] != _CHUNK:
        return b""
    (n,) = struct.unpack_from("<I", tail, head)
    start = head + 4 + n + 8  # the compression's name, then the records' length
    if len(tail) <= start:
        return b""
    compression, data = tail[head + 4 : head + 4 + n].decode(errors="replace"), tail[start:]
    try:
        if compression == "":
            return data
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except Exception:  # the decompressor's own errors: nothing more is readable
        return b""
    return b""


@contextmanager
def repaired(paths: list[Any]) -> Iterator[list[Any]]:
    """``paths`` with every cut-short MCAP among them replaced by a repaired copy, each said in a
    warning; the copies are unlinked on leaving, so open them inside."""
    copies: list[str] = []
    try:
        out = []
        for path in paths:
            if not cut_short(path):
                out.append(path)
                continue
            fd, copy = tempfile.mkstemp(prefix="vla0-repaired-", suffix=".mcap")
            os.close(fd)
            copies.append(copy)
            messages, left = _copy_whole_records(path, copy)
            if not messages:
                raise RecordingError(
                    f"{path}: cut short (it ends without the summary an MCAP writer adds when it "
                    "closes the file), and no whole message comes before the cut"
                )
            warnings.warn(
                f"{path}: cut short (it ends without the summary an MCAP writer adds when it closes "
                f"the file: a recording killed?); read the {messages} message(s) before the cut from "
                f"a repaired copy, the last {left} byte(s) (an unfinished record) left out",
                Vla0Warning,
                stacklevel=4,
            )
            out.append(Path(copy))
        yield out
    finally:
        for copy in copies:  # a reader holds it open: the space is freed when it closes
            os.unlink(copy)
