"""Kinova (ros_kortex) and KUKA iiwa (iiwa_stack) state logs written with the real writers:
rosbags' rosbag1 and rosbag2 writers and the mcap writer (``ftaudit.ingest.write.write_mcap``),
the messages as the drivers fill them, from a joint stream in rad and the estimate."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys.store import Typestore

from ftaudit.ingest.iiwa_msgs import (
    AXES,
    JOINT_POSITION,
    JOINT_POSITION_VELOCITY,
    JOINT_TORQUE,
    JOINT_VELOCITY,
)
from ftaudit.ingest.kortex_msgs import BASE_CYCLIC_FEEDBACK
from ftaudit.ingest.typestores import ros1_store, ros2_store
from ftaudit.ingest.write import Encoded, split_stamps, write_mcap
from ftaudit.records import JointStream, LogFormat
from tests.franka_logs import blank

KINOVA_TOPIC = "/my_gen3/base_feedback"
IIWA_STATE = "/iiwa/state"
# iiwa_stack reads the clock for each message of a cycle: stamps (and receipt) of one cycle's
# JointPosition, JointVelocity, JointTorque, ExternalJointTorque differ by microseconds
IIWA_STAMP_OFFSETS_NS = {"JointTorque": 30_000, "ExternalJointTorque": 45_000}
IIWA_LOG_OFFSETS_NS = {
    "JointVelocity": 20_000,
    "JointTorque": 40_000,
    "ExternalJointTorque": 60_000,
}


@dataclass(frozen=True)
class Series:
    """One topic to write: its type, log times (N,) int64 and its messages, built for a store
    of one ROS generation (``messages(store, ros1)``)."""

    topic: str
    msgtype: str
    log_ns: np.ndarray
    messages: Callable[[Typestore, bool], Iterator[Any]]


def write_series(path: Path, fmt: LogFormat, series: Sequence[Series], *,
                 definition: bool = True) -> Path:  # fmt: skip
    """Write the topics with the writer of ``fmt`` (a rosbag2 folder when ``path`` has no
    suffix); ``definition=False`` writes a rosbag2 bag whose storage holds no definitions."""
    ros1 = fmt in (LogFormat.ROS1_BAG, LogFormat.MCAP_ROS1)
    store = ros1_store() if ros1 else ros2_store()
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    payloads = [[bytes(serialize(m, s.msgtype)) for m in s.messages(store, ros1)] for s in series]
    order = sorted((int(t), k, i) for k, s in enumerate(series) for i, t in enumerate(s.log_ns))
    if fmt is LogFormat.ROS1_BAG:
        with Writer1(path) as w1:
            conns = [w1.add_connection(s.topic, s.msgtype, typestore=store) for s in series]
            for t, k, i in order:
                w1.write(conns[k], t, payloads[k][i])
    elif fmt in (LogFormat.ROS2_SQLITE3, LogFormat.ROS2_MCAP) and not path.suffix:
        plugin = StoragePlugin.SQLITE3 if fmt is LogFormat.ROS2_SQLITE3 else StoragePlugin.MCAP
        with Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin) as w2:
            conns = [
                w2.add_connection(s.topic, s.msgtype, typestore=store)
                if definition
                else w2.add_connection(s.topic, s.msgtype, msgdef="", rihs01="RIHS01_" + "0" * 64)
                for s in series
            ]
            for t, k, i in order:
                w2.write(conns[k], t, payloads[k][i])
    else:
        encoded = [Encoded(s.topic, s.msgtype, s.log_ns, p)
                   for s, p in zip(series, payloads, strict=True)]  # fmt: skip
        write_mcap(path, encoded, store, ros1=ros1)
    return path


def _header(store: Typestore, ros1: bool, t_ns: int, seq: int) -> Any:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    return blank(store, "std_msgs/msg/Header", stamp=stamp, **({"seq": seq} if ros1 else {}))


@dataclass(frozen=True)
class KinovaLog:
    """What ros_kortex's BaseCyclic_Feedback carries, as the actuators send it: log times
    (N,) int64, position (N, n) degrees in [0, 360), velocity deg/s, torque N m, all float32,
    and the tool's external wrench (N, 6) ``[f; mu]`` float32."""

    log_ns: np.ndarray
    position_deg: np.ndarray
    velocity_deg: np.ndarray
    torque: np.ndarray
    wrench: np.ndarray


