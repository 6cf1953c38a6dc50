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

from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

from ftaudit.errors import InputError
from ftaudit.ingest.bag1 import IndexedBag, SalvageReader, read_chunks
from ftaudit.ingest.bulk import Feeder
from ftaudit.ingest.chunks import LimitExceeded, damage_findings, log_seconds
from ftaudit.ingest.columns import Collectors, wanted
from ftaudit.ingest.formats import LIBRARY_ERRORS, Span, cannot_read, describe
from ftaudit.ingest.mcapindex import index_stats
from ftaudit.ingest.storages import (
    read_mcap_storage,
    read_sqlite,
    sqlite_spans,
)
from ftaudit.ingest.typestores import CDR, ROS1, Decoder, TypeResolver, normalize_type
from ftaudit.records import Finding, LogFormat, Severity

Raw = tuple[tuple[str, str], int, bytes]
_DEF_FORMATS = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}


def _reader(path: Path, fmt: LogFormat, fast: bool = False) -> Reader1 | Reader2:
    if fmt is LogFormat.ROS1_BAG:
        return IndexedBag(path) if fast else SalvageReader(path)
    return Reader2(path)


def _wrap(path: Path, fmt: LogFormat, err: BaseException) -> InputError:
    if isinstance(err, PermissionError):
        return cannot_read(path, "permission denied")
    if isinstance(err, LimitExceeded):
        return cannot_read(path, describe(err))
    kind = "ROS 1 bag" if fmt is LogFormat.ROS1_BAG else "rosbag2 bag"
    return cannot_read(path, f"not a readable {kind}, or truncated/corrupt ({describe(err)})")


def _encoding(conn: Connection) -> str:
    ext = conn.ext
    return ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else ROS1


def _decoder(resolver: TypeResolver, conn: Connection) -> Decoder:
    encoding = _encoding(conn)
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


def _storages(reader: Reader2) -> list[tuple[Any, bool]]:
    """The storage readers of a rosbag2 bag, each with whether its messages are zstd-compressed
    one by one."""
    directory = getattr(reader, "storage", None)
    if isinstance(directory, DirectoryReader):
        per_message = directory.metadata.compression_mode == "message"
        return [(storage, per_message) for storage in directory.storages]
    return [(directory, False)]


def _storage_spans(storage: Any) -> dict[int, tuple[int, int, int]] | None:
    """Count, first and last log time per connection id from a storage's own index (sqlite3
    aggregate, MCAP message indexes), or None when it has none to trust."""
    if isinstance(storage, Sqlite3Reader):
        return sqlite_spans(storage.dbconn, [c.id for c in storage.connections])
    if not isinstance(storage, McapReader):
        return None
    from mcap.reader import SeekingReader

    try:
        with Path(str(storage.path)).open("rb") as stream:
            summary = SeekingReader(stream).get_summary()
            stats = index_stats(stream, summary) if summary is not None else None
    except LIBRARY_ERRORS:
        return None
    if stats is None:
        return None
    return {
        cid: (s.count, s.t_first, s.t_last)
        for cid, s in stats.items()
        if s.count and s.t_first is not None and s.t_last is not None
    }


Stats = dict[int, tuple[int, int, int]]  # connection id -> (count, first, last log time)


def _fast_spans(reader: Reader2, known: dict[int, Stats] | None = None) -> dict[Key, Span]:
    """As the raw scan of ``_spans``, from the storages' indexes where they have them; keys in
    the order of their first message, as the scan finds them. ``known`` has the stats of the
    connections a sqlite3 storage (by its position in ``_storages``) had read already."""
    spans: dict[Key, Span] = {}
    for k, (storage, _) in enumerate(_storages(reader)):
        found: dict[Key, tuple[int, int, int]] = {}
        if known is not None and k in known and isinstance(storage, Sqlite3Reader):
            rest = [c.id for c in storage.connections if c.id not in known[k]]
            read = {cid: v for cid, v in known[k].items() if v[0]}
            by_id: Stats | None = {**read, **sqlite_spans(storage.dbconn, rest)}
        else:
            by_id = _storage_spans(storage)
        if by_id is None:
            times: dict[Key, list[int]] = {}
            for conn, t, _ in storage.messages(storage.connections):
                times.setdefault(_key(conn), []).append(t)
            found = {key: (len(ts), min(ts), max(ts)) for key, ts in times.items()}
        else:
            for conn in storage.connections:
                if conn.id in by_id:
                    n, first, last = by_id[conn.id]
                    if _key(conn) in found:
                        m, f, la = found[_key(conn)]
                        n, first, last = n + m, min(first, f), max(last, la)
                    found[_key(conn)] = (n, first, last)
            found = dict(sorted(found.items(), key=lambda kv: kv[1][1]))
        for key, (n, first, last) in found.items():
            spans.setdefault(key, Span(key[1])).add(n, first, last)
    return spans


