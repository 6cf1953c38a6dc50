"""A ROS 1 bag whose index stays on disk, for a time-block read of a long bag.

``IndexedBag`` keeps every index entry as numpy (16 bytes a message: 0.9 GB for 8 hours of two
1 kHz topics). ``LazyBag`` reads the same IDXDATA records on opening but keeps, per chunk and
connection, only where the record is, its count and its log-time span and order; a chunk's
records are read again (a few kB, with ``os.pread``, in the worker thread that reads the chunk)
when the chunk is read. Counts, spans and the time-order test are those of ``IndexedBag``. A
bag whose index had to be rebuilt from its chunks keeps ``IndexedBag``'s arrays.
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftaudit.ingest.bag1 import IndexedBag, Parts, index_record
from ftaudit.ingest.chunks import pread


@dataclass(frozen=True)
class _Part:
    """One connection's IDXDATA record after one chunk: the chunk's position, the record's
    offset in the file and size, its count, first and last log time (ns) in record order, the
    least and the greatest, and whether it is in time order."""

    pos: int
    at: int
    size: int
    count: int
    head: int
    tail: int
    low: int
    high: int
    ordered: bool


class _Reread(Mapping[int, list[tuple[int, np.ndarray, np.ndarray]]]):
    """A chunk's index entries of the wanted connections, read again from the file."""

    def __init__(self, fd: int, parts: dict[int, list[_Part]]) -> None:
        self.fd, self.parts = fd, parts

    def __getitem__(self, pos: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
        out = []
        for part in self.parts[pos]:
            conn, times, offsets = index_record(io.BytesIO(pread(self.fd, part.size, part.at)))
            if times.size != part.count:
                raise ValueError(f"the index after the chunk at {pos} changed")
            out.append((conn, times, offsets))
        return out

    def __iter__(self) -> Iterator[int]:
        return iter(self.parts)

    def __len__(self) -> int:
        return len(self.parts)


class LazyBag(IndexedBag):
    """An ``IndexedBag`` that keeps its index entries on disk (module docstring)."""

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self.parts: dict[int, list[_Part]] = {}  # connection id -> its records, in file order

    @property
    def lazy(self) -> bool:
        return not self.salvage.reindexed

    def _open(self) -> None:
        self.parts = {}
        super()._open()

    def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
        """Read one IDXDATA record (after the chunk at ``pos``); keep where it is and its span."""
        assert self.bio
        at = self.bio.tell()
        conn, times, _ = index_record(self.bio)
        indexes.setdefault(conn, [])
        if times.size:
            ordered = bool(np.all(times[1:] >= times[:-1]))
            low, high = int(times.min()), int(times.max())
            part = _Part(pos, at, self.bio.tell() - at, int(times.size), int(times[0]),
                         int(times[-1]), low, high, ordered)  # fmt: skip
            self.parts.setdefault(conn, []).append(part)

    def drop_chunk(self, pos: int, reason: str) -> None:
        """Skip the chunk at ``pos`` (found damaged while reading)."""
        self.parts = {c: [p for p in ps if p.pos != pos] for c, ps in self.parts.items()}
        super().drop_chunk(pos, reason)

    def span(self, conn: int) -> tuple[int, int | None, int | None]:
        if not self.lazy:
            return super().span(conn)
        parts = self.parts.get(conn, [])
        if not parts:
            return 0, None, None
        return sum(p.count for p in parts), min(p.low for p in parts), max(p.high for p in parts)

    def in_time_order(self, conn: int) -> bool:
        if not self.lazy:
            return super().in_time_order(conn)
        parts = self.parts.get(conn, [])
        joined = all(b.head >= a.tail for a, b in itertools.pairwise(parts))
        return joined and all(p.ordered for p in parts)

    def time_span(self) -> tuple[int, int | None, int | None]:
        if not self.lazy:
            return super().time_span()
        spans = [self.span(c) for c in self.parts]
        lows = [a for _, a, _ in spans if a is not None]
        highs = [b for _, _, b in spans if b is not None]
        return sum(n for n, _, _ in spans), min(lows, default=None), max(highs, default=None)

    def message_times(self) -> np.ndarray:
        if not self.lazy:
            return super().message_times()
        chunks, parts = self.chunk_parts(self.parts)
        times = [t for pos in chunks for _, t, _ in parts[pos]]
        return np.concatenate(times) if times else np.empty(0, dtype=np.int64)

    def chunk_parts(self, conns: Iterable[int]) -> tuple[list[int], Parts]:
        if not self.lazy:
            return super().chunk_parts(conns)
        by_chunk: dict[int, list[_Part]] = {}
        for conn in conns:
            for part in self.parts.get(conn, []):
                by_chunk.setdefault(part.pos, []).append(part)
        assert self.bio is not None
        chunks = [c.pos for c in self.chunk_infos if c.pos in by_chunk]
        return chunks, _Reread(self.bio.fileno(), by_chunk)


__all__ = ["LazyBag"]
