"""Camera frames to mp4 as LeRobot writes them, and episodes' mp4s joined without re-encoding.

LeRobot encodes with PyAV: AV1 (libsvtav1, preset 12) where the encoder exists, yuv420p,
a keyframe every 2 frames (``g=2``, so any frame decodes from its neighbour), crf 30. Frames
carry their tick on the episode's timeline as their pts (time base 1/fps), so a dropped tick
leaves a gap in the video exactly where it leaves one in the ``timestamp`` column, and LeRobot's
timestamp lookup finds each row's frame. Episodes are encoded in parallel, each to its own file,
then appended to the dataset's video file by copying packets with their times shifted: the
result is what LeRobot's own concatenation gives, at copying speed.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error
from vla0_data.io.durable import replace_durably, temp_path, written

# Encoder name -> how LeRobot's info.json names the codec (the stream's canonical name).
CODEC_NAMES = {"libsvtav1": "av1", "libx264": "h264", "mpeg4": "mpeg4"}
# The frame sizes each encoder opens with (found with this PyAV's builds): (smallest side, widest,
# tallest, whether both sides must be even). Outside them avcodec_open2 fails mid-export.
SIZE_LIMITS = {
    "libsvtav1": (2, 16384, 8704, False),
    "libx264": (2, 16384, 16384, True),  # yuv420p: 4:2:0 subsampling with whole chroma pixels
    "mpeg4": (1, 8191, 8191, False),
}


def available_encoder(preferred: str = "auto") -> str:
    """``auto``: libsvtav1 where this PyAV has it, else libx264. A named encoder is checked."""
    import av

    names = ("libsvtav1", "libx264") if preferred == "auto" else (preferred,)
    for name in names:
        if name not in CODEC_NAMES:
            raise Vla0Error(
                f"video codec {name!r} is not one of auto, {', '.join(CODEC_NAMES)}, image (PNG cells)"
            )
        try:
            av.codec.Codec(name, "w")
            return name
        except Exception:
            continue
    raise Vla0Error(f"this PyAV ({av.__version__}) has no {' or '.join(names)} encoder")


@dataclass(frozen=True)
class VideoSettings:
    """What every camera's video is encoded with; recorded in ``info.json`` as LeRobot does."""

    encoder: str = "libsvtav1"
    crf: int = 30
    gop: int = 2
    pix_fmt: str = "yuv420p"
    preset: int | None = 12  # libsvtav1's; None for libx264's default
    threads: int | None = None  # encoder threads; None: the encoder decides

    @classmethod
    def lerobot(cls, encoder: str, crf: int = 30) -> VideoSettings:
        """LeRobot's defaults for ``encoder``: preset 12 for libsvtav1, the encoder's own else."""
        return cls(encoder, crf, preset=12 if encoder == "libsvtav1" else None)

    @property
    def codec(self) -> str:
        return CODEC_NAMES[self.encoder]

    def options(self) -> dict[str, str]:
        if self.encoder == "mpeg4":  # MPEG-4 part 2 has no crf: a fixed bit rate instead
            return {"g": str(self.gop), "b": "4000000"}
        opts = {"g": str(self.gop), "crf": str(self.crf)}
        if self.encoder == "libsvtav1":
            if self.threads:
                opts["svtav1-params"] = f"lp={self.threads}"
            if self.preset is not None:
                opts["preset"] = str(self.preset)
        elif self.encoder == "libx264" and self.threads:
            opts["threads"] = str(self.threads)
        return opts

    def info(self, width: int, height: int, fps: float) -> dict[str, Any]:
        """The ``info`` block of a video feature in ``info.json``."""
        return {
            "video.height": height,
            "video.width": width,
            "video.codec": self.codec,
            "video.pix_fmt": self.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(fps) if float(fps).is_integer() else fps,
            "video.channels": 3,
            "video.g": self.gop,
            "video.crf": self.crf,
            "video.preset": self.preset,
            "has_audio": False,
        }


# The crf each encoder takes: libsvtav1 0 (best) to 63, libx264 0 to 51 (8-bit); mpeg4 has none.
CRF_RANGE = {"libsvtav1": (0, 63), "libx264": (0, 51)}


def check_crf(crf: int, encoder: str) -> None:
    """Refuse a crf the encoder does not take, before any episode is encoded (libsvtav1 fails
    at its first frame; libx264 clips it without a word)."""
    lo, hi = CRF_RANGE.get(encoder, (None, None))
    if lo is not None and not lo <= crf <= hi:
        raise Vla0Error(f"--crf {crf}: {encoder} takes a crf from {lo} (best) to {hi} (smallest)")


def check_video_size(size: tuple[int, int], encoder: str, where: str) -> None:
    """Refuse a (w, h) frame size ``encoder`` cannot take, before anything is encoded."""
    w, h = size
    low, wide, tall, even = SIZE_LIMITS[encoder]
    problem = (
        f"below {low} pixels a side"
        if min(w, h) < low
        else f"more than {wide}x{tall}"
        if w > wide or h > tall
        else "odd (it needs even sides)"
        if even and (w % 2 or h % 2)
        else ""
    )
    if problem:
        raise Vla0Error(
            f"{where}: images of {w}x{h} are {problem} for the {encoder} encoder "
            "(pass --image-size WxH to resize, or --video image)"
        )


