"""ROS 1 bags read chunk by chunk: the bag index into numpy arrays, message records located in bulk.

rosbags' ``Reader`` builds one Python tuple per message from the bag index when it opens a bag
(about 1.5 µs each); ``IndexedBag`` keeps rosbags' parsing of connections, chunk infos and chunk
headers, but reads each IDXDATA record's ``(secs, nsecs, offset)`` entries with
``np.frombuffer``. Chunks are decompressed in worker threads; the message data records of one
connection in one chunk are checked against the first one's record header (same header length
and bytes, the connection's id, the index's time) and cut out in one numpy pass, or, when they
differ, walked one by one the way rosbags does.
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1.reader import Header, RecordType, read_bytes, read_uint32

from ftaudit.ingest.bulk import Batch, Block, Feeder
from ftaudit.ingest.chunks import ordered_map, workers

_NS = 1_000_000_000
_ENTRY = np.dtype([("secs", "<u4"), ("nsecs", "<u4"), ("offset", "<u4")])


@dataclass
class _Entries:
    """Index entries of one connection, chunk by chunk in file order."""

    chunks: list[int] = field(default_factory=list)  # chunk position of each part
    times: list[np.ndarray] = field(default_factory=list)  # (n,) int64 ns
    offsets: list[np.ndarray] = field(default_factory=list)  # (n,) int64, in the chunk

    def all_times(self) -> np.ndarray:
        return np.concatenate(self.times) if self.times else np.empty(0, dtype=np.int64)


class IndexedBag(Reader):
    """A rosbags ``Reader`` whose index is numpy arrays (``entries``); ``messages`` is unused."""

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self.entries: dict[int, _Entries] = {}

    def open(self) -> None:
        """Open the bag and read its index; connections carry their message counts."""
        self.entries = {}
        super().open()
        self.connections = [c._replace(msgcount=self.span(c.id)[0]) for c in self.connections]

    def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
        """Read one IDXDATA record (after the chunk at ``pos``) into ``entries``."""
        assert self.bio
        head = Header.read(self.bio, RecordType.IDXDATA)
        if head.get_uint32("ver") != 1:
            raise ReaderError(f"IDXDATA version {head.get_uint32('ver')} is not supported.")
        conn, count = head.get_uint32("conn"), head.get_uint32("count")
        data = read_bytes(self.bio, read_uint32(self.bio))
        if len(data) != 12 * count:
            raise ReaderError("IDXDATA size does not match its count.")
        arr = np.frombuffer(data, dtype=_ENTRY)
        entries = self.entries.setdefault(conn, _Entries())
        entries.chunks.append(pos)
        entries.times.append(arr["secs"].astype(np.int64) * _NS + arr["nsecs"].astype(np.int64))
        entries.offsets.append(arr["offset"].astype(np.int64))
        indexes.setdefault(conn, [])

    def span(self, conn: int) -> tuple[int, int | None, int | None]:
        """Count, first and last log time (ns) of a connection, as rosbags' index gives them."""
        times = self.entries[conn].all_times() if conn in self.entries else None
        if times is None or not times.size:
            return 0, None, None
        return int(times.size), int(times.min()), int(times.max())

    def in_time_order(self, conn: int) -> bool:
        """True when the connection's index, in file order, is sorted by time: then reading chunk
        by chunk feeds the messages in the order rosbags yields them (a stable time sort)."""
        times = self.entries[conn].all_times() if conn in self.entries else np.empty(0)
        return bool(np.all(times[1:] >= times[:-1]))


def _walk(chunk: bytes, conn: int, times: np.ndarray, offsets: np.ndarray) -> Batch:
    """Message data records at ``offsets``, read one by one as rosbags' ``Reader.messages``."""
    bio = io.BytesIO(chunk)
    starts, sizes = [], []
    for t, offset in zip(times.tolist(), offsets.tolist(), strict=True):
        bio.seek(offset)
        while True:
            header = Header.read(bio)
            have = header.get_uint8("op")
            if have != RecordType.CONNECTION:
                break
            bio.seek(read_uint32(bio), os.SEEK_CUR)
        if have != RecordType.MSGDATA:
            raise ReaderError("Expected to find message data.")
        size = read_uint32(bio)
        if header.get_uint32("conn") != conn or header.get_time("time") != t:
            raise ReaderError("a message record disagrees with the bag index")
        starts.append(bio.tell())
        sizes.append(size)
        if bio.seek(size, os.SEEK_CUR) > len(chunk):
            raise ReaderError("a message record runs past the end of its chunk")
    buf = np.frombuffer(chunk, dtype=np.uint8)
    return Batch(buf, np.asarray(starts, np.int64), np.asarray(sizes, np.int64), times)


