"""Kinova's and KUKA iiwa's state messages as joint states: written with the real writers as the
drivers fill them (ros_kortex's BaseCyclic_Feedback; iiwa_stack's topics of one cycle), read
back exactly, with the robot's own estimate beside the joint stream."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.ingest import inspect_log, load_log
from ftaudit.ingest.iiwa_msgs import JOINT_POSITION, JOINT_TORQUE, JOINT_VELOCITY
from ftaudit.ingest.kortex_msgs import BASE_CYCLIC_FEEDBACK
from ftaudit.ingest.typestores import TypeResolver
from ftaudit.records import JointStream, LogFormat, Severity
from tests.test_ingest import make_streams
from tests.vendor_logs import (
    IIWA_LOG_OFFSETS_NS,
    IIWA_STAMP_OFFSETS_NS,
    IIWA_STATE,
    KINOVA_TOPIC,
    KinovaLog,
    as_float32,
    iiwa_series,
    kinova_log,
    kinova_series,
    write_series,
)

FORMATS = [
    # a rosbag2 sqlite3 bag without definitions: a ROS 1 log converted (both drivers are ROS 1)
    (LogFormat.ROS1_BAG, "log.bag", True),
    (LogFormat.MCAP_ROS1, "log_ros1.mcap", True),
    (LogFormat.ROS2_SQLITE3, "converted", False),
]
IDS = [f[1] for f in FORMATS]
GEN3 = tuple(f"joint_{k}" for k in range(1, 8))
IIWA = tuple(f"iiwa_joint_{k}" for k in range(1, 8))


def streams(seed: int = 0) -> tuple[JointStream, np.ndarray]:
    """make_streams' joint stream (2000 samples at 1 kHz, jittered) and a seeded estimate."""
    js, _ = make_streams(seed)
    return js, np.random.default_rng(seed + 1).normal(0.0, 10.0, (len(js), 7))


def wrapped(x: np.ndarray) -> np.ndarray:
    """An angle (rad) on (-pi, pi], by the complex argument (not the reader's formula)."""
    return np.angle(np.exp(1j * x))


