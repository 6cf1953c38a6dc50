"""ROS 1 bags and rosbag2 bags (folders, or bare ``.db3`` storage files), read with rosbags.

Message definitions come from the bag (rosbag1 connection headers; rosbag2 type descriptions in
the storage) and else from rosbags' default ROS 2 typestore. Counts and times of ROS 1 bags come
from the bag index; rosbag2 storages are scanned for log times (payloads are not decoded).
"""

from __future__ import annotations

import sys
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.reader import DirectoryReader

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

from ftaudit.errors import InputError
from ftaudit.ingest.columns import Collectors, wanted
from ftaudit.ingest.formats import LIBRARY_ERRORS, Span, cannot_read, describe
from ftaudit.ingest.typestores import ROS1, Decoder, TypeResolver, normalize_type
from ftaudit.records import Finding, LogFormat, Severity

Raw = tuple[tuple[str, str], int, bytes]
_DEF_FORMATS = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}


def _reader(path: Path, fmt: LogFormat) -> Reader1 | Reader2:
    return Reader1(path) if fmt is LogFormat.ROS1_BAG else Reader2(path)


def _wrap(path: Path, fmt: LogFormat, err: BaseException) -> InputError:
    if isinstance(err, PermissionError):
        return cannot_read(path, "permission denied")
    kind = "ROS 1 bag" if fmt is LogFormat.ROS1_BAG else "rosbag2 bag"
    return cannot_read(path, f"not a readable {kind}, or truncated/corrupt ({describe(err)})")


def _decoder(resolver: TypeResolver, conn: Connection) -> Decoder:
    ext = conn.ext
    encoding = ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else ROS1
    fmt = _DEF_FORMATS.get(conn.msgdef.format, "")
    msgtype = normalize_type(conn.msgtype)
    return resolver.decoder(msgtype, encoding, fmt, conn.msgdef.data if fmt else "")


Key = tuple[str, str]  # (topic, normalized type)


def _key(conn: Connection) -> Key:
    return conn.topic, normalize_type(conn.msgtype)


def _raw(reader: Reader1 | Reader2, keys: Collection[Key] | None = None) -> Iterator[Raw]:
    """(key, log_ns, raw bytes) of every message, or of those whose key is in ``keys``.

    rosbag2 folders are read storage by storage: rosbags' folder reader matches storage
    connections to metadata.yaml by QoS too, and silently yields nothing when a recorder wrote
    different QoS into the two (rosbag2's own talker test bags do).
    """
    directory = getattr(reader, "storage", None)
    if isinstance(reader, Reader2) and isinstance(directory, DirectoryReader):
        per_message = directory.metadata.compression_mode == "message"
        for storage in directory.storages:
            conns = [c for c in storage.connections if keys is None or _key(c) in keys]
            if not conns:
                continue
            for conn, t, data in storage.messages(conns):
                yield _key(conn), t, zstd.decompress(data) if per_message else data
        return
    conns = [c for c in reader.connections if keys is None or _key(c) in keys]
    if conns:
        for conn, t, data in reader.messages(connections=conns):
            yield _key(conn), t, data


def _spans(reader: Reader1 | Reader2) -> dict[Key, Span]:
    """Per-(topic, type) count and log-time span; from the ROS 1 bag index or a raw scan."""
    spans: dict[Key, Span] = {}
    if isinstance(reader, Reader1):
        indexes = getattr(reader, "indexes", {})
        for conn in reader.connections:
            entries = indexes.get(conn.id, [])
            span = spans.setdefault(_key(conn), Span(_key(conn)[1]))
            if entries:
                span.add(len(entries), entries[0].time, entries[-1].time)
        return spans
    times: dict[Key, list[int]] = {}
    for key, t, _ in _raw(reader):
        times.setdefault(key, []).append(t)
    for key, ts in times.items():
        arr = np.asarray(ts, dtype=np.int64)
        spans.setdefault(key, Span(key[1])).add(int(arr.size), int(arr.min()), int(arr.max()))
    return spans


def _scan(
    reader: Reader1 | Reader2, resolver: TypeResolver
) -> tuple[dict[str, Span], dict[Key, Span], list[Finding]]:
    by_key = _spans(reader)
    spans: dict[str, Span] = {}
    stated: dict[str, int] = {}
    decoders = {_key(c): _decoder(resolver, c) for c in reader.connections}
    keys = list(dict.fromkeys([*decoders, *by_key]))
    for key in keys:
        dec = decoders.get(key)
        span = Span(key[1], reason=dec.reason if dec else "not listed in the bag metadata")
        if key in by_key:
            span.merge(by_key[key])
        if key[0] in spans:
            spans[key[0]].merge(span)
        else:
            spans[key[0]] = span
    for conn in reader.connections:
        stated[conn.topic] = stated.get(conn.topic, 0) + conn.msgcount
    findings = [
        Finding(
            "ingest.count_mismatch",
            Severity.WARNING,
            f"topic {topic!r}: the bag metadata says {stated[topic]} messages, "
            f"the storage holds {span.count}",
        )
        for topic, span in spans.items()
        if isinstance(reader, Reader2) and stated.get(topic, span.count) != span.count
    ]
    return spans, by_key, findings


def scan_bag(path: Path, fmt: LogFormat) -> tuple[dict[str, Span], list[Finding]]:
    """Per-topic spans of a ROS 1 bag or rosbag2 bag without decoding payloads."""
    try:
        reader = _reader(path, fmt)
        with reader:
            spans, _, findings = _scan(reader, TypeResolver())
    except LIBRARY_ERRORS as err:
        raise _wrap(path, fmt, err) from err
    return spans, findings


def collect_bag(
    path: Path, fmt: LogFormat, topics: Collection[str] | None, collectors: Collectors
) -> list[Finding]:
    """Feed the JointState, Wrench(Stamped) and robot_description messages to ``collectors``."""
    resolver = TypeResolver()
    try:
        reader = _reader(path, fmt)
        with reader:
            counts = _spans(reader) if isinstance(reader, Reader1) else {}
            sinks: dict[Key, Any] = {}
            for conn in reader.connections:
                key = _key(conn)
                if key in sinks or (topics is not None and conn.topic not in topics):
                    continue
                dec = _decoder(resolver, conn)
                if not dec.decodable or not wanted(conn.topic, dec.msgtype):
                    continue
                count = counts[key].count if key in counts else max(conn.msgcount, 0)
                sinks[key] = (collectors.sink(conn.topic, dec.msgtype, count), dec.deserialize)
            if sinks:
                for key, t, raw in _raw(reader, sinks):
                    sink, deserialize = sinks[key]
                    sink(t, deserialize(raw))
    except LIBRARY_ERRORS as err:
        raise _wrap(path, fmt, err) from err
    return []


__all__ = ["collect_bag", "scan_bag"]
