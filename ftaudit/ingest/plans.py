"""The containers opened for a time-block read: each part of a log as a ``units.PartPlan``.

A plan reads the part's index once, when it is opened (the spans and findings that the
container's ``scan`` gives), keeps the part open, and offers its messages as units (chunks,
time slices, whole files; ``ftaudit.ingest.units``) through the same fast paths and in the same
order per topic as ``load_log`` reads them: ``chunks.feed_chunks`` for MCAP chunks,
``bag1.feed_chunks`` for ROS 1 bag chunks, ``storages.read_sqlite`` for sqlite3 rows; whatever
those cannot read goes through the readers ``load_log`` uses for it, as one unit.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Callable, Collection, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

from ftaudit.errors import InputError
from ftaudit.ingest import mcapfile, rosbag
from ftaudit.ingest.bag1 import IndexedBag, SalvageReader
from ftaudit.ingest.bag1 import feed_chunks as feed_bag_chunks
from ftaudit.ingest.bag1lazy import LazyBag
from ftaudit.ingest.bulk import Feeder
from ftaudit.ingest.chunks import Damage, chunk_plan, damage_findings, feed_chunks
from ftaudit.ingest.columns import Collectors
from ftaudit.ingest.formats import LIBRARY_ERRORS
from ftaudit.ingest.rosbag import Key, Stats
from ftaudit.ingest.storages import read_sqlite, sqlite_spans, storage_chunks, time_indexed
from ftaudit.ingest.typestores import TypeResolver
from ftaudit.ingest.units import Cuts, Stream, chain, each, merge, single
from ftaudit.records import Finding, LogFormat


def _none() -> Stream:
    return Stream([], iter(()))


def _guarded(
    fed: Iterator[object], wrap: Callable[[BaseException], InputError]
) -> Iterator[object]:
    """``fed``, the libraries' errors raised while it runs as InputError."""
    try:
        yield from fed
    except LIBRARY_ERRORS as err:
        raise wrap(err) from err


class McapPlan:
    """A plain MCAP file: one unit per chunk, by the summary's chunk index (its message start
    time); a file without a chunk index (cut short, unchunked) or whose decoded channels share a
    topic is one unit, read as ``mcapfile.collect_mcap`` reads it. Damaged chunks are skipped
    and reported as ``collect_mcap`` reports them."""

    def __init__(self, path: Path, collectors: Collectors, stack: ExitStack) -> None:
        self.path, self.collectors = path, collectors
        self.file = stack.enter_context(mcapfile._open(path))
        self.contents = mcapfile._opened(path, self.file)
        try:
            self.spans = mcapfile._spans(self.contents, TypeResolver())
        except LIBRARY_ERRORS as err:
            raise self._wrap(err) from err
        self.scanned = mcapfile.walk_findings(path, self.contents)
        self.damage: list[Damage] = []
        self.found: list[Finding] = []

    def _wrap(self, err: BaseException) -> InputError:
        return mcapfile._wrap(self.path, err)

    def stream(self, topics: Collection[str], cuts: Cuts) -> Stream:
        """The units of the decoded ``topics`` (an MCAP file has no time slices: no ``cuts``)."""
        contents = self.contents
        try:
            sinks = mcapfile._sinks(contents, topics, self.collectors, TypeResolver(), False)
            if not sinks:
                return _none()
            feeders = mcapfile._feeders(contents, sinks, self.collectors)
            summary = mcapfile._summary(self.file) if contents.walk is None else None
            chunks = chunk_plan(summary, feeders)
        except LIBRARY_ERRORS as err:
            raise self._wrap(err) from err
        if chunks is None:
            stats = [s.t_first for c, s in contents.stats.items() if c in sinks]
            start = min((t for t in stats if t is not None), default=0)
            return single(start, lambda: self.found.extend(self._whole(sinks, feeders)))
        fed = feed_chunks(self.file.fileno(), feeders, chunks, self.damage)
        return each([c.message_start_time for c in chunks], _guarded(fed, self._wrap))

    def _whole(self, sinks: dict[int, Any], feeders: dict[int, Feeder]) -> list[Finding]:
        try:
            return mcapfile._read_file(self.file, self.path, self.contents, sinks, feeders)
        except LIBRARY_ERRORS as err:
            raise self._wrap(err) from err

    def findings(self) -> list[Finding]:
        """The damaged chunks skipped, as ``collect_mcap`` reports them."""
        return [*mcapfile._damage(self.path, self.damage, self.contents.t0()), *self.found]


