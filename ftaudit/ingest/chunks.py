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

import contextlib
import io
import os
import struct
import zlib
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex
from mcap.summary import Summary

from ftaudit.ingest.bulk import Batch, Block, Feeder
from ftaudit.records import Finding, Severity
from ftaudit.threads import ordered_map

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
_NO_TIMES = np.empty(0, dtype=np.uint64)


def _decompress_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [ValueError, RuntimeError, struct.error, IndexError]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errors)


DECOMPRESS_ERRORS = _decompress_errors()  # what a damaged chunk raises while it is read
RECORD_ERRORS: tuple[type[BaseException], ...] = (*DECOMPRESS_ERRORS, EOFError, McapError)


def pread(fd: int, length: int, offset: int) -> bytes:
    """``os.pread`` bounded by the file's size: an index that claims more bytes than the file
    holds (corrupt or hostile) reads what is there instead of allocating what it claims."""
    size = os.fstat(fd).st_size
    if offset < 0 or offset >= size:
        return b""
    return os.pread(fd, max(0, min(length, size - offset)), offset)


def workers() -> int:
    """Threads for decompression: the cores this process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


class LimitExceeded(ValueError):
    """A record claims more memory than ftaudit will spend on one chunk (a corrupt or hostile
    file, a decompression bomb): one clear error, never a skip or an allocation."""


CHUNK_LIMIT = 1 << 30  # bytes: the most one decompressed chunk may claim (writers use ~1-8 MiB)


def check_size(size: int, where: str) -> None:
    """Raise LimitExceeded when a chunk at ``where`` claims more than CHUNK_LIMIT bytes."""
    if size > CHUNK_LIMIT:
        raise LimitExceeded(
            f"{where} claims {size} bytes uncompressed, more than the limit of "
            f"{CHUNK_LIMIT >> 20} MiB (a corrupt or hostile file)"
        )


def decompress(data: bytes, compression: str, size: int, partial: bool = False) -> bytes:
    """Chunk records of an MCAP chunk (``size`` bytes uncompressed, as its header says); raises
    ValueError for an unknown or broken compression, LimitExceeded for a size beyond
    CHUNK_LIMIT. ``partial``: ``data`` is cut short; return what decompresses of it (at most
    ``size`` bytes) instead of raising."""
    check_size(size, "a chunk")
    if compression == "":
        return data if partial else _exact(data, size)
    if compression == "zstd":
        import zstandard

        if partial:
            return _zstd_prefix(data, size)
        declared = zstandard.frame_content_size(data)
        if declared > size:  # -1 when the frame does not say; then max_output_size bounds it
            raise ValueError(f"zstd frame claims {declared} bytes, the chunk {size}")
        return _exact(zstandard.ZstdDecompressor().decompress(data, max_output_size=size), size)
    if compression == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
        try:
            out = bytes(dec.decompress(data, max_length=size))
        except RuntimeError as err:
            if partial:
                return b""
            raise ValueError(f"lz4 chunk does not decompress: {err}") from err
        if partial:
            return out
        if not dec.eof:
            raise ValueError("lz4 chunk does not decompress to its stated size")
        return _exact(out, size)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _exact(out: bytes, size: int) -> bytes:
    if len(out) != size:
        raise ValueError(f"chunk decompresses to {len(out)} bytes, its header says {size}")
    return out


def _zstd_prefix(data: bytes, size: int) -> bytes:
    """What a cut-short zstd frame yields, at most ``size`` bytes."""
    import io

    import zstandard

    out = bytearray()
    try:
        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)) as reader:
            while len(out) < size:
                block = reader.read(min(1 << 16, size - len(out)))
                if not block:
                    break
                out += block
    except zstandard.ZstdError:
        pass
    return bytes(out)


@dataclass(frozen=True)
class ChunkHead:
    """The fields of an MCAP chunk record: log-time span (ns), uncompressed size and CRC, the
    compression, and the compressed records (``data``; shorter than ``length`` when cut)."""

    start_time: int
    end_time: int
    size: int
    crc: int
    compression: str
    length: int
    data: bytes


def parse_chunk(body: bytes, where: str) -> ChunkHead:
    """The chunk record whose body (after opcode and length) is ``body``; ValueError when even
    its header is incomplete."""
    if len(body) < 32:
        raise ValueError(f"{where}: chunk header cut short")
    start, end, size, crc, name_len = struct.unpack_from("<QQQII", body, 0)
    pos = 32 + name_len
    if pos + 8 > len(body):
        raise ValueError(f"{where}: chunk header cut short")
    compression = body[32:pos].decode(errors="replace")
    (length,) = struct.unpack_from("<Q", body, pos)
    return ChunkHead(start, end, size, crc, compression, length, body[pos + 8 : pos + 8 + length])


def chunk_data(head: ChunkHead, where: str) -> bytes:
    """Decompressed records of a whole chunk, CRC checked (when the writer set one)."""
    if len(head.data) != head.length:
        raise ValueError(f"{where} is cut short")
    data = decompress(head.data, head.compression, head.size)
    if head.crc and zlib.crc32(data) != head.crc:
        raise ValueError(f"{where}: CRC mismatch (the chunk's data is corrupt)")
    return data


def whole_records(data: bytes) -> bytes:
    """The longest prefix of ``data`` that is a sequence of whole records (opcode, length, body)."""
    pos, end = 0, len(data)
    while pos + 9 <= end:
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > end:
            break
        pos += 9 + length
    return data[:pos]


def _chunk_records(fd: int, index: ChunkIndex) -> bytes:
    where = f"chunk at byte {index.chunk_start_offset}"
    raw = pread(fd, index.chunk_length, index.chunk_start_offset)
    if len(raw) < 9 + 40 or raw[0] != _OP_CHUNK:
        raise ValueError(f"no chunk record at byte {index.chunk_start_offset}")
    return chunk_data(parse_chunk(raw[9:], where), where)


def _indexed(fd: int, index: ChunkIndex, wanted: Iterable[int]) -> dict[int, np.ndarray] | None:
    """Record offsets of the wanted channels from the chunk's message indexes (file order)."""
    want = set(wanted) & set(index.message_index_offsets)
    if not index.message_index_offsets:
        return None
    start = min(index.message_index_offsets.values())
    data = pread(fd, index.message_index_length, start)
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
        # a log time past 2^63 ns has no int64: the message is left out, its time kept apart
        ok = heads["log_time"] <= _INT64_MAX
        if not bool(ok.all()):
            dropped = heads["log_time"][~ok].astype(np.uint64)
            heads, offs = heads[ok], offs[ok]
        else:
            dropped = _NO_TIMES
        sizes = heads["length"].astype(np.int64) - 22
        times = heads["log_time"].astype(np.int64)
        out[channel] = Batch(buf, offs + 31, sizes, times, dropped)
    return out


