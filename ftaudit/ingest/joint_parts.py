"""Joint states published in parts, one topic per quantity (iiwa_stack's ``iiwa_msgs``), read as
one joint stream per namespace with the robot's external torque estimate beside it.

iiwa_stack publishes ``<robot>/state/JointPosition`` (q), ``JointPositionVelocity`` (q, dq),
``JointVelocity`` (dq), ``JointTorque`` (tau_J, measured) and ``ExternalJointTorque`` (a
``JointTorque``: the controller's external torque); definitions in ``ftaudit.ingest.iiwa_msgs``.
Each topic is collected on its own (:class:`PartCollector`: stamps and values), and
:func:`assemble` builds one JointStream per namespace (the topics' parent, ``<robot>/state``) on
its position topic (``JointPositionVelocity`` when the log has it, else ``JointPosition``): the
stream's samples and stamps are the position topic's, and each takes the velocity and the torque
of the sample of their topic nearest in header stamp, within half the position topic's median
period (NaN past it, and a finding). iiwa_stack reads the clock for each message of a cycle, so
a cycle's stamps differ by microseconds; its ``JointVelocity`` carries no stamp
(``MessageGenerator.getCurrentJointVelocity`` sets none), so a topic whose stamps are all zero
is matched on log time instead. The external torque keeps its own samples: an ExternalEstimate
(tau_ext; no wrench, NaN) under the stream's topic, its ``topic`` the ExternalJointTorque one.

This is the collectors' one extension for a joint state split over topics: each topic is
collected like any other, and the parts are combined once, when the collectors finish
(``columns.Collectors``); the readers and the bulk paths are unchanged.

Joints are named ``<robot>_joint_1..7``, iiwa_stack's own names (``MessageGenerator``: the robot
name and ``_joint_k``), from the namespace: ``/iiwa`` gives ``iiwa_joint_1..7``, the built-in
iiwa7's and iiwa14's (names_from "topic"; a topic without a namespace: the same, "default").
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ftaudit.ingest.iiwa_msgs import (
    AXES,
    JOINT_POSITION,
    JOINT_POSITION_VELOCITY,
    JOINT_TORQUE,
    JOINT_VELOCITY,
)
from ftaudit.records import ExternalEstimate, Finding, JointStream, Severity

VENDOR = "kuka"
# the JointQuantity fields of each type, in the order PartCollector stores them
PART_TYPES: dict[str, tuple[str, ...]] = {
    JOINT_POSITION: ("position",),
    JOINT_POSITION_VELOCITY: ("position", "velocity"),
    JOINT_VELOCITY: ("velocity",),
    JOINT_TORQUE: ("torque",),
}


Assembled = tuple[dict[str, JointStream], dict[str, ExternalEstimate], list[Finding]]


class Role(enum.Enum):
    """What one topic of a namespace contributes."""

    POSITION = "position"
    POSITION_VELOCITY = "position and velocity"
    VELOCITY = "velocity"
    TORQUE = "torque"
    EXTERNAL = "external torque"


def role(topic: str, msgtype: str) -> Role:
    """A part's role: by its type, and a ``JointTorque`` named ``*External*`` is the estimate."""
    if msgtype == JOINT_TORQUE:
        return Role.EXTERNAL if "external" in topic.rsplit("/", 1)[-1].lower() else Role.TORQUE
    return {
        JOINT_POSITION: Role.POSITION,
        JOINT_POSITION_VELOCITY: Role.POSITION_VELOCITY,
        JOINT_VELOCITY: Role.VELOCITY,
    }[msgtype]


def lacking(fields: Sequence[str], msgtype: str) -> list[str]:
    """The needed fields of a part type that a definition with ``fields`` lacks."""
    if msgtype not in PART_TYPES:
        return []
    return [f for f in ("header", *PART_TYPES[msgtype]) if f not in fields]


def iiwa_names(topic: str) -> tuple[tuple[str, ...], str]:
    """iiwa_stack's joint names for a ``<robot>/state/<type>`` topic, and where they came from."""
    parts = topic.strip("/").split("/")
    robot = parts[-3] if len(parts) >= 3 and parts[-2] == "state" else ""
    names = tuple(f"{robot or 'iiwa'}_joint_{k}" for k in range(1, len(AXES) + 1))
    return names, "topic" if robot else "default"


class PartCollector:
    """Collects one topic of an iiwa_msgs joint type: log and header times (N,) int64 and the
    values (N, fields, 7) of its JointQuantity fields (rad, rad/s or N m)."""

    def __init__(self, topic: str, msgtype: str, capacity: int = 0) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.fields = PART_TYPES[msgtype]
        rows = max(capacity, 16)
        self.n = 0
        self.log_ns = np.empty(rows, dtype=np.int64)
        self.header_ns = np.empty(rows, dtype=np.int64)
        self.values = np.full((rows, len(self.fields), len(AXES)), np.nan)

    def add(self, log_ns: int, msg: Any) -> None:
        """Add one decoded message received at ``log_ns``."""
        if self.n == self.log_ns.shape[0]:
            rows = 2 * self.n
            self.log_ns = np.resize(self.log_ns, rows)
            self.header_ns = np.resize(self.header_ns, rows)
            self.values = np.resize(self.values, (rows, *self.values.shape[1:]))
        i = self.n
        stamp = msg.header.stamp
        self.log_ns[i] = log_ns
        self.header_ns[i] = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.values[i] = [[getattr(getattr(msg, f), a) for a in AXES] for f in self.fields]
        self.n = i + 1

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """log_ns, header_ns and values of the collected messages, in log-time order."""
        order = np.argsort(self.log_ns[: self.n], kind="stable")
        return self.log_ns[order], self.header_ns[order], self.values[order]


