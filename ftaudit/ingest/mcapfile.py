"""Plain MCAP files (and bare rosbag2 MCAP storage files), read with the ``mcap`` library.

Each channel is decoded by its own message encoding: ``cdr`` with a ``ros2msg``/``ros2idl``
schema, ``ros1`` with a ``ros1msg`` schema. Other encodings (json, protobuf, ...) are counted but
marked not decodable. ``inspect`` uses the summary (statistics and message indexes) when the file
has them and scans the records otherwise.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from ftaudit.errors import InputError
from ftaudit.ingest.bulk import Feeder
from ftaudit.ingest.chunks import read_chunks
from ftaudit.ingest.columns import Collectors, wanted
from ftaudit.ingest.formats import LIBRARY_ERRORS, Span, cannot_read, describe
from ftaudit.ingest.typestores import CDR, ROS1, Decoder, TypeResolver, normalize_type
from ftaudit.records import Finding, LogFormat, Severity

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl"}
_OP_MESSAGE_INDEX = 0x07


@dataclass
class _ChannelStats:
    count: int = 0
    t_first: int | None = None
    t_last: int | None = None

    def add(self, t_first: int, t_last: int, count: int) -> None:
        self.count += count
        self.t_first = t_first if self.t_first is None else min(self.t_first, t_first)
        self.t_last = t_last if self.t_last is None else max(self.t_last, t_last)


@dataclass
class _Contents:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    stats: dict[int, _ChannelStats] = field(default_factory=dict)


def _type_name(schema: Schema | None) -> str:
    if schema is None:
        return ""
    if schema.encoding in _SCHEMA_FORMATS:
        return normalize_type(schema.name)
    return schema.name


def _decoder(resolver: TypeResolver, channel: Channel, schema: Schema | None) -> Decoder:
    msgtype = _type_name(schema)
    if channel.message_encoding not in (CDR, ROS1):
        return Decoder(
            msgtype, None, f"message encoding {channel.message_encoding!r} is not cdr or ros1"
        )
    if schema is None:
        return Decoder(msgtype, None, "the channel has no schema")
    fmt = _SCHEMA_FORMATS.get(schema.encoding)
    if fmt is None:
        return Decoder(msgtype, None, f"schema encoding {schema.encoding!r} is not a ROS one")
    try:
        text = schema.data.decode()
    except UnicodeDecodeError:
        return Decoder(msgtype, None, "the schema text is not UTF-8")
    return resolver.decoder(msgtype, channel.message_encoding, fmt, text)


def _summary(reader: SeekingReader) -> Summary | None:
    return reader.get_summary()


def index_stats(stream: IO[bytes], summary: Summary) -> dict[int, _ChannelStats] | None:
    """Per-channel counts and time spans from the message indexes, or None if incomplete."""
    stats = summary.statistics
    if (
        stats is None
        or not summary.chunk_indexes
        or stats.chunk_count != len(summary.chunk_indexes)
    ):
        return None
    out: dict[int, _ChannelStats] = {}
    for chunk in summary.chunk_indexes:
        if not chunk.message_index_offsets:
            return None
        start = min(chunk.message_index_offsets.values())
        stream.seek(start)
        data = stream.read(chunk.message_index_length)
        pos = 0
        while pos + 9 <= len(data):
            op, length = struct.unpack_from("<BQ", data, pos)
            body = pos + 9
            if op == _OP_MESSAGE_INDEX:
                channel_id, size = struct.unpack_from("<HI", data, body)
                entries = np.frombuffer(data, dtype="<u8", count=size // 8, offset=body + 6)
                times = entries[0::2]
                if times.size:
                    cs = out.setdefault(channel_id, _ChannelStats())
                    cs.add(int(times.min()), int(times.max()), int(times.size))
            pos = body + length
    total = sum(x.count for x in out.values())
    if total != stats.message_count:
        return None
    return out


def _scan(stream: IO[bytes]) -> _Contents:
    """Read every record; count messages per channel."""
    contents = _Contents()
    per_channel: dict[int, list[int]] = {}
    for record in StreamReader(stream).records:
        if isinstance(record, Message):
            per_channel.setdefault(record.channel_id, []).append(record.log_time)
        elif isinstance(record, Channel):
            contents.channels.setdefault(record.id, record)
        elif isinstance(record, Schema):
            contents.schemas.setdefault(record.id, record)
    for channel_id, times in per_channel.items():
        arr = np.asarray(times, dtype=np.int64)
        contents.stats[channel_id] = _ChannelStats(arr.size, int(arr.min()), int(arr.max()))
    return contents


def _contents(stream: IO[bytes]) -> _Contents:
    reader = SeekingReader(stream)
    summary = _summary(reader)
    if summary is not None:
        stats = index_stats(stream, summary)
        complete = set(stats or ()) <= set(summary.channels) and all(
            c.schema_id == 0 or c.schema_id in summary.schemas for c in summary.channels.values()
        )
        if stats is not None and complete:
            return _Contents(dict(summary.schemas), dict(summary.channels), stats)
    stream.seek(0)
    return _scan(stream)


def _open(path: Path) -> IO[bytes]:
    try:
        return path.open("rb")
    except PermissionError as err:
        raise cannot_read(path, "permission denied") from err
    except OSError as err:
        raise cannot_read(path, err.strerror or describe(err)) from err


def _wrap(path: Path, err: BaseException) -> InputError:
    return cannot_read(path, f"not a valid MCAP file, or truncated/corrupt ({describe(err)})")


def _spans(contents: _Contents, resolver: TypeResolver) -> dict[str, Span]:
    spans: dict[str, Span] = {}
    for cid, channel in sorted(contents.channels.items()):
        dec = _decoder(resolver, channel, contents.schemas.get(channel.schema_id))
        span = Span(dec.msgtype, reason=dec.reason)
        cs = contents.stats.get(cid)
        if cs is not None:
            span.add(cs.count, cs.t_first, cs.t_last)
        if channel.topic in spans:
            spans[channel.topic].merge(span)
        else:
            spans[channel.topic] = span
    return spans


def _ros2_profile(path: Path) -> bool:
    """True when the MCAP header names the ros2 profile (then rosbags can read it too)."""
    with _open(path) as stream:
        head = stream.read(64)
    if len(head) < 21 or head[8] != 0x01:
        return False
    (size,) = struct.unpack_from("<I", head, 17)
    return head[21 : 21 + size] == b"ros2"


def _fallback(path: Path, err: BaseException) -> bool:
    """Whether to retry with rosbags' own MCAP reader after the mcap library failed."""
    try:
        return _ros2_profile(path)
    except (InputError, *LIBRARY_ERRORS):  # type: ignore[misc]  # a runtime-built tuple
        raise _wrap(path, err) from err


