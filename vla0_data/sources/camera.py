"""Camera messages of every supported type to RGB arrays.

ROS ``sensor_msgs/Image`` and ``CompressedImage``, Foxglove ``RawImage``, ``CompressedImage``
and ``CompressedVideo`` (h264/h265/vp9/av1, decoded in order with PyAV). A video stream must be
fed every message in order, since frames depend on earlier ones; still images are decoded only
when a frame needs them.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from vla0_data.sources.extract import get_field
from vla0_data.sources.images import ImageDecodeError, Size, decode_compressed, decode_raw


def _bytes(value: Any) -> bytes:
    if isinstance(value, str):  # Foxglove JSON encoding carries binary fields as base64
        return base64.b64decode(value)
    if isinstance(value, np.ndarray):
        return value.tobytes()
    return bytes(value)


def _kind(msgtype: str) -> str:
    t = msgtype.replace("/msg/", "/").split("/")[-1].split(".")[-1]
    return {
        "Image": "raw",
        "RawImage": "raw",
        "CompressedImage": "compressed",
        "CompressedVideo": "video",
    }.get(t, "")


class CameraDecoder:
    """Decode one camera stream; ``is_video`` streams need ``feed`` for every message in order."""

    def __init__(self, msgtype: str, min_size: Size | None = None) -> None:
        self.msgtype = msgtype
        self.kind = _kind(msgtype)
        if not self.kind:
            raise ImageDecodeError(f"message type {msgtype!r} is not an image type")
        self.min_size = min_size
        self._codec: Any = None
        self._last: np.ndarray | None = None

    @property
    def is_video(self) -> bool:
        return self.kind == "video"

    def decode(self, msg: Any) -> np.ndarray:
        """Still images only: the RGB array of one message."""
        try:
            if self.kind == "raw":
                return decode_raw(
                    _bytes(get_field(msg, "data")),
                    int(get_field(msg, "width")),
                    int(get_field(msg, "height")),
                    str(get_field(msg, "encoding")),
                    int(get_field(msg, "step")),
                    bool(_maybe(msg, "is_bigendian", False)),
                    self.min_size,
                )
            return decode_compressed(
                _bytes(get_field(msg, "data")), str(_maybe(msg, "format", "")), self.min_size
            )
        except KeyError as e:
            raise ImageDecodeError(f"{self.msgtype} message lacks field {e.args[0]!r}") from None

    def feed(self, msg: Any, want: bool) -> np.ndarray | None:
        """Video: decode the next message; return its frame as RGB when ``want``."""
        import av

        if self._codec is None:
            fmt = str(_maybe(msg, "format", "h264")).lower() or "h264"
            name = {"h265": "hevc", "hevc": "hevc", "vp9": "vp9", "av1": "libdav1d"}.get(fmt, "h264")
            try:
                self._codec = av.CodecContext.create(name, "r")
            except Exception as e:
                raise ImageDecodeError(f"no decoder for video format {fmt!r}: {e}") from None
        try:
            frames = self._codec.decode(av.Packet(_bytes(get_field(msg, "data"))))
        except Exception as e:
            raise ImageDecodeError(f"corrupt video packet: {e}") from None
        for f in frames:  # one packet yields at most one frame for the low-delay streams robots record
            self._last = f.to_ndarray(format="rgb24") if want else None
        if want and self._last is None:
            raise ImageDecodeError("video packet produced no frame (missing keyframe?)")
        return self._last if want else None


def _maybe(msg: Any, name: str, default: Any) -> Any:
    try:
        return get_field(msg, name)
    except KeyError:
        return default
