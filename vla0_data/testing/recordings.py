"""Synthetic robot recordings written with the real writers (rosbags, mcap, PyAV).

Tests, benchmarks and the examples use these instead of hand-made bytes. Rates are realistic
(camera 30 Hz, joints 200 Hz, both jittered, log time = capture time + transport latency). Each
camera image encodes its own message index in flat colour blocks that survive JPEG, so a test
can check which image alignment picked for a frame (:func:`camera_index`).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

MessageSource = Callable[[Any], list[tuple[str, str, int, Any]]]
SO100_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")
START_NS = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class SynthConfig:
    duration_s: float = 3.0
    camera_hz: float = 30.0
    joint_hz: float = 200.0
    jitter_ms: float = 2.0
    latency_ms: float = 4.0
    image_size: tuple[int, int] = (640, 480)  # (width, height)
    # jpeg | png | rgb8 | bgr8 | rgba8 | bgra8 | mono8 | mono16 | rgb16 | bayer_{rggb,bggr,gbrg,grbg}{8,16}
    # | yuv422 | uyvy | yuv422_yuy2 | yuyv | nv12 | nv21
    image_encoding: str = "jpeg"
    joints: tuple[str, ...] = SO100_JOINTS
    command_lead_s: float = 0.1  # the leader arm runs this far ahead of the follower
    cameras: tuple[str, ...] = ("front",)
    seed: int = 0
    episodes: int = 1
    episode_gap_s: float = 3.0  # pause between episodes inside one recording
    # Deliberate defects for tests: "corrupt_image:K" (every K-th image is garbage), "nan_joint:K"
    # (every K-th follower state has a NaN), "backwards_stamp:K" (every K-th joint header stamp
    # jumps 30 ms back), "bomb_image:K" (every K-th compressed image is a PNG whose header claims
    # 60000x60000 pixels: a decompression bomb).
    faults: tuple[str, ...] = ()

    def fault(self, name: str) -> int:
        for f in self.faults:
            key, _, every = f.partition(":")
            if key == name:
                return int(every)
        return 0


def joint_positions(t_s: np.ndarray, joints: int, seed: int = 0) -> np.ndarray:
    """Smooth, distinct trajectories in radians (gripper in 0..1)."""
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.1, 0.5, joints)
    phase = rng.uniform(0, 2 * np.pi, joints)
    amp = rng.uniform(0.3, 1.2, joints)
    q = amp * np.sin(2 * np.pi * freq * np.asarray(t_s)[:, None] + phase)
    q[:, -1] = 0.5 + 0.5 * np.sin(2 * np.pi * freq[-1] * np.asarray(t_s))
    return q


def camera_image(index: int, size: tuple[int, int], camera: int = 0) -> np.ndarray:
    """An RGB image whose left half holds ``index`` as three grey base-16 digits (0..4095).

    Grey levels 16 apart survive JPEG and the chroma subsampling of video codecs.
    """
    w, h = size
    img = np.zeros((h, w, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    img[..., 2] = (xx * 255 // max(w - 1, 1)).astype(np.uint8)
    img[..., 1] = (yy * 255 // max(h - 1, 1)).astype(np.uint8) // 2
    img[..., 0] = 40 * camera
    bh = h // 3
    for k in range(3):
        img[k * bh : (k + 1) * bh, : w // 2] = ((index >> (4 * k)) & 0xF) * 16 + 8
    return img


def camera_index(img: np.ndarray) -> int:
    """Inverse of :func:`camera_image` for an image of any size (reads the blocks' centres)."""
    h, w = img.shape[:2]
    bh = h // 3
    digits = [
        int(np.mean(img[k * bh + bh // 2 - 1 : k * bh + bh // 2 + 2, w // 4 - 1 : w // 4 + 2])) // 16
        for k in range(3)
    ]
    return digits[0] + 16 * digits[1] + 256 * digits[2]


def _jittered(
    hz: float, start_s: float, duration_s: float, jitter_ms: float, rng: np.random.Generator
) -> np.ndarray:
    n = int(duration_s * hz) + 1
    t = start_s + np.arange(n) / hz + rng.uniform(-jitter_ms, jitter_ms, n) / 1e3
    return np.sort(np.clip(t, start_s, None))


@dataclass(frozen=True)
class Timeline:
    """Capture times (s, relative) and log times (ns) of every stream."""

    joint_t: np.ndarray
    joint_log: np.ndarray
    cam_t: np.ndarray
    cam_log: np.ndarray
    episode_starts: np.ndarray  # capture time (s) of each episode's start


def make_timeline(cfg: SynthConfig) -> Timeline:
    rng = np.random.default_rng(cfg.seed)
    jt, ct, starts = [], [], []
    for e in range(cfg.episodes):
        s = e * (cfg.duration_s + cfg.episode_gap_s)
        starts.append(s)
        jt.append(_jittered(cfg.joint_hz, s, cfg.duration_s, cfg.jitter_ms, rng))
        ct.append(_jittered(cfg.camera_hz, s, cfg.duration_s, cfg.jitter_ms, rng))
    joint_t, cam_t = np.concatenate(jt), np.concatenate(ct)

    def log_of(t: np.ndarray) -> np.ndarray:
        lat = cfg.latency_ms + rng.uniform(0, cfg.jitter_ms, len(t))
        return START_NS + np.round((t + lat / 1e3) * 1e9).astype(np.int64)

    return Timeline(joint_t, log_of(joint_t), cam_t, log_of(cam_t), np.array(starts))


def bomb_png(width: int = 60_000, height: int = 60_000) -> bytes:
    """A PNG that claims ``width`` x ``height`` RGB pixels in its header and holds a few bytes."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(b"\0" * 64))
        + chunk(b"IEND", b"")
    )


def _encode_image(img: np.ndarray, encoding: str) -> tuple[bytes, str, int]:
    """(bytes, format-or-encoding string, step) for one image."""
    h, w = img.shape[:2]
    if encoding in ("jpeg", "png"):
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG" if encoding == "jpeg" else "PNG", quality=90)
        return buf.getvalue(), encoding, 0
    if encoding == "rgb8":
        return img.tobytes(), encoding, w * 3
    if encoding == "bgr8":
        return img[..., ::-1].tobytes(), encoding, w * 3
    if encoding in ("rgba8", "bgra8"):
        px = img if encoding == "rgba8" else img[..., ::-1]
        return np.concatenate([px, np.full((h, w, 1), 255, np.uint8)], axis=2).tobytes(), encoding, w * 4
    if encoding == "mono8":
        return img[..., 0].tobytes(), encoding, w
    if encoding == "mono16":
        return (img[..., 0].astype(">u2") * 257).tobytes(), encoding, w * 2
    if encoding == "rgb16":
        return (img.astype(">u2") * 257).tobytes(), encoding, w * 6
    if encoding.startswith("bayer_"):  # each pixel keeps its tile position's colour alone
        tile = encoding[len("bayer_") : len("bayer_") + 4]
        mosaic = np.empty((h, w), np.uint8)
        for k, c in enumerate(tile):
            mosaic[k // 2 :: 2, k % 2 :: 2] = img[k // 2 :: 2, k % 2 :: 2, "rgb".index(c)]
        if encoding.endswith("16"):
            return (mosaic.astype(">u2") * 257).tobytes(), encoding, w * 2
        return mosaic.tobytes(), encoding, w
    if encoding in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv", "nv12", "nv21"):
        return _yuv_image(img, encoding), encoding, w * 2 if "nv" not in encoding else w
    raise ValueError(f"unknown synthetic image encoding {encoding!r}")


def _yuv_image(img: np.ndarray, encoding: str) -> bytes:
    """``img`` as studio-range BT.601 YCbCr (the forward transform of ITU-R BT.601), its chroma
    averaged over each pixel pair (4:2:2) or 2x2 block (NV12/NV21)."""
    rgb = img.astype(np.float64)
    y = 16 + rgb @ np.array([65.481, 128.553, 24.966]) / 255
    cb = 128 + rgb @ np.array([-37.797, -74.203, 112.0]) / 255
    cr = 128 + rgb @ np.array([112.0, -93.786, -18.214]) / 255
    h, w = y.shape
    as8 = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    if encoding.startswith("nv"):
        u = cb.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
        v = cr.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
        chroma = np.stack([u, v] if encoding == "nv12" else [v, u], axis=-1).reshape(h // 2, w)
        return as8(y).tobytes() + as8(chroma).tobytes()
    u, v = cb.reshape(h, w // 2, 2).mean(axis=2), cr.reshape(h, w // 2, 2).mean(axis=2)
    y0, y1 = y[:, 0::2], y[:, 1::2]
    order = (u, y0, v, y1) if encoding in ("yuv422", "uyvy") else (y0, u, y1, v)
    return as8(np.stack(order, axis=-1)).tobytes()


def _h264_packets(n: int, size: tuple[int, int]) -> list[bytes]:
    """One Annex-B h264 access unit per frame (no B-frames), as a Foxglove CompressedVideo stream."""
    import av

    ctx = av.CodecContext.create("libx264", "w")
    ctx.width, ctx.height = size
    ctx.pix_fmt = "yuv420p"
    ctx.framerate = 30
    ctx.options = {"tune": "zerolatency", "bf": "0", "g": "30", "crf": "18"}
    out: list[bytes] = []
    for i in range(n):
        frame = av.VideoFrame.from_ndarray(camera_image(i, size), format="rgb24")
        frame.pts = i
        out += [bytes(p) for p in ctx.encode(frame)]
    out += [bytes(p) for p in ctx.encode(None)]
    if len(out) != n:
        raise RuntimeError(f"h264 encoder produced {len(out)} packets for {n} frames")
    return out


def _ros_stamp(types, t_s: float):
    ns = START_NS + round(t_s * 1e9)
    return types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def joint_state_msg(typestore, stamp_s: float, names: tuple[str, ...], position: np.ndarray, ros1: bool):
    T = typestore.types
    h = T["std_msgs/msg/Header"](
        stamp=_ros_stamp(T, stamp_s), frame_id="base", **({"seq": 0} if ros1 else {})
    )
    return T["sensor_msgs/msg/JointState"](
        header=h,
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.zeros(0, np.float64),
        effort=np.zeros(0, np.float64),
    )


def compressed_image_msg(typestore, stamp_s: float, frame_id: str, data: bytes, fmt: str, ros1: bool):
    T = typestore.types
    h = T["std_msgs/msg/Header"](
        stamp=_ros_stamp(T, stamp_s), frame_id=frame_id, **({"seq": 0} if ros1 else {})
    )
    return T["sensor_msgs/msg/CompressedImage"](header=h, format=fmt, data=np.frombuffer(data, np.uint8))


def _ros_messages(cfg: SynthConfig, typestore, ros1: bool):
    """(topic, msgtype, log_ns, message) in log-time order."""
    T = typestore.types
    tl = make_timeline(cfg)
    q = joint_positions(tl.joint_t, len(cfg.joints), cfg.seed)
    lead = joint_positions(tl.joint_t + cfg.command_lead_s, len(cfg.joints), cfg.seed)
    out = []
    header_kw = {"seq": 0} if ros1 else {}
    nan_every, back_every, bad_every, bomb_every = (
        cfg.fault("nan_joint"),
        cfg.fault("backwards_stamp"),
        cfg.fault("corrupt_image"),
        cfg.fault("bomb_image"),
    )
    for i, (t, log) in enumerate(zip(tl.joint_t, tl.joint_log, strict=True)):
        follower = q[i].copy()
        if nan_every and i % nan_every == nan_every - 1:
            follower[1] = np.nan
        stamp_t = t - 0.03 if back_every and i % back_every == back_every - 1 else t
        for topic, values in (("/follower/joint_states", follower), ("/leader/joint_states", lead[i])):
            msg = joint_state_msg(typestore, stamp_t, cfg.joints, values, ros1)
            out.append((topic, "sensor_msgs/msg/JointState", int(log), msg))
    compressed = cfg.image_encoding in ("jpeg", "png")
    for ci, cam in enumerate(cfg.cameras):
        for i, (t, log) in enumerate(zip(tl.cam_t, tl.cam_log, strict=True)):
            data, fmt, step = _encode_image(camera_image(i, cfg.image_size, ci), cfg.image_encoding)
            if bad_every and i % bad_every == bad_every - 1:
                data = data[: len(data) // 3]  # cut short: undecodable
            if bomb_every and i % bomb_every == bomb_every - 1:
                data = bomb_png()
            h = T["std_msgs/msg/Header"](stamp=_ros_stamp(T, t), frame_id=cam, **header_kw)
            if compressed:
                msg = compressed_image_msg(typestore, t, cam, data, fmt, ros1)
                out.append(
                    (f"/camera/{cam}/image/compressed", "sensor_msgs/msg/CompressedImage", int(log) + ci, msg)
                )
            else:
                w, hh = cfg.image_size
                msg = T["sensor_msgs/msg/Image"](
                    header=h,
                    height=hh,
                    width=w,
                    encoding=fmt,
                    is_bigendian=int(fmt.endswith("16")),
                    step=step,
                    data=np.frombuffer(data, np.uint8),
                )
                out.append((f"/camera/{cam}/image_raw", "sensor_msgs/msg/Image", int(log) + ci, msg))
    for s in tl.episode_starts if cfg.episodes > 1 else ():
        msg = T["std_msgs/msg/String"](data="start")
        out.append(("/episode_start", "std_msgs/msg/String", START_NS + int((s - 0.01) * 1e9), msg))
    out.sort(key=lambda m: m[2])
    return out


def write_ros2_bag(
    path: str | os.PathLike[str], cfg: SynthConfig = SynthConfig(), storage: str = "mcap"
) -> Path:
    """A ROS 2 bag folder (``storage`` mcap or sqlite3); ``path`` must not exist."""
    return write_ros2_messages(path, lambda ts: _ros_messages(cfg, ts, ros1=False), storage)


def write_ros1_bag(path: str | os.PathLike[str], cfg: SynthConfig = SynthConfig()) -> Path:
    return write_ros1_messages(path, lambda ts: _ros_messages(cfg, ts, ros1=True))


def write_ros2_messages(path: str | os.PathLike[str], messages: MessageSource, storage: str = "mcap") -> Path:
    """Write ``messages(typestore)`` -- (topic, msgtype, log_ns, message) in log order -- as a ROS 2 bag."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(Path(path), version=9, storage_plugin=plugin) as w:
        _write_all(w, ts, ts.serialize_cdr, messages)
    return Path(path)


def write_ros1_messages(path: str | os.PathLike[str], messages: MessageSource) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer(Path(path)) as w:
        _write_all(w, ts, ts.serialize_ros1, messages)
    return Path(path)


def _write_all(writer: Any, ts: Any, serialize: Callable[[Any, str], Any], messages: MessageSource) -> None:
    """One connection per topic (in order of first use), then every message serialised."""
    conns = {}
    for topic, msgtype, log, msg in messages(ts):
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        writer.write(conns[topic], log, serialize(msg, msgtype))


def write_foxglove_mcap(
    path: str | os.PathLike[str],
    cfg: SynthConfig = SynthConfig(),
    encoding: str = "json",
    compression: str = "zstd",  # zstd | lz4 | none (chunks as written, for byte-flip tests)
    also_video: bool = False,
) -> Path:
    """Foxglove-schema MCAP: ``foxglove.CompressedImage`` (or ``RawImage``) plus joint positions
    as a JSON object or a ``foxglove.PoseInFrame``-free protobuf-compatible JSON schema.
    ``also_video`` (JSON only): the same camera published a second time, as a
    ``foxglove.CompressedVideo`` stream of the same frames on ``/camera/<name>/video``."""
    import base64
    import json

    from mcap.writer import CompressionType, Writer

    tl = make_timeline(cfg)
    q = joint_positions(tl.joint_t, len(cfg.joints), cfg.seed)
    compressed = cfg.image_encoding in ("jpeg", "png")
    video = cfg.image_encoding == "h264"
    packets = _h264_packets(len(tl.cam_t), cfg.image_size) if video else []
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType[compression.upper()])
        w.start(profile="", library="vla0-data synth")
        if encoding == "json":
            img_schema = w.register_schema(
                name="foxglove.CompressedVideo"
                if video
                else "foxglove.CompressedImage"
                if compressed
                else "foxglove.RawImage",
                encoding="jsonschema",
                data=json.dumps({"type": "object"}).encode(),
            )
            joint_schema = w.register_schema(
                name="robot.JointPositions",
                encoding="jsonschema",
                data=json.dumps({"type": "object", "properties": {"positions": {"type": "array"}}}).encode(),
            )
            enc = "json"
        elif encoding == "protobuf":
            from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
            from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
            from google.protobuf import descriptor_pb2

            cls = CompressedImage if compressed else RawImage
            fds = descriptor_pb2.FileDescriptorSet()
            seen: set[str] = set()

            def add(fd) -> None:
                if fd.name in seen:
                    return
                seen.add(fd.name)
                for dep in fd.dependencies:
                    add(dep)
                fd.CopyToProto(fds.file.add())

            add(cls.DESCRIPTOR.file)
            img_schema = w.register_schema(
                name=cls.DESCRIPTOR.full_name, encoding="protobuf", data=fds.SerializeToString()
            )
            joint_schema = w.register_schema(
                name="robot.JointPositions",
                encoding="jsonschema",
                data=json.dumps({"type": "object"}).encode(),
            )
            enc = "protobuf"
        else:
            raise ValueError(f"unknown encoding {encoding!r}")
        img_ch = w.register_channel(
            topic=f"/camera/{cfg.cameras[0]}", message_encoding=enc, schema_id=img_schema
        )
        joint_ch = w.register_channel(topic="/joints", message_encoding="json", schema_id=joint_schema)
        events = []
        if also_video:
            if enc != "json" or video:
                raise ValueError("also_video needs JSON encoding and still images")
            video_schema = w.register_schema(
                name="foxglove.CompressedVideo",
                encoding="jsonschema",
                data=json.dumps({"type": "object"}).encode(),
            )
            video_ch = w.register_channel(
                topic=f"/camera/{cfg.cameras[0]}/video", message_encoding="json", schema_id=video_schema
            )
            for t, log, packet in zip(
                tl.cam_t, tl.cam_log, _h264_packets(len(tl.cam_t), cfg.image_size), strict=True
            ):
                ns = START_NS + round(t * 1e9)
                body = {
                    "timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                    "frame_id": "cam",
                    "data": base64.b64encode(packet).decode(),
                    "format": "h264",
                }
                events.append((int(log) + 1, video_ch, json.dumps(body).encode()))
        for i, (t, log) in enumerate(zip(tl.joint_t, tl.joint_log, strict=True)):
            ns = START_NS + round(t * 1e9)
            body = {
                "timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                "name": list(cfg.joints),
                "positions": q[i].tolist(),
            }
            events.append((int(log), joint_ch, json.dumps(body).encode()))
        for i, (t, log) in enumerate(zip(tl.cam_t, tl.cam_log, strict=True)):
            ns = START_NS + round(t * 1e9)
            if video:
                data, fmt, step = packets[i], "h264", 0
            else:
                data, fmt, step = _encode_image(camera_image(i, cfg.image_size), cfg.image_encoding)
            if enc == "json":
                body = {
                    "timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                    "frame_id": "cam",
                    "data": base64.b64encode(data).decode(),
                }
                if compressed or video:
                    body["format"] = fmt
                else:
                    body.update(width=cfg.image_size[0], height=cfg.image_size[1], encoding=fmt, step=step)
                payload = json.dumps(body).encode()
            else:
                m = cls()
                m.timestamp.FromNanoseconds(ns)
                m.frame_id = "cam"
                m.data = data
                if compressed:
                    m.format = fmt
                else:
                    m.width, m.height, m.encoding, m.step = cfg.image_size[0], cfg.image_size[1], fmt, step
                payload = m.SerializeToString()
            events.append((int(log), img_ch, payload))
        for i, (log, ch, payload) in enumerate(sorted(events, key=lambda e: e[0])):
            w.add_message(channel_id=ch, log_time=log, publish_time=log, data=payload, sequence=i)
        w.finish()
    return Path(path)


@dataclass(frozen=True)
class Scripted:
    """A recording whose every value is given, one message per stream per frame at exactly
    ``hz``: for tests that count frames exactly (curation). ``images[i]`` is the
    :func:`camera_image` index frame i's camera message shows (repeat one: a frozen camera).
    The camera's header stamp minus its log time changes linearly by ``camera_drift_ms`` from
    the first frame to the last; the state's header stamp jumps 50 ms back at each of ``state_backwards``."""

    state: np.ndarray  # (T, D)
    action: np.ndarray  # (T, D)
    images: tuple[int, ...]
    hz: float = 30.0
    image_size: tuple[int, int] = (64, 48)
    camera_drift_ms: float = 0.0
    state_backwards: tuple[int, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"j{d}" for d in range(self.state.shape[1]))


def write_scripted_bag(path: str | os.PathLike[str], rec: Scripted) -> Path:
    """``rec`` as a ROS 2 bag (MCAP storage): ``/follower/joint_states`` (state),
    ``/leader/joint_states`` (action), ``/camera/front/image/compressed`` (JPEG)."""

    def messages(ts: Any) -> list[tuple[str, str, int, Any]]:
        n = len(rec.images)
        out = []
        jpegs: dict[int, bytes] = {}
        for i in range(n):
            t = round(i * 1e9 / rec.hz) / 1e9
            log = START_NS + round(i * 1e9 / rec.hz)
            back = 0.05 if i in rec.state_backwards else 0.0
            for topic, values, stamp in (
                ("/follower/joint_states", rec.state[i], t - back),
                ("/leader/joint_states", rec.action[i], t),
            ):
                msg = joint_state_msg(ts, stamp, rec.names, values, ros1=False)
                out.append((topic, "sensor_msgs/msg/JointState", log, msg))
            k = rec.images[i]
            if k not in jpegs:
                jpegs[k] = _encode_image(camera_image(k, rec.image_size), "jpeg")[0]
            drift = rec.camera_drift_ms / 1e3 * i / max(n - 1, 1)
            msg = compressed_image_msg(ts, t + drift, "front", jpegs[k], "jpeg", ros1=False)
            out.append(("/camera/front/image/compressed", "sensor_msgs/msg/CompressedImage", log, msg))
        return out

    return write_ros2_messages(path, messages)