def _header_fields(raw: bytes) -> dict[str, tuple[int, int]]:
    """Field name -> (start, end) of its value in a record header's bytes."""
    out, pos = {}, 0
    while pos + 4 <= len(raw):
        (size,) = struct.unpack_from("<I", raw, pos)
        name, sep, _ = raw[pos + 4 : pos + 4 + size].partition(b"=")
        if not sep or pos + 4 + size > len(raw):
            return {}
        start = pos + 4 + len(name) + 1
        out[name.decode(errors="replace")] = (start, pos + 4 + size)
        pos += 4 + size
    return out if pos == len(raw) else {}


def _u32(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    rows = np.lib.stride_tricks.sliding_window_view(buf, 4)[at]
    out: np.ndarray = rows.view("<u4")[:, 0].astype(np.int64)
    return out


def _batch(chunk: bytes, conn: int, times: np.ndarray, offsets: np.ndarray) -> Batch:
    """The connection's message payloads in one chunk, located in bulk when the records agree."""
    buf = np.frombuffer(chunk, dtype=np.uint8)
    end = buf.size
    if not offsets.size or int(offsets.max()) + 4 > end or int(offsets.min()) < 0:
        return _walk(chunk, conn, times, offsets)
    hlen = _u32(buf, offsets)
    hl = int(hlen[0])
    if bool(np.any(hlen != hl)) or int(offsets.max()) + 8 + hl > end:
        return _walk(chunk, conn, times, offsets)
    raw0 = chunk[int(offsets[0]) + 4 : int(offsets[0]) + 4 + hl]
    fields = _header_fields(raw0)
    if {"op", "conn", "time"} - set(fields) or raw0[slice(*fields["op"])] != b"\x02":
        return _walk(chunk, conn, times, offsets)
    heads = np.lib.stride_tricks.sliding_window_view(buf, hl)[offsets + 4]
    t0, t1 = fields["time"]
    if t1 - t0 != 8 or raw0[slice(*fields["conn"])] != struct.pack("<I", conn):
        return _walk(chunk, conn, times, offsets)
    fixed = [(0, t0), (t1, hl)]
    if not all(bool((heads[:, a:b] == heads[0, a:b]).all()) for a, b in fixed if b > a):
        return _walk(chunk, conn, times, offsets)
    stamp = np.ascontiguousarray(heads[:, t0:t1]).view("<u4")
    if not np.array_equal(stamp[:, 0].astype(np.int64) * _NS + stamp[:, 1], times):
        return _walk(chunk, conn, times, offsets)
    sizes = _u32(buf, offsets + 4 + hl)
    starts = offsets + 8 + hl
    if bool(np.any(starts + sizes > end)):
        return _walk(chunk, conn, times, offsets)
    return Batch(buf, starts, sizes, times)


def read_chunks(bag: IndexedBag, feeders: dict[int, Feeder]) -> None:
    """Feed the messages of the ``feeders``' connections (by id), chunk by chunk in file order.

    Each connection must have its own collector and ``bag.in_time_order`` (the caller checks).
    """
    parts: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
    for conn in feeders:
        entries = bag.entries.get(conn, _Entries())
        for pos, times, offsets in zip(entries.chunks, entries.times, entries.offsets, strict=True):
            parts.setdefault(pos, []).append((conn, times, offsets))
    chunks = [c.pos for c in bag.chunk_infos if c.pos in parts]
    assert bag.bio is not None
    fd = bag.bio.fileno()

    def job(pos: int) -> list[tuple[int, Batch, Block | None]]:
        chunk = bag.chunks[pos]
        data = os.pread(fd, chunk.datasize, chunk.datapos)
        if len(data) != chunk.datasize:
            raise ReaderError(f"chunk at {pos} is cut short")
        raw = bytes(chunk.decompressor(data))
        out = []
        for conn, times, offsets in parts[pos]:
            batch = _batch(raw, conn, times, offsets)
            out.append((conn, batch, feeders[conn].decode(batch)))
        return out

    for decoded in ordered_map(job, chunks, workers()):
        for conn, batch, block in decoded:
            feeders[conn].feed(batch, block)


__all__ = ["IndexedBag", "read_chunks"]