def kinova_log(js: JointStream, wrench: np.ndarray) -> KinovaLog:
    """A joint stream (rad, rad/s, N m) as the Gen3's actuators report it."""
    f32 = np.float32
    deg = np.mod(np.rad2deg(js.position), 360.0)
    return KinovaLog(js.log_ns, deg.astype(f32), np.rad2deg(js.velocity).astype(f32),
                     js.effort.astype(f32), np.asarray(wrench).astype(f32))  # fmt: skip


def kinova_series(log: KinovaLog, topic: str = KINOVA_TOPIC) -> Series:
    """The log as ``kortex_driver/BaseCyclic_Feedback`` messages (no header; ``frame_id`` the
    driver's counter)."""
    axes = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")

    def messages(store: Typestore, ros1: bool) -> Iterator[Any]:
        pos, vel, tau = (x.tolist() for x in (log.position_deg, log.velocity_deg, log.torque))
        w = log.wrench.tolist()
        for i in range(log.log_ns.size):
            base = blank(
                store,
                "kortex_driver/msg/BaseFeedback",
                **{f"tool_external_wrench_{a}": w[i][k] for k, a in enumerate(axes)},
            )
            actuators = [
                blank(store, "kortex_driver/msg/ActuatorFeedback", position=p, velocity=v, torque=t)
                for p, v, t in zip(pos[i], vel[i], tau[i], strict=True)
            ]
            yield blank(store, BASE_CYCLIC_FEEDBACK, frame_id=i, base=base, actuators=actuators)

    return Series(topic, BASE_CYCLIC_FEEDBACK, log.log_ns, messages)


def _quantity(store: Typestore, values: Sequence[float]) -> Any:
    return store.types["iiwa_msgs/msg/JointQuantity"](*values)


def _iiwa(msgtype: str, stamps: np.ndarray | None, fields: dict[str, np.ndarray]) -> Callable[
        [Typestore, bool], Iterator[Any]]:  # fmt: skip
    """Messages of one iiwa_msgs type; ``stamps`` None: header stamp 0 (iiwa_stack's
    JointVelocity)."""

    def messages(store: Typestore, ros1: bool) -> Iterator[Any]:
        rows = {k: v.tolist() for k, v in fields.items()}
        n = len(next(iter(rows.values())))
        for i in range(n):
            header = _header(store, ros1, 0 if stamps is None else int(stamps[i]), i)
            yield store.types[msgtype](header, *(_quantity(store, rows[k][i]) for k in rows))

    return messages


def iiwa_series(
    js: JointStream, tau_ext: np.ndarray, *, combined: bool = False, ns: str = IIWA_STATE
) -> list[Series]:
    """The joint stream (q, dq, tau_J at its stamps) and the external torque (N, 7) as
    iiwa_stack's topics of one cycle: JointPosition and JointVelocity (its stamp 0), or
    JointPositionVelocity (``combined``), JointTorque and ExternalJointTorque, each a few
    microseconds after the position (IIWA_STAMP_OFFSETS_NS, IIWA_LOG_OFFSETS_NS)."""
    h = js.header_ns
    parts: list[tuple[str, str, np.ndarray | None, dict[str, np.ndarray]]] = [
        ("JointPositionVelocity", JOINT_POSITION_VELOCITY, h,
         {"position": js.position, "velocity": js.velocity}),
    ] if combined else [
        ("JointPosition", JOINT_POSITION, h, {"position": js.position}),
        ("JointVelocity", JOINT_VELOCITY, None, {"velocity": js.velocity}),
    ]  # fmt: skip
    parts += [
        (name, JOINT_TORQUE, h + IIWA_STAMP_OFFSETS_NS[name], {"torque": values})
        for name, values in (("JointTorque", js.effort), ("ExternalJointTorque", tau_ext))
    ]
    return [
        Series(f"{ns}/{name}", msgtype, js.log_ns + IIWA_LOG_OFFSETS_NS.get(name, 0),
               _iiwa(msgtype, stamps, fields))
        for name, msgtype, stamps, fields in parts
    ]  # fmt: skip


def as_float32(x: np.ndarray) -> np.ndarray:
    """What a float32 field gives back: x rounded to float32, as float64."""
    return np.asarray(x).astype(np.float32).astype(np.float64)


__all__ = [
    "AXES",
    "IIWA_LOG_OFFSETS_NS",
    "IIWA_STAMP_OFFSETS_NS",
    "IIWA_STATE",
    "KINOVA_TOPIC",
    "KinovaLog",
    "Series",
    "as_float32",
    "iiwa_series",
    "kinova_log",
    "kinova_series",
    "split_stamps",
    "write_series",
]
