"""A fast decoder for ``sensor_msgs/JointState``, the most common numeric stream in robot bags.

rosbags builds a full message object (~45 us each); reading the fields straight from the buffer
takes a fraction of that, which matters at 200-1000 Hz. Serialisation rules: ROS 2 CDR (XCDR1,
4-byte encapsulation header, primitives aligned to their size relative to the body) and ROS 1
(packed, little-endian, uint32 lengths, no terminating NUL). Anything unexpected returns None and
the caller deserialises the usual way.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_U32 = struct.Struct("<I")


@dataclass(frozen=True)
class Time:
    sec: int
    nanosec: int


@dataclass(frozen=True)
class Header:
    stamp: Time
    frame_id: str


@dataclass(frozen=True)
class JointStateView:
    header: Header
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


# A JointState's layout: frame id, joint names, and (offset, count) of its three float64 arrays,
# offsets from the start of the serialised message. The stamp is at bytes 4..12 in both formats.
_Layout = tuple[str, list[str], list[tuple[int, int]]]


def _cdr_layout(buf: memoryview) -> _Layout | None:
    if len(buf) < 16 or buf[0] != 0 or buf[1] != 1:  # little-endian plain CDR only
        return None
    body = buf[4:]
    try:
        off = 8  # after the stamp
        n = _U32.unpack_from(body, off)[0]
        frame_id = bytes(body[off + 4 : off + 4 + n - 1]).decode()
        off += 4 + n
        off += -off % 4
        count = _U32.unpack_from(body, off)[0]
        off += 4
        names = []
        for _ in range(count):
            off += -off % 4
            n = _U32.unpack_from(body, off)[0]
            names.append(bytes(body[off + 4 : off + 4 + n - 1]).decode())
            off += 4 + n
        spans = []
        for _ in range(3):
            off += -off % 4
            k = _U32.unpack_from(body, off)[0]
            off += 4
            if k:
                off += -off % 8
            if off + 8 * k > len(body):
                return None
            spans.append((off + 4, k))
            off += 8 * k
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return frame_id, names, spans


def _ros1_layout(buf: memoryview) -> _Layout | None:
    try:
        n = _U32.unpack_from(buf, 12)[0]  # after seq and stamp
        off = 16
        frame_id = bytes(buf[off : off + n]).decode()
        off += n
        count = _U32.unpack_from(buf, off)[0]
        off += 4
        names = []
        for _ in range(count):
            n = _U32.unpack_from(buf, off)[0]
            names.append(bytes(buf[off + 4 : off + 4 + n]).decode())
            off += 4 + n
        spans = []
        for _ in range(3):
            k = _U32.unpack_from(buf, off)[0]
            off += 4
            if off + 8 * k > len(buf):
                return None
            spans.append((off, k))
            off += 8 * k
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return frame_id, names, spans


def _view(buf: memoryview, layout: _Layout | None, ros1: bool) -> JointStateView | None:
    if layout is None:
        return None
    frame_id, names, spans = layout
    sec, nsec = struct.unpack_from("<II" if ros1 else "<iI", buf, 4)
    arrays = [np.frombuffer(buf, dtype="<f8", count=k, offset=off).copy() for off, k in spans]
    return JointStateView(Header(Time(sec, nsec), frame_id), names, *arrays)


def joint_state_cdr(raw: bytes | memoryview) -> JointStateView | None:
    buf = memoryview(raw)
    return _view(buf, _cdr_layout(buf), ros1=False)


def joint_state_ros1(raw: bytes | memoryview) -> JointStateView | None:
    buf = memoryview(raw)
    return _view(buf, _ros1_layout(buf), ros1=True)


@dataclass(frozen=True)
class JointStateColumns:
    """Many JointState messages of one layout: one frame id and joint list, arrays by row."""

    stamp_ns: np.ndarray  # (N,) int64
    frame_id: str
    name: list[str]
    position: np.ndarray  # (N, J) float64, likewise velocity and effort
    velocity: np.ndarray
    effort: np.ndarray


def joint_state_columns(raws: Sequence[bytes | memoryview], ros1: bool) -> JointStateColumns | None:
    """Decode ``raws`` at once when every one has the first one's layout, byte for byte outside the
    stamp (and ROS 1 sequence number) and the float arrays; None otherwise.

    A 200-1000 Hz joint stream almost always qualifies: the values then sit at fixed offsets,
    and one strided view of the concatenated messages reads them all.
    """
    if not raws:
        return None
    first = memoryview(raws[0])
    layout = _ros1_layout(first) if ros1 else _cdr_layout(first)
    size = len(first)
    if layout is None or any(len(r) != size for r in raws):
        return None
    frame_id, names, spans = layout
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    varies = np.zeros(size, dtype=bool)
    varies[0 if ros1 else 4 : 12] = True
    for off, k in spans:
        varies[off : off + 8 * k] = True
    if not (buf[:, ~varies] == buf[0, ~varies]).all():
        return None
    sec = np.ascontiguousarray(buf[:, 4:8]).view("<u4" if ros1 else "<i4")[:, 0].astype(np.int64)
    nsec = np.ascontiguousarray(buf[:, 8:12]).view("<u4")[:, 0].astype(np.int64)
    arrays = [
        np.ascontiguousarray(buf[:, off : off + 8 * k]).view("<f8").astype(np.float64) for off, k in spans
    ]
    return JointStateColumns(sec * 1_000_000_000 + nsec, frame_id, names, *arrays)


@dataclass(frozen=True)
class CompressedImageView:
    header: Header
    format: str
    data: memoryview  # the compressed bytes, not copied


def compressed_image_cdr(raw: bytes | memoryview) -> CompressedImageView | None:
    buf = memoryview(raw)
    if len(buf) < 16 or buf[0] != 0 or buf[1] != 1:
        return None
    body = buf[4:]
    try:
        sec, nsec = struct.unpack_from("<iI", body, 0)
        n = _U32.unpack_from(body, 8)[0]
        frame_id = bytes(body[12 : 12 + n - 1]).decode()
        off = 12 + n
        off += -off % 4
        n = _U32.unpack_from(body, off)[0]
        fmt = bytes(body[off + 4 : off + 4 + n - 1]).decode()
        off += 4 + n
        off += -off % 4
        k = _U32.unpack_from(body, off)[0]
        off += 4
    except (struct.error, UnicodeDecodeError):
        return None
    if off + k > len(body):
        return None
    return CompressedImageView(Header(Time(sec, nsec), frame_id), fmt, body[off : off + k])


def compressed_image_ros1(raw: bytes | memoryview) -> CompressedImageView | None:
    buf = memoryview(raw)
    try:
        _seq, sec, nsec, n = struct.unpack_from("<IIII", buf, 0)
        frame_id = bytes(buf[16 : 16 + n]).decode()
        off = 16 + n
        n = _U32.unpack_from(buf, off)[0]
        fmt = bytes(buf[off + 4 : off + 4 + n]).decode()
        off += 4 + n
        k = _U32.unpack_from(buf, off)[0]
        off += 4
    except (struct.error, UnicodeDecodeError):
        return None
    if off + k > len(buf):
        return None
    return CompressedImageView(Header(Time(sec, nsec), frame_id), fmt, buf[off : off + k])
