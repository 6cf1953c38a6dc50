"""rosbag2 storages read in bulk: sqlite3 rows in large batches, MCAP storage files by chunk.

Both feed each (topic, type) key's messages in the order rosbags' storage readers yield them,
so the collectors see what they see on the reference path: sqlite3 runs rosbags' own query
(``ORDER BY timestamp`` over the wanted topic ids) and splits each batch of rows by key; an MCAP
storage is read chunk by chunk (``ftaudit.ingest.chunks``) only when that order is rosbags'
time-merged order, i.e. when each key has one channel whose message-index log times are
non-decreasing in file order and the chunks lie in file order; otherwise the caller reads it
with rosbags.
"""

from __future__ import annotations

import itertools
import struct
import sys
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

from ftaudit.ingest.bulk import Batch, Feeder
from ftaudit.ingest.chunks import chunk_plan, feed_chunks, pread

K = TypeVar("K", bound=Hashable)
_ROWS = 1 << 16
_OP_MESSAGE_INDEX = 0x07


def _batch(blobs: list[bytes], times: list[int]) -> Batch:
    sizes = np.fromiter(map(len, blobs), dtype=np.int64, count=len(blobs))
    starts = np.zeros_like(sizes)
    np.cumsum(sizes[:-1], out=starts[1:])
    buf = np.frombuffer(b"".join(blobs), dtype=np.uint8)
    return Batch(buf, starts, sizes, np.asarray(times, dtype=np.int64))


def read_sqlite(
    dbconn: Any,
    conn_keys: Mapping[int, K],
    feeders: Mapping[K, Feeder],
    per_message: bool,
    start: int | None = None,
    stop: int | None = None,
) -> dict[int, tuple[int, int, int]]:
    """Feed the messages of the topic ids ``conn_keys`` (id -> key) to ``feeders[key]``, those
    with a timestamp in [start, stop) when given; returns the count, first and last timestamp of
    each id ((0, 0, 0) for one without messages)."""
    ids = tuple(conn_keys)
    query = (
        "SELECT topics.id,messages.timestamp,messages.data FROM messages JOIN topics ON "
        f"messages.topic_id=topics.id WHERE topics.id IN ({','.join('?' for _ in ids)}) "
    )
    args: tuple[int, ...] = ids
    if start is not None:
        query, args = query + "AND messages.timestamp >= ? ", (*args, start)
    if stop is not None:
        query, args = query + "AND messages.timestamp < ? ", (*args, stop)
    rows = iter(dbconn.execute(query + "ORDER BY timestamp", args))
    keys = list(dict.fromkeys(conn_keys.values()))
    key_of = np.zeros(max(ids) + 1, dtype=np.int64)
    for cid, key in conn_keys.items():
        key_of[cid] = keys.index(key)
    stats: dict[int, tuple[int, int, int]] = {}
    while block := list(itertools.islice(rows, _ROWS)):
        times = [row[1] for row in block]
        blobs = [row[2] for row in block]
        if per_message:
            blobs = list(map(zstd.decompress, blobs))
        cids = np.array([row[0] for row in block], dtype=np.int64)
        stamps = np.asarray(times, dtype=np.int64)
        for cid in np.unique(cids).tolist():
            mine = stamps[cids == cid]
            n, first, last = stats.get(cid, (0, int(mine[0]), int(mine[0])))
            stats[cid] = (n + mine.size, min(first, int(mine.min())), max(last, int(mine.max())))
        which = key_of[cids]
        for k, key in enumerate(keys):
            if len(keys) == 1:
                batch = _batch(blobs, times)
            else:
                idx = np.flatnonzero(which == k).tolist()
                if not idx:
                    continue
                batch = _batch([blobs[i] for i in idx], [times[i] for i in idx])
            feeder = feeders[key]
            feeder.feed(batch, feeder.decode(batch))
    return {cid: stats.get(cid, (0, 0, 0)) for cid in ids}


