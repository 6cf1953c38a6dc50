"""Plain MCAP files (and bare rosbag2 MCAP storage files), read with the ``mcap`` library.

Each channel is decoded by its own message encoding: ``cdr`` with a ``ros2msg``/``ros2idl``
schema, ``ros1`` with a ``ros1msg`` schema. Other encodings (json, protobuf, ...) are counted but
marked not decodable. ``inspect`` uses the summary (statistics and message indexes) when the file
has them and scans the records otherwise.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary

from ftaudit.errors import InputError
from ftaudit.ingest.bulk import Feeder
from ftaudit.ingest.chunks import (
    RECORD_ERRORS,
    Damage,
    LimitExceeded,
    Walk,
    batches,
    chunk_contents,
    chunk_data,
    chunk_message_count,
    damage_findings,
    log_seconds,
    message_heads,
    parse_chunk,
    pread,
    read_chunks,
    walk_mcap,
)
from ftaudit.ingest.columns import Collectors, wanted
from ftaudit.ingest.formats import LIBRARY_ERRORS, Span, cannot_read, describe
from ftaudit.ingest.mcapindex import ChannelStats, index_stats
from ftaudit.ingest.typestores import CDR, ROS1, Decoder, TypeResolver, normalize_type
from ftaudit.records import Finding, LogFormat, Severity
from ftaudit.safe_read import check_regular

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl"}
_OP_CHUNK = 0x06


@dataclass
class _Contents:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    stats: dict[int, ChannelStats] = field(default_factory=dict)
    walk: Walk | None = None  # set when the file was read sequentially (no usable summary)

    def t0(self) -> int | None:
        """Log time (ns) of the first message read."""
        firsts = [s.t_first for s in self.stats.values() if s.t_first is not None]
        return min(firsts) if firsts else None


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


def _summary(stream: IO[bytes]) -> Summary | None:
    """The file's summary, or None when it has none or it cannot be read (cut short, corrupt)."""
    try:
        stream.seek(0)
        return SeekingReader(stream).get_summary()
    except RECORD_ERRORS:
        return None


def _scan(stream: IO[bytes]) -> _Contents:
    """Read the data section record by record up to any damage; count messages per channel."""
    contents = _Contents(walk=Walk(_size(stream)))
    assert contents.walk is not None
    for op, record in walk_mcap(stream, contents.walk):
        records: list[object] = [record]
        if op == _OP_CHUNK:
            assert isinstance(record, bytes)
            records, offsets = chunk_contents(record)
            for cid, offs in offsets.items():
                times = message_heads(record, offs)["log_time"]
                cs = contents.stats.setdefault(cid, ChannelStats())
                cs.add(int(times.min()), int(times.max()), int(times.size))
        for item in records:
            if isinstance(item, Message):
                contents.stats.setdefault(item.channel_id, ChannelStats()).add(
                    item.log_time, item.log_time, 1
                )
            elif isinstance(item, Channel):
                contents.channels.setdefault(item.id, item)
            elif isinstance(item, Schema):
                contents.schemas.setdefault(item.id, item)
    return contents


def _size(stream: IO[bytes]) -> int:
    return os.fstat(stream.fileno()).st_size


def _contents(stream: IO[bytes]) -> _Contents:
    summary = _summary(stream)
    if summary is not None:
        try:
            stats = index_stats(stream, summary)
        except RECORD_ERRORS:
            stats = None
        complete = set(stats or ()) <= set(summary.channels) and all(
            c.schema_id == 0 or c.schema_id in summary.schemas for c in summary.channels.values()
        )
        if stats is not None and complete:
            return _Contents(dict(summary.schemas), dict(summary.channels), stats)
    return _scan(stream)


def _open(path: Path) -> IO[bytes]:
    check_regular(path, "log")
    try:
        return path.open("rb")
    except PermissionError as err:
        raise cannot_read(path, "permission denied") from err
    except OSError as err:
        raise cannot_read(path, err.strerror or describe(err)) from err


def _wrap(path: Path, err: BaseException) -> InputError:
    if isinstance(err, LimitExceeded):
        return cannot_read(path, describe(err))
    return cannot_read(path, f"not a valid MCAP file, or corrupt ({describe(err)})")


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


class RosbagsFallback(Exception):
    """The mcap library cannot read the file but rosbags' rosbag2 MCAP reader may: the reader
    table (``ingest.readers``) reads it so, with ``finding`` saying so."""

    def __init__(self, finding: Finding) -> None:
        super().__init__(finding.message)
        self.finding = finding


