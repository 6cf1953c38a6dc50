"""Joint-state sources besides ``sensor_msgs/JointState``: vendor state messages, read as joint
states with the robot's own external-load estimate beside them.

``JOINT_SOURCES`` maps a message type to its extractor, which turns one decoded message into a
:class:`StateSample`: the joint part (names, q, dq, tau_J) that ftaudit's joint stream takes,
and the vendor's estimate (filtered external joint torque, external wrench) that becomes an
:class:`~ftaudit.records.ExternalEstimate`. A new vendor is one extractor and one row.
``sensor_msgs/JointState`` itself is read by ``columns.JointCollector`` (and in bulk by
``ingest.bulk``), not through this table.

Franka (``franka_msgs/FrankaState`` of franka_ros and franka_ros2, ``FrankaRobotState`` of
franka_ros2; definitions in ``ftaudit.ingest.franka_msgs``): q, dq, tau_J (measured link-side
torques) at ``header.stamp``; ``tau_ext_hat_filtered`` (7) and ``O_F_ext_hat_K`` (6). The flat
messages carry no joint names. They are named, in this order: the message's own names (the
nested ``FrankaRobotState.measured_joint_state``), else by the topic (``fr3`` or ``panda`` in
it: ``fr3_joint1..7`` or ``panda_joint1..7``), else by the message's generation: franka_ros
(ROS 1, ``tau_J``) defaults to the Panda's ``panda_joint*``, franka_ros2 (``tau_j``, nested) to
the FR3's ``fr3_joint*``.

Kinova (``kortex_driver/BaseCyclic_Feedback`` of ros_kortex, ROS 1; definitions in
``ftaudit.ingest.kortex_msgs``): one row per actuator in ``actuators``, position (degrees) and
velocity (degrees per second) converted to rad and rad/s, the position wrapped to [-pi, pi] as
the driver's own ``base_feedback/joint_state`` has it (the actuators report 0 to 360 degrees),
``torque`` (N m, the actuator's joint torque sensor) as tau_J. The estimate is the tool's
external wrench ``base.tool_external_wrench_force_*``, ``_torque_*`` only; Kinova publishes no
external joint torque (tau_ext NaN). The message has no header: both stamps are the log time.
Joints are named ``joint_1..n`` (the Gen3's URDF names, which ros_kortex's driver publishes
unprefixed by default).

A robot model given to the analysis renames names that were not the message's own to its joints
(``ftaudit.vendor_states.named_for_model``). Vendors that publish a joint state on several
topics (iiwa_stack) are read by ``ftaudit.ingest.joint_parts`` instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit.ingest.franka_msgs import FRANKA_ROBOT_STATE, FRANKA_STATE
from ftaudit.ingest.kortex_msgs import BASE_CYCLIC_FEEDBACK
from ftaudit.records import ExternalEstimate

if TYPE_CHECKING:
    from ftaudit.ingest.columns import JointCollector

FRANKA_JOINTS = 7


Values = Sequence[float] | np.ndarray


@dataclass(frozen=True)
class StateSample:
    """One message's joint part and the vendor's estimate: names ("" entries: not named by the
    message), q (rad), dq (rad/s), tau (N m), tau_ext (N m), wrench ``[f; mu]`` (N, N m)."""

    names: Sequence[str]
    q: Values
    dq: Values
    tau: Values
    tau_ext: Values
    wrench: Values
    generation: str  # "ros1" or "ros2": the message's form, for the default joint names


Extractor = Callable[[Any], StateSample]
Namer = Callable[[str, StateSample], tuple[tuple[str, ...], str]]  # names, where they came from


def _wrench(x: Any) -> Values:
    """A 6-array, or a ``geometry_msgs/WrenchStamped`` as ``[f; mu]``."""
    if hasattr(x, "wrench"):
        f, t = x.wrench.force, x.wrench.torque
        return (f.x, f.y, f.z, t.x, t.y, t.z)
    return x  # type: ignore[no-any-return]


def franka_state(msg: Any) -> StateSample:
    """A Franka state message of any published form (ROS 1 ``tau_J`` and ``O_F_ext_hat_K``;
    ROS 2 flat ``tau_j`` and ``o_f_ext_hat_k``; ROS 2 nested ``measured_joint_state``)."""
    joint = getattr(msg, "measured_joint_state", None)
    if joint is not None:
        ext = msg.tau_ext_hat_filtered
        return StateSample(
            joint.name,
            joint.position,
            joint.velocity,
            joint.effort,
            ext.effort if hasattr(ext, "effort") else ext,
            _wrench(msg.o_f_ext_hat_k),
            "ros2",
        )
    if hasattr(msg, "tau_J"):
        return StateSample(
            (), msg.q, msg.dq, msg.tau_J, msg.tau_ext_hat_filtered, msg.O_F_ext_hat_K, "ros1"
        )
    return StateSample(
        (), msg.q, msg.dq, msg.tau_j, msg.tau_ext_hat_filtered, _wrench(msg.o_f_ext_hat_k), "ros2"
    )


_WRENCH_FIELDS = tuple(f"tool_external_wrench_{v}_{a}" for v in ("force", "torque")
                       for a in "xyz")  # fmt: skip


def kinova_feedback(msg: Any) -> StateSample:
    """A ros_kortex ``BaseCyclic_Feedback``: q (rad, to [-pi, pi]), dq (rad/s) and tau (N m)
    of each actuator; the tool's external wrench where the base feedback has it."""
    acts = msg.actuators
    deg = np.array([(a.position, a.velocity, a.torque) for a in acts], dtype=np.float64)
    deg = deg.reshape(-1, 3)
    q = np.deg2rad(deg[:, 0])
    q = np.where(q > np.pi, q - 2 * np.pi, q)  # the driver's wrap, for the actuators' 0..360
    wrench = [getattr(msg.base, name, None) for name in _WRENCH_FIELDS]
    w: Values = () if None in wrench else [float(x) for x in wrench if x is not None]
    return StateSample((), q, np.deg2rad(deg[:, 1]), deg[:, 2], (), w, "ros1")


