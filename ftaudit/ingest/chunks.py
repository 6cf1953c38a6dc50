"""Read MCAP chunks directly: decompress in worker threads, locate messages with numpy.

The mcap library parses every record of a chunk in Python; here a chunk is read with
``os.pread``, decompressed (zstd, lz4 or none; both libraries release the GIL, so two threads
use both cores), and its messages are found from the chunk's message index records, checked
against the record headers they point at (opcode, channel, log time, length) in one numpy pass.
A chunk without message indexes, or whose index disagrees with its records, is walked record by
record instead. Messages of each channel go to its ``Feeder`` as one ``Batch`` per chunk, in
the order the mcap library yields them (chunk index order, then record order), so the
collectors see the same sequence as on the reference path.
"""

from __future__ import annotations

import os
import struct
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import IO, TypeVar

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex

from ftaudit.ingest.bulk import Batch, Block, Feeder

_OP_CHUNK = 0x06
_OP_MESSAGE = 0x05
_OP_MESSAGE_INDEX = 0x07
_MESSAGE_HEAD = np.dtype(
    {
        "names": ["op", "length", "channel", "log_time"],
        "formats": ["u1", "<u8", "<u2", "<u8"],
        "offsets": [0, 1, 9, 15],
        "itemsize": 31,
    }
)
_INT64_MAX = np.iinfo(np.int64).max

T = TypeVar("T")
R = TypeVar("R")


def workers() -> int:
    """Threads for decompression: the cores this process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def ordered_map(job: Callable[[T], R], items: Iterable[T], threads: int) -> Iterator[R]:
    """``map(job, items)`` on ``threads`` threads, in order, at most 2 x threads ahead."""
    if threads <= 1:
        yield from map(job, items)
        return
    with ThreadPoolExecutor(threads) as pool:
        pending: deque[Future[R]] = deque()
        try:
            for item in items:
                pending.append(pool.submit(job, item))
                if len(pending) >= 2 * threads:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for future in pending:
                future.cancel()


def decompress(data: bytes, compression: str, size: int) -> bytes:
    """Chunk records of an MCAP chunk; raises ValueError for an unknown or broken compression."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        try:
            return bytes(lz4.frame.decompress(data))
        except RuntimeError as err:
            raise ValueError(f"lz4 chunk does not decompress: {err}") from err
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_records(fd: int, index: ChunkIndex) -> bytes:
    raw = os.pread(fd, index.chunk_length, index.chunk_start_offset)
    if len(raw) < 9 + 40 or raw[0] != _OP_CHUNK:
        raise ValueError(f"no chunk record at offset {index.chunk_start_offset}")
    size, _crc, name_len = struct.unpack_from("<QIi", raw, 9 + 16)
    pos = 9 + 32 + name_len
    compression = raw[9 + 32 : pos].decode()
    (records_len,) = struct.unpack_from("<Q", raw, pos)
    data = raw[pos + 8 : pos + 8 + records_len]
    if len(data) != records_len:
        raise ValueError(f"chunk at offset {index.chunk_start_offset} is cut short")
    return decompress(data, compression, size)


