"""The message backend contract: one small interface over the containers of message recordings
(rosbags for ROS 1/ROS 2 bags and ROS 2 MCAP, ``mcap`` for Foxglove JSON/protobuf MCAP). Everything
above works with topics, log times and decoded messages, whatever the container.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from vla0_data.errors import Vla0Error

if TYPE_CHECKING:
    from vla0_data.sources.fastcdr import JointStateColumns


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str
    count: int


class RecordingError(Vla0Error):
    """A recording cannot be opened or read; the message names the file."""


class Backend(Protocol):
    """The contract of a message container: raw messages in log-time order, decoded on demand.

    Implementations subclass it for the defaults below (a header stamp read by decoding, no
    batch JointState decoding, a context manager)."""

    path: str

    def topics(self) -> dict[str, TopicInfo]: ...

    def iter_raw(
        self, topics: Sequence[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """(topic, log_time_ns, raw) with start <= log_time < stop, in log-time order."""
        ...

    def decode(self, topic: str, raw: Any) -> Any: ...

    def time_span(self) -> tuple[int, int] | None:
        """(first, last) log time in ns as the file's index or metadata give them, without reading
        the messages; None where it has neither. Only a hint: windows cut at it still see every
        message (the first starts and the last ends unbounded)."""
        return None

    def header_stamp(self, topic: str, raw: Any) -> int | None:
        """The message's header stamp in ns (read cheaply where possible), or None."""
        from vla0_data.sources.extract import stamp_ns

        return stamp_ns(self.decode(topic, raw))

    def joint_state_columns(self, topic: str, raws: Sequence[Any]) -> JointStateColumns | None:
        """Many JointState messages of ``topic`` decoded at once, or None where this backend or
        these messages do not allow it (the caller then decodes them one by one)."""
        return None

    def close(self) -> None:
        return None

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def short_error(e: BaseException) -> str:
    """An exception as one line of at most 300 characters. A reader's own error types pass as
    their message; Python's (a KeyError's bare key, an empty AssertionError) keep their name,
    which is often all that says what went wrong."""
    text = " ".join(str(e).replace("\\n", " ").split())
    if type(e).__module__ == "builtins":
        text = f"{type(e).__name__}: {text}" if text else f"{type(e).__name__} (the file looks damaged)"
    text = text or type(e).__name__
    return text if len(text) < 300 else text[:297] + "..."
