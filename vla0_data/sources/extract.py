"""Decoded messages to numeric vectors, for every message kind a pipeline spec can name.

Messages arrive as rosbags dataclasses, protobuf objects or JSON dicts; every accessor here
works on all three (attribute or key). Each extractor is built once per stream and checks the
first message thoroughly, so a wrong joint name or field path is one clear error up front.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error

_PATH_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(-?\d*)(?::(-?\d*))?\])?$")


def get_field(msg: Any, name: str) -> Any:
    if isinstance(msg, dict):
        if name not in msg:
            raise KeyError(name)
        return msg[name]
    if not hasattr(msg, name):
        raise KeyError(name)
    return getattr(msg, name)


def field_names(msg: Any) -> list[str]:
    if isinstance(msg, dict):
        return list(msg)
    if hasattr(msg, "__dataclass_fields__"):
        return [f for f in msg.__dataclass_fields__ if not f.startswith("__")]
    if hasattr(msg, "DESCRIPTOR"):
        return [f.name for f in msg.DESCRIPTOR.fields]
    return [n for n in dir(msg) if not n.startswith("_")]


@functools.lru_cache(maxsize=1024)
def _parse_path(path: str) -> tuple[tuple[str, str | None, str | None, bool], ...]:
    out = []
    for part in path.split("."):
        m = _PATH_PART.match(part)
        if not m:
            raise Vla0Error(f"bad field path {path!r} at {part!r}")
        out.append((m.group(1), m.group(2), m.group(3), ":" in part))
    return tuple(out)


def resolve_path(msg: Any, path: str) -> Any:
    """``a.b[3]`` or ``a.b[0:6]`` on a message; errors list the fields that do exist. A JSON
    object's key that itself holds dots (``observation.state``) is taken whole."""
    if isinstance(msg, dict) and path in msg:
        return msg[path]
    cur = msg
    for name, i, j, is_slice in _parse_path(path):
        try:
            cur = get_field(cur, name)
        except KeyError:
            raise Vla0Error(
                f"field {name!r} of path {path!r} does not exist; fields here: {', '.join(field_names(cur))}"
            ) from None
        if i is not None or j is not None:
            seq = np.asarray(cur)
            cur = seq[int(i) if i else None : int(j) if j else None] if is_slice else seq[int(i)]  # type: ignore[arg-type]
    return cur


def _numeric(value: Any, where: str) -> np.ndarray:
    if isinstance(value, bool | int | float | np.number):
        return np.array([float(value)])
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise Vla0Error(f"{where} is not numeric (got {type(value).__name__})")
    return arr.astype(np.float64, copy=False).ravel()


