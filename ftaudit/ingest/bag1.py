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

import bz2
import io
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1.reader import (
    Chunk,
    ChunkInfo,
    Header,
    IndexData,
    RecordType,
    read_bytes,
    read_uint32,
)

from ftaudit.ingest.bulk import Batch, Block, Feeder
from ftaudit.ingest.chunks import (
    DECOMPRESS_ERRORS,
    Damage,
    LimitExceeded,
    check_size,
    pread,
    workers,
)
from ftaudit.threads import ordered_map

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


_BAG_ERRORS: tuple[type[BaseException], ...] = (
    ReaderError,
    *DECOMPRESS_ERRORS,
    EOFError,
    AssertionError,
    KeyError,
    OSError,
)


def bag_decompress(compression: str, size: int, partial: bool = False) -> Callable[[bytes], bytes]:
    """The decompressor of a chunk record (``size`` bytes uncompressed, as its header says),
    bounded to ``size``: ValueError when the data do not decompress to it, LimitExceeded when it
    is beyond the chunk limit. ``partial``: the data are cut short; return what decompresses."""
    check_size(size, "a bag chunk")

    def run(data: bytes) -> bytes:
        if compression == "none":
            out = bytes(data)
        elif compression == "bz2":
            dec = bz2.BZ2Decompressor()
            try:
                out = dec.decompress(data, max_length=size)
            except OSError as err:
                if not partial:
                    raise ValueError(f"bz2 chunk does not decompress: {err}") from err
                out = b""
            if not partial and not dec.eof:
                raise ValueError("bz2 chunk does not decompress to its stated size")
        elif compression == "lz4":
            import lz4.frame

            ldec = lz4.frame.LZ4FrameDecompressor()
            try:
                out = bytes(ldec.decompress(data, max_length=size))
            except RuntimeError as err:
                if not partial:
                    raise ValueError(f"lz4 chunk does not decompress: {err}") from err
                out = b""
            if not partial and not ldec.eof:
                raise ValueError("lz4 chunk does not decompress to its stated size")
        else:
            raise ValueError(f"chunk compression {compression!r} is not supported")
        if not partial and len(out) != size:
            raise ValueError(f"chunk decompresses to {len(out)} bytes, its header says {size}")
        return out

    return run


@dataclass
class Salvage:
    """What opening a ROS 1 bag found wrong: ``reindexed`` when its index was missing or
    unreadable and was rebuilt from its chunks (``cut`` the byte where the readable data end,
    None when the file ends at a record boundary; ``unindexed`` when its header says the
    recorder never wrote the index), and the chunks skipped or cut short."""

    size: int = 0
    reindexed: bool = False
    unindexed: bool = False
    index_lost: bool = False
    cut: int | None = None
    damage: list[Damage] = field(default_factory=list)