def _fallback(path: Path, err: BaseException) -> bool:
    """Whether to retry with rosbags' own MCAP reader after the mcap library failed."""
    if isinstance(err, LimitExceeded):
        raise _wrap(path, err) from err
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
            contents = _contents(stream)
            return _spans(contents, TypeResolver()), walk_findings(path, contents)
        except LIBRARY_ERRORS as err:
            if not _fallback(path, err):
                raise _wrap(path, err) from err
            raise RosbagsFallback(_fallback_finding(path, err)) from err


def _fallback_finding(path: Path, err: BaseException) -> Finding:
    return Finding(
        "ingest.mcap_fallback",
        Severity.INFO,
        f"{path.name}: the mcap library could not read the file ({describe(err)}); "
        "read it with rosbags' rosbag2 MCAP reader instead",
    )


def _damage(path: Path, damage: list[Damage], t0: int | None) -> list[Finding]:
    """damage_findings of an MCAP file's records; a cut has its own finding."""
    return damage_findings(
        path, damage, t0, lambda r: r.startswith("chunk cut short") or r.endswith("cut short")
    )


def walk_findings(path: Path, contents: _Contents) -> list[Finding]:
    """What a sequential read found: the file cut short (what was read, what is lost) and the
    damaged records it stepped over."""
    walk = contents.walk
    if walk is None:
        return []
    t0 = contents.t0()
    lasts = [s.t_last for s in contents.stats.values() if s.t_last is not None]
    count = sum(s.count for s in contents.stats.values())
    out = _damage(path, walk.damage or [], t0)
    if walk.end is None:
        return out
    if walk.data_end:
        text = (
            f"{path.name} ends inside its summary section (at byte {walk.end} of {walk.size}): "
            f"its index is lost, but the data section is complete; all {count} messages read"
        )
        return [*out, Finding("ingest.no_summary", Severity.WARNING, text)]
    cut = [d for d in walk.damage or [] if d.offset == walk.end]
    text = (
        f"{path.name} is cut short at byte {walk.size} (no summary or footer; the last whole "
        f"record ends at byte {walk.end}): {count} messages read"
    )
    if lasts:
        text += f", log time 0 to {log_seconds(max(lasts), t0)} s"
    if cut and cut[0].start_time is not None:
        d = cut[0]
        text += (
            f"; the chunk at byte {d.offset} (log time {log_seconds(d.start_time, t0)} to "
            f"{log_seconds(d.end_time, t0)} s) is incomplete: {d.read} of its messages read, "
            "the rest of it is lost"
        )
    text += "; whatever was recorded after it is lost"
    return [*out, Finding("ingest.truncated", Severity.WARNING, text)]


def _reference_chunks(
    stream: IO[bytes], summary: Summary, names: set[str], sinks: dict[int, Any]
) -> list[Damage]:
    """The messages of the chunks that hold the ``names`` topics, chunk by chunk in the summary's
    order (as the mcap library's ``iter_messages(log_time_order=False)``), records parsed by the
    mcap library; a damaged chunk is skipped, as ``read_chunks`` does."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    damage: list[Damage] = []
    fd = stream.fileno()
    for index in summary.chunk_indexes:
        ids = index.message_index_offsets
        if ids and not any(
            summary.channels[c].topic in names for c in ids if c in summary.channels
        ):
            continue
        where = f"chunk at byte {index.chunk_start_offset}"
        raw = pread(fd, index.chunk_length, index.chunk_start_offset)
        try:
            if len(raw) < 9 or raw[0] != _OP_CHUNK:
                raise ValueError(f"no chunk record at byte {index.chunk_start_offset}")
            head = parse_chunk(raw[9:], where)
            data = chunk_data(head, where)
            chunk = Chunk("", data, head.start_time, head.end_time, 0, len(data))
            try:
                records = breakup_chunk(chunk)
            except RECORD_ERRORS as err:
                raise ValueError(f"{where} is corrupt") from err
        except LimitExceeded:
            raise
        except RECORD_ERRORS as err:
            damage.append(
                Damage(
                    index.chunk_start_offset,
                    str(err) or type(err).__name__,
                    index.message_start_time,
                    index.message_end_time,
                    chunk_message_count(fd, index),
                )
            )
            continue
        for record in records:
            if isinstance(record, Message) and record.channel_id in sinks:
                sink, deserialize = sinks[record.channel_id][:2]
                sink(record.log_time, deserialize(record.data))
    return damage


def _walked(
    stream: IO[bytes], sinks: dict[int, Any], feeders: dict[int, Feeder] | None, walk: Walk
) -> None:
    """Feed the ``sinks``' messages from a sequential read (``walk_mcap``): whole chunks in bulk
    through ``feeders`` when given, else (and for messages outside chunks) one by one."""
    for op, record in walk_mcap(stream, walk):
        if op == _OP_CHUNK:
            assert isinstance(record, bytes)
            _, offsets = chunk_contents(record)
            mine = {cid: offs for cid, offs in offsets.items() if cid in sinks}
            if feeders is not None:
                for cid, batch in batches(record, mine).items():
                    feeders[cid].feed(batch, feeders[cid].decode(batch))
                continue
            heads = {cid: message_heads(record, offs) for cid, offs in mine.items()}
            order = sorted(
                (int(o), cid, k) for cid, offs in mine.items() for k, o in enumerate(offs)
            )
            for off, cid, k in order:
                size = int(heads[cid]["length"][k]) - 22
                data = record[off + 31 : off + 31 + size]
                sinks[cid][0](int(heads[cid]["log_time"][k]), sinks[cid][1](data))
        elif isinstance(record, Message) and record.channel_id in sinks:
            sink, deserialize = sinks[record.channel_id][:2]
            sink(record.log_time, deserialize(record.data))


def _opened(path: Path, stream: IO[bytes]) -> _Contents:
    """The file's contents; RosbagsFallback when rosbags should read it instead."""
    try:
        return _contents(stream)
    except LIBRARY_ERRORS as err:
        if not _fallback(path, err):
            raise _wrap(path, err) from err
        raise RosbagsFallback(_fallback_finding(path, err)) from err


