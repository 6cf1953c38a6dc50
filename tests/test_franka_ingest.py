"""Franka state messages as joint states: every published form, written with the real writers,
read back exactly, with the robot's own estimate beside the joint stream."""

from __future__ import annotations

import sqlite3
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ftaudit.ingest import inspect_log, load_log
from ftaudit.ingest.franka_msgs import definitions
from ftaudit.ingest.typestores import TypeResolver
from ftaudit.ingest.write import Encoded, split_stamps, write_mcap
from ftaudit.records import JointStream, LogFormat
from tests.franka_logs import (
    FRANKA_ROBOT_STATE,
    FRANKA_STATE,
    TOPIC,
    FrankaLog,
    blank,
    write_franka,
)
from tests.test_ingest import make_streams

CASES = [
    # (format, file name, message type, the log carries the definition, names the ingest picks)
    (LogFormat.ROS1_BAG, "state.bag", FRANKA_STATE, True, "panda"),
    (LogFormat.MCAP_ROS1, "state_ros1.mcap", FRANKA_STATE, True, "panda"),
    (LogFormat.ROS2_SQLITE3, "state_sqlite3", FRANKA_STATE, True, "fr3"),
    (LogFormat.ROS2_SQLITE3, "state_no_definition", FRANKA_STATE, False, "fr3"),
    (LogFormat.ROS2_MCAP, "state.mcap", FRANKA_STATE, True, "fr3"),
    (LogFormat.ROS2_MCAP, "robot_state_mcap", FRANKA_ROBOT_STATE, True, "message"),
    (LogFormat.ROS2_SQLITE3, "robot_state_no_definition", FRANKA_ROBOT_STATE, False, "message"),
]


def franka_log(seed: int = 0) -> FrankaLog:
    """make_streams' joint stream under Franka's names, and a seeded estimate."""
    js, _ = make_streams(seed)
    js = replace(js, topic=TOPIC, names=tuple(f"fr3_joint{i}" for i in range(1, 8)))
    rng = np.random.default_rng(seed + 1)
    return FrankaLog(js, rng.normal(0.0, 3.0, (len(js), 7)), rng.normal(0.0, 10.0, (len(js), 6)))


