"""The pieces a time-block read (``ftaudit.ingest.blocks``) reads a log by, and the protocol the
containers' readers offer it.

A unit is what one container read takes as one: an MCAP or ROS 1 bag chunk (by its index), a
time slice of a rosbag2 sqlite3 storage (one query on the timestamp index), or a whole file
(a storage without an index to plan by). Its start is a lower bound of the log times (ns) of
its messages, from that index; the block reader reads a unit before any block that ends after
its start. A stream is units in the order they must be read, so that each topic's messages
reach its collector in the order ``load_log`` feeds them (which the collectors' stable sort by
log time keeps for equal log times).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

from ftaudit.ingest.formats import Span
from ftaudit.records import Finding


@dataclass
class Stream:
    """Units read in a fixed order: ``starts[i]`` is a lower bound (ns, log time) of the log
    times of unit i's messages; each ``next(run)`` feeds the next unit to the collectors."""

    starts: list[int]
    run: Iterator[object]


def single(start: int, read: Callable[[], None]) -> Stream:
    """One unit: ``read()`` feeds it."""

    def run() -> Iterator[None]:
        read()
        yield

    return Stream([start], run())


def each(starts: Sequence[int], fed: Iterator[object]) -> Stream:
    """Units fed by an iterator that yields once after feeding each of them."""
    return Stream(list(starts), fed)


def close(run: Iterator[object]) -> None:
    """Stop a stream's run early (its files stay open: the plan's stack closes them)."""
    stop = getattr(run, "close", None)
    if stop is not None:
        stop()


def chain(streams: Sequence[Stream]) -> Stream:
    """The streams one after the other (the parts of a log, the storages of a bag)."""

    def run() -> Iterator[object]:
        for s in streams:
            yield from s.run

    return Stream([t for s in streams for t in s.starts], run())


def merge(streams: Sequence[Stream]) -> Stream:
    """The units of streams that feed different topics, interleaved by start; each stream's own
    order is kept."""
    order = list(
        heapq.merge(*[[(t, k, i) for i, t in enumerate(s.starts)] for k, s in enumerate(streams)])
    )

    def run() -> Iterator[object]:
        try:
            for _, k, _ in order:
                next(streams[k].run)
                yield None
        finally:
            for s in streams:
                close(s.run)

    return Stream([t for t, _, _ in order], run())


Cuts = Sequence[int]  # ascending log times (ns) where the time slices of a storage end (a range)


class PartPlan(Protocol):
    """One part (file or rosbag2 folder) of a log, opened for a time-block read: its index read
    once (``spans``, ``scanned``: what ``PartReader.scan`` gives), its messages read by units."""

    spans: dict[str, Span]
    scanned: list[Finding]

    def stream(self, topics: Collection[str], cuts: Cuts) -> Stream:
        """The units that feed the decoded ``topics`` to the plan's collectors, a storage read by
        time slices cut at ``cuts``."""
        ...

    def findings(self) -> list[Finding]:
        """What reading the units found (damaged chunks skipped), once every unit is read."""
        ...


__all__ = ["Cuts", "PartPlan", "Stream", "chain", "close", "each", "merge", "single"]