class SalvageReader(Reader):
    """rosbags' ``Reader`` that reads what is intact of a damaged bag: chunk sizes bounded, a
    chunk that does not decompress skipped (its index entries dropped), and a missing or
    damaged index rebuilt by walking the chunks, as ``rosbag reindex`` does."""

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self.salvage = Salvage()

    def open(self) -> None:
        """Open the bag; rebuild its index when it is missing or damaged. When that fails the
        file is closed again (the caller has no reader to close)."""
        try:
            self._open()
        except BaseException:
            if self.bio is not None:
                self.close()
            raise

    def _open(self) -> None:
        if self._read_index(super().open):
            self._check_chunks()

    def _read_index(self, read: Callable[[], None]) -> bool:
        """``read()`` (rosbags' open: header, connections, chunk infos); True when that read
        the index, False when it was missing or damaged and the chunks were walked instead."""
        self.salvage = Salvage(size=self.path.stat().st_size)
        try:
            read()
        except PermissionError:
            raise
        except _BAG_ERRORS as err:
            if self.bio is not None:
                self.close()
            if isinstance(err, LimitExceeded) or not self._magic_ok():
                raise
            self._reindex()
            return False
        return True

    def _magic_ok(self) -> bool:
        with self.path.open("rb") as f:
            return f.read(13) == b"#ROSBAG V2.0\n"

    def read_chunk(self) -> Chunk:
        """Read a chunk record header; its decompressor is bounded to the size it states."""
        assert self.bio
        header = Header.read(self.bio, RecordType.CHUNK)
        compression = header.get_string("compression")
        size = header.get_uint32("size")
        datasize = read_uint32(self.bio)
        datapos = self.bio.tell()
        self.bio.seek(datasize, os.SEEK_CUR)
        return Chunk(datasize, datapos, bag_decompress(compression, size))

    def message_times(self) -> np.ndarray:
        """Log times (ns) of every message in the index, int64."""
        times = [e.time for es in self.indexes.values() for e in es]
        return np.asarray(times, dtype=np.int64)

    def time_span(self) -> tuple[int, int | None, int | None]:
        """Count, first and last log time (ns) of the messages in the index."""
        times = self.message_times()
        if not times.size:
            return 0, None, None
        return int(times.size), int(times.min()), int(times.max())

    def drop_chunk(self, pos: int, reason: str) -> None:
        """Skip the chunk at ``pos``: its index entries go, the damage is recorded."""
        info = next((c for c in self.chunk_infos if c.pos == pos), None)
        lost = sum(info.connection_counts.values()) if info else None
        start, end = (info.start_time, info.end_time - 1) if info else (None, None)
        self.salvage.damage.append(Damage(pos, reason, start, end, lost))
        self.indexes = {k: [e for e in v if e.chunk_pos != pos] for k, v in self.indexes.items()}
        self.connections = [
            c._replace(msgcount=len(self.indexes.get(c.id, []))) for c in self.connections
        ]

    def _check_chunks(self) -> None:
        """Reference path: decompress every chunk once, so that a damaged one is skipped as the
        fast path skips it while reading."""
        assert self.bio
        for info in list(self.chunk_infos):
            chunk = self.chunks[info.pos]
            try:
                chunk.decompressor(read_bytes(self._seek(chunk.datapos), chunk.datasize))
            except LimitExceeded:
                raise
            except _BAG_ERRORS as err:
                self.drop_chunk(info.pos, str(err) or type(err).__name__)

    def _seek(self, pos: int) -> Any:
        assert self.bio
        self.bio.seek(pos)
        return self.bio

    def _reindex(self) -> None:
        """Rebuild connections, chunk infos and index entries by walking the records."""
        self.bio = self.path.open("rb")
        bio, size, sv = self.bio, self.salvage.size, self.salvage
        sv.reindexed = True
        bio.readline()
        connections: dict[int, Connection] = {}
        index: dict[int, list[IndexData]] = {}
        infos: list[ChunkInfo] = []
        pos = bio.tell()
        first = True
        while pos < size:
            bio.seek(pos)
            try:
                header = Header.read(bio)
                datasize = read_uint32(bio)
                op = header.get_uint8("op")
            except _BAG_ERRORS:
                sv.cut = pos
                break
            datapos = bio.tell()
            if first and op == RecordType.BAGHEADER:
                sv.unindexed = header.get_uint64("index_pos") == 0
                sv.index_lost = header.get_uint64("index_pos") >= size
            first = False
            cut = datapos + datasize > size
            if op == RecordType.CHUNK:
                self._walk_chunk(pos, header, datapos, min(datasize, size - datapos), cut,
                                 connections, index, infos)  # fmt: skip
            elif op == RecordType.CONNECTION and not cut:
                try:
                    conn = self._connection_at(bio, pos)
                    connections.setdefault(conn.id, conn)
                except _BAG_ERRORS:
                    pass
            if cut:
                sv.cut = pos
                break
            pos = datapos + datasize
        self.indexes = {cid: sorted(index.get(cid, [])) for cid in connections}
        self.connections = [
            c._replace(msgcount=len(self.indexes[c.id])) for c in connections.values()
        ]
        self.chunk_infos = infos

    def _connection_at(self, bio: Any, pos: int) -> Connection:
        saved = self.bio
        try:
            bio.seek(pos)
            self.bio = bio
            return self.read_connection()
        finally:
            self.bio = saved

    def _walk_chunk(
        self,
        pos: int,
        header: Header,
        datapos: int,
        datasize: int,
        cut: bool,
        connections: dict[int, Connection],
        index: dict[int, list[IndexData]],
        infos: list[ChunkInfo],
    ) -> None:
        assert self.bio
        sv = self.salvage
        try:
            compression = header.get_string("compression")
            usize = header.get_uint32("size")
            decompress = bag_decompress(compression, usize, partial=cut)
            raw = decompress(read_bytes(self._seek(datapos), datasize))
        except LimitExceeded:
            raise
        except _BAG_ERRORS as err:
            sv.damage.append(Damage(pos, "chunk cut short" if cut else str(err)))
            return
        bio = io.BytesIO(raw)
        found: list[IndexData] = []
        conns: dict[int, int] = {}
        at = 0
        broken = ""
        while at < len(raw):
            try:
                bio.seek(at)
                head = Header.read(bio)
                length = read_uint32(bio)
                op = head.get_uint8("op")
                after = bio.tell() + length
                if after > len(raw):
                    raise ReaderError("record runs past the end of its chunk")
                if op == RecordType.CONNECTION:
                    conn = self._connection_at(bio, at)
                    connections.setdefault(conn.id, conn)
                elif op == RecordType.MSGDATA:
                    cid = head.get_uint32("conn")
                    found.append(IndexData(head.get_time("time"), pos, at))
                    conns[cid] = conns.get(cid, 0) + 1
                    index.setdefault(cid, []).append(found[-1])
            except _BAG_ERRORS as err:
                broken = str(err) or type(err).__name__
                break
            at = after
        times = [e.time for e in found]
        start, end = (min(times), max(times)) if times else (None, None)
        if found and start is not None and end is not None:
            infos.append(ChunkInfo(pos, start, end + 1, conns))
            # a cut chunk is kept decompressed; a whole one is read again from the file
            self.chunks[pos] = (
                Chunk(0, 0, _constant(raw))
                if cut
                else Chunk(datasize, datapos, bag_decompress(compression, usize))
            )
        if cut:
            sv.damage.append(Damage(pos, "chunk cut short", start, end, None, len(found)))
        elif broken:
            reason = f"its records are corrupt ({broken})"
            sv.damage.append(Damage(pos, reason, start, end, None, len(found)))