class VideoEncoder:
    """One camera of one episode into an mp4 of ``size`` (w, h), frame by frame: each frame at
    its tick (increasing from 0) on the 1/fps time base. A frame of another size is resized."""

    def __init__(
        self, path: str | os.PathLike[str], fps: float, size: tuple[int, int], settings: VideoSettings
    ) -> None:
        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's banner and notes off, its errors on
        self.size = size
        self._rate = Fraction(fps).limit_denominator(1001)
        self._out = av.open(str(path), "w", format="mp4")  # any name, a temporary one too
        self._stream = self._out.add_stream(settings.encoder, rate=self._rate, options=settings.options())
        self._stream.width, self._stream.height = size
        self._stream.pix_fmt = settings.pix_fmt
        self._stream.codec_context.time_base = 1 / self._rate
        self._opened = False

    def add(self, tick: int, image: np.ndarray) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts, frame.time_base = int(tick), 1 / self._rate
        for packet in self._stream.encode(frame):
            self._out.mux(packet)
        if not self._opened:  # the first frame opened the encoder, which started its threads
            self._opened = True
            ordinary_scheduling()

    def close(self) -> None:
        for packet in self._stream.encode(None):
            self._out.mux(packet)
        self._out.close()


def ordinary_scheduling() -> int:
    """Every thread of this process back to the ordinary time-sharing policy; how many had a
    real-time one.

    Run as root (a container's usual user), SVT-AV1 gives the threads it starts, and the one that
    opens it, the real-time policy SCHED_FIFO at priority 99. They then run before every ordinary
    thread of the machine until they block: left so, another worker of the same export starting
    beside an encoder takes 0.8 s to import PyAV instead of 0.09 s, the episodes encode one after
    the other, and the process handing out the tasks and whatever else the machine runs wait too.
    Lowering its own threads' policy needs no privilege; the bitstream does not depend on it."""
    if not hasattr(os, "sched_setscheduler"):  # not Linux: no such policies to undo
        return 0
    real_time = (os.SCHED_FIFO, os.SCHED_RR)
    lowered = 0
    try:
        threads = os.listdir("/proc/self/task")
    except OSError:
        return 0
    for name in threads:
        try:
            if os.sched_getscheduler(int(name)) in real_time:
                os.sched_setscheduler(int(name), os.SCHED_OTHER, os.sched_param(0))
                lowered += 1
        except OSError:  # a thread that ended since the listing
            continue
    return lowered


class VideoAppender:
    """One dataset video file being filled with episodes' mp4s, back to back, without decoding;
    filled under a temporary name, it takes its own when :meth:`close` has finished it."""

    def __init__(self, path: Path) -> None:
        import av

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._tmp = temp_path(path)
        self._out = av.open(str(self._tmp), "w", format="mp4", options={"movflags": "faststart"})
        self._stream: Any = None

    def append(self, episode_mp4: Path, offset_s: float) -> None:
        """Copy every packet of ``episode_mp4``, shifted to start ``offset_s`` into this file."""
        import av

        with av.open(str(episode_mp4)) as src:
            stream = src.streams.video[0]
            if self._stream is None:
                self._stream = self._out.add_stream_from_template(stream, opaque=True)
            shift = round(offset_s / stream.time_base)
            for packet in _packets(src.demux(stream)):
                packet.pts += shift
                packet.dts += shift
                packet.stream = self._stream
                self._out.mux(packet)

    def close(self) -> None:
        try:
            self._out.close()
            replace_durably(self._tmp, self.path)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise

    def discard(self) -> None:
        """Stop without a file: what an export that failed leaves of it (nothing)."""
        try:
            self._out.close()
        finally:
            self._tmp.unlink(missing_ok=True)


def _packets(demuxed: Iterator[Any]) -> Iterator[Any]:
    for packet in demuxed:
        if packet.dts is not None:  # the demuxer's final empty packet
            yield packet


def transcode(path: Path, size: tuple[int, int], fps: float, settings: VideoSettings) -> Path:
    """``path`` re-encoded at ``size`` (w, h), every frame at its own tick, beside it."""
    import av
    from PIL import Image

    dst = path.with_name(path.stem + f".{size[0]}x{size[1]}.mp4")
    with written(dst) as tmp:
        enc = VideoEncoder(tmp, fps, size, settings)
        try:
            with av.open(str(path)) as src:
                stream = src.streams.video[0]
                for frame in src.decode(stream):
                    tick = round(float(frame.pts * stream.time_base) * fps)
                    image = frame.to_image().resize(size, Image.BILINEAR)
                    enc.add(tick, np.asarray(image))
        finally:
            enc.close()
    return dst
