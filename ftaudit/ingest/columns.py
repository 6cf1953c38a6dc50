"""Turn decoded messages into columnar numpy arrays, one collector per topic.

A collector receives ``(log_ns, message)`` pairs, where ``message`` is a rosbags message object
(ROS 1 and ROS 2 decode to the same field names: ``header.stamp.sec``/``nanosec``), writes the
numbers into preallocated arrays that grow geometrically, and keeps nothing per message.
``finish`` returns the project's record and the findings it made (length mismatches, frame
changes). Header times are ``sec * 10**9 + nanosec`` in int64 arithmetic. A message whose log
time is negative or past 2^63 ns (no int64 holds it) is dropped and counted per topic
(``ingest.time_out_of_range``), whichever reader hands it over. Vendor state messages go to
``joint_sources.EstimateCollector`` (one message, one joint sample) or, for a joint state split
over topics, to ``joint_parts.PartCollector`` (combined when the collectors finish).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit.errors import InputError
from ftaudit.ingest.joint_parts import PART_TYPES, Assembled, PartCollector, assemble
from ftaudit.ingest.joint_sources import JOINT_SOURCES, EstimateCollector
from ftaudit.records import ExternalEstimate, Finding, JointStream, Severity, WrenchStream

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
WRENCH = "geometry_msgs/msg/Wrench"
STRING = "std_msgs/msg/String"
DECODED_TYPES = frozenset(
    {JOINT_STATE, WRENCH_STAMPED, WRENCH, STRING, *JOINT_SOURCES, *PART_TYPES}
)

_FIELDS = ("position", "velocity", "effort")
INT64_MAX = 2**63 - 1  # the latest log time (ns) an int64 column holds


@dataclass(frozen=True)
class Undecodable:
    """What a decoder gives for a message whose bytes do not decode (a length prefix that
    claims more than the message holds, a cut string), in place of the message: the reason, in
    the decoder's words. The collectors count these per topic (``ingest.undecodable_message``)
    and read the rest of the topic."""

    reason: str


def is_description_topic(topic: str) -> bool:
    """True for topics that carry the URDF (``/robot_description`` or ``*robot_description``)."""
    return topic.endswith("robot_description")


def wanted(topic: str, msgtype: str) -> bool:
    """True when ftaudit decodes messages of this topic and type."""
    if msgtype == STRING:
        return is_description_topic(topic)
    return msgtype in DECODED_TYPES


class _Times:
    """Growable int64 log and header time columns."""

    def __init__(self, capacity: int) -> None:
        self.n = 0
        self.log_ns = np.empty(max(capacity, 16), dtype=np.int64)
        self.header_ns = np.empty_like(self.log_ns)

    def _grow(self) -> None:
        cap = 2 * self.log_ns.shape[0]
        self.log_ns = np.resize(self.log_ns, cap)
        self.header_ns = np.resize(self.header_ns, cap)

    def trimmed(self, arrays: list[np.ndarray], order: np.ndarray | None) -> list[np.ndarray]:
        """The first ``n`` rows of each array, in ``order``; an array filled to its capacity is
        handed over as it is (the collector is done with it), a longer one is copied."""
        out = []
        for x in arrays:
            rows = x[: self.n]
            if order is not None:
                rows = rows[order]
            elif x.shape[0] != self.n:
                rows = rows.copy()
            out.append(rows)
        return out

    def order(self) -> np.ndarray | None:
        """Stable permutation that sorts by log time, or None when already sorted."""
        log_ns = self.log_ns[: self.n]
        if self.n < 2 or bool(np.all(log_ns[1:] >= log_ns[:-1])):
            return None
        return np.argsort(log_ns, kind="stable")


class JointCollector(_Times):
    """Collects ``sensor_msgs/JointState`` into (N, n) position/velocity/effort arrays.

    Joints are the union of the names seen, in first-seen order; values are mapped by name. A
    field that is empty in a message is NaN; a field whose length differs from the message's name
    list is NaN too and counted as a length mismatch.
    """

    def __init__(self, topic: str, capacity: int = 0) -> None:
        super().__init__(capacity)
        self.topic = topic
        self.columns: dict[str, int] = {}
        self.data = [self._nan_block(self.log_ns.shape[0], 0) for _ in _FIELDS]
        self.mismatch = [0, 0, 0]
        self.duplicates = 0
        self._last_names: list[str] | None = None
        self._last_idx: Any = None

    @staticmethod
    def _nan_block(rows: int, cols: int) -> np.ndarray:
        return np.full((rows, cols), np.nan)

    def _grow(self) -> None:
        super()._grow()
        rows = self.log_ns.shape[0]
        for k, arr in enumerate(self.data):
            grown = self._nan_block(rows, arr.shape[1])
            grown[: arr.shape[0]] = arr
            self.data[k] = grown

    def _index(self, names: list[str]) -> Any:
        if names == self._last_names:
            return self._last_idx
        if len(set(names)) != len(names):
            self.duplicates += 1
        new = [x for x in dict.fromkeys(names) if x not in self.columns]
        if new:
            for x in new:
                self.columns[x] = len(self.columns)
            width = len(self.columns)
            for k, arr in enumerate(self.data):
                grown = self._nan_block(arr.shape[0], width)
                grown[:, : arr.shape[1]] = arr
                self.data[k] = grown
        idx: Any = [self.columns[x] for x in names]
        # A contiguous run of columns lets numpy write with a slice instead of fancy indexing.
        if idx and idx == list(range(idx[0], idx[0] + len(idx))):
            idx = slice(idx[0], idx[0] + len(idx))
        self._last_names = list(names)
        self._last_idx = idx
        return idx

    def add(self, log_ns: int, msg: Any) -> None:
        """Add one decoded JointState received at ``log_ns``."""
        if self.n == self.log_ns.shape[0]:
            self._grow()
        i = self.n
        stamp = msg.header.stamp
        self.log_ns[i] = log_ns
        self.header_ns[i] = stamp.sec * 1_000_000_000 + stamp.nanosec
        names = msg.name
        idx = self._index(names)
        n = len(names)
        for k, values in enumerate((msg.position, msg.velocity, msg.effort)):
            m = len(values)
            if m == n and n:
                self.data[k][i, idx] = values
            elif m:
                self.mismatch[k] += 1
        self.n = i + 1

    def add_block(
        self,
        log_ns: np.ndarray,
        header_ns: np.ndarray,
        names: Sequence[str],
        fields: Sequence[np.ndarray],
    ) -> None:
        """Add N messages that share ``names``: the same as N calls of ``add``.

        log_ns, header_ns: (N,) int64; fields: position, velocity, effort as (N, m) float64.
        """
        count = int(log_ns.shape[0])
        while self.n + count > self.log_ns.shape[0]:
            self._grow()
        i, j = self.n, self.n + count
        self.log_ns[i:j] = log_ns
        self.header_ns[i:j] = header_ns
        idx = self._index(list(names))
        n = len(names)
        for k, values in enumerate(fields):
            m = values.shape[1]
            if m == n and n:
                self.data[k][i:j, idx] = values
            elif m:
                self.mismatch[k] += count
        self.n = j

    def finish(self) -> tuple[JointStream, list[Finding]]:
        """Return the stream and its findings."""
        order = self.order()
        arrays = self.trimmed([self.log_ns, self.header_ns, *self.data], order)
        findings = []
        if any(self.mismatch):
            counts = ", ".join(f"{f} {c}" for f, c in zip(_FIELDS, self.mismatch, strict=True) if c)
            findings.append(
                Finding(
                    "ingest.length_mismatch",
                    Severity.WARNING,
                    f"topic {self.topic!r}: {sum(self.mismatch)} message field(s) whose length "
                    f"differs from the name list ({counts}); those values are NaN",
                )
            )
        if self.duplicates:
            findings.append(
                Finding(
                    "ingest.duplicate_joint_names",
                    Severity.WARNING,
                    f"topic {self.topic!r}: joint names repeat within a message; "
                    "the last value of each name is kept",
                )
            )
        stream = JointStream(
            topic=self.topic,
            names=tuple(self.columns),
            log_ns=arrays[0],
            header_ns=arrays[1],
            position=arrays[2],
            velocity=arrays[3],
            effort=arrays[4],
        )
        return stream, findings


class WrenchCollector(_Times):
    """Collects ``geometry_msgs/WrenchStamped`` or bare ``Wrench`` into an (N, 6) array."""

    def __init__(self, topic: str, stamped: bool, capacity: int = 0) -> None:
        super().__init__(capacity)
        self.topic = topic
        self.stamped = stamped
        self.wrench = np.empty((self.log_ns.shape[0], 6))
        self.frames: dict[str, int] = {}

    def _grow(self) -> None:
        super()._grow()
        self.wrench = np.resize(self.wrench, (self.log_ns.shape[0], 6))

    def add(self, log_ns: int, msg: Any) -> None:
        """Add one decoded (stamped) wrench received at ``log_ns``."""
        if self.n == self.log_ns.shape[0]:
            self._grow()
        i = self.n
        self.log_ns[i] = log_ns
        if self.stamped:
            header = msg.header
            self.header_ns[i] = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
            frame = header.frame_id
            self.frames[frame] = self.frames.get(frame, 0) + 1
            msg = msg.wrench
        else:
            self.header_ns[i] = log_ns
        f, t = msg.force, msg.torque
        self.wrench[i] = (f.x, f.y, f.z, t.x, t.y, t.z)
        self.n = i + 1

    def add_block(
        self, log_ns: np.ndarray, header_ns: np.ndarray, frame_id: str, wrench: np.ndarray
    ) -> None:
        """Add N messages of one frame: the same as N calls of ``add``; wrench (N, 6)."""
        count = int(log_ns.shape[0])
        while self.n + count > self.log_ns.shape[0]:
            self._grow()
        i, j = self.n, self.n + count
        self.log_ns[i:j] = log_ns
        if self.stamped:
            self.header_ns[i:j] = header_ns
            self.frames[frame_id] = self.frames.get(frame_id, 0) + count
        else:
            self.header_ns[i:j] = log_ns
        self.wrench[i:j] = wrench
        self.n = j

    def finish(self) -> tuple[WrenchStream, list[Finding]]:
        """Return the stream and its findings; ``frame_id`` is the first frame seen."""
        order = self.order()
        arrays = self.trimmed([self.log_ns, self.header_ns, self.wrench], order)
        findings = []
        if len(self.frames) > 1:
            seen = ", ".join(f"{k!r} ({v})" for k, v in self.frames.items())
            findings.append(
                Finding(
                    "ingest.frame_change",
                    Severity.WARNING,
                    f"topic {self.topic!r}: frame_id changes between messages: {seen}; "
                    f"the stream is labelled with the first, {next(iter(self.frames))!r}",
                )
            )
        stream = WrenchStream(
            topic=self.topic,
            frame_id=next(iter(self.frames), ""),
            log_ns=arrays[0],
            header_ns=arrays[1],
            wrench=arrays[2],
            stamped=self.stamped,
        )
        return stream, findings


class Collectors:
    """One collector per decoded topic, plus the robot description."""

    def __init__(self) -> None:
        self.joints: dict[str, JointCollector] = {}
        self.estimates: dict[str, EstimateCollector] = {}  # the joint sources' own estimates
        self.parts: dict[str, PartCollector] = {}  # the topics of joint states split over topics
        self._assembled: Assembled | None = None  # the parts, combined when finishing
        self.wrenches: dict[str, WrenchCollector] = {}
        self.descriptions: dict[str, tuple[int, str]] = {}  # topic: the latest URDF text
        self.undecodable: dict[str, tuple[int, int, str]] = {}  # topic: count, first log ns, why
        self.out_of_range: dict[str, tuple[int, int]] = {}  # topic: count, lowest log ns

    def sink(self, topic: str, msgtype: str, capacity: int = 0) -> Callable[[int, Any], None]:
        """Return ``add(log_ns, msg)`` for a topic of a decoded type (an :class:`Undecodable`
        in place of a message is counted, not added)."""
        add: Callable[[int, Any], None]
        if msgtype == JOINT_STATE:
            if topic not in self.joints:
                self.joints[topic] = JointCollector(topic, capacity)
            add = self.joints[topic].add
        elif msgtype in JOINT_SOURCES:
            if topic not in self.estimates:
                self.joints[topic] = JointCollector(topic, capacity)
                self.estimates[topic] = EstimateCollector(
                    topic, msgtype, self.joints[topic], capacity
                )
            add = self.estimates[topic].add
        elif msgtype in PART_TYPES:
            if topic not in self.parts:
                self.parts[topic] = PartCollector(topic, msgtype, capacity)
            add = self.parts[topic].add
        elif msgtype in (WRENCH_STAMPED, WRENCH):
            if topic not in self.wrenches:
                self.wrenches[topic] = WrenchCollector(topic, msgtype == WRENCH_STAMPED, capacity)
            add = self.wrenches[topic].add
        else:

            def add(log_ns: int, msg: Any) -> None:
                latest = self.descriptions.get(topic)
                if latest is None or log_ns >= latest[0]:
                    self.descriptions[topic] = (log_ns, msg.data)

        def added(log_ns: int, msg: Any) -> None:
            if not 0 <= log_ns <= INT64_MAX:
                n, low = self.out_of_range.get(topic, (0, log_ns))
                self.out_of_range[topic] = (n + 1, min(low, log_ns))
            elif isinstance(msg, Undecodable):
                n, first, why = self.undecodable.get(topic, (0, log_ns, msg.reason))
                self.undecodable[topic] = (n + 1, min(first, log_ns), why)
            else:
                add(log_ns, msg)

        return added

    def collector(self, topic: str, msgtype: str) -> JointCollector | WrenchCollector | None:
        """The collector behind ``sink(topic, msgtype)`` (None for the robot description)."""
        if msgtype == JOINT_STATE:
            return self.joints.get(topic)
        if msgtype in (WRENCH_STAMPED, WRENCH):
            return self.wrenches.get(topic)
        return None

    def _parts(self) -> Assembled:
        """The split joint states' streams, estimates and findings (assembled once)."""
        if self._assembled is None:
            self._assembled = assemble(self.parts)
        return self._assembled

    def finish_estimates(self) -> dict[str, ExternalEstimate]:
        """The joint sources' estimates by the joint stream's topic (call before ``finish``,
        which may hand the joint columns over)."""
        return {**{topic: ec.finish() for topic, ec in self.estimates.items()}, **self._parts()[1]}

    def check_times(self, path: Path) -> None:
        """InputError when every joint state and wrench was dropped for its log time (a
        recorder clock gone wrong), which no analysis can use."""
        kept = [c.n for c in (*self.joints.values(), *self.wrenches.values())]
        if not self.out_of_range or any(kept) or any(p.n for p in self.parts.values()):
            return
        dropped = sum(n for t, (n, _) in self.out_of_range.items() if not is_description_topic(t))
        if not dropped:
            return
        low = min(low for _, low in self.out_of_range.values())
        raise InputError(
            f"cannot read {str(path)!r}: every joint state and wrench ({dropped}) has a log time "
            f"outside 0 to 2^63 ns (the lowest {low} ns); the recorder's clock was wrong: "
            "rewrite the log times (from the header stamps, say) and analyse the copy"
        )

    def finish(
        self,
    ) -> tuple[dict[str, JointStream], dict[str, WrenchStream], dict[str, str], list[Finding]]:
        """Build all streams; returns joints, wrenches, robot descriptions by topic (the latest
        message of each), findings."""
        findings: list[Finding] = []
        joints = {}
        for topic, jc in self.joints.items():
            joints[topic], found = jc.finish()
            findings += found
        split, _, found = self._parts()
        joints.update(split)
        findings += found
        wrenches = {}
        for topic, wc in self.wrenches.items():
            wrenches[topic], found = wc.finish()
            findings += found
        descriptions = {topic: text for topic, (_, text) in sorted(self.descriptions.items())}
        for topic, (n, first, why) in self.undecodable.items():
            findings.append(
                Finding(
                    "ingest.undecodable_message",
                    Severity.WARNING,
                    f"topic {topic!r}: {n} message(s) that do not decode skipped ({why}; the "
                    f"first at log time {first} ns); the topic's other messages are read",
                )
            )
        for topic, (n, low) in sorted(self.out_of_range.items()):  # the readers' orders differ
            findings.append(time_finding(topic, n, low))
        return joints, wrenches, descriptions, findings


def time_finding(topic: str, count: int, low: int) -> Finding:
    """``ingest.time_out_of_range``: messages of ``topic`` whose log times are negative or past
    2^63 ns (the year 2262), which no recorder's clock gives, were dropped."""
    return Finding(
        "ingest.time_out_of_range",
        Severity.WARNING,
        f"topic {topic!r}: {count} message(s) with a log time outside 0 to 2^63 ns (the lowest "
        f"{low} ns; a clock gone wrong or damaged records) dropped; the topic's other messages "
        "are read",
    )