def _constant(raw: bytes) -> Callable[[bytes], bytes]:
    def run(_data: bytes) -> bytes:
        return raw

    return run


# chunk position -> (connection, times, offsets) of each connection's entries in the chunk
Parts = Mapping[int, list[tuple[int, np.ndarray, np.ndarray]]]


def index_record(bio: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """The connection, log times (ns) and record offsets of the IDXDATA record at ``bio``."""
    head = Header.read(bio, RecordType.IDXDATA)
    if head.get_uint32("ver") != 1:
        raise ReaderError(f"IDXDATA version {head.get_uint32('ver')} is not supported.")
    conn, count = head.get_uint32("conn"), head.get_uint32("count")
    data = read_bytes(bio, read_uint32(bio))
    if len(data) != 12 * count:
        raise ReaderError("IDXDATA size does not match its count.")
    arr = np.frombuffer(data, dtype=_ENTRY)
    times = arr["secs"].astype(np.int64) * _NS + arr["nsecs"].astype(np.int64)
    return conn, times, arr["offset"].astype(np.int64)


class IndexedBag(SalvageReader):
    """A ``SalvageReader`` whose index is numpy arrays (``entries``); ``messages`` is unused."""

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self.entries: dict[int, _Entries] = {}

    def _open(self) -> None:
        """Open the bag and read its index; connections carry their message counts."""
        self.entries = {}
        if not self._read_index(lambda: Reader.open(self)):
            self.entries = {}
            self._entries_from_index()
        self.connections = [c._replace(msgcount=self.span(c.id)[0]) for c in self.connections]

    def _entries_from_index(self) -> None:
        """``entries`` of a rebuilt index: per connection, chunk by chunk in file order, each
        chunk's messages in record order."""
        order = {info.pos: k for k, info in enumerate(self.chunk_infos)}
        for cid, items in self.indexes.items():
            parts: dict[int, list[IndexData]] = {}
            for e in sorted(items, key=lambda e: (order[e.chunk_pos], e.offset)):
                parts.setdefault(e.chunk_pos, []).append(e)
            entries = self.entries.setdefault(cid, _Entries())
            for chunk_pos, es in parts.items():
                entries.chunks.append(chunk_pos)
                entries.times.append(np.array([e.time for e in es], dtype=np.int64))
                entries.offsets.append(np.array([e.offset for e in es], dtype=np.int64))

    def drop_chunk(self, pos: int, reason: str) -> None:
        """Skip the chunk at ``pos`` (found damaged while reading): its entries go too."""
        super().drop_chunk(pos, reason)
        for entries in self.entries.values():
            keep = [k for k, c in enumerate(entries.chunks) if c != pos]
            entries.chunks = [entries.chunks[k] for k in keep]
            entries.times = [entries.times[k] for k in keep]
            entries.offsets = [entries.offsets[k] for k in keep]
        self.connections = [c._replace(msgcount=self.span(c.id)[0]) for c in self.connections]

    def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
        """Read one IDXDATA record (after the chunk at ``pos``) into ``entries``."""
        assert self.bio
        conn, times, offsets = index_record(self.bio)
        entries = self.entries.setdefault(conn, _Entries())
        entries.chunks.append(pos)
        entries.times.append(times)
        entries.offsets.append(offsets)
        indexes.setdefault(conn, [])

    def chunk_parts(self, conns: Iterable[int]) -> tuple[list[int], Parts]:
        """The chunks (positions, in file order) that hold messages of the connections
        ``conns``, and each chunk's index entries of them."""
        parts: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
        for conn in conns:
            entries = self.entries.get(conn, _Entries())
            chunks = zip(entries.chunks, entries.times, entries.offsets, strict=True)
            for pos, times, offsets in chunks:
                parts.setdefault(pos, []).append((conn, times, offsets))
        return [c.pos for c in self.chunk_infos if c.pos in parts], parts

    def message_times(self) -> np.ndarray:
        """Log times (ns) of every message in the index, int64."""
        parts = [e.all_times() for e in self.entries.values()]
        return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)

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


