"""Franka state logs written with the real writers: rosbags' rosbag1 and rosbag2 writers and
the mcap writer (``ftaudit.ingest.write.write_mcap``), from a joint stream and the estimate to
put in ``tau_ext_hat_filtered`` and ``O_F_ext_hat_K``."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from ftaudit import model
from ftaudit import simulate as sim
from ftaudit.ingest.franka_msgs import FRANKA_ROBOT_STATE, FRANKA_STATE
from ftaudit.ingest.typestores import ros1_store, ros2_store
from ftaudit.ingest.write import Encoded, split_stamps, write_mcap
from ftaudit.records import JointStream, LogFormat

TOPIC = "/franka_state_controller/franka_states"

_DTYPES = {"bool": np.bool_, "float32": np.float32, "float64": np.float64, "char": np.uint8}


@dataclass(frozen=True)
class FrankaLog:
    """What to write: the joint stream (q, dq, tau_J, stamps, log times) and the estimate,
    tau_ext (N, 7) N m and wrench (N, 6)."""

    joints: JointStream
    tau_ext: np.ndarray
    wrench: np.ndarray


def _value(store: Typestore, desc: tuple[Any, Any]) -> Any:
    kind, detail = desc
    if kind is Nodetype.NAME:
        return blank(store, detail)
    if kind is Nodetype.BASE:
        name = detail[0]
        return "" if name == "string" else (False if name == "bool" else 0)
    (sub_kind, sub), length = detail
    if kind is Nodetype.SEQUENCE:
        length = 0
    if sub_kind is Nodetype.BASE and sub[0] != "string":
        return np.zeros(length, dtype=_DTYPES.get(sub[0], np.int64 if "64" in sub[0] else np.int32))
    return [_value(store, (sub_kind, sub)) for _ in range(length)]


def blank(store: Typestore, msgtype: str, **values: Any) -> Any:
    """A message of ``msgtype`` with every field zero (empty), then ``values``."""
    fields = {name: _value(store, desc) for name, desc in store.fielddefs[msgtype][1]}
    fields.update(values)
    return store.types[msgtype](**fields)


def _stamp(store: Typestore, ros1: bool, sec: int, nsec: int, seq: int) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    extra = {"seq": seq} if ros1 else {}
    return blank(store, "std_msgs/msg/Header", stamp=t, **extra)


def _wrench_stamped(store: Typestore, header: Any, w: np.ndarray) -> Any:
    vec = store.types["geometry_msgs/msg/Vector3"]
    wrench = store.types["geometry_msgs/msg/Wrench"](force=vec(*w[:3]), torque=vec(*w[3:]))
    return blank(store, "geometry_msgs/msg/WrenchStamped", header=header, wrench=wrench)


def messages(store: Typestore, msgtype: str, ros1: bool, log: FrankaLog) -> Iterator[Any]:
    """The state messages of ``log`` in the form of ``msgtype`` (ROS 1 or ROS 2 FrankaState,
    ROS 2 FrankaRobotState with named joints)."""
    js = log.joints
    sec, nsec = (x.tolist() for x in split_stamps(js.header_ns))
    f64 = np.float64
    for i in range(len(js)):
        header = _stamp(store, ros1, sec[i], nsec[i], i)
        q, dq, tau = (np.asarray(a[i], dtype=f64) for a in (js.position, js.velocity, js.effort))
        ext, w = np.asarray(log.tau_ext[i], dtype=f64), np.asarray(log.wrench[i], dtype=f64)
        if ros1:
            yield blank(store, msgtype, header=header, q=q, dq=dq, tau_J=tau,
                        tau_ext_hat_filtered=ext, O_F_ext_hat_K=w)  # fmt: skip
        elif msgtype == FRANKA_STATE:
            yield blank(store, msgtype, header=header, q=q, dq=dq, tau_j=tau,
                        tau_ext_hat_filtered=ext,
                        o_f_ext_hat_k=_wrench_stamped(store, header, w))  # fmt: skip
        else:
            joint_state = store.types["sensor_msgs/msg/JointState"]
            empty = np.empty(0, dtype=f64)
            names = list(js.names)
            yield blank(
                store,
                msgtype,
                header=header,
                measured_joint_state=joint_state(header, names, q, dq, tau),
                tau_ext_hat_filtered=joint_state(header, names, empty, empty, ext),
                o_f_ext_hat_k=_wrench_stamped(store, header, w),
            )


JOINT_STATE = "sensor_msgs/msg/JointState"


def _joint_states(store: Typestore, js: JointStream) -> Iterator[Any]:
    sec, nsec = (x.tolist() for x in split_stamps(js.header_ns))
    for i in range(len(js)):
        header = _stamp(store, True, sec[i], nsec[i], i)
        yield store.types[JOINT_STATE](
            header, list(js.names), js.position[i], js.velocity[i], js.effort[i]
        )


def write_franka(
    path: Path,
    fmt: LogFormat,
    log: FrankaLog,
    *,
    msgtype: str = FRANKA_STATE,
    topic: str = TOPIC,
    definition: bool = True,
    joint_states: bool = False,
) -> Path:
    """Write ``log`` as Franka state messages on ``topic``; ``definition=False`` writes a
    rosbag2 bag whose storage holds no message definition (as rosbag2 before Iron did);
    ``joint_states`` (ROS 1 bags) also writes the joint stream as ``sensor_msgs/JointState`` on
    its own topic, as franka_ros publishes both."""
    ros1 = fmt in (LogFormat.ROS1_BAG, LogFormat.MCAP_ROS1)
    store = ros1_store() if ros1 else ros2_store()
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    log_ns = np.asarray(log.joints.log_ns, dtype=np.int64)
    payloads = (bytes(serialize(m, msgtype)) for m in messages(store, msgtype, ros1, log))
    if fmt is LogFormat.ROS1_BAG:
        with Writer1(path) as w1:
            conn = w1.add_connection(topic, msgtype, typestore=store)
            plain = None
            if joint_states:
                plain = w1.add_connection(log.joints.topic, JOINT_STATE, typestore=store)
            states = _joint_states(store, log.joints)
            for t, data in zip(log_ns.tolist(), payloads, strict=True):
                w1.write(conn, t, data)
                if plain is not None:
                    w1.write(plain, t, store.serialize_ros1(next(states), JOINT_STATE))
    elif fmt in (LogFormat.ROS2_SQLITE3, LogFormat.ROS2_MCAP) and not path.suffix:
        plugin = StoragePlugin.SQLITE3 if fmt is LogFormat.ROS2_SQLITE3 else StoragePlugin.MCAP
        with Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin) as w2:
            if definition:
                conn = w2.add_connection(topic, msgtype, typestore=store)
            else:
                conn = w2.add_connection(topic, msgtype, msgdef="", rihs01="RIHS01_" + "0" * 64)
            for t, data in zip(log_ns.tolist(), payloads, strict=True):
                w2.write(conn, t, data)
    else:
        write_mcap(path, [Encoded(topic, msgtype, log_ns, payloads)], store, ros1=ros1)
    return path


JOINT_NOISE = 0.05  # N m, white, on tau_J and on the written estimate


def simulated(
    robot: str = "panda",
    contacts: tuple[tuple[float, float, tuple[float, float, float]], ...] = (),
    duration_s: float = 8.0,
    seed: int = 5,
) -> tuple[sim.SimResult, FrankaLog]:
    """A simulated arm with joint torque sensors only (white noise JOINT_NOISE), at rest for
    the first second, with half-sine contacts (start s, duration s, force N in F_0) on the EE;
    the estimate written is the simulation's true external torque (tau_J minus the model's, as
    Franka defines it) plus its own white noise JOINT_NOISE, and a zero wrench."""
    arm = model.load_robot(model.RobotSpec(name=robot))
    cfg = sim.SimConfig(
        robot=robot,
        duration_s=duration_s,
        seed=seed,
        base_present=False,
        rest_s=1.0,
        joint_noise=sim.SensorNoise(white=JOINT_NOISE),
        contacts=tuple(sim.Contact(arm.ee_frame, t, d, f) for t, d, f in contacts),
    )
    result = sim.simulate(cfg)
    rng = np.random.default_rng([seed, 77])
    tau_ext = result.truth.tau_ext + rng.normal(0.0, JOINT_NOISE, result.truth.tau_ext.shape)
    joints = result.joints
    return result, FrankaLog(joints, tau_ext, np.zeros((len(joints), 6)))


__all__ = [
    "FRANKA_ROBOT_STATE",
    "FRANKA_STATE",
    "JOINT_NOISE",
    "TOPIC",
    "FrankaLog",
    "blank",
    "simulated",
    "write_franka",
]
