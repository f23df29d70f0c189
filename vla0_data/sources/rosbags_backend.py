"""ROS 1 ``.bag``, ROS 2 bag folders (sqlite3 or MCAP storage, split) and bare ``.db3``/``.mcap``
files, through rosbags' ``AnyReader``."""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error, Vla0Warning
from vla0_data.sources.backend import Backend, RecordingError, TopicInfo
from vla0_data.sources.backend import short_error as _short
from vla0_data.sources.salvage import cut_short, repaired
from vla0_data.storage.rpath import RemotePath, path_of


def _ros2_name(msgtype: str) -> str:
    """``pkg/Type`` (how non-ROS tools and ROS 1 name types) as rosbags registers it,
    ``pkg/msg/Type``; other names as they are."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 and all(parts) else msgtype


def _register_msg_files(typestore: Any, msg_files: Sequence[str]) -> None:
    from rosbags.typesys import get_types_from_msg

    for f in msg_files:
        p = Path(f)
        parts = p.with_suffix("").parts
        if len(parts) < 3 or parts[-2] != "msg":
            raise Vla0Error(f"{f}: a custom message file must sit at <pkg>/msg/<Name>.msg")
        try:
            text = p.read_text()
        except OSError as e:
            raise Vla0Error(f"{f}: cannot read message definition: {e.strerror}") from None
        name = f"{parts[-3]}/msg/{parts[-1]}"
        try:
            typestore.register(get_types_from_msg(text, name))
        except Exception as e:  # rosbags raises several parser error types
            raise Vla0Error(f"{f}: invalid message definition for {name}: {e}") from None


def _fast_decoders() -> dict[str, tuple[Callable[[Any], Any], Callable[[Any], Any]]]:
    from vla0_data.sources import fastcdr as f

    return {
        "sensor_msgs/msg/JointState": (f.joint_state_cdr, f.joint_state_ros1),
        "sensor_msgs/msg/CompressedImage": (f.compressed_image_cdr, f.compressed_image_ros1),
    }


_FAST = _fast_decoders()


def _bag_files(path: Any) -> list[Any]:
    """What to hand rosbags: the path itself, or for a ROS 2 bag folder without metadata.yaml
    (rosbag2 writes it last, so a killed recording lacks it) its storage files, read directly."""
    if not path.is_dir() or (path / "metadata.yaml").exists():
        return [path]
    files = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
    if not files:
        return [path]
    import warnings

    warnings.warn(
        f"{path}: no metadata.yaml (a recording killed before rosbag2 wrote it?); reading its "
        f"{len(files)} {files[0].suffix} file(s) directly",
        Vla0Warning,
        stacklevel=3,
    )
    return files


def _with_msg_files(typestore: Any, defaults: Any, msg_files: Sequence[str]) -> Any:
    """The file's types (``typestore``) over the ``defaults``, with those of ``msg_files`` in
    place of any of the same name: the user's definitions win over a file's (which may be empty
    placeholders), and their dependencies come from the defaults where the file has none."""
    from rosbags.typesys import Stores, get_typestore

    ours = get_typestore(Stores.EMPTY)
    _register_msg_files(ours, msg_files)
    merged = get_typestore(Stores.EMPTY)
    types = {**defaults.fielddefs, **typestore.fielddefs, **ours.fielddefs}
    merged.register(types)
    return merged


class _DefaultTypes:
    """ROS 2 Humble's types, with those of ``msg_files``, for bags that carry no definitions of
    their own (rosbag2's sqlite3 storage before Iron). Built on first use: every ROS 1 bag and
    MCAP file, and newer sqlite3 bags, carry theirs, and the store takes a tenth of a second to
    import. Custom message files are read at once, so that a bad one is reported at open."""

    def __init__(self, msg_files: Sequence[str]) -> None:
        self._msg_files = msg_files
        self._store: Any = None
        if msg_files:
            self.store()

    def store(self) -> Any:
        if self._store is None:
            from rosbags.typesys import Stores, get_typestore

            store = get_typestore(Stores.ROS2_HUMBLE)
            _register_msg_files(store, self._msg_files)
            self._store = store
        return self._store

    @property
    def fielddefs(self) -> Any:  # all AnyReader reads of its default_typestore
        return self.store().fielddefs


def _cut_short(paths: list[Any]) -> str:
    """Which storage file of a bag that has its metadata is cut short, as the reason it does not
    open (rosbag2 writes metadata.yaml after closing every file: such a file was damaged later,
    and is not repaired behind the metadata's back)."""
    files = [
        f for p in paths if isinstance(p, Path) for f in ([p] if p.is_file() else sorted(p.glob("*.mcap")))
    ]
    cut = [f for f in files if cut_short(f)]
    if not cut:
        return ""
    return (
        f"{cut[0].name} is cut short (it ends without the summary an MCAP writer adds when it closes "
        "the file); the bag's metadata.yaml lists it as whole"
    )


class RosbagsBackend(Backend):
    """ROS 1 ``.bag``, ROS 2 bag folders (sqlite3 or MCAP storage, split), bare ``.db3``/``.mcap``."""

    def __init__(self, path: str | os.PathLike[str], msg_files: Sequence[str] = ()) -> None:
        from rosbags.highlevel import AnyReader

        self.path = path.uri if isinstance(path, RemotePath) else str(path)  # a URI keeps its options
        defaults = _DefaultTypes(msg_files)
        paths = _bag_files(path_of(path))  # a URI: rosbags reads it through its RPath protocol
        self._alias: str | None = None
        if (
            len(paths) == 1
            and isinstance(paths[0], Path)
            and paths[0].is_dir()
            and paths[0].suffix.lower() == ".bag"
        ):
            # AnyReader takes any path ending in .bag for a ROS 1 bag; a ROS 2 bag folder named
            # so is read through a link without the suffix
            self._alias = tempfile.mkdtemp(prefix="vla0-ros2-")
            link = Path(self._alias) / "bag"
            link.symlink_to(paths[0].resolve(), target_is_directory=True)
            paths = [link]
        try:
            with repaired(paths) as readable:  # a storage file cut short: its repaired copy
                self._reader = AnyReader(readable, default_typestore=defaults)
                self._reader.open()
        except RecordingError:
            self._remove_alias()
            raise
        except Exception as e:  # rosbags raises many reader error types; all mean "cannot open"
            self._remove_alias()
            raise RecordingError(
                f"{path}: cannot open as a ROS bag: {_cut_short(paths) or _short(e)}"
            ) from None
        self._ros1 = not self._reader.is2
        if msg_files and self._reader.is2:
            # a bag that carries definitions gets a typestore of its own, built from them alone:
            # the custom types must reach that one too
            self._reader.typestore = _with_msg_files(self._reader.typestore, defaults, msg_files)
        known = self._reader.typestore.fielddefs
        self._type: dict[int, str] = {}  # per connection: the type name to decode with
        self._by_topic: dict[str, list[Any]] = {}
        for c in self._reader.connections:
            name = c.msgtype
            if name not in known and not self._ros1 and _ros2_name(name) in known:
                name = _ros2_name(name)
            self._type[id(c)] = name
            self._by_topic.setdefault(c.topic, []).append(c)
        self._header_first: dict[str, bool] = {}

    def topics(self) -> dict[str, TopicInfo]:
        return {
            t: TopicInfo(t, self._type[id(cs[0])], sum(int(c.msgcount) for c in cs))
            for t, cs in sorted(self._by_topic.items())
        }

    def time_span(self):
        try:
            first, last = int(self._reader.start_time), int(self._reader.end_time)
        except Exception:  # rosbags raises where the bag has no messages or no index
            return None
        return (first, last) if first < last else None

    def iter_raw(self, topics, start_ns=None, stop_ns=None):
        conns = [c for t in topics for c in self._by_topic.get(t, [])]
        if not conns:
            return
        read, last = 0, None
        try:
            for conn, t, raw in self._reader.messages(connections=conns, start=start_ns, stop=stop_ns):
                read, last = read + 1, (conn.topic, int(t))
                yield conn.topic, int(t), (conn, raw)
        except Exception as e:
            after = (
                f"after {read} message(s), the last on {last[0]!r} at {last[1] / 1e9:.6f} s"
                if last
                else "at its first message"
            )
            raise RecordingError(f"{self.path}: unreadable {after}: {_short(e)}") from None

    def decode(self, topic, raw):
        conn, data = raw
        msgtype = self._type[id(conn)]
        fast = _FAST.get(msgtype)
        if fast is not None:
            view = fast[self._ros1](data)
            if view is not None:
                return view
        try:
            if msgtype != conn.msgtype:  # deserialize() looks the connection's own name up
                return self._reader.typestore.deserialize_cdr(data, msgtype)
            return self._reader.deserialize(data, msgtype)
        except KeyError as e:
            raise RecordingError(
                f"{self.path}: topic {topic!r}: message type {e.args[0]!r} is unknown and the bag carries no "
                "definition for it; add its .msg file to msg_files in the pipeline spec"
            ) from None
        except Exception as e:
            msgdef = getattr(conn, "msgdef", None)
            if msgdef is not None and not str(msgdef.data).strip() and msgdef.format.name != "NONE":
                hint = f"; the file carries an empty definition of {msgtype}: add its .msg file to msg_files"
            else:
                hint = ""
            raise RecordingError(
                f"{self.path}: topic {topic!r}: cannot decode a {msgtype} message: {_short(e)}{hint}"
            ) from None

    def joint_state_columns(self, topic, raws):
        from vla0_data.sources.fastcdr import joint_state_columns

        if not raws or self._type[id(raws[0][0])] != "sensor_msgs/msg/JointState":
            return None
        if any(conn is not raws[0][0] for conn, _ in raws):
            return None  # one connection at a time: a split bag may differ in layout between them
        return joint_state_columns([data for _, data in raws], self._ros1)

    def header_stamp(self, topic, raw):
        conn, data = raw
        msgtype = self._type[id(conn)]
        first = self._header_first.get(msgtype)
        if first is None:
            try:
                fields = self._reader.typestore.fielddefs[msgtype][1]
                first = bool(fields) and fields[0][0] == "header"
            except KeyError:
                first = False
            self._header_first[msgtype] = first
        if first and len(data) >= 12:
            if self._ros1:
                sec, nsec = struct.unpack_from("<II", data, 4)  # after uint32 seq
            else:
                little = data[1] == 1
                sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 4)  # after encapsulation
            return sec * 1_000_000_000 + nsec
        return super().header_stamp(topic, raw)

    def close(self) -> None:
        self._reader.close()
        self._remove_alias()

    def _remove_alias(self) -> None:
        if self._alias is not None:
            shutil.rmtree(self._alias, ignore_errors=True)  # the link only, never its target
            self._alias = None