def _sinks(
    contents: _Contents,
    topics: Collection[str] | None,
    collectors: Collectors,
    resolver: TypeResolver,
    preallocate: bool = True,
) -> dict[int, Any]:
    """Channel id -> (sink, deserialize, msgtype, bulk) of the decoded channels of ``topics``
    (all when None); ``preallocate``: each collector sized for its topic's whole count."""
    sinks: dict[int, Any] = {}
    for cid, channel in contents.channels.items():
        if topics is not None and channel.topic not in topics:
            continue
        dec = _decoder(resolver, channel, contents.schemas.get(channel.schema_id))
        if not dec.decodable or not wanted(channel.topic, dec.msgtype):
            continue
        count = contents.stats[cid].count if cid in contents.stats and preallocate else 0
        sink = collectors.sink(channel.topic, dec.msgtype, count)
        sinks[cid] = (sink, dec.deserialize, dec.msgtype, dec.bulk)
    return sinks


def _feeders(
    contents: _Contents, sinks: dict[int, Any], collectors: Collectors
) -> dict[int, Feeder]:
    return {
        cid: Feeder(
            msgtype,
            contents.channels[cid].message_encoding == CDR,
            deserialize,
            sink,
            collectors.collector(contents.channels[cid].topic, msgtype) if bulk else None,
        )
        for cid, (sink, deserialize, msgtype, bulk) in sinks.items()
    }


def _read_file(
    stream: IO[bytes],
    path: Path,
    contents: _Contents,
    sinks: dict[int, Any],
    feeders: dict[int, Feeder] | None,
) -> list[Finding]:
    """Feed the ``sinks``' messages of the whole file: by chunk (``feeders``, fast) or through
    the mcap library (None), else sequentially; returns what damage that found."""
    t0 = contents.t0()
    if contents.walk is None:
        damage: list[Damage] = []
        summary = _summary(stream)
        if feeders is not None and read_chunks(stream, feeders, damage):
            return _damage(path, damage, t0)
        if summary is not None and summary.chunk_indexes and feeders is None:
            names = {contents.channels[cid].topic for cid in sinks}
            return _damage(path, _reference_chunks(stream, summary, names, sinks), t0)
    walk = Walk(_size(stream))
    _walked(stream, sinks, feeders, walk)
    # a file read sequentially reported its damage when it was scanned
    return [] if contents.walk is not None else _damage(path, walk.damage or [], t0)


def collect_mcap(
    path: Path, topics: Collection[str] | None, collectors: Collectors, *, fast: bool = True
) -> list[Finding]:
    """Feed the JointState, Wrench(Stamped) and robot_description messages to ``collectors``.

    ``fast`` reads the chunks with ``ftaudit.ingest.chunks`` and decodes in bulk where it can;
    False keeps to the mcap library and one rosbags decode per message (the reference).
    """
    with _open(path) as stream:
        contents = _opened(path, stream)
        try:
            sinks = _sinks(contents, topics, collectors, TypeResolver())
            if not sinks:
                return []
            feeders = _feeders(contents, sinks, collectors) if fast else None
            return _read_file(stream, path, contents, sinks, feeders)
        except LIBRARY_ERRORS as err:
            raise _wrap(path, err) from err


__all__ = ["collect_mcap", "mcap_format", "scan_mcap"]