def _nearest(t: np.ndarray, s: np.ndarray, tol: float) -> np.ndarray:
    """For each time of ``t``, the index into ``s`` of the nearest time within ``tol`` ns, or
    -1 (t, s int64 ns)."""
    if s.size == 0:
        return np.full(t.shape, -1)
    order = np.argsort(s, kind="stable")
    ss = s[order]
    hi = np.clip(np.searchsorted(ss, t), 0, ss.size - 1)
    lo = np.clip(hi - 1, 0, ss.size - 1)
    pick = np.where(np.abs(ss[hi] - t) < np.abs(t - ss[lo]), hi, lo)
    return np.where(np.abs(ss[pick] - t) <= tol, order[pick], -1)


def _half_period(t: np.ndarray) -> float:
    """Half the median positive difference of the times (ns); 0 with fewer than two."""
    d = np.diff(np.sort(t))
    d = d[d > 0]
    return 0.5 * float(np.median(d)) if d.size else 0.0


def _matched(
    base: tuple[np.ndarray, np.ndarray], part: PartCollector, what: str, notes: list[Finding]
) -> np.ndarray:
    """The part's first field at the base topic's samples (N, 7), NaN where none is near."""
    log_ns, header_ns = base
    p_log, p_header, values = part.rows()
    if p_log.size == 0:
        return np.full((log_ns.size, len(AXES)), np.nan)
    stamped = bool(header_ns.any()) and bool(p_header.any())
    t, s = (header_ns, p_header) if stamped else (log_ns, p_log)
    tol = _half_period(t)
    idx = _nearest(t, s, tol)
    out = np.where((idx >= 0)[:, None], values[np.maximum(idx, 0), 0], np.nan)
    clock = "header stamp" if stamped else "log time"
    missed = int((idx < 0).sum())
    if missed:
        notes.append(Finding(
            "ingest.unmatched_part", Severity.WARNING,
            f"{missed} of {idx.size} samples have no {part.topic} sample within "
            f"{tol * 1e-6:.3g} ms ({clock}); their {what} is NaN",
        ))  # fmt: skip
    elif not stamped:
        notes.append(Finding(
            "ingest.part_on_log_time", Severity.INFO,
            f"{part.topic} is matched to the joint positions on log time (within "
            f"{tol * 1e-6:.3g} ms): its messages carry no header stamp",
        ))  # fmt: skip
    return out


def _estimate(part: PartCollector, names: tuple[str, ...], names_from: str) -> ExternalEstimate:
    """The external torque topic as the robot's estimate, on its own samples."""
    log_ns, header_ns, values = part.rows()
    return ExternalEstimate(
        topic=part.topic, vendor=VENDOR, msgtype=part.msgtype, names=names,
        names_from=names_from, log_ns=log_ns, header_ns=header_ns, tau_ext=values[:, 0],
        wrench=np.full((log_ns.size, 6), np.nan),
    )  # fmt: skip


def assemble(parts: Mapping[str, PartCollector]) -> Assembled:
    """One joint stream (and estimate) per namespace of the part topics, by the position
    topic's name; findings for unmatched samples and for parts without positions."""
    groups: dict[str, dict[Role, PartCollector]] = {}
    for topic, pc in sorted(parts.items()):
        groups.setdefault(topic.rsplit("/", 1)[0], {}).setdefault(role(topic, pc.msgtype), pc)
    joints: dict[str, JointStream] = {}
    estimates: dict[str, ExternalEstimate] = {}
    findings: list[Finding] = []
    for ns, by_role in groups.items():
        base = by_role.get(Role.POSITION_VELOCITY) or by_role.get(Role.POSITION)
        if base is None:
            topics = sorted(pc.topic for pc in by_role.values())
            findings.append(Finding(
                "ingest.part_without_position", Severity.WARNING,
                f"{topics} have no JointPosition or JointPositionVelocity topic beside them in "
                f"{ns or '/'}: not read as joint states",
            ))  # fmt: skip
            continue
        log_ns, header_ns, values = base.rows()
        notes: list[Finding] = []
        nan = np.full((log_ns.size, len(AXES)), np.nan)
        if base.msgtype == JOINT_POSITION_VELOCITY:
            dq = values[:, 1]
        elif Role.VELOCITY in by_role:
            dq = _matched((log_ns, header_ns), by_role[Role.VELOCITY], "velocity", notes)
        else:
            dq = nan
        tau = nan
        if Role.TORQUE in by_role:
            tau = _matched((log_ns, header_ns), by_role[Role.TORQUE], "effort", notes)
        names, names_from = iiwa_names(base.topic)
        joints[base.topic] = JointStream(base.topic, names, log_ns, header_ns, values[:, 0],
                                         dq, tau)  # fmt: skip
        if Role.EXTERNAL in by_role:
            estimates[base.topic] = _estimate(by_role[Role.EXTERNAL], names, names_from)
        findings += [Finding(f.id, f.severity, f"{base.topic}: {f.message}") for f in notes]
    return joints, estimates, findings
