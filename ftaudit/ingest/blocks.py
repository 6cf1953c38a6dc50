"""Read a log in time blocks, in memory bounded by a block rather than by the log.

``LogBlocks(path, block_s=60, margin_s=1)`` reads the log's index once, on opening (the
``LogIndex`` that ``inspect_log`` gives: topics, counts, span), then yields one ``LogBlock`` per
block of log time: block k owns [t0 + k L, t0 + (k + 1) L) (L the block length, t0 the log's
first log time), and its ``log`` holds the samples whose log time lies in that range widened by
the margin on both sides, so that filters and derivatives have context at the edges. The
blocks' own samples, put together, are ``load_log``'s, array for array.

How a container is read by time range (``ftaudit.ingest.units``, ``ftaudit.ingest.plans``): an
MCAP file or storage by its chunk index (each chunk's message start time), a ROS 1 bag by its
chunk infos, a rosbag2 sqlite3 storage by queries of time slices on its timestamp index, a
split rosbag2 bag storage by storage. A unit (chunk, slice, file) is read once, before the
first block that ends (margin included) after its start, and its rows are dropped once no block
needs them; memory is a block with its margins, plus the chunks read ahead (a few, decompressed
in worker threads) and what a unit holds past the block: a whole file for a storage read whole
(no index to plan by, a storage whose chunk order is not log-time order, an unindexed sqlite3
table). A table (CSV, Parquet) is read whole, then cut.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType

from ftaudit.errors import ConfigError, NotInBlocks
from ftaudit.ingest import readers, rolling
from ftaudit.ingest.columns import STRING, Collectors, is_description_topic
from ftaudit.ingest.formats import Span, check_part, check_topics, make_index, parts
from ftaudit.ingest.joint_parts import PART_TYPES
from ftaudit.ingest.timerange import between
from ftaudit.ingest.units import PartPlan, Stream, chain, close
from ftaudit.records import Finding, Log, LogIndex


@dataclass(frozen=True)
class LogBlock:
    """One block of a log read in time blocks.

    number: 0, 1, ... in log-time order; start_ns, end_ns: the block's own range
    [start_ns, end_ns) in log time (ns); margin_ns: the margin (ns); last: the last block.
    log: the samples with log time in [start_ns - margin_ns, end_ns + margin_ns), each stream
    sorted by log time as ``load_log``'s; ``log.index`` the whole log's (the same object in
    every block); the robot descriptions the whole log's; ``log.findings`` empty except in the
    last block (``LogBlocks`` says why).
    """

    number: int
    start_ns: int
    end_ns: int
    margin_ns: int
    last: bool
    log: Log

    def own(self) -> Log:
        """The block's own samples, log time in [start_ns, end_ns): views of ``log``'s arrays."""
        return between(self.log, self.start_ns, self.end_ns)


class LogBlocks:
    """A log opened for a read in time blocks: its ``index`` and ``robot_descriptions`` read on
    opening; iterating yields ``count`` blocks of ``block_s`` seconds of log time with
    ``margin_s`` seconds on each side (``LogBlock``), and closes the log after the last.

    ``topics`` as for ``load_log`` (InputError for one not in the log). The robot descriptions
    (the latest URDF per topic, as ``load_log`` keeps it) are read first, from the chunks or
    rows that hold them; every block carries them. Joint names are those seen up to the
    block's read (the whole log's unless a stream adds joints later). Joint states split over
    several topics (iiwa_stack) are not read in blocks: InputError (read them with
    ``load_log``).

    Findings, none lost and none twice: the index's findings (those of the scan: count
    mismatches, a bag rebuilt or cut short) are ``index.findings``, once; the reading's (length
    mismatches, frame changes, undecodable messages, times out of range, damaged chunks
    skipped) are counts over every message, so one set of collectors takes all messages, each
    once, and the last block's ``log.findings`` is theirs, the tuple ``load_log``'s
    ``Log.findings`` is; the other blocks have none. (A chunk of a ROS 1 bag found damaged only
    while reading is among the last block's findings; ``load_log`` puts it among the index's.)
    What a consumer finds per block between consecutive samples (gaps, clock jumps, duplicate
    stamps: ``ftaudit.align``) is counted once when each interval is given to the block that
    owns its later sample: the margin holds the sample before it for an interval shorter than
    the margin; for a longer one, the consumer keeps the previous block's last own sample.
    A block is iterated once; the log is closed after the last block (or ``close``).

    Log times of a unit before the start its index gives (a corrupt index) would come after a
    block that needed them: InputError instead.
    """

    def __init__(
        self,
        path: Path,
        *,
        block_s: float,
        margin_s: float = 0.0,
        topics: Collection[str] | None = None,
    ) -> None:
        if not block_s > 0 or not margin_s >= 0:
            raise ConfigError(
                f"time blocks of {block_s:g} s with margins of {margin_s:g} s: the block length "
                "must be positive and the margin at least 0"
            )
        self.path = Path(path)
        self.block_ns, self.margin_ns = round(block_s * 1e9), round(margin_s * 1e9)
        self.wanted = None if topics is None else frozenset(topics)
        self._stack = ExitStack()
        self._collectors = Collectors()
        self._plans: list[PartPlan] = []
        self._table: Log | None = None
        try:
            self.index = self._open()
            self.robot_descriptions = self._descriptions()
        except BaseException:
            self._stack.close()
            raise
        t0, t1 = self.index.t0_ns or 0, self.index.t1_ns or 0
        self.t0_ns = t0
        self.count = (t1 - t0) // self.block_ns + 1

    def _open(self) -> LogIndex:
        path = self.path
        fmt = readers.detect_format(path)
        if fmt.is_table:
            from ftaudit.ingest.table import load_table

            self._table = load_table(path, fmt, self.wanted)
            index = self._table.index
        else:
            spans: dict[str, Span] = {}
            scanned: list[Finding] = []
            for part in parts(path):
                check_part(part, fmt)
                plan = readers.plan(part, fmt, self._collectors, self._stack)
                self._plans.append(plan)
                scanned += plan.scanned
                for topic, span in plan.spans.items():
                    if topic in spans:
                        spans[topic].merge(span)
                    else:
                        spans[topic] = span
            index = make_index(path, fmt, spans, scanned)
        if self.wanted is not None:
            check_topics(path, index, self.wanted)
        names = set(index.topics) if self.wanted is None else self.wanted
        if split := sorted(
            t for t in names if set(index.topics[t].type.split("|")) & PART_TYPES.keys()
        ):
            raise NotInBlocks(
                f"cannot read {str(path)!r} in time blocks: {split} hold a joint state split "
                "over topics, which is assembled from the whole log; read it with load_log, or "
                "leave these topics out"
            )
        return index

    def _topics(self) -> tuple[set[str], set[str]]:
        """The topics to read: the robot descriptions' and the others."""
        names = set(self.index.topics) if self.wanted is None else set(self.wanted)
        urdf = {t for t in names if is_description_topic(t) and self.index.topics[t].type == STRING}
        return urdf, names - urdf

    def _descriptions(self) -> dict[str, str]:
        if self._table is not None:
            return self._table.robot_descriptions
        urdf, _ = self._topics()
        if urdf:
            for plan in self._plans:
                for _ in plan.stream(urdf, ()).run:
                    pass
        return {t: text for t, (_, text) in sorted(self._collectors.descriptions.items())}

    def __enter__(self) -> LogBlocks:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the log's files (iterating to the end closes them too)."""
        self._stack.close()

    def bounds(self, k: int) -> tuple[int, int]:
        """Block k's own range [start, end) in log time (ns)."""
        start = self.t0_ns + k * self.block_ns
        return start, start + self.block_ns

    def __iter__(self) -> Iterator[LogBlock]:
        try:
            if self._table is not None:
                yield from self._cut(self._table)
            else:
                yield from self._read()
        finally:
            self.close()

    def _block(self, k: int, log: Log) -> LogBlock:
        start, end = self.bounds(k)
        return LogBlock(k, start, end, self.margin_ns, k == self.count - 1, log)

    def _cut(self, whole: Log) -> Iterator[LogBlock]:
        m = self.margin_ns
        for k in range(self.count):
            start, end = self.bounds(k)
            log = between(whole, start - m, end + m)
            yield self._block(k, log if k == self.count - 1 else replace(log, findings=()))

    def _read(self) -> Iterator[LogBlock]:
        m = self.margin_ns
        _, topics = self._topics()
        first_cut = self.bounds(0)[1] + m
        cuts = range(first_cut, first_cut + (self.count - 1) * self.block_ns, self.block_ns)
        stream = chain([plan.stream(topics, cuts) for plan in self._plans])
        # floor[j]: no unit from the j-th on holds a message before this log time
        floor = [*stream.starts, 2**64]
        for j in range(len(floor) - 2, -1, -1):
            floor[j] = min(floor[j], floor[j + 1])
        try:
            yield from self._run(stream, floor)
        finally:
            close(stream.run)

    def _run(self, stream: Stream, floor: list[int]) -> Iterator[LogBlock]:
        collectors, m = self._collectors, self.margin_ns
        j, done = 0, None
        for k in range(self.count):
            start, end = self.bounds(k)
            last = k == self.count - 1
            while j < len(stream.starts) and (last or floor[j] < end + m):
                before = rolling.sizes(collectors)
                next(stream.run)
                j += 1
                self._check(rolling.earliest_added(collectors, before), done)
            joints, wrenches, estimates = rolling.window(collectors, start - m, end + m)
            findings: tuple[Finding, ...] = ()
            if last:
                collectors.check_times(self.path)
                *_, found = collectors.finish()
                collected = [f for plan in self._plans for f in plan.findings()]
                findings = (*dict.fromkeys(collected), *found)
            log = Log(self.index, joints, wrenches, self.robot_descriptions, findings, estimates)
            yield self._block(k, log)
            done = end + m
            rolling.drop_before(collectors, self.bounds(k + 1)[0] - m)

    def _check(self, earliest: int | None, done: int | None) -> None:
        if earliest is not None and done is not None and earliest < done:
            raise NotInBlocks(
                f"cannot read {str(self.path)!r} in time blocks: its index puts a message at "
                f"log time {earliest} ns after the blocks up to {done} ns were read (a damaged "
                "index); read it with load_log"
            )


def read_blocks(
    path: Path, block_s: float, margin_s: float = 0.0, *, topics: Collection[str] | None = None
) -> Iterator[LogBlock]:
    """The blocks of ``LogBlocks(path, block_s=..., margin_s=..., topics=...)``, in order."""
    with LogBlocks(path, block_s=block_s, margin_s=margin_s, topics=topics) as blocks:
        yield from blocks


__all__ = ["LogBlock", "LogBlocks", "read_blocks"]
