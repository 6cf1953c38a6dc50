"""ftaudit's external torque estimate against Franka's own, on simulated Franka state logs
written with the real writers and analysed with the command line, no cell file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import dynamics, model
from ftaudit.cli import app
from ftaudit.records import LogFormat
from ftaudit.vendor_events import FRANKA_LOWER_TORQUE_THRESHOLDS_NM, match_events, robot_events
from tests.franka_logs import (
    FRANKA_ROBOT_STATE,
    FRANKA_STATE,
    JOINT_NOISE,
    simulated,
    write_franka,
)

BIG = (2.5, 0.6, (0.0, 60.0, -80.0))  # N: above Franka's thresholds on some joint
SMALL = (5.0, 0.6, (0.0, 6.0, -8.0))  # N: below them (a few N m), far above ftaudit's noise
BUMP_AT_S, BUMP_S, BUMP_NM = 6.5, 0.3, 25.0  # written into tau_ext_hat of joint 1 only
# ftaudit's e follows a 0.6 s half-sine a few ms late: a few per cent of the contact's torque
TRACKING = 0.1


def agreement_bound(tau_ext: np.ndarray) -> np.ndarray:
    """Largest RMS difference per joint (N m) when both estimates see the true external
    torque ``tau_ext`` (N, 7): TRACKING of its RMS, plus the written estimate's own noise
    (ftaudit's e is 0 outside events, so there the difference is that noise) with a margin."""
    return TRACKING * np.sqrt(np.mean(tau_ext**2, axis=0)) + 1.3 * JOINT_NOISE


def analyze(path: Path, out: Path, *extra: str) -> dict[str, Any]:
    r = CliRunner().invoke(app, ["analyze", str(path), "-o", str(out), "-q", *extra])
    assert r.exit_code == 0, r.output
    assert "estimate is itself model-based" in (out / "report.html").read_text()
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return summary


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """One simulated panda log, written three times: the robot's estimate agreeing with the
    truth, the same with a bump only the robot sees, and with the estimate's sign flipped."""
    d = tmp_path_factory.mktemp("vendor")
    result, agree = simulated(contacts=(BIG, SMALL), duration_s=8.0)
    t = (agree.joints.header_ns - agree.joints.header_ns[0]) * 1e-9
    bump = agree.tau_ext.copy()
    inside = (t >= BUMP_AT_S) & (t < BUMP_AT_S + BUMP_S)
    bump[inside, 0] += BUMP_NM * np.sin(np.pi * (t[inside] - BUMP_AT_S) / BUMP_S)
    logs = {
        "agree": agree,
        "bump": replace(agree, tau_ext=bump),
        "flipped": replace(agree, tau_ext=-agree.tau_ext),
    }
    out = {}
    for name, log in logs.items():
        path = write_franka(d / f"{name}.bag", LogFormat.ROS1_BAG, log)
        out[name] = analyze(path, d / name, "--robot", "panda")
    out["truth"] = {"tau_ext": result.truth.tau_ext}
    return out


def test_sign_of_frankas_estimate_is_ftauditss_residual() -> None:
    """Franka's tau_ext_hat is tau_J minus the model's torque (libfranka robot_state.h); for a
    wrench F by the environment on the EE that is -J^T F, the sign of ftaudit's joint residual
    residual (docs/method.md): checked on a noise-free simulated contact."""
    result, _ = simulated(contacts=(BIG,))
    truth = result.truth
    robot = model.load_robot(model.RobotSpec(name="panda"))
    expected = dynamics.expected_wrenches(robot, truth.q, truth.v, truth.a).tau
    franka = truth.tau_clean - expected  # what Franka calls tau_ext (before its filter)
    J, _ = dynamics.point_jacobians(robot, truth.q, robot.ee_frame, np.zeros(3))
    F = truth.load_F[0]
    np.testing.assert_allclose(franka, -np.einsum("nij,ni->nj", J, F), atol=1e-8)
    assert np.abs(franka).max() > 20.0  # the contact is there


def test_agreeing_estimates(runs: dict[str, dict[str, Any]]) -> None:
    """Written estimate = truth + its own noise: the RMS difference is at the noise level, both
    find the big contact, only ftaudit the small one."""
    v = runs["agree"]["vendor_estimate"]
    assert (v["vendor"], v["msgtype"], v["joint_names_from"]) == ("franka", FRANKA_STATE, "default")
    assert v["channels"] == [f"panda_joint{i}" for i in range(1, 8)]
    assert v["samples"] > 7000
    rms = np.array(v["rms_difference_Nm"])
    assert np.all(rms >= 0.8 * JOINT_NOISE), rms
    assert np.all(rms <= agreement_bound(runs["truth"]["tau_ext"])), rms
    quiet = np.array(v["robot_rms_outside_events_Nm"])
    np.testing.assert_allclose(quiet, JOINT_NOISE, rtol=0.15)
    events = runs["agree"]["events"]
    assert len(events) == 2
    assert len(v["robot_events"]) == 1
    assert v["matched"] == [[0, 0]] and v["only_ftaudit"] == [1] and v["only_robot"] == []
    assert v["robot_thresholds_Nm"] == list(FRANKA_LOWER_TORQUE_THRESHOLDS_NM)
    mdt = np.array(v["ftaudit_min_detectable_torque_Nm"])
    assert np.all((mdt > 0) & (mdt < np.array(FRANKA_LOWER_TORQUE_THRESHOLDS_NM)))


def test_an_event_only_the_robot_found(runs: dict[str, dict[str, Any]]) -> None:
    """A bump written into tau_ext_hat of joint 1 alone is an event of the robot's only, at its
    time, on that joint; the difference on joint 1 grows, the others keep the noise level."""
    v = runs["bump"]["vendor_estimate"]
    assert len(v["robot_events"]) == 2
    (j,) = v["only_robot"]
    e = v["robot_events"][j]
    assert e["joints"] == ["panda_joint1"]
    assert BUMP_AT_S < e["t_start_s"] < e["t_end_s"] < BUMP_AT_S + BUMP_S
    assert e["peak_ratio"] == pytest.approx(BUMP_NM / 20.0, rel=0.05)
    assert v["only_ftaudit"] == [1] and len(v["matched"]) == 1
    (warning,) = [f for f in runs["bump"]["findings"] if f["id"] == "vendor_estimate.only_robot"]
    assert warning["severity"] == "warning" and "(panda_joint1)" in warning["message"]
    assert not [f for f in runs["agree"]["findings"] if f["id"] == "vendor_estimate.only_robot"]
    rms = np.array(v["rms_difference_Nm"])
    assert v["largest_difference_joint"] == "panda_joint1"
    assert rms[0] > 10 * JOINT_NOISE
    np.testing.assert_allclose(rms[1:], runs["agree"]["vendor_estimate"]["rms_difference_Nm"][1:])


def test_a_flipped_sign_shows(runs: dict[str, dict[str, Any]]) -> None:
    """The robot's estimate with the opposite sign: the RMS difference is about twice the
    contact's torque (``e + tau_ext``) on every joint the contact loads, past the agreement
    bound."""
    true_rms = np.sqrt(np.mean(runs["truth"]["tau_ext"] ** 2, axis=0))
    flipped = np.array(runs["flipped"]["vendor_estimate"]["rms_difference_Nm"])
    loaded = true_rms > 10 * JOINT_NOISE
    assert loaded.sum() >= 3
    assert np.all(flipped[loaded] > 1.8 * true_rms[loaded]), (flipped, true_rms)
    assert np.all(flipped[loaded] > agreement_bound(runs["truth"]["tau_ext"])[loaded])


@pytest.mark.parametrize(
    ("fmt", "name", "msgtype", "robot", "names_from"),
    [
        (LogFormat.ROS2_SQLITE3, "no_definition", FRANKA_STATE, "fr3", "default"),
        (LogFormat.ROS2_MCAP, "robot_state", FRANKA_ROBOT_STATE, "fr3", "message"),
        (LogFormat.ROS1_BAG, "panda_names.bag", FRANKA_STATE, "fr3", "model"),
    ],
)
def test_formats_and_models(
    tmp_path: Path, fmt: LogFormat, name: str, msgtype: str, robot: str, names_from: str
) -> None:
    """A ROS 2 sqlite3 bag without definitions and an FR3 model; franka_ros2's named
    FrankaRobotState; a ROS 1 log (panda_joint* by default) analysed on the FR3: the model
    names the joints."""
    result, log = simulated("fr3", contacts=(BIG,), duration_s=5.0, seed=2)
    log = replace(log, joints=replace(log.joints, names=tuple(f"fr3_joint{i}" for i in
                                                               range(1, 8))))  # fmt: skip
    path = write_franka(tmp_path / name, fmt, log, msgtype=msgtype, definition=False)
    s = analyze(path, tmp_path / "out", "--robot", robot)
    v = s["vendor_estimate"]
    assert (v["msgtype"], v["joint_names_from"]) == (msgtype, names_from)
    assert v["channels"] == [f"fr3_joint{i}" for i in range(1, 8)]
    assert np.all(np.array(v["rms_difference_Nm"]) <= agreement_bound(result.truth.tau_ext))
    assert v["matched"] == [[0, 0]]


def test_robot_events_and_matching() -> None:
    """Runs over the thresholds merge when closer than MERGE_GAP_S; events match when they
    overlap within MATCH_TOLERANCE_S."""
    t = np.arange(0, 2, 0.01)
    x = np.zeros((t.size, 2))
    x[10:20, 0] = 30.0  # 0.10-0.19 s
    x[25:30, 0] = -30.0  # 0.05 s later: the same event
    x[100:110, 1] = 21.0  # 1.00-1.09 s
    ev = robot_events(t, x, np.array([20.0, 20.0]), ("a", "b"))
    assert [(e.t_start_s, e.t_end_s, e.joints) for e in ev] == [
        (pytest.approx(0.10), pytest.approx(0.29), ("a",)),
        (pytest.approx(1.00), pytest.approx(1.09), ("b",)),
    ]
    assert ev[0].peak_ratio == pytest.approx(1.5)
    pairs, ours, theirs = match_events([(0.35, 0.5), (3.0, 3.1)], [(e.t_start_s, e.t_end_s)
                                                                   for e in ev])  # fmt: skip
    assert (pairs, ours, theirs) == (((0, 0),), (1,), (1,))


def test_joint_states_beside_the_state_messages(tmp_path: Path) -> None:
    """franka_ros publishes /joint_states beside franka_states: the JointState topic is the
    joint stream (no --joint-topic needed), and the state messages' estimate is compared;
    --joint-topic picks the state topic instead."""
    result, log = simulated(contacts=(BIG,), duration_s=5.0, seed=3)
    log = replace(log, joints=replace(log.joints, topic="/joint_states"))
    path = write_franka(tmp_path / "both.bag", LogFormat.ROS1_BAG, log, joint_states=True)
    s = analyze(path, tmp_path / "out", "--robot", "panda")
    assert s["sensors"]["joints"]["topic"] == "/joint_states"
    v = s["vendor_estimate"]
    assert v["topic"] == "/franka_state_controller/franka_states"
    assert np.all(np.array(v["rms_difference_Nm"]) <= agreement_bound(result.truth.tau_ext))
    assert v["matched"] == [[0, 0]]
    franka = "/franka_state_controller/franka_states"
    s = analyze(path, tmp_path / "out2", "--robot", "panda", "--joint-topic", franka)
    assert s["sensors"]["joints"]["topic"] == franka == s["vendor_estimate"]["topic"]
