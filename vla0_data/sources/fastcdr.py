"""A fast decoder for ``sensor_msgs/JointState``, the most common numeric stream in robot bags.

rosbags builds a full message object (~45 us each); reading the fields straight from the buffer
takes a fraction of that, which matters at 200-1000 Hz. Serialisation rules: ROS 2 CDR (XCDR1,
4-byte encapsulation header, primitives aligned to their size relative to the body) and ROS 1
(packed, little-endian, uint32 lengths, no terminating NUL). Anything unexpected returns None and
the caller deserialises the usual way.
"""

from __future__ import annotations

import struct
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


def joint_state_cdr(raw: bytes | memoryview) -> JointStateView | None:
    buf = memoryview(raw)
    if len(buf) < 16 or buf[0] != 0 or buf[1] != 1:  # little-endian plain CDR only
        return None
    body = buf[4:]
    try:
        sec, nsec = struct.unpack_from("<iI", body, 0)
        off = 8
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
        arrays = []
        for _ in range(3):
            off += -off % 4
            k = _U32.unpack_from(body, off)[0]
            off += 4
            if k:
                off += -off % 8
            if off + 8 * k > len(body):
                return None
            arrays.append(np.frombuffer(body, dtype="<f8", count=k, offset=off).copy())
            off += 8 * k
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return JointStateView(Header(Time(sec, nsec), frame_id), names, *arrays)


def joint_state_ros1(raw: bytes | memoryview) -> JointStateView | None:
    buf = memoryview(raw)
    try:
        _seq, sec, nsec, n = struct.unpack_from("<IIII", buf, 0)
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
        arrays = []
        for _ in range(3):
            k = _U32.unpack_from(buf, off)[0]
            off += 4
            if off + 8 * k > len(buf):
                return None
            arrays.append(np.frombuffer(buf, dtype="<f8", count=k, offset=off).copy())
            off += 8 * k
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return JointStateView(Header(Time(sec, nsec), frame_id), names, *arrays)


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
