"""The records that flow between stages: frozen dataclasses of numpy arrays.

Time is int64 nanoseconds. ``log_ns`` is the time the recorder received the message (bag/MCAP log
time); ``header_ns`` is the message's own ``header.stamp`` (sensor clock), equal to ``log_ns`` for
messages without a header. Forces are N, moments N m, angles rad, lengths m.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DESCRIPTION_TOPIC = "/robot_description"  # where robot_state_publisher records the URDF


class LogFormat(enum.Enum):
    """Container formats ftaudit reads and writes."""

    ROS1_BAG = "ros1"  # ROS 1 .bag
    ROS2_SQLITE3 = "ros2-sqlite3"  # rosbag2 folder (or bare .db3) with sqlite3 storage
    ROS2_MCAP = "ros2-mcap"  # rosbag2 folder (or bare .mcap) with mcap storage, cdr messages
    MCAP_ROS1 = "mcap-ros1"  # plain .mcap with ros1 message encoding
    CSV = "csv"  # table export, see ftaudit.ingest.table
    PARQUET = "parquet"  # table export, see ftaudit.ingest.table

    @property
    def is_table(self) -> bool:
        return self in (LogFormat.CSV, LogFormat.PARQUET)


SUFFIX_FORMATS: dict[str, LogFormat] = {
    ".bag": LogFormat.ROS1_BAG,
    ".mcap": LogFormat.ROS2_MCAP,
    ".db3": LogFormat.ROS2_SQLITE3,
    ".csv": LogFormat.CSV,
    ".parquet": LogFormat.PARQUET,
}
"""ftaudit's file suffixes in one table: the format a log written under the suffix gets (and
CSV's, which has no magic bytes to read it by; every other format is read by its content)."""
STORAGE_SUFFIXES = (".db3", ".mcap")  # a rosbag2 folder's storage files
SCANNED_SUFFIXES = (".bag", ".mcap")  # the files a folder scan of batch picks up (tables: named)


class Severity(enum.Enum):
    """How much a finding matters."""

    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True)
class Finding:
    """Something a stage noticed that the user should know; bad samples are findings, not errors."""

    id: str
    severity: Severity
    message: str

    def as_dict(self) -> dict[str, str]:
        return {"id": self.id, "severity": self.severity.value, "message": self.message}


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log: its type, message count, rate (Hz: (count - 1) over the log-time
    span of its messages) and that span (ns).

    ``decodable`` is False when ftaudit has no definition for the type (then ``reason`` says why).
    """

    name: str
    type: str
    count: int
    rate_hz: float | None
    decodable: bool = True
    reason: str = ""
    first_ns: int | None = None  # log time of the topic's first and last message
    last_ns: int | None = None

    def as_dict(self) -> dict[str, object]:
        return {"type": self.type, "count": self.count, "rate_hz": self.rate_hz}


@dataclass(frozen=True)
class LogIndex:
    """What ``inspect`` sees without decoding: format, topics, time span (log time, ns).

    range_s: (start, end) in s from the first message when the span was narrowed to a range
    of the log (``analyze --start/--end``; t0_ns, t1_ns are then the range's); topic counts
    stay the whole log's."""

    path: Path
    format: LogFormat
    topics: dict[str, TopicInfo]
    t0_ns: int | None
    t1_ns: int | None
    findings: tuple[Finding, ...] = ()
    range_s: tuple[float, float] | None = None

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


@dataclass(frozen=True)
class JointStream:
    """``sensor_msgs/JointState`` samples of one topic, columnar.

    names: joint names as logged (columns of the arrays), length n.
    log_ns, header_ns: (N,) int64.
    position (rad or m), velocity (rad/s or m/s), effort (N m or N): (N, n) float64, NaN where a
    message did not carry the field or the joint.
    """

    topic: str
    names: tuple[str, ...]
    log_ns: np.ndarray
    header_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])


@dataclass(frozen=True)
class WrenchStream:
    """``geometry_msgs/WrenchStamped`` (or bare ``Wrench``) samples of one topic, columnar.

    wrench: (N, 6) float64, ``[fx, fy, fz, mx, my, mz]`` in N and N m, in ``frame_id``.
    For bare ``Wrench`` messages ``stamped`` is False, ``frame_id`` is "" and header_ns == log_ns.
    """

    topic: str
    frame_id: str
    log_ns: np.ndarray
    header_ns: np.ndarray
    wrench: np.ndarray
    stamped: bool = True

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])


@dataclass(frozen=True)
class ExternalEstimate:
    """A robot's own estimate of the external load, as its state messages publish it, columnar.

    vendor: whose estimate ("franka", "kinova", "kuka"); topic, msgtype: the topic and message
    type it came from (``Log.estimates`` keys it by the joint stream's topic, which is the same
    but for iiwa_stack's ExternalJointTorque beside its JointPosition). names: the joint
    names of the columns (length n); names_from: "message" (the message names its joints),
    "topic" (chosen from the topic name) or "default" (the vendor's default arm); a model may
    rename the last two (``ftaudit.vendor_states``). log_ns, header_ns: (N,) int64.
    tau_ext: (N, n) N m, the robot's external joint torque, in its own convention (for Franka
    and KUKA measured minus model, the sign of ftaudit's residual; Kinova publishes none).
    wrench: (N, 6) ``[f; mu]`` N, N m, the robot's external wrench estimate as published (for
    Franka the wrench BY the robot ON the environment at its stiffness frame, base-frame axes:
    minus ftaudit's F; for Kinova the tool's external wrench, in a frame its definition does
    not state; KUKA's iiwa_stack topics carry none). NaN where a message did not carry the
    field.
    """

    topic: str
    vendor: str
    msgtype: str
    names: tuple[str, ...]
    names_from: str
    log_ns: np.ndarray
    header_ns: np.ndarray
    tau_ext: np.ndarray
    wrench: np.ndarray

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])


@dataclass(frozen=True)
class Log:
    """Everything ftaudit decoded from one log; no per-message Python objects remain."""

    index: LogIndex
    joints: dict[str, JointStream] = field(default_factory=dict)
    wrenches: dict[str, WrenchStream] = field(default_factory=dict)
    robot_descriptions: dict[str, str] = field(default_factory=dict)  # topic: URDF text
    findings: tuple[Finding, ...] = ()
    estimates: dict[str, ExternalEstimate] = field(default_factory=dict)  # topic: vendor estimate

    @property
    def robot_description(self) -> str | None:
        """The URDF on ``/robot_description``, else the only one the log has (None when it has
        none, or several elsewhere: the pipeline's rule chooses among those)."""
        if DESCRIPTION_TOPIC in self.robot_descriptions:
            return self.robot_descriptions[DESCRIPTION_TOPIC]
        if len(self.robot_descriptions) == 1:
            return next(iter(self.robot_descriptions.values()))
        return None