def _indexed(fd: int, index: ChunkIndex, wanted: Iterable[int]) -> dict[int, np.ndarray] | None:
    """Record offsets of the wanted channels from the chunk's message indexes (file order)."""
    want = set(wanted) & set(index.message_index_offsets)
    if not index.message_index_offsets:
        return None
    start = min(index.message_index_offsets.values())
    data = os.pread(fd, index.message_index_length, start)
    out: dict[int, np.ndarray] = {}
    pos = 0
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if op == _OP_MESSAGE_INDEX and body + 6 <= len(data):
            channel, size = struct.unpack_from("<HI", data, body)
            if channel in want:
                entries = np.frombuffer(data, dtype="<u8", count=size // 8, offset=body + 6)
                out[channel] = np.sort(entries[1::2].astype(np.int64), kind="stable")
        pos = body + length
    return out if want <= set(out) else None


def _walk(data: bytes, wanted: Iterable[int]) -> dict[int, np.ndarray]:
    """Record offsets of the wanted channels, walking the chunk's records one by one."""
    want = set(wanted)
    found: dict[int, list[int]] = {}
    pos, end = 0, len(data)
    head = struct.Struct("<BQ").unpack_from
    channel_at = struct.Struct("<H").unpack_from
    while pos < end:
        if pos + 9 > end:
            raise ValueError("chunk records end inside a record header")
        op, length = head(data, pos)
        if pos + 9 + length > end:
            raise ValueError("chunk record runs past the end of its chunk")
        if op == _OP_MESSAGE:
            if length < 22:
                raise ValueError(f"message record of length {length} < 22")
            if channel_at(data, pos + 9)[0] in want:
                found.setdefault(channel_at(data, pos + 9)[0], []).append(pos)
        pos += 9 + length
    return {k: np.asarray(v, dtype=np.int64) for k, v in found.items()}


def _heads(buf: np.ndarray, offsets: np.ndarray, channel: int) -> np.ndarray | None:
    """Message record headers at ``offsets``, or None when any is not a whole message of
    ``channel``."""
    if offsets.size and (int(offsets.min()) < 0 or int(offsets.max()) + 31 > buf.size):
        return None
    heads = np.lib.stride_tricks.sliding_window_view(buf, 31)[offsets].view(_MESSAGE_HEAD)[:, 0]
    ok = (
        (heads["op"] == _OP_MESSAGE)
        & (heads["channel"] == channel)
        & (heads["length"] >= 22)
        & (heads["length"] <= buf.size)
        & (heads["log_time"] <= _INT64_MAX)
    )
    ends = offsets + 9 + heads["length"].astype(np.int64)
    if not bool(ok.all()) or bool(np.any(ends > buf.size)):
        return None
    out: np.ndarray = heads
    return out


def _batches(buf: np.ndarray, offsets: dict[int, np.ndarray]) -> dict[int, Batch] | None:
    out = {}
    for channel, offs in offsets.items():
        heads = _heads(buf, offs, channel)
        if heads is None:
            return None
        sizes = heads["length"].astype(np.int64) - 22
        out[channel] = Batch(buf, offs + 31, sizes, heads["log_time"].astype(np.int64))
    return out


Decoded = list[tuple[int, Batch, Block | None]]


def _chunk_job(fd: int, feeders: dict[int, Feeder]) -> Callable[[ChunkIndex], Decoded]:
    def job(index: ChunkIndex) -> Decoded:
        data = _chunk_records(fd, index)
        buf = np.frombuffer(data, dtype=np.uint8)
        offsets = _indexed(fd, index, feeders)
        batches = _batches(buf, offsets) if offsets is not None else None
        if batches is None:
            batches = _batches(buf, _walk(data, feeders))
            if batches is None:
                raise ValueError(f"chunk at offset {index.chunk_start_offset} is corrupt")
        return [(cid, b, feeders[cid].decode(b)) for cid, b in batches.items() if len(b)]

    return job


def read_chunks(stream: IO[bytes], feeders: dict[int, Feeder]) -> bool:
    """Feed the messages of the ``feeders``' channels (by channel id) from the file's chunks.

    Returns False, having read nothing, when the file has no chunk index (then the caller reads
    it sequentially) or when channels that share a topic would need their messages interleaved.
    Raises ValueError (or a decompression library's error) for a corrupt chunk.
    """
    stream.seek(0)
    summary = SeekingReader(stream).get_summary()
    if summary is None or not summary.chunk_indexes or not set(feeders) <= set(summary.channels):
        return False
    topics = [summary.channels[cid].topic for cid in feeders]
    if len(set(topics)) != len(topics):
        return False
    wanted = set(topics)
    chunks = []
    for index in summary.chunk_indexes:
        ids = index.message_index_offsets
        if not set(ids) <= set(summary.channels):
            return False
        if not ids or any(summary.channels[cid].topic in wanted for cid in ids):
            chunks.append(index)
    job = _chunk_job(stream.fileno(), feeders)
    for decoded in ordered_map(job, chunks, workers()):
        for cid, batch, block in decoded:
            feeders[cid].feed(batch, block)
    return True


__all__ = ["decompress", "ordered_map", "read_chunks", "workers"]