def quat_to_rpy(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (XYZ fixed axes, radians) of a unit quaternion."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


Extractor = Callable[[Any], np.ndarray]


def _first_present(msg: Any, paths: Sequence[str]) -> str | None:
    for p in paths:
        try:
            resolve_path(msg, p)
            return p
        except Vla0Error:
            continue
    return None


def make_extractor(kind: str, first: Any, topic: str, **opt: Any) -> tuple[Extractor, list[str]]:
    """An extractor for ``kind`` and the dimension names it produces, checked on ``first``."""
    where = f"topic {topic!r}"
    if kind == "joint_state":
        return _joint_state(first, where, opt.get("joints") or (), opt.get("field") or "position")
    if kind == "multiarray":
        n = len(_numeric(resolve_path(first, "data"), f"{where} field 'data'"))
        idx = list(opt.get("indices") or range(n))
        if any(not -n <= i < n for i in idx):
            raise Vla0Error(f"{where}: indices {idx} out of range for {n} values")
        return (lambda m: _numeric(resolve_path(m, "data"), where)[idx]), [f"data[{i}]" for i in idx]
    if kind == "pose":
        return _pose(first, where, opt.get("rotation") or "rpy")
    if kind == "twist":
        base = _first_present(first, ("twist.twist", "twist", ""))
        pre = f"{base}." if base else ""
        names = [f"{a}.{c}" for a in ("linear", "angular") for c in "xyz"]
        paths = [pre + n for n in names]
        for p in paths:
            resolve_path(first, p)
        return (lambda m: np.array([float(resolve_path(m, p)) for p in paths])), names
    if kind == "fields":
        paths = list(opt.get("paths") or ()) or numeric_leaves(first)
        if not paths:
            raise Vla0Error(f"{where}: no numeric fields found; fields: {', '.join(field_names(first))}")
        names: list[str] = []
        for p in paths:
            n = len(_numeric(resolve_path(first, p), f"{where} field {p!r}"))
            names += [p] if n == 1 else [f"{p}[{i}]" for i in range(n)]

        def fields(m: Any) -> np.ndarray:
            return np.concatenate([_numeric(resolve_path(m, p), f"{where} field {p!r}") for p in paths])

        return fields, names
    raise Vla0Error(
        f"{where}: unknown vector kind {kind!r}; use joint_state, multiarray, pose, twist or fields"
    )


def _joint_state(first: Any, where: str, joints: Sequence[str], field: str) -> tuple[Extractor, list[str]]:
    names = [str(n) for n in resolve_path(first, "name")]
    values = _numeric(resolve_path(first, field), f"{where} field {field!r}")
    if names and len(names) != len(values):
        other = [
            f
            for f in ("position", "velocity", "effort")
            if f != field and len(getattr(first, f, ())) == len(names)
        ]
        hint = (
            f" (its {other[0]} has {len(names)}: set field = {other[0]!r})"
            if other and not len(values)
            else ""
        )
        raise Vla0Error(f"{where}: {len(names)} joint names but {len(values)} {field} values{hint}")
    if not joints and names:
        # The first message's joints, found by name in every message: a publisher may list its
        # joints in another order later (a driver restarted, two publishers on one topic).
        joints = names
    if not joints:
        out_names = [f"joint_{i}" for i in range(len(values))]
        count = len(values)

        def by_order(m: Any) -> np.ndarray:
            v = _numeric(resolve_path(m, field), where)
            if len(v) != count:
                raise Vla0Error(f"{where}: message has {len(v)} {field} values, the first had {count}")
            return v

        return by_order, out_names
    if not names:
        raise Vla0Error(
            f"{where}: messages carry no joint names, so joints {list(joints)} cannot be found by name"
        )
    missing = [j for j in joints if j not in names]
    if missing:
        raise Vla0Error(f"{where}: joints {missing} not in the message; it has {names}")
    cache: dict[tuple[str, ...], np.ndarray] = {}

    def by_name(m: Any) -> np.ndarray:
        key = tuple(resolve_path(m, "name"))
        order = cache.get(key)
        if order is None:
            lookup = {n: i for i, n in enumerate(key)}
            try:
                order = np.array([lookup[j] for j in joints])
            except KeyError as e:
                raise Vla0Error(f"{where}: a message lacks joint {e.args[0]!r}; it has {list(key)}") from None
            cache[key] = order
        v = _numeric(resolve_path(m, field), where)
        if len(v) != len(key):
            raise Vla0Error(f"{where}: a message has {len(key)} joint names but {len(v)} {field} values")
        return v[order]

    return by_name, list(joints)


def _pose(first: Any, where: str, rotation: str) -> tuple[Extractor, list[str]]:
    if rotation not in ("rpy", "quat"):
        raise Vla0Error(f"{where}: rotation must be 'rpy' or 'quat', got {rotation!r}")
    for pos, rot in (
        ("pose.pose.position", "pose.pose.orientation"),
        ("pose.position", "pose.orientation"),
        ("transform.translation", "transform.rotation"),
        ("position", "orientation"),
        ("translation", "rotation"),
    ):
        if _first_present(first, (f"{pos}.x",)) and _first_present(first, (f"{rot}.w",)):
            break
    else:
        raise Vla0Error(f"{where}: no position/orientation found; fields: {', '.join(field_names(first))}")

    def pose(m: Any) -> np.ndarray:
        p, q = resolve_path(m, pos), resolve_path(m, rot)
        xyz = [float(get_field(p, c)) for c in "xyz"]
        quat = [float(get_field(q, c)) for c in "xyzw"]
        return np.array(xyz + (quat if rotation == "quat" else list(quat_to_rpy(*quat))))

    names = ["x", "y", "z"] + (["qx", "qy", "qz", "qw"] if rotation == "quat" else ["roll", "pitch", "yaw"])
    return pose, names


_POSE_TYPES = {
    "Pose",
    "PoseStamped",
    "PoseWithCovariance",
    "PoseWithCovarianceStamped",
    "Transform",
    "TransformStamped",
}


def detect_kind(msgtype: str) -> str | None:
    """The vector kind for a well-known message type, or None."""
    t = msgtype.replace("/msg/", "/")
    pkg, _, name = t.rpartition("/")
    if "." in name:  # protobuf names such as foxglove.PoseInFrame
        pkg, _, name = name.rpartition(".")
    if name == "JointState":
        return "joint_state"
    if name.endswith("MultiArray") and pkg.endswith("std_msgs"):
        return "multiarray"
    if (name in _POSE_TYPES and pkg.endswith("geometry_msgs")) or (
        pkg == "foxglove" and name in ("PoseInFrame", "FrameTransform")
    ):
        return "pose"
    if name in ("Twist", "TwistStamped") and pkg.endswith("geometry_msgs"):
        return "twist"
    return None


def numeric_leaves(msg: Any, prefix: str = "", depth: int = 0) -> list[str]:
    """Dotted paths of every numeric field (scalars and numeric arrays or repeated fields),
    headers left out.

    ROS messages keep their definition's order. JSON objects and protobuf messages are walked in
    field-name order: a JSON object's key order is its writer's choice, so this is the one order
    that gives the JSON and the protobuf encoding of one message the same vector and names.
    """
    out: list[str] = []
    names = field_names(msg)
    if isinstance(msg, dict) or hasattr(msg, "DESCRIPTOR"):
        names = sorted(names)
    for name in names:
        if name in ("header", "stamp", "timestamp", "seq") or depth > 3:
            continue
        try:
            v = get_field(msg, name)
        except KeyError:
            continue
        path = f"{prefix}{name}"
        numeric_array = isinstance(v, np.ndarray) and v.dtype.kind in "biuf" and v.size
        sequence = isinstance(v, Sequence) and not isinstance(v, str | bytes | np.ndarray)
        numeric_list = sequence and len(v) and all(isinstance(x, int | float) for x in v)
        if isinstance(v, bool | int | float | np.number) or numeric_array or numeric_list:
            out.append(path)
        elif not sequence and not isinstance(v, str | bytes | np.ndarray) and v is not None:
            out += numeric_leaves(v, path + ".", depth + 1)
    return out


def is_image_type(msgtype: str) -> bool:
    t = msgtype.replace("/msg/", "/").split("/")[-1].split(".")[-1]
    return t in ("Image", "CompressedImage", "RawImage", "CompressedVideo")


def stamp_ns(msg: Any) -> int | None:
    """header.stamp (ROS) or timestamp (Foxglove) in ns, if the message has one."""
    for path in ("header.stamp", "timestamp"):
        try:
            s = resolve_path(msg, path)
        except Vla0Error:
            continue
        for sec, nsec in (("sec", "nanosec"), ("sec", "nsec"), ("secs", "nsecs"), ("seconds", "nanos")):
            try:
                return int(get_field(s, sec)) * 1_000_000_000 + int(get_field(s, nsec))
            except KeyError:
                continue
    return None