@dataclass(frozen=True)
class JointSource:
    """How to read one message type as joint states: the vendor, the extractor, the fields the
    type's definition must have (each a tuple of alternatives, one of which must exist), and
    the joint names for messages that carry none."""

    vendor: str
    extract: Extractor
    needs: tuple[tuple[str, ...], ...]
    names: Namer


_FRANKA_NEEDS = (
    ("header",),
    ("q", "measured_joint_state"),
    ("dq", "measured_joint_state"),
    ("tau_J", "tau_j", "measured_joint_state"),
    ("tau_ext_hat_filtered",),
    ("O_F_ext_hat_K", "o_f_ext_hat_k"),
)


def franka_names(topic: str, generation: str) -> tuple[tuple[str, ...], str]:
    """Joint names for a Franka topic whose messages carry none, and where they came from."""
    low = topic.lower()
    for arm in ("fr3", "panda"):
        if arm in low:
            return tuple(f"{arm}_joint{i}" for i in range(1, FRANKA_JOINTS + 1)), "topic"
    arm = "panda" if generation == "ros1" else "fr3"
    return tuple(f"{arm}_joint{i}" for i in range(1, FRANKA_JOINTS + 1)), "default"


def kinova_names(topic: str, s: StateSample) -> tuple[tuple[str, ...], str]:
    """``joint_1..n`` for the n actuators of a Kinova feedback message."""
    return tuple(f"joint_{i}" for i in range(1, len(s.q) + 1)), "default"