def mcap_format(path: Path) -> LogFormat:
    """ROS2_MCAP or MCAP_ROS1, by the message encoding of the majority of messages/channels."""
    with _open(path) as stream:
        try:
            contents = _contents(stream)
        except LIBRARY_ERRORS as err:
            if _fallback(path, err):
                return LogFormat.ROS2_MCAP
            raise _wrap(path, err) from err
    counts = {k: v.count for k, v in contents.stats.items()}
    ros1 = cdr = 0
    for cid, channel in contents.channels.items():
        weight = counts.get(cid, 0) if any(counts.values()) else 1
        if channel.message_encoding == ROS1:
            ros1 += weight
        elif channel.message_encoding == CDR:
            cdr += weight
    return LogFormat.MCAP_ROS1 if ros1 > cdr else LogFormat.ROS2_MCAP


def scan_mcap(path: Path) -> tuple[dict[str, Span], list[Finding]]:
    """Per-topic spans of an MCAP file without decoding payloads."""
    with _open(path) as stream:
        try:
            return _spans(_contents(stream), TypeResolver()), []
        except LIBRARY_ERRORS as err:
            if not _fallback(path, err):
                raise _wrap(path, err) from err
            first_error = err
    from ftaudit.ingest.rosbag import scan_bag

    spans, findings = scan_bag(path, LogFormat.ROS2_MCAP)
    return spans, [*findings, _fallback_finding(path, first_error)]


def _fallback_finding(path: Path, err: BaseException) -> Finding:
    return Finding(
        "ingest.mcap_fallback",
        Severity.INFO,
        f"{path.name}: the mcap library could not read the file ({describe(err)}); "
        "read it with rosbags' rosbag2 MCAP reader instead",
    )


def _messages(stream: IO[bytes], topics: Collection[str]) -> Iterator[Message]:
    reader = SeekingReader(stream)
    summary = _summary(reader)
    if summary is not None and summary.chunk_indexes:
        for _, _, message in reader.iter_messages(topics=list(topics), log_time_order=False):
            yield message
        return
    stream.seek(0)
    for record in StreamReader(stream).records:
        if isinstance(record, Message):
            yield record


def collect_mcap(
    path: Path, topics: Collection[str] | None, collectors: Collectors, *, fast: bool = True
) -> list[Finding]:
    """Feed the JointState, Wrench(Stamped) and robot_description messages to ``collectors``.

    ``fast`` reads the chunks with ``ftaudit.ingest.chunks`` and decodes in bulk where it can;
    False keeps to the mcap library and one rosbags decode per message (the reference).
    """
    resolver = TypeResolver()
    with _open(path) as stream:
        try:
            contents = _contents(stream)
        except LIBRARY_ERRORS as err:
            if not _fallback(path, err):
                raise _wrap(path, err) from err
            from ftaudit.ingest.rosbag import collect_bag

            return [
                *collect_bag(path, LogFormat.ROS2_MCAP, topics, collectors, fast=fast),
                _fallback_finding(path, err),
            ]
        try:
            sinks: dict[int, Any] = {}
            for cid, channel in contents.channels.items():
                if topics is not None and channel.topic not in topics:
                    continue
                dec = _decoder(resolver, channel, contents.schemas.get(channel.schema_id))
                if not dec.decodable or not wanted(channel.topic, dec.msgtype):
                    continue
                count = contents.stats[cid].count if cid in contents.stats else 0
                sink = collectors.sink(channel.topic, dec.msgtype, count)
                sinks[cid] = (sink, dec.deserialize, dec.msgtype, dec.bulk)
            if sinks and fast:
                feeders = {
                    cid: Feeder(
                        msgtype,
                        contents.channels[cid].message_encoding == CDR,
                        deserialize,
                        sink,
                        collectors.collector(contents.channels[cid].topic, msgtype)
                        if bulk
                        else None,
                    )
                    for cid, (sink, deserialize, msgtype, bulk) in sinks.items()
                }
                if read_chunks(stream, feeders):
                    return []
            if sinks:
                stream.seek(0)
                names = {contents.channels[cid].topic for cid in sinks}
                for message in _messages(stream, names):
                    entry = sinks.get(message.channel_id)
                    if entry is not None:
                        entry[0](message.log_time, entry[1](message.data))
        except LIBRARY_ERRORS as err:
            raise _wrap(path, err) from err
    return []


__all__ = ["collect_mcap", "mcap_format", "scan_mcap"]