def assert_same_samples(got: JointStream, want: JointStream) -> None:
    for name in ("log_ns", "header_ns", "position", "velocity", "effort"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


@pytest.mark.parametrize(("fmt", "name", "msgtype", "definition", "arm"), CASES,
                         ids=[c[1] for c in CASES])  # fmt: skip
@pytest.mark.parametrize("fast", [True, False], ids=["fast", "reference"])
def test_franka_state_is_a_joint_stream(
    tmp_path: Path, fmt: LogFormat, name: str, msgtype: str, definition: bool, arm: str, fast: bool
) -> None:
    """q, dq, tau_J at header.stamp become the joint stream; tau_ext_hat_filtered and
    O_F_ext_hat_K the estimate, value for value; names by the message, else by generation."""
    want = franka_log()
    path = write_franka(tmp_path / name, fmt, want, msgtype=msgtype, definition=definition)
    info = inspect_log(path).topics[TOPIC]
    assert (info.type, info.count, info.decodable) == (msgtype, len(want.joints), True)
    log = load_log(path, fast=fast)
    assert log.findings == ()
    js, est = log.joints[TOPIC], log.estimates[TOPIC]
    assert_same_samples(js, want.joints)
    if arm == "message":
        assert (js.names, est.names_from) == (want.joints.names, "message")
    else:
        assert js.names == tuple(f"{arm}_joint{i}" for i in range(1, 8))
        assert est.names_from == "default"
    assert (est.vendor, est.msgtype, est.names) == ("franka", msgtype, js.names)
    np.testing.assert_array_equal(est.header_ns, want.joints.header_ns)
    np.testing.assert_array_equal(est.log_ns, want.joints.log_ns)
    np.testing.assert_array_equal(est.tau_ext, want.tau_ext)
    np.testing.assert_array_equal(est.wrench, want.wrench)


def test_a_sqlite_bag_without_definitions_decodes_through_ftaudits(tmp_path: Path) -> None:
    """The bag holds only the type name (an empty definition), and rosbags' own store has no
    franka_msgs: it is ftaudit's registered definition that decodes it."""
    path = write_franka(tmp_path / "bag", LogFormat.ROS2_SQLITE3, franka_log(), definition=False)
    (db,) = path.glob("*.db3")
    with sqlite3.connect(db) as con:
        rows = con.execute(
            "SELECT topic_type, length(encoded_message_definition) FROM message_definitions"
        ).fetchall()
    assert rows == [(FRANKA_STATE, 0)]
    assert FRANKA_STATE not in get_typestore(Stores.LATEST).types
    assert TypeResolver().decoder(FRANKA_STATE, "cdr").decodable


def test_names_by_topic(tmp_path: Path) -> None:
    """A topic that names the arm names the joints: panda in a franka_ros2 (ROS 2) log."""
    want = franka_log()
    path = write_franka(
        tmp_path / "bag", LogFormat.ROS2_SQLITE3, want, topic="/panda/franka_robot_state"
    )
    log = load_log(path)
    est = log.estimates["/panda/franka_robot_state"]
    assert est.names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert est.names_from == "topic"


def test_a_definition_without_the_estimate_is_not_decoded() -> None:
    """A log's own FrankaState definition that lacks tau_ext_hat_filtered says so."""
    text = "std_msgs/Header header\nfloat64[7] q\nfloat64[7] dq\nfloat64[7] tau_J\n"
    dec = TypeResolver().decoder(FRANKA_STATE, "ros1", "msg", text)
    assert not dec.decodable
    assert "tau_ext_hat_filtered" in dec.reason and "O_F_ext_hat_K or o_f_ext_hat_k" in dec.reason


def test_a_flat_robot_state_definition_in_the_log(tmp_path: Path) -> None:
    """A flat FrankaRobotState (``tau_j`` and ``o_f_ext_hat_k`` a 6-array, the form franka_ros2
    v0.1.0-v0.1.8 published) that an MCAP carries as its schema decodes through it."""
    flat = definitions(False)[FRANKA_STATE].replace(
        "geometry_msgs/WrenchStamped o_f_ext_hat_k", "float64[6] o_f_ext_hat_k"
    )
    store = get_typestore(Stores.LATEST)
    store.register(
        {
            **get_types_from_msg(flat, FRANKA_ROBOT_STATE),
            **get_types_from_msg(definitions(False)["franka_msgs/msg/Errors"],
                                 "franka_msgs/msg/Errors"),
        }
    )  # fmt: skip
    want = franka_log()
    js = want.joints
    sec, nsec = split_stamps(js.header_ns)
    time_t = store.types["builtin_interfaces/msg/Time"]
    header_t = store.types["std_msgs/msg/Header"]
    payloads = [
        bytes(
            store.serialize_cdr(
                blank(store, FRANKA_ROBOT_STATE,
                      header=header_t(time_t(int(sec[i]), int(nsec[i])), ""),
                      q=js.position[i], dq=js.velocity[i], tau_j=js.effort[i],
                      tau_ext_hat_filtered=want.tau_ext[i], o_f_ext_hat_k=want.wrench[i]),
                FRANKA_ROBOT_STATE,
            )
        )
        for i in range(len(js))
    ]  # fmt: skip
    path = tmp_path / "flat.mcap"
    write_mcap(path, [Encoded(TOPIC, FRANKA_ROBOT_STATE, js.log_ns, payloads)], store)
    log = load_log(path)
    assert_same_samples(log.joints[TOPIC], js)
    np.testing.assert_array_equal(log.estimates[TOPIC].tau_ext, want.tau_ext)
    np.testing.assert_array_equal(log.estimates[TOPIC].wrench, want.wrench)
