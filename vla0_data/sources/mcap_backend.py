"""MCAP files of non-ROS profiles (Foxglove JSON, protobuf) and ROS 2 MCAP without a bag, through
the ``mcap`` library."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.sources.backend import Backend, RecordingError, TopicInfo
from vla0_data.sources.backend import short_error as _short
from vla0_data.storage.rpath import RemotePath, path_of


def _mcap_decoder_factories() -> list[Any]:
    from mcap.decoder import DecoderFactory

    class JsonDecoderFactory(DecoderFactory):
        def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
            if message_encoding != "json":
                return None
            from vla0_data.io.jsonfile import parse_json

            topic = "a JSON message"
            return lambda data: parse_json(data, topic)

    factories: list[Any] = [JsonDecoderFactory()]
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

        factories.append(ProtobufDecoderFactory())
    except ImportError:  # protobuf support is optional
        pass
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        factories.append(Ros2DecoderFactory())
    except ImportError:
        pass
    return factories


class McapBackend(Backend):
    """MCAP with JSON, protobuf or ROS 2 message encodings, through the ``mcap`` library.

    Files with a usable summary are read with the seeking reader (log-time order, time ranges
    by index); files without one, or whose summary lacks channels or schemas, are read front to
    back.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from mcap.reader import make_reader

        from vla0_data.sources.salvage import repaired

        self.path = path.uri if isinstance(path, RemotePath) else str(path)  # a URI keeps its options
        try:
            with repaired([path_of(path)]) as (readable,):  # cut short: its repaired copy
                self._file = readable.open("rb")  # closed in close(); a URI's reads are ranged GETs
            self._reader = make_reader(self._file, validate_crcs=True)
            self._header = self._reader.get_header()
        except RecordingError:
            raise
        except Exception as e:
            raise RecordingError(f"{path}: cannot open as MCAP: {_short(e)}") from None
        try:
            self._summary = self._reader.get_summary()
        except Exception:  # a damaged summary section: the data section may still be sound
            self._summary = None
        sm = self._summary
        self._seekable = (
            sm is not None
            and bool(sm.channels)
            and all(c.schema_id == 0 or c.schema_id in sm.schemas for c in sm.channels.values())
        )
        self._factories = _mcap_decoder_factories()
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._topics: dict[str, TopicInfo] | None = None

    @property
    def profile(self) -> str:
        return self._header.profile

    def topics(self):
        if self._topics is None:
            counts: dict[str, int] = {}
            types: dict[str, str] = {}
            s = self._summary
            if self._seekable and s is not None and s.statistics is not None:
                for cid, ch in s.channels.items():
                    sch = s.schemas.get(ch.schema_id)
                    types[ch.topic] = sch.name if sch else ""
                    counts[ch.topic] = counts.get(ch.topic, 0) + s.statistics.channel_message_counts.get(
                        cid, 0
                    )
            else:  # no usable summary: scan the file once
                for schema, channel, _ in self._iter(None, None, None):
                    types[channel.topic] = schema.name if schema else ""
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
            self._topics = {t: TopicInfo(t, types[t], counts.get(t, 0)) for t in sorted(types)}
        return self._topics

    def time_span(self):
        st = self._summary.statistics if self._seekable and self._summary is not None else None
        if st is None or st.message_start_time >= st.message_end_time:
            return None
        return int(st.message_start_time), int(st.message_end_time)

    def _iter(self, topics, start_ns, stop_ns):
        from mcap.reader import NonSeekingReader
        from mcap.stream_reader import CRCValidationError

        topics = list(topics) if topics is not None else None
        try:
            if self._seekable:
                yield from self._reader.iter_messages(
                    topics=topics, log_time_order=True, **_time_range(start_ns, stop_ns)
                )
                return
            with path_of(self.path).open("rb") as f:
                for schema, channel, message in NonSeekingReader(f, validate_crcs=True).iter_messages(
                    topics=topics
                ):
                    if (start_ns is None or message.log_time >= start_ns) and (
                        stop_ns is None or message.log_time < stop_ns
                    ):
                        yield schema, channel, message
        except Vla0Error:
            raise
        except CRCValidationError as e:
            raise RecordingError(
                f"{self.path}: damaged MCAP data: {_short(e)} (bytes changed since it was written)"
            ) from None
        except Exception as e:
            raise RecordingError(
                f"{self.path}: unreadable MCAP data: {type(e).__name__}: {_short(e)}"
            ) from None

    def iter_raw(self, topics, start_ns=None, stop_ns=None):
        for schema, channel, message in self._iter(topics, start_ns, stop_ns):
            yield channel.topic, int(message.log_time), (schema, channel, message)

    def decode(self, topic, raw):
        schema, channel, message = raw
        dec = self._decoders.get(channel.id)
        if dec is None:
            for f in self._factories:
                dec = f.decoder_for(channel.message_encoding, schema)
                if dec is not None:
                    break
            if dec is None:
                enc = schema.encoding if schema else "none"
                raise RecordingError(
                    f"{self.path}: topic {topic!r}: no decoder for message encoding "
                    f"{channel.message_encoding!r} (schema encoding {enc!r})"
                )
            self._decoders[channel.id] = dec
        try:
            return dec(message.data)
        except Exception as e:
            raise RecordingError(
                f"{self.path}: topic {topic!r}: cannot decode a message: {_short(e)}"
            ) from None

    def close(self) -> None:
        self._file.close()


def header_profile(path: Any) -> str | None:
    """The profile in an MCAP file's header record, its first; None where it has none."""
    from mcap.records import Header
    from mcap.stream_reader import StreamReader

    try:
        with path_of(path).open("rb") as f:
            first = next(iter(StreamReader(f).records), None)
    except Exception as e:
        raise RecordingError(f"{path}: cannot open as MCAP: {_short(e)}") from None
    return first.profile if isinstance(first, Header) else None


def _time_range(start_ns: int | None, stop_ns: int | None) -> dict[str, int]:
    """Keyword arguments for a [start, stop) range, in the spelling this mcap version takes."""
    import inspect

    from mcap.reader import SeekingReader

    params = inspect.signature(SeekingReader.iter_messages).parameters
    kw: dict[str, int] = {}
    if start_ns is not None:
        kw["starting_at" if "starting_at" in params else "start_time"] = start_ns
    if stop_ns is not None:
        kw["ending_before" if "ending_before" in params else "end_time"] = stop_ns
    return kw