def _spans(
    reader: Reader1 | Reader2, fast: bool = False, known: dict[int, Stats] | None = None
) -> dict[Key, Span]:
    """Per-(topic, type) count and log-time span; from the ROS 1 bag index or a raw scan."""
    if fast and isinstance(reader, Reader2):
        return _fast_spans(reader, known)
    spans: dict[Key, Span] = {}
    if isinstance(reader, IndexedBag):
        for conn in reader.connections:
            spans.setdefault(_key(conn), Span(_key(conn)[1])).add(*reader.span(conn.id))
        return spans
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
        # Python ints: an MCAP storage's log times are uint64, past what an int64 holds
        spans.setdefault(key, Span(key[1])).add(len(ts), min(ts), max(ts))
    return spans


def _scan(
    reader: Reader1 | Reader2,
    resolver: TypeResolver,
    fast: bool = False,
    known: dict[int, Stats] | None = None,
) -> tuple[dict[str, Span], dict[Key, Span], list[Finding]]:
    by_key = _spans(reader, fast, known)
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
    if isinstance(reader, SalvageReader):
        findings += salvage_findings(Path(str(reader.path)), reader)
    return spans, by_key, findings


def salvage_findings(path: Path, bag: SalvageReader) -> list[Finding]:
    """What opening a damaged ROS 1 bag found: the index rebuilt (and why), the file cut short
    (what was read, what is lost), the chunks skipped (how many messages of which log time)."""
    sv = bag.salvage
    count, t0, t1 = bag.time_span()
    out = damage_findings(
        path, sv.damage, t0, lambda r: r == "chunk cut short", record="chunk", origin="bag"
    )
    if not sv.reindexed:
        return out
    cut = [d for d in sv.damage if d.reason == "chunk cut short"]
    if sv.cut is None and sv.unindexed and not cut:
        text = (
            f"{path.name} has no index (the recorder did not close it): the index was rebuilt "
            f"from its chunks; all {count} messages read"
        )
        return [*out, Finding("ingest.no_index", Severity.WARNING, text)]
    where = f"at byte {sv.cut}" if sv.cut is not None else "before its index"
    text = (
        f"{path.name} is cut short {where} (of {sv.size}; its index is lost and was rebuilt "
        f"from the chunks): {count} messages read"
    )
    if t1 is not None:
        text += f", log time 0 to {log_seconds(t1, t0)} s"
    if cut:
        d = cut[0]
        text += f"; the chunk at byte {d.offset}"
        if d.start_time is not None:
            text += (
                f" (log time {log_seconds(d.start_time, t0)} to {log_seconds(d.end_time, t0)} s)"
            )
        text += f" is incomplete: {d.read} of its messages read, the rest of it is lost"
    text += "; whatever was recorded after it is lost"
    return [*out, Finding("ingest.truncated", Severity.WARNING, text)]


def scan_bag(
    path: Path, fmt: LogFormat, *, fast: bool = True
) -> tuple[dict[str, Span], list[Finding]]:
    """Per-topic spans of a ROS 1 bag or rosbag2 bag without decoding payloads.

    ``fast`` reads a ROS 1 bag's index with numpy (``IndexedBag``) instead of rosbags' Reader.
    """
    try:
        reader = _reader(path, fmt, fast)
        with reader:
            spans, _, findings = _scan(reader, TypeResolver(), fast)
    except LIBRARY_ERRORS as err:
        raise _wrap(path, fmt, err) from err
    return spans, findings


def _split_indexed(
    bag: IndexedBag, sinks: dict[Key, Any], collectors: Collectors
) -> tuple[dict[int, Feeder], dict[Key, Any]]:
    """The feeders (by connection id) of the topics read chunk by chunk, those with one
    connection whose index is in time order, and the sinks of the others (read through rosbags'
    Reader, the reference)."""
    feeders: dict[int, Feeder] = {}
    slow: dict[Key, Any] = {}
    for key, entry in sinks.items():
        sink, deserialize, msgtype, bulk, _ = entry
        conns = [c for c in bag.connections if _key(c) == key]
        if len(conns) == 1 and bag.in_time_order(conns[0].id):
            target = collectors.collector(key[0], msgtype) if bulk else None
            feeders[conns[0].id] = Feeder(msgtype, False, deserialize, sink, target)
        else:
            slow[key] = entry
    return feeders, slow


def _collect_indexed(
    path: Path, bag: IndexedBag, sinks: dict[Key, Any], collectors: Collectors
) -> None:
    """ROS 1 bag, fast: chunk by chunk for each topic with one connection whose index is in time
    order; any other topic through rosbags' Reader (the reference)."""
    feeders, slow = _split_indexed(bag, sinks, collectors)
    read_chunks(bag, feeders)
    if slow:
        with SalvageReader(path) as reader:
            for key, t, raw in _raw(reader, slow):
                slow[key][0](t, slow[key][1](raw))


def _storage_feeders(
    storage: Any, sinks: dict[Key, Any], collectors: Collectors
) -> tuple[dict[int, Key], dict[Key, Feeder]]:
    """Connection id -> key of a storage's connections in ``sinks``, and a feeder per key."""
    conn_keys = {c.id: _key(c) for c in storage.connections if _key(c) in sinks}
    feeders = {}
    for key in dict.fromkeys(conn_keys.values()):
        sink, deserialize, msgtype, bulk, cdr = sinks[key]
        target = collectors.collector(key[0], msgtype) if bulk else None
        feeders[key] = Feeder(msgtype, cdr, deserialize, sink, target)
    return conn_keys, feeders