def feed_chunks(
    bag: IndexedBag, feeders: dict[int, Feeder], chunks: Sequence[int], parts: Parts
) -> Iterator[int]:
    """Feed the ``feeders``' messages of ``chunks`` (of ``bag.chunk_parts``) in order,
    decompressed in worker threads a few chunks ahead; yields each chunk's position once its
    messages are fed (or it was skipped). Damage as ``read_chunks``."""
    assert bag.bio is not None
    fd = bag.bio.fileno()

    def job(pos: int) -> list[tuple[int, Batch, Block | None]] | str:
        chunk = bag.chunks[pos]
        try:
            data = pread(fd, chunk.datasize, chunk.datapos)
            if len(data) != chunk.datasize:
                raise ReaderError(f"chunk at {pos} is cut short")
            raw = bytes(chunk.decompressor(data))
            out = []
            for conn, times, offsets in parts[pos]:
                batch = _batch(raw, conn, times, offsets)
                out.append((conn, batch, feeders[conn].decode(batch)))
        except LimitExceeded:
            raise
        except _BAG_ERRORS as err:
            return str(err) or type(err).__name__
        return out

    for pos, decoded in zip(chunks, ordered_map(job, chunks, workers()), strict=True):
        if isinstance(decoded, str):
            bag.drop_chunk(pos, decoded)
        else:
            for conn, batch, block in decoded:
                feeders[conn].feed(batch, block)
        yield pos


def read_chunks(bag: IndexedBag, feeders: dict[int, Feeder]) -> None:
    """Feed the messages of the ``feeders``' connections (by id), chunk by chunk in file order.

    Each connection must have its own collector and ``bag.in_time_order`` (the caller checks).
    A chunk that does not decompress to its stated size, or whose records disagree with the
    index, is skipped (``bag.drop_chunk``); one beyond the chunk limit raises LimitExceeded.
    """
    chunks, parts = bag.chunk_parts(feeders)
    for _ in feed_chunks(bag, feeders, chunks, parts):
        pass


__all__ = [
    "IndexedBag",
    "Salvage",
    "SalvageReader",
    "bag_decompress",
    "feed_chunks",
    "index_record",
    "read_chunks",
]
