"""The readers of log containers behind one protocol, in a table keyed by container, and the
dispatcher's policies: which reader reads a part (MCAP by its magic bytes, everything else
through rosbags), an MCAP file the mcap library cannot read taken by rosbags' rosbag2 MCAP
reader instead (with a finding), and an MCAP file's message encoding for ``detect_format``.
A new container is one module with these functions (and its time-block plan in
``ingest.plans``) and one row of READERS."""

from __future__ import annotations

from collections.abc import Collection
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ftaudit.ingest import formats, mcapfile, plans, rosbag
from ftaudit.ingest.columns import Collectors
from ftaudit.ingest.formats import Span
from ftaudit.ingest.units import Cuts, PartPlan, Stream
from ftaudit.records import Finding, LogFormat


class PartReader(Protocol):
    """What the dispatcher asks of a container's reader, for one part (file) of a log."""

    def scan(self, part: Path, fmt: LogFormat, fast: bool) -> tuple[dict[str, Span], list[Finding]]:
        """Per-topic spans without decoding payloads, and what the reading found."""
        ...

    def collect(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None,
        collectors: Collectors, fast: bool,
    ) -> list[Finding]:  # fmt: skip
        """Feed the decoded joint, wrench and description messages to ``collectors``."""
        ...

    def read(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None, collectors: Collectors
    ) -> tuple[dict[str, Span], list[Finding], list[Finding]]:
        """scan and collect in one open where the container allows: spans, scan findings and
        collection findings."""
        ...

    def plan(
        self, part: Path, fmt: LogFormat, collectors: Collectors, stack: ExitStack
    ) -> PartPlan:
        """The part opened (until ``stack`` closes) for a time-block read, its index read."""
        ...


@dataclass(frozen=True)
class _Mcap:
    """Plain MCAP files (``ingest.mcapfile``)."""

    def scan(self, part: Path, fmt: LogFormat, fast: bool) -> tuple[dict[str, Span], list[Finding]]:
        return mcapfile.scan_mcap(part)

    def collect(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None,
        collectors: Collectors, fast: bool,
    ) -> list[Finding]:  # fmt: skip
        return mcapfile.collect_mcap(part, wanted, collectors, fast=fast)

    def read(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None, collectors: Collectors
    ) -> tuple[dict[str, Span], list[Finding], list[Finding]]:
        spans, scanned = mcapfile.scan_mcap(part)
        return spans, scanned, mcapfile.collect_mcap(part, wanted, collectors)

    def plan(
        self, part: Path, fmt: LogFormat, collectors: Collectors, stack: ExitStack
    ) -> PartPlan:
        return plans.McapPlan(part, collectors, stack)


@dataclass(frozen=True)
class _Rosbags:
    """ROS 1 bags and rosbag2 storages through rosbags (``ingest.rosbag``)."""

    def scan(self, part: Path, fmt: LogFormat, fast: bool) -> tuple[dict[str, Span], list[Finding]]:
        return rosbag.scan_bag(part, fmt, fast=fast)

    def collect(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None,
        collectors: Collectors, fast: bool,
    ) -> list[Finding]:  # fmt: skip
        return rosbag.collect_bag(part, fmt, wanted, collectors, fast=fast)

    def read(
        self, part: Path, fmt: LogFormat, wanted: Collection[str] | None, collectors: Collectors
    ) -> tuple[dict[str, Span], list[Finding], list[Finding]]:
        spans, scanned = rosbag.read_bag(part, fmt, wanted, collectors)
        return spans, scanned, []

    def plan(
        self, part: Path, fmt: LogFormat, collectors: Collectors, stack: ExitStack
    ) -> PartPlan:
        return plans.BagPlan(part, fmt, collectors, stack)


READERS: dict[str, PartReader] = {"mcap": _Mcap(), "rosbags": _Rosbags()}


def reader_of(part: Path) -> PartReader:
    """The reader of one part: the MCAP reader for a file with MCAP's magic bytes (a plain MCAP
    named ``.bag`` is one, a bag named ``.mcap`` is not), rosbags for every other."""
    return READERS["mcap" if is_mcap_part(part) else "rosbags"]


def is_mcap_part(part: Path) -> bool:
    """Whether the MCAP reader reads this part (its bytes are an MCAP file's)."""
    return formats.is_mcap(part)


def scan(part: Path, fmt: LogFormat, fast: bool = True) -> tuple[dict[str, Span], list[Finding]]:
    """The part's spans and findings, by its reader (an MCAP file the mcap library cannot read:
    by rosbags' rosbag2 MCAP reader, with the finding that says so)."""
    try:
        return reader_of(part).scan(part, fmt, fast)
    except mcapfile.RosbagsFallback as fb:
        spans, found = READERS["rosbags"].scan(part, LogFormat.ROS2_MCAP, True)
        return spans, [*found, fb.finding]


def collect(
    part: Path, fmt: LogFormat, wanted: Collection[str] | None, collectors: Collectors,
    fast: bool = True,
) -> list[Finding]:  # fmt: skip
    """The part's messages into ``collectors``, by its reader (with the fallback of scan)."""
    try:
        return reader_of(part).collect(part, fmt, wanted, collectors, fast)
    except mcapfile.RosbagsFallback as fb:
        found = READERS["rosbags"].collect(part, LogFormat.ROS2_MCAP, wanted, collectors, fast)
        return [*found, fb.finding]


def read(
    part: Path, fmt: LogFormat, wanted: Collection[str] | None, collectors: Collectors
) -> tuple[dict[str, Span], list[Finding], list[Finding]]:
    """scan and collect of one part in one open where its reader can."""
    try:
        return reader_of(part).read(part, fmt, wanted, collectors)
    except mcapfile.RosbagsFallback:
        spans, scanned = scan(part, fmt)
        return spans, scanned, collect(part, fmt, wanted, collectors)


def plan(part: Path, fmt: LogFormat, collectors: Collectors, stack: ExitStack) -> PartPlan:
    """The part opened for a time-block read, by its reader (with the fallback of scan: the
    fallback's finding among the index's and the reading's, as ``load_log`` has it)."""
    try:
        return reader_of(part).plan(part, fmt, collectors, stack)
    except mcapfile.RosbagsFallback as fb:
        found = READERS["rosbags"].plan(part, LogFormat.ROS2_MCAP, collectors, stack)
        return _Noted(found, fb.finding)


class _Noted:
    """A plan whose index and reading both carry one more finding."""

    def __init__(self, plan: PartPlan, finding: Finding) -> None:
        self.plan, self.finding = plan, finding
        self.spans, self.scanned = plan.spans, [*plan.scanned, finding]

    def stream(self, topics: Collection[str], cuts: Cuts) -> Stream:
        return self.plan.stream(topics, cuts)

    def findings(self) -> list[Finding]:
        return [*self.plan.findings(), self.finding]


def detect_format(path: Path) -> LogFormat:
    """The container format of ``path`` (``formats.detect_format``), an MCAP file's message
    encoding by the MCAP reader."""
    return formats.detect_format(path, mcapfile.mcap_format)
