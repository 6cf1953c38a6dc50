"""An MCAP file's message indexes read directly: per chunk the log times of each channel's
messages, and per channel the counts and time spans of a whole file (without its data)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
from mcap.summary import Summary

from ftaudit.ingest.chunks import pread

OP_MESSAGE_INDEX = 0x07  # the MCAP record opcode of a message index


@dataclass
class ChannelStats:
    """One channel's message count and first and last log time (ns)."""

    count: int = 0
    t_first: int | None = None
    t_last: int | None = None

    def add(self, t_first: int, t_last: int, count: int) -> None:
        self.count += count
        self.t_first = t_first if self.t_first is None else min(self.t_first, t_first)
        self.t_last = t_last if self.t_last is None else max(self.t_last, t_last)


def message_index_times(stream: IO[bytes], chunk: Any) -> list[tuple[int, np.ndarray]] | None:
    """(channel id, log times) of each message index record of one chunk (times as the index
    lists them, uint64 ns), or None when the chunk has no message indexes."""
    if not chunk.message_index_offsets:
        return None
    start = min(chunk.message_index_offsets.values())
    data = pread(stream.fileno(), chunk.message_index_length, start)
    out = []
    pos = 0
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if op == OP_MESSAGE_INDEX:
            channel_id, size = struct.unpack_from("<HI", data, body)
            entries = np.frombuffer(data, dtype="<u8", count=size // 8, offset=body + 6)
            out.append((int(channel_id), entries[0::2]))
        pos = body + length
    return out


def index_stats(stream: IO[bytes], summary: Summary) -> dict[int, ChannelStats] | None:
    """Per-channel counts and time spans from the message indexes, or None if incomplete."""
    stats = summary.statistics
    if (
        stats is None
        or not summary.chunk_indexes
        or stats.chunk_count != len(summary.chunk_indexes)
    ):
        return None
    out: dict[int, ChannelStats] = {}
    for chunk in summary.chunk_indexes:
        found = message_index_times(stream, chunk)
        if found is None:
            return None
        for channel_id, times in found:
            if times.size:
                cs = out.setdefault(channel_id, ChannelStats())
                cs.add(int(times.min()), int(times.max()), int(times.size))
    total = sum(x.count for x in out.values())
    if total != stats.message_count:
        return None
    return out