class BagPlan:
    """A ROS 1 bag or a rosbag2 bag (folder or bare storage file), its index read as
    ``rosbag.scan_bag`` reads it.

    Units: a ROS 1 bag's chunks, by its chunk infos' start times (its index entries read again
    chunk by chunk: ``bag1lazy.LazyBag``); a topic that rosbags' Reader reads instead (several
    connections, an index out of time order) in time slices of that Reader's one pass in
    log-time order. A rosbag2 bag's storages in order, each by: its chunks
    when it is MCAP and chunk order is rosbags' order; time slices (one query on the timestamp
    index each, cut at ``cuts`` within the span of the topics read) when it is sqlite3; else
    the whole storage, through rosbags' storage reader.
    """

    def __init__(
        self, path: Path, fmt: LogFormat, collectors: Collectors, stack: ExitStack
    ) -> None:
        self.path, self.fmt, self.collectors, self.stack = path, fmt, collectors, stack
        self.resolver = TypeResolver()
        try:
            lazy = fmt is LogFormat.ROS1_BAG
            self.reader = LazyBag(path) if lazy else rosbag._reader(path, fmt, True)
            stack.enter_context(self.reader)
            self.stats = self._sqlite_stats()
            self.spans, _, self.scanned = rosbag._scan(self.reader, self.resolver, True, self.stats)
        except LIBRARY_ERRORS as err:
            raise self._wrap(err) from err
        bag = self.reader
        self.damaged = len(bag.salvage.damage) if isinstance(bag, IndexedBag) else 0

    def _wrap(self, err: BaseException) -> InputError:
        return rosbag._wrap(self.path, self.fmt, err)

    def _sqlite_stats(self) -> dict[int, Stats]:
        """Count, first and last log time of every connection of each sqlite3 storage (by
        position): the scan's aggregate, kept to clip the time slices."""
        out: dict[int, Stats] = {}
        if isinstance(self.reader, Reader2):
            for k, (storage, _) in enumerate(rosbag._storages(self.reader)):
                if isinstance(storage, Sqlite3Reader):
                    ids = [c.id for c in storage.connections]
                    found = sqlite_spans(storage.dbconn, ids)
                    out[k] = {cid: found.get(cid, (0, 0, 0)) for cid in ids}
        return out

    def stream(self, topics: Collection[str], cuts: Cuts) -> Stream:
        """The units that feed the decoded ``topics``; time slices end at ``cuts``."""
        try:
            sinks = rosbag._sinks(self.reader, topics, self.collectors, self.resolver, True, False)
            if not sinks:
                return _none()
            if isinstance(self.reader, IndexedBag):
                return self._bag1(self.reader, sinks, cuts)
            assert isinstance(self.reader, Reader2)
            storages = rosbag._storages(self.reader)
            return chain([self._storage(k, *s, sinks, cuts) for k, s in enumerate(storages)])
        except LIBRARY_ERRORS as err:
            raise self._wrap(err) from err

    def _bag1(self, bag: IndexedBag, sinks: dict[Key, Any], cuts: Cuts) -> Stream:
        feeders, slow = rosbag._split_indexed(bag, sinks, self.collectors)
        chunks, parts = bag.chunk_parts(feeders)
        start = {c.pos: c.start_time for c in bag.chunk_infos}
        fed = feed_bag_chunks(bag, feeders, chunks, parts)
        fast = each([start[pos] for pos in chunks], _guarded(fed, self._wrap))
        if not slow:
            return fast

        def sliced() -> Iterator[None]:
            reader = self.stack.enter_context(SalvageReader(self.path))
            messages = rosbag._raw(reader, slow)  # in log-time order: rosbags merges the indexes
            pending = next(messages, None)
            for stop in [*cuts, None]:
                while pending is not None and (stop is None or pending[1] < stop):
                    key, t, raw = pending
                    slow[key][0](t, slow[key][1](raw))
                    pending = next(messages, None)
                yield

        return merge([fast, each([0, *cuts], _guarded(sliced(), self._wrap))])

    def _storage(
        self, k: int, storage: Any, per_message: bool, sinks: dict[Key, Any], cuts: Cuts
    ) -> Stream:
        conn_keys, feeders = rosbag._storage_feeders(storage, sinks, self.collectors)
        if not conn_keys:
            return _none()
        if isinstance(storage, Sqlite3Reader):
            stats = self.stats.get(k, {})
            return self._slices(storage, stats, conn_keys, feeders, per_message, cuts)
        if isinstance(storage, McapReader) and not per_message:
            file = self.stack.enter_context(open(str(storage.path), "rb"))  # noqa: SIM115
            chunks = storage_chunks(file, conn_keys, LIBRARY_ERRORS)
            if chunks is not None:
                by_channel = {cid: feeders[key] for cid, key in conn_keys.items()}
                fed = feed_chunks(file.fileno(), by_channel, chunks)
                return each([c.message_start_time for c in chunks], _guarded(fed, self._wrap))
        conns = [c for c in storage.connections if c.id in conn_keys]
        found = rosbag._storage_spans(storage) or {}
        start = min((found[c.id][1] for c in conns if c.id in found), default=0)
        read = rosbag._messages
        whole = single(start, lambda: read(storage, per_message, sinks, conns))
        return Stream(whole.starts, _guarded(whole.run, self._wrap))

    def _slices(
        self,
        storage: Sqlite3Reader,
        stats: Stats,
        conn_keys: dict[int, Key],
        feeders: dict[Key, Feeder],
        per_message: bool,
        cuts: Cuts,
    ) -> Stream:
        mine = [stats[cid] for cid in conn_keys if stats.get(cid, (0,))[0]]
        if not mine:
            return _none()
        first, end = min(m[1] for m in mine), max(m[2] for m in mine) + 1
        inside = cuts[bisect.bisect_right(cuts, first) : bisect.bisect_left(cuts, end)]
        edges = [first, *inside, end]
        if not time_indexed(storage.dbconn):  # each slice would read the whole table
            edges = [first, end]
        slices = list(itertools.pairwise(edges))

        def sliced() -> Iterator[None]:
            for a, b in slices:
                read_sqlite(storage.dbconn, conn_keys, feeders, per_message, a, b)
                yield

        return Stream([a for a, _ in slices], _guarded(sliced(), self._wrap))

    def findings(self) -> list[Finding]:
        """The chunks of a ROS 1 bag found damaged while reading (and skipped)."""
        bag = self.reader
        if not isinstance(bag, IndexedBag) or len(bag.salvage.damage) == self.damaged:
            return []
        _, t0, _ = bag.time_span()
        new = bag.salvage.damage[self.damaged :]
        cut = "chunk cut short"
        return damage_findings(self.path, new, t0, lambda r: r == cut, "chunk", "bag")


__all__ = ["BagPlan", "McapPlan"]