def time_indexed(dbconn: Any) -> bool:
    """Whether the messages table has an index led by its timestamp (rosbag2's and rosbags'
    ``timestamp_idx``): then a query of a time range reads that range alone."""
    query = (
        "SELECT 1 FROM pragma_index_list('messages') AS il, pragma_index_info(il.name) AS ii "
        "WHERE ii.seqno = 0 AND ii.name = 'timestamp'"
    )
    return any(True for _ in dbconn.execute(query))


def _in_time_order(stream: Any, channels: set[int]) -> bool:
    """Each channel's message-index log times are non-decreasing in file order, and the
    chunks are listed in file order: then chunk order is rosbags' time-merged order."""
    summary = SeekingReader(stream).get_summary()
    if summary is None or not summary.chunk_indexes:
        return False
    offsets = [c.chunk_start_offset for c in summary.chunk_indexes]
    if offsets != sorted(offsets):
        return False
    last: dict[int, int] = {}
    fd = stream.fileno()
    for chunk in summary.chunk_indexes:
        ids = set(chunk.message_index_offsets)
        if not ids:
            return False
        if not ids & channels:
            continue
        start = min(chunk.message_index_offsets.values())
        data = pread(fd, chunk.message_index_length, start)
        pos = 0
        while pos + 9 <= len(data):
            op, length = struct.unpack_from("<BQ", data, pos)
            body = pos + 9
            if op == _OP_MESSAGE_INDEX:
                channel, size = struct.unpack_from("<HI", data, body)
                if channel in channels and size >= 16:
                    entries = np.frombuffer(data, "<u8", count=size // 8, offset=body + 6)
                    order = np.argsort(entries[1::2], kind="stable")
                    times = entries[0::2][order].astype(np.int64)
                    if bool(np.any(times[1:] < times[:-1])):
                        return False
                    if int(times[0]) < last.get(channel, -(2**63)):
                        return False
                    last[channel] = int(times[-1])
            pos = body + length
    return True


def storage_chunks(
    stream: Any, conn_keys: Mapping[int, K], errors: tuple[type[BaseException], ...]
) -> list[ChunkIndex] | None:
    """The chunks of an MCAP storage file to feed, in order, or None when reading them so would
    not be rosbags' order or the mcap library cannot index the file."""
    keys = list(conn_keys.values())
    if len(set(keys)) != len(keys):
        return None
    try:
        if not _in_time_order(stream, set(conn_keys)):
            return None
        stream.seek(0)
        return chunk_plan(SeekingReader(stream).get_summary(), conn_keys)
    except errors:
        return None


def read_mcap_storage(
    path: Path,
    conn_keys: Mapping[int, K],
    feeders: Mapping[K, Feeder],
    errors: tuple[type[BaseException], ...],
) -> bool:
    """Feed an MCAP storage file's messages chunk by chunk, or return False (nothing read) when
    that would not be rosbags' order or the mcap library cannot index the file."""
    by_channel = {cid: feeders[key] for cid, key in conn_keys.items()}
    with path.open("rb") as stream:
        chunks = storage_chunks(stream, conn_keys, errors)
        if chunks is None:
            return False
        for _ in feed_chunks(stream.fileno(), by_channel, chunks):
            pass
        return True


def sqlite_spans(dbconn: Any, ids: list[int]) -> dict[int, tuple[int, int, int]]:
    """Count, first and last timestamp of each topic id with messages."""
    if not ids:
        return {}
    query = (
        "SELECT topics.id,COUNT(*),MIN(messages.timestamp),MAX(messages.timestamp) FROM messages "
        "JOIN topics ON messages.topic_id=topics.id "
        f"WHERE topics.id IN ({','.join('?' for _ in ids)}) GROUP BY topics.id"
    )
    return {int(c): (int(n), int(a), int(b)) for c, n, a, b in dbconn.execute(query, tuple(ids))}


__all__ = [
    "read_mcap_storage",
    "read_sqlite",
    "sqlite_spans",
    "storage_chunks",
    "time_indexed",
]