_FRANKA = JointSource(
    "franka", franka_state, _FRANKA_NEEDS, lambda t, s: franka_names(t, s.generation)
)
JOINT_SOURCES: dict[str, JointSource] = {
    FRANKA_STATE: _FRANKA,
    FRANKA_ROBOT_STATE: _FRANKA,
    BASE_CYCLIC_FEEDBACK: JointSource(
        "kinova", kinova_feedback, (("base",), ("actuators",)), kinova_names
    ),
}


def lacking(fields: Sequence[str], msgtype: str) -> list[str]:
    """The needed fields of a joint-source type that a definition with ``fields`` lacks."""
    source = JOINT_SOURCES.get(msgtype)
    if source is None:
        return []
    have = set(fields)
    return [" or ".join(alt) for alt in source.needs if not have.intersection(alt)]


class _LogHeader:
    """The header of a message that has none: its ``stamp`` is the log time."""

    __slots__ = ("nanosec", "sec", "stamp")

    def __init__(self, log_ns: int) -> None:
        self.sec, self.nanosec = divmod(log_ns, 1_000_000_000)
        self.stamp = self


class _JointView:
    """The JointState fields ``columns.JointCollector.add`` reads, of one state message."""

    __slots__ = ("effort", "header", "name", "position", "velocity")

    def __init__(self, header: Any, s: StateSample, names: Sequence[str]) -> None:
        self.header = header
        self.name = names
        self.position, self.velocity, self.effort = s.q, s.dq, s.tau


class EstimateCollector:
    """Collects one topic of a joint-source type: the joint part into ``joints`` (a
    ``columns.JointCollector``, row by row with this collector) and the estimate here."""

    def __init__(self, topic: str, msgtype: str, joints: JointCollector, capacity: int = 0) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.source = JOINT_SOURCES[msgtype]
        self.joints = joints
        rows = max(capacity, 16)
        self.tau_ext = np.full((rows, 0), np.nan)  # as wide as the first message's joints
        self.wrench = np.full((rows, 6), np.nan)
        self.names: tuple[str, ...] | None = None
        self.names_from = "message"

    def _row(self, i: int) -> None:
        while i >= self.tau_ext.shape[0]:
            rows = 2 * self.tau_ext.shape[0]
            for name in ("tau_ext", "wrench"):
                old = getattr(self, name)
                grown = np.full((rows, old.shape[1]), np.nan)
                grown[: old.shape[0]] = old
                setattr(self, name, grown)

    def add(self, log_ns: int, msg: Any) -> None:
        """Add one decoded state message received at ``log_ns``."""
        s = self.source.extract(msg)
        names = tuple(s.names)
        named = len(names) == len(s.q) and all(names)
        if self.names is None:
            self.names, self.names_from = (
                (names, "message") if named else self.source.names(self.topic, s)
            )
            self.tau_ext = np.full((self.tau_ext.shape[0], len(self.names)), np.nan)
        if not named:
            names = self.names
        i = self.joints.n
        header = msg.header if hasattr(msg, "header") else _LogHeader(log_ns)
        self.joints.add(log_ns, _JointView(header, s, names))
        self._row(i)
        if len(s.tau_ext) == self.tau_ext.shape[1]:
            self.tau_ext[i] = s.tau_ext
        if len(s.wrench) == 6:
            self.wrench[i] = s.wrench

    def finish(self) -> ExternalEstimate:
        """The estimate, in the joint stream's (log-time) order."""
        n = self.joints.n
        order = self.joints.order()
        cols = [
            self.joints.log_ns[:n],
            self.joints.header_ns[:n],
            self.tau_ext[:n],
            self.wrench[:n],
        ]
        if order is not None:
            cols = [c[order] for c in cols]
        return ExternalEstimate(
            topic=self.topic,
            vendor=self.source.vendor,
            msgtype=self.msgtype,
            names=self.names or (),
            names_from=self.names_from,
            log_ns=cols[0].copy(),
            header_ns=cols[1].copy(),
            tau_ext=cols[2].copy(),
            wrench=cols[3].copy(),
        )