def _messages(storage: Any, per_message: bool, sinks: dict[Key, Any], conns: list[Any]) -> None:
    """A storage's messages of ``conns`` through rosbags' storage reader, one decode each."""
    for conn, t, data in storage.messages(conns):
        sink, deserialize = sinks[_key(conn)][:2]
        sink(t, deserialize(zstd.decompress(data) if per_message else data))


def _collect_storages(
    reader: Reader2, sinks: dict[Key, Any], collectors: Collectors
) -> dict[int, Stats]:
    """rosbag2, fast: sqlite3 rows in batches, MCAP storages by chunk; else rosbags' storage
    reader, in the same storage-by-storage order as ``_raw``. Returns the stats of the
    connections read from each sqlite3 storage (by position)."""
    known: dict[int, Stats] = {}
    for k, (storage, per_message) in enumerate(_storages(reader)):
        conn_keys, feeders = _storage_feeders(storage, sinks, collectors)
        if not conn_keys:
            continue
        if isinstance(storage, Sqlite3Reader):
            known[k] = read_sqlite(storage.dbconn, conn_keys, feeders, per_message)
            continue
        if (
            isinstance(storage, McapReader)
            and not per_message
            and read_mcap_storage(Path(str(storage.path)), conn_keys, feeders, LIBRARY_ERRORS)
        ):
            continue
        _messages(
            storage, per_message, sinks, [c for c in storage.connections if c.id in conn_keys]
        )
    return known


def _sinks(
    reader: Reader1 | Reader2,
    topics: Collection[str] | None,
    collectors: Collectors,
    resolver: TypeResolver,
    fast: bool,
    preallocate: bool = True,
) -> dict[Key, Any]:
    """Key -> (sink, deserialize, msgtype, bulk, cdr) of the decoded connections of ``topics``
    (all when None); ``preallocate``: each collector sized for its topic's whole count."""
    counts = _spans(reader, fast) if isinstance(reader, Reader1) and preallocate else {}
    sinks: dict[Key, Any] = {}
    for conn in reader.connections:
        key = _key(conn)
        if key in sinks or (topics is not None and conn.topic not in topics):
            continue
        dec = _decoder(resolver, conn)
        if not dec.decodable or not wanted(conn.topic, dec.msgtype):
            continue
        count = counts[key].count if key in counts else max(conn.msgcount, 0)
        sink = collectors.sink(conn.topic, dec.msgtype, count if preallocate else 0)
        sinks[key] = (sink, dec.deserialize, dec.msgtype, dec.bulk, _encoding(conn) == CDR)
    return sinks


def _collect(
    reader: Reader1 | Reader2,
    path: Path,
    topics: Collection[str] | None,
    collectors: Collectors,
    resolver: TypeResolver,
    fast: bool,
) -> dict[int, Stats]:
    """Feed the decoded topics to ``collectors``; returns what ``_collect_storages`` learnt."""
    sinks = _sinks(reader, topics, collectors, resolver, fast)
    if sinks and isinstance(reader, IndexedBag):
        _collect_indexed(path, reader, sinks, collectors)
    elif sinks and fast and isinstance(reader, Reader2):
        return _collect_storages(reader, sinks, collectors)
    elif sinks:
        for key, t, raw in _raw(reader, sinks):
            sink, deserialize = sinks[key][:2]
            sink(t, deserialize(raw))
    return {}


def collect_bag(
    path: Path,
    fmt: LogFormat,
    topics: Collection[str] | None,
    collectors: Collectors,
    *,
    fast: bool = True,
) -> list[Finding]:
    """Feed the JointState, Wrench(Stamped) and robot_description messages to ``collectors``.

    ``fast`` reads chunks and storages directly and decodes in bulk where it can (``bag1``,
    ``bulk``); False keeps to rosbags' readers and one decode per message (the reference).
    """
    try:
        with _reader(path, fmt, fast) as reader:
            _collect(reader, path, topics, collectors, TypeResolver(), fast)
    except LIBRARY_ERRORS as err:
        raise _wrap(path, fmt, err) from err
    return []


def read_bag(
    path: Path, fmt: LogFormat, topics: Collection[str] | None, collectors: Collectors
) -> tuple[dict[str, Span], list[Finding]]:
    """``collect_bag`` and ``scan_bag`` (fast) with the bag opened once; returns the scan's
    spans and findings. (rosbags counts a sqlite3 storage's rows on every open, and the scan
    takes the spans of the topics read from the rows read.)"""
    resolver = TypeResolver()
    try:
        with _reader(path, fmt, True) as reader:
            known = _collect(reader, path, topics, collectors, resolver, True)
            spans, _, findings = _scan(reader, resolver, True, known)
    except LIBRARY_ERRORS as err:
        raise _wrap(path, fmt, err) from err
    return spans, findings


__all__ = ["collect_bag", "read_bag", "scan_bag"]