Decoded = list[tuple[int, Batch, Block | None]]


@dataclass(frozen=True)
class Damage:
    """A damaged record of an MCAP file: where, why, the log-time span (ns) its header gives
    (None when unknown), how many of its messages are lost (None when unknown) and read."""

    offset: int
    reason: str
    start_time: int | None = None
    end_time: int | None = None
    lost: int | None = None
    read: int = 0


def log_seconds(t: int | None, t0: int | None) -> str:
    """Log time t (ns) as seconds from t0, or "?" when either is unknown."""
    return "?" if t is None or t0 is None else f"{(t - t0) * 1e-9:.3f}"


def damage_findings(
    path: Path,
    damage: list[Damage],
    t0: int | None,
    skip: Callable[[str], bool],
    record: str = "record",
    origin: str = "file",
) -> list[Finding]:
    """One finding per damaged record (of an MCAP file, or a bag's chunk) that was skipped:
    where, why, how many messages of which log-time span (seconds from the first message read
    of the ``origin``); records whose reason ``skip`` accepts (a cut, which has its own finding)
    are left out."""
    out = []
    for d in damage:
        if skip(d.reason):
            continue
        lost = "its messages" if d.lost is None else f"{d.lost} message(s)"
        span = (
            f", log time {log_seconds(d.start_time, t0)} to {log_seconds(d.end_time, t0)} s"
            if d.start_time is not None
            else ""
        )
        out.append(
            Finding(
                "ingest.damaged_chunk",
                Severity.WARNING,
                f"{path.name}: the {record} at byte {d.offset} is damaged ({d.reason}); skipped "
                f"{lost}{span} (from the {origin}'s first message)",
            )
        )
    return out


def chunk_message_count(fd: int, index: ChunkIndex) -> int | None:
    """Messages of a chunk by its message index records, or None when it has none."""
    if not index.message_index_offsets:
        return None
    start = min(index.message_index_offsets.values())
    data = pread(fd, index.message_index_length, start)
    count, pos = 0, 0
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == _OP_MESSAGE_INDEX and pos + 15 <= len(data):
            count += struct.unpack_from("<I", data, pos + 11)[0] // 16
        pos += 9 + length
    return count


