"""Read robot logs into columnar records, and write them (for tests and exports).

Reads ROS 1 bags, rosbag2 bags (sqlite3 or mcap storage; folders with metadata.yaml, folders of
bare storage files, or a bare storage file), plain MCAP files with ROS 2 (cdr) or ROS 1 message
encoding, and CSV/Parquet tables (convention in ``ftaudit.ingest.table``). Decodes
``sensor_msgs/JointState``, ``geometry_msgs/WrenchStamped`` and ``Wrench``, the URDF on
``*robot_description`` (``std_msgs/String``), and vendor state messages as joint states with the
robot's own external-load estimate (``ftaudit.ingest.joint_sources``: Franka's FrankaState and
FrankaRobotState, Kinova's BaseCyclic_Feedback; ``ftaudit.ingest.joint_parts``: iiwa_stack's
joint topics, one stream per namespace); every other topic is only counted. rosbags and mcap
are used only inside this package; errors they raise on bad input leave as ``InputError``.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

from ftaudit.ingest import readers
from ftaudit.ingest.blocks import LogBlock, LogBlocks, read_blocks
from ftaudit.ingest.columns import Collectors
from ftaudit.ingest.columns import wanted as decoded
from ftaudit.ingest.formats import Span, check_part, check_topics, make_index, parts
from ftaudit.ingest.readers import detect_format
from ftaudit.ingest.timerange import within
from ftaudit.ingest.write import write_log
from ftaudit.records import Finding, Log, LogFormat, LogIndex

__all__ = [
    "LogBlock",
    "LogBlocks",
    "decoded",
    "detect_format",
    "inspect_log",
    "load_log",
    "read_blocks",
    "within",
    "write_log",
]


def _scan(path: Path, fmt: LogFormat, fast: bool = True) -> LogIndex:
    spans: dict[str, Span] = {}
    findings: list[Finding] = []
    for part in parts(path):
        check_part(part, fmt)
        found, notes = readers.scan(part, fmt, fast)
        findings += notes
        for topic, span in found.items():
            if topic in spans:
                spans[topic].merge(span)
            else:
                spans[topic] = span
    return make_index(path, fmt, spans, findings)


def _read_parts(
    path: Path, fmt: LogFormat, wanted: frozenset[str] | None, collectors: Collectors
) -> tuple[LogIndex, list[Finding]]:
    """Scan and collect each part of a bag with one open (``read_bag``), as ``_scan`` and then
    ``collect_*`` would: the same index, findings in the same order; returns the index and the
    findings of the collection (the index's own findings are not repeated). A missing topic in
    ``wanted`` is reported after the reading, not before."""
    spans: dict[str, Span] = {}
    scanned: list[Finding] = []
    collected: list[Finding] = []
    for part in parts(path):
        check_part(part, fmt)
        found, notes, got = readers.read(part, fmt, wanted, collectors)
        collected += got
        scanned += notes
        for topic, span in found.items():
            if topic in spans:
                spans[topic].merge(span)
            else:
                spans[topic] = span
    index = make_index(path, fmt, spans, scanned)
    if wanted is not None:
        check_topics(path, index, wanted)
    return index, collected


def inspect_log(path: Path) -> LogIndex:
    """Topics, types, counts, rates and time span of a log, without decoding payloads."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt.is_table:
        from ftaudit.ingest.table import inspect_table

        return inspect_table(path, fmt)
    return _scan(path, fmt)


def load_log(path: Path, *, topics: Collection[str] | None = None, fast: bool = True) -> Log:
    """Decode the joint, wrench and robot-description topics of a log (only ``topics`` if given).

    ``fast`` reads chunks directly and decodes JointState and Wrench(Stamped) in bulk where their
    layout allows (``ftaudit.ingest.bulk``); False is the plain reference path (the libraries'
    readers, one rosbags decode per message). Both give identical records.
    Raises InputError when a topic in ``topics`` is not in the log.
    """
    path = Path(path)
    fmt = detect_format(path)
    wanted = None if topics is None else frozenset(topics)
    if fmt.is_table:
        from ftaudit.ingest.table import load_table

        log = load_table(path, fmt, wanted)
    elif fast and any(
        readers.reader_of(part) is not readers.READERS["mcap"] for part in parts(path)
    ):
        collectors = Collectors()
        index, findings = _read_parts(path, fmt, wanted, collectors)
        collectors.check_times(path)
        estimates = collectors.finish_estimates()
        joints, wrenches, descriptions, found = collectors.finish()
        log = Log(
            index, joints, wrenches, descriptions, (*dict.fromkeys(findings), *found), estimates
        )
    else:
        index = _scan(path, fmt, fast)
        if wanted is not None:
            check_topics(path, index, wanted)
        collectors = Collectors()
        collected: list[Finding] = []
        for part in parts(path):
            collected += readers.collect(part, fmt, wanted, collectors, fast)
        collectors.check_times(path)
        estimates = collectors.finish_estimates()
        joints, wrenches, descriptions, found = collectors.finish()
        log = Log(
            index, joints, wrenches, descriptions, (*dict.fromkeys(collected), *found), estimates
        )
    if wanted is not None:
        check_topics(path, log.index, wanted)
    return log