@pytest.mark.parametrize(("fmt", "name", "definition"), FORMATS, ids=IDS)
@pytest.mark.parametrize("fast", [True, False], ids=["fast", "reference"])
def test_kinova_feedback_is_a_joint_stream(
    tmp_path: Path, fmt: LogFormat, name: str, definition: bool, fast: bool
) -> None:
    """Each actuator's position (degrees, 0..360) and velocity (deg/s) come back in rad and
    rad/s, its torque as the effort, at the log time (no header); the tool wrench is the
    estimate, the joint-space estimate NaN."""
    js, w = streams()
    sent = kinova_log(js, w[:, :6])
    path = write_series(tmp_path / name, fmt, [kinova_series(sent)], definition=definition)
    info = inspect_log(path).topics[KINOVA_TOPIC]
    assert (info.type, info.count, info.decodable) == (BASE_CYCLIC_FEEDBACK, 2000, True)
    log = load_log(path, fast=fast)
    assert log.findings == ()
    got, est = log.joints[KINOVA_TOPIC], log.estimates[KINOVA_TOPIC]
    assert got.names == GEN3 == est.names
    np.testing.assert_array_equal(got.log_ns, js.log_ns)
    np.testing.assert_array_equal(got.header_ns, js.log_ns)  # no header: the log time
    deg = sent.position_deg.astype(np.float64)
    assert deg.min() >= 0.0 and deg.max() < 360.0 and (deg > 180.0).mean() > 0.4
    assert np.all(np.abs(got.position) <= np.pi)
    np.testing.assert_allclose(got.position, wrapped(np.deg2rad(deg)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(wrapped(got.position - js.position), 0.0, atol=5e-7)
    np.testing.assert_array_equal(got.velocity, np.deg2rad(sent.velocity_deg.astype(np.float64)))
    np.testing.assert_allclose(got.velocity, js.velocity, rtol=1e-6)
    np.testing.assert_array_equal(got.effort, as_float32(js.effort))
    assert (est.vendor, est.msgtype, est.names_from) == ("kinova", BASE_CYCLIC_FEEDBACK, "default")
    np.testing.assert_array_equal(est.header_ns, js.log_ns)
    assert est.tau_ext.shape == (2000, 7) and np.isnan(est.tau_ext).all()
    np.testing.assert_array_equal(est.wrench, as_float32(w[:, :6]))


def test_kinova_units_known_answers(tmp_path: Path) -> None:
    """Actuator readings to joint values: 90 deg -> pi/2, 180 -> pi (the driver wraps only
    past pi), 270 -> -pi/2, 359.5 -> -0.5 deg; 180 deg/s -> pi rad/s; 6 actuators, 6 joints."""
    t = np.array([1_000_000_000, 1_001_000_000], dtype=np.int64)
    pos = np.array([[0.0, 90.0, 180.0, 270.0, 359.5, 45.25]] * 2, dtype=np.float32)
    vel = np.array([[180.0, -90.0, 0.0, 1.0, 0.5, -360.0]] * 2, dtype=np.float32)
    tau = np.array([[1.5, -2.25, 0.0, 3.0, 0.125, -8.0]] * 2, dtype=np.float32)
    sent = KinovaLog(t, pos, vel, tau, np.zeros((2, 6), dtype=np.float32))
    log = load_log(write_series(tmp_path / "six.bag", LogFormat.ROS1_BAG, [kinova_series(sent)]))
    got = log.joints[KINOVA_TOPIC]
    assert got.names == GEN3[:6]
    q = [0.0, np.pi / 2, np.pi, -np.pi / 2, np.deg2rad(-0.5), np.deg2rad(45.25)]
    np.testing.assert_allclose(got.position[0], q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.velocity[1], [np.pi, -np.pi / 2, 0.0, np.pi / 180,
                                                 np.pi / 360, -2 * np.pi], rtol=1e-15)  # fmt: skip
    np.testing.assert_array_equal(got.effort[0], tau[0])
    assert log.estimates[KINOVA_TOPIC].tau_ext.shape == (2, 6)


@pytest.mark.parametrize(("fmt", "name", "definition"), FORMATS, ids=IDS)
@pytest.mark.parametrize("combined", [False, True], ids=["separate", "position_velocity"])
@pytest.mark.parametrize("fast", [True, False], ids=["fast", "reference"])
def test_iiwa_topics_are_one_joint_stream(
    tmp_path: Path, fmt: LogFormat, name: str, definition: bool, combined: bool, fast: bool
) -> None:
    """iiwa_stack's JointPosition (or JointPositionVelocity), JointVelocity (no stamp),
    JointTorque and ExternalJointTorque of each cycle become one joint stream on the position
    topic, at its stamps, values as float32 sent them; ExternalJointTorque is the estimate on
    its own samples."""
    js, ext = streams()
    series = iiwa_series(js, ext, combined=combined)
    path = write_series(tmp_path / name, fmt, series, definition=definition)
    topics = inspect_log(path).topics
    assert {s.topic: (topics[s.topic].type, topics[s.topic].count) for s in series} == {
        s.topic: (s.msgtype, 2000) for s in series
    }
    log = load_log(path, fast=fast)
    base = f"{IIWA_STATE}/JointPositionVelocity" if combined else f"{IIWA_STATE}/JointPosition"
    assert list(log.joints) == [base] and list(log.estimates) == [base]
    if combined:
        assert log.findings == ()
    else:
        (note,) = log.findings
        assert (note.id, note.severity) == ("ingest.part_on_log_time", Severity.INFO)
        assert (
            f"{IIWA_STATE}/JointVelocity" in note.message
            and "carry no header stamp" in note.message
        )
    got, est = log.joints[base], log.estimates[base]
    assert got.names == IIWA
    np.testing.assert_array_equal(got.log_ns, js.log_ns)
    np.testing.assert_array_equal(got.header_ns, js.header_ns)
    for field in ("position", "velocity", "effort"):
        np.testing.assert_array_equal(getattr(got, field), as_float32(getattr(js, field)), field)
    assert (est.topic, est.vendor, est.msgtype) == (
        f"{IIWA_STATE}/ExternalJointTorque",
        "kuka",
        JOINT_TORQUE,
    )
    assert (est.names, est.names_from) == (IIWA, "topic")
    np.testing.assert_array_equal(
        est.log_ns, js.log_ns + IIWA_LOG_OFFSETS_NS["ExternalJointTorque"]
    )
    np.testing.assert_array_equal(
        est.header_ns, js.header_ns + IIWA_STAMP_OFFSETS_NS["ExternalJointTorque"]
    )
    np.testing.assert_array_equal(est.tau_ext, as_float32(ext))
    assert est.wrench.shape == (2000, 6) and np.isnan(est.wrench).all()


def test_iiwa_samples_without_a_torque(tmp_path: Path) -> None:
    """50 JointTorque messages lost: those 50 of the 2000 samples have a NaN effort and the
    finding counts them; the others keep theirs. A namespace's name names the joints."""
    js, ext = streams(3)
    series = iiwa_series(js, ext, ns="/arm_left/state")
    torque = next(s for s in series if s.topic.endswith("/JointTorque"))
    keep = np.r_[0:100, 150:2000]
    kept = replace(js, header_ns=js.header_ns[keep], effort=js.effort[keep], log_ns=js.log_ns[keep])
    (lossy,) = [s for s in iiwa_series(kept, ext[keep], ns="/arm_left/state")
                if s.topic == torque.topic]  # fmt: skip
    series = [lossy if s.topic == torque.topic else s for s in series]
    log = load_log(write_series(tmp_path / "lossy.bag", LogFormat.ROS1_BAG, series))
    got = log.joints["/arm_left/state/JointPosition"]
    assert got.names == tuple(f"arm_left_joint_{k}" for k in range(1, 8))
    assert np.isnan(got.effort[100:150]).all()
    np.testing.assert_array_equal(got.effort[keep], as_float32(js.effort[keep]))
    (missed,) = [f for f in log.findings if f.id == "ingest.unmatched_part"]
    assert missed.severity is Severity.WARNING
    assert "50 of 2000 samples have no /arm_left/state/JointTorque sample" in missed.message


def test_iiwa_torques_without_positions(tmp_path: Path) -> None:
    """JointTorque topics alone are no joint stream, and a finding says why."""
    js, ext = streams()
    series = [s for s in iiwa_series(js, ext) if s.msgtype == JOINT_TORQUE]
    log = load_log(write_series(tmp_path / "torques.bag", LogFormat.ROS1_BAG, series))
    assert log.joints == {} and log.estimates == {}
    (f,) = log.findings
    assert f.id == "ingest.part_without_position" and "/iiwa/state" in f.message


def test_definitions_without_the_fields_read_are_not_decoded() -> None:
    """A log's own JointTorque without ``torque``, or BaseCyclic_Feedback without
    ``actuators``, says what it lacks."""
    resolver = TypeResolver()
    dec = resolver.decoder(JOINT_TORQUE, "ros1", "msg", "Header header\nfloat64[7] effort\n")
    assert not dec.decodable and dec.reason.endswith("lacks torque")
    text = "uint32 frame_id\n"
    dec = resolver.decoder(BASE_CYCLIC_FEEDBACK, "ros1", "msg", text)
    assert not dec.decodable and "base, actuators" in dec.reason
    assert resolver.decoder(JOINT_VELOCITY, "ros1").decodable
    assert resolver.decoder(JOINT_POSITION, "cdr").decodable


def test_inspect_shows_the_vendor_topics_as_joints(tmp_path: Path) -> None:
    """``inspect``: the Kinova feedback topic and iiwa_stack's position topic are joint topics
    with all three fields filled, analyze's joint topic, and name the built-ins that fit;
    ``init`` writes the Gen3 for the Kinova log, unasked."""
    js, ext = make_streams(0)[0], streams()[1]
    short = replace(js, log_ns=js.log_ns[:200], header_ns=js.header_ns[:200],
                    position=js.position[:200], velocity=js.velocity[:200],
                    effort=js.effort[:200])  # fmt: skip
    kinova = write_series(tmp_path / "gen3.bag", LogFormat.ROS1_BAG,
                          [kinova_series(kinova_log(short, ext[:200, :6]))])  # fmt: skip
    iiwa = write_series(tmp_path / "iiwa.mcap", LogFormat.MCAP_ROS1, iiwa_series(short, ext[:200]))
    runner = CliRunner()
    for path, topic, names, builtins in (
        (kinova, KINOVA_TOPIC, GEN3, ["gen3"]),
        (iiwa, f"{IIWA_STATE}/JointPosition", IIWA, ["iiwa14", "iiwa7"]),
    ):
        r = runner.invoke(app, ["inspect", str(path), "--json"])
        assert r.exit_code == 0, r.output
        out = json.loads(r.stdout)
        row = out["topics"][topic]
        assert row["joint_names"] == list(names)
        assert row["fields"] == {"position": True, "velocity": True, "effort": True}
        assert out["analyze"]["joint_topic"]["topic"] == topic
        assert out["analyze"]["robot"]["builtins_with_the_log_joints"] == builtins
        text = runner.invoke(app, ["inspect", str(path)]).stdout
        assert f"{topic}: 7 joints ({names[0]}, {names[1]} .. {names[-1]}); filled: " in text
    r = runner.invoke(app, ["init", str(kinova), "-o", str(tmp_path / "cell.toml"), "-q"])
    assert r.exit_code == 0, r.output
    assert 'name = "gen3"' in (tmp_path / "cell.toml").read_text()