def _chunk_job(
    fd: int, feeders: dict[int, Feeder], skip: bool
) -> Callable[[ChunkIndex], Decoded | Damage]:
    def job(index: ChunkIndex) -> Decoded | Damage:
        try:
            data = _chunk_records(fd, index)
            buf = np.frombuffer(data, dtype=np.uint8)
            offsets = _indexed(fd, index, feeders)
            batches = _batches(buf, offsets) if offsets is not None else None
            if batches is None:
                batches = _batches(buf, _walk(data, feeders))
                if batches is None:
                    raise ValueError(f"chunk at byte {index.chunk_start_offset} is corrupt")
        except LimitExceeded:
            raise
        except DECOMPRESS_ERRORS as err:
            if not skip:
                raise
            reason = str(err) or type(err).__name__
            lost = chunk_message_count(fd, index)
            return Damage(
                index.chunk_start_offset,
                reason,
                index.message_start_time,
                index.message_end_time,
                lost,
            )
        return [
            (cid, b, feeders[cid].decode(b))
            for cid, b in batches.items()
            if len(b) or b.dropped.size
        ]

    return job


def chunk_plan(summary: Summary | None, channels: Collection[int]) -> list[ChunkIndex] | None:
    """The chunks holding messages of ``channels`` (ids), in the summary's order; None when the
    file has no chunk index (then the caller reads it sequentially) or when channels that share
    a topic would need their messages interleaved."""
    if summary is None or not summary.chunk_indexes or not set(channels) <= set(summary.channels):
        return None
    topics = [summary.channels[cid].topic for cid in channels]
    if len(set(topics)) != len(topics):
        return None
    wanted = set(topics)
    chunks = []
    for index in summary.chunk_indexes:
        ids = index.message_index_offsets
        if not set(ids) <= set(summary.channels):
            return None
        if not ids or any(summary.channels[cid].topic in wanted for cid in ids):
            chunks.append(index)
    return chunks


def feed_chunks(
    fd: int,
    feeders: dict[int, Feeder],
    chunks: Sequence[ChunkIndex],
    damage: list[Damage] | None = None,
) -> Iterator[ChunkIndex]:
    """Feed the ``feeders``' messages of ``chunks`` (of ``chunk_plan``) in order, decompressed in
    worker threads a few chunks ahead; yields each chunk once its messages are fed. Damage as
    ``read_chunks``."""
    job = _chunk_job(fd, feeders, damage is not None)
    for index, decoded in zip(chunks, ordered_map(job, chunks, workers()), strict=True):
        if isinstance(decoded, Damage):
            assert damage is not None
            damage.append(decoded)
        else:
            for cid, batch, block in decoded:
                feeders[cid].feed(batch, block)
        yield index


def read_chunks(
    stream: IO[bytes], feeders: dict[int, Feeder], damage: list[Damage] | None = None
) -> bool:
    """Feed the messages of the ``feeders``' channels (by channel id) from the file's chunks.

    Returns False, having read nothing, when the file has no chunk index (then the caller reads
    it sequentially) or when channels that share a topic would need their messages interleaved.
    A chunk that does not decompress, fails its CRC or whose records are corrupt is skipped and
    appended to ``damage``; without a ``damage`` list it raises ValueError (or a decompression
    library's error). A chunk claiming more than CHUNK_LIMIT bytes raises LimitExceeded.
    """
    stream.seek(0)
    chunks = chunk_plan(SeekingReader(stream).get_summary(), feeders)
    if chunks is None:
        return False
    for _ in feed_chunks(stream.fileno(), feeders, chunks, damage):
        pass
    return True


_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_DATA_END = 0x01, 0x02, 0x03, 0x04, 0x0F
MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Walk:
    """What a sequential walk of an MCAP file found besides its records: the file size, the
    byte where reading had to stop (None when the footer was reached), whether the data section
    was complete (its DataEnd record read), and the damaged records."""

    size: int
    end: int | None = None
    data_end: bool = False
    damage: list[Damage] | None = None


Item = tuple[int, object]  # (opcode, record): chunk records as bytes, others parsed


def walk_mcap(stream: IO[bytes], walk: Walk) -> Iterator[Item]:
    """The data section of an MCAP file, record by record, up to the first damage it cannot
    step over: (0x06, decompressed chunk records) per chunk, (0x03, Schema), (0x04, Channel)
    and (0x05, Message) for the records outside chunks. A chunk that does not decompress or
    fails its CRC is stepped over (its record length is intact); a record cut short ends the
    walk, and a chunk cut short yields the whole records that decompress from what is there.
    Everything damaged is appended to ``walk.damage``; ValueError when the file is not MCAP.
    """
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Message, Schema

    if walk.damage is None:
        walk.damage = []
    stream.seek(0)
    if stream.read(8) != MAGIC:
        raise ValueError("bad magic bytes")
    pos = 8
    while True:
        head = stream.read(9)
        if len(head) < 9:
            if head or not walk.data_end:
                walk.end = pos
            return
        op, length = struct.unpack("<BQ", head)
        body_at = pos + 9
        if length > walk.size - body_at:
            walk.end = pos
            if op == _OP_CHUNK:
                data = _cut_chunk(stream.read(max(0, walk.size - body_at)), pos, walk.damage)
                if data:
                    yield op, data
            else:
                walk.damage.append(Damage(pos, f"record (opcode {op:#04x}) cut short"))
            return
        if op == _OP_FOOTER:
            return
        if op == _OP_CHUNK:
            check_size(length, f"chunk record at byte {pos}")
            body = stream.read(length)
            where = f"chunk at byte {pos}"
            try:
                head_ = parse_chunk(body, where)
                data = chunk_data(head_, where)
                _walk(data, ())
            except LimitExceeded:
                raise
            except DECOMPRESS_ERRORS as err:
                h = _try_head(body, where)
                walk.damage.append(
                    Damage(pos, str(err), h.start_time if h else None, h.end_time if h else None)
                )
            else:
                yield op, data
        elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
            body = stream.read(length)
            rs = ReadDataStream(io.BytesIO(body))
            try:
                record: object = (
                    Schema.read(rs)
                    if op == _OP_SCHEMA
                    else Channel.read(rs)
                    if op == _OP_CHANNEL
                    else Message.read(rs, length)
                )
            except RECORD_ERRORS as err:
                walk.damage.append(Damage(pos, f"record (opcode {op:#04x}) is corrupt ({err})"))
            else:
                yield op, record
        else:
            if op == _OP_DATA_END:
                walk.data_end = True
            stream.seek(length, io.SEEK_CUR)
        pos = body_at + length


def _try_head(body: bytes, where: str) -> ChunkHead | None:
    try:
        return parse_chunk(body, where)
    except ValueError:
        return None


def _cut_chunk(body: bytes, pos: int, damage: list[Damage]) -> bytes:
    """Record the damage of a chunk cut short; return the whole records that decompress from
    what is there."""
    where = f"chunk at byte {pos}"
    head = _try_head(body, where)
    if head is None:
        damage.append(Damage(pos, "chunk cut short inside its header"))
        return b""
    check_size(head.size, where)
    try:
        data = whole_records(decompress(head.data, head.compression, head.size, partial=True))
        read = sum(v.size for v in chunk_contents(data)[1].values())
    except DECOMPRESS_ERRORS:
        data, read = b"", 0
    damage.append(Damage(pos, "chunk cut short", head.start_time, head.end_time, None, read))
    return data


def chunk_contents(data: bytes) -> tuple[list[object], dict[int, np.ndarray]]:
    """The Schema and Channel records of a chunk's (decompressed) records, and the offsets of
    its message records per channel (record order)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Schema

    records: list[object] = []
    found: dict[int, list[int]] = {}
    pos, end = 0, len(data)
    while pos + 9 <= end:
        op, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > end:
            break
        if op == _OP_MESSAGE and length >= 22:
            found.setdefault(struct.unpack_from("<H", data, pos + 9)[0], []).append(pos)
        elif op in (_OP_SCHEMA, _OP_CHANNEL):
            rs = ReadDataStream(io.BytesIO(data[pos + 9 : pos + 9 + length]))
            with contextlib.suppress(*RECORD_ERRORS):
                records.append(Schema.read(rs) if op == _OP_SCHEMA else Channel.read(rs))
        pos += 9 + length
    offsets = {}
    for cid, offs in found.items():
        offsets[cid] = np.asarray(offs, dtype=np.int64)
    return records, offsets


def message_heads(data: bytes, offsets: np.ndarray) -> np.ndarray:
    """Channel, log time and length of the message records at ``offsets`` (structured array)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    if len(data) < 31:
        return np.empty(0, dtype=_MESSAGE_HEAD)
    out: np.ndarray = np.lib.stride_tricks.sliding_window_view(buf, 31)[offsets].view(
        _MESSAGE_HEAD
    )[:, 0]
    return out


def batches(data: bytes, offsets: dict[int, np.ndarray]) -> dict[int, Batch]:
    """One Batch per channel of the message records at ``offsets`` in a chunk's records."""
    out = _batches(np.frombuffer(data, dtype=np.uint8), offsets)
    if out is None:
        raise ValueError("chunk records are corrupt")
    return out


__all__ = [
    "CHUNK_LIMIT",
    "Damage",
    "LimitExceeded",
    "Walk",
    "batches",
    "chunk_contents",
    "chunk_plan",
    "decompress",
    "feed_chunks",
    "message_heads",
    "read_chunks",
    "walk_mcap",
    "workers",
]
