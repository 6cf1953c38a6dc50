"""``ftaudit analyze`` of simulated arms logged in their vendors' messages, with the matching
built-in robot and no cell file: a KUKA iiwa in iiwa_stack's topics (its external torque against
ftaudit's), a Kinova Gen3 in ros_kortex's feedback (degrees, no header; its wrench is not
compared). The simulator's log is re-encoded by the real writers (tests/vendor_logs.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.outputs import summary_schema
from ftaudit.records import LogFormat
from tests.franka_logs import JOINT_NOISE, simulated
from tests.vendor_logs import (
    IIWA_STATE,
    KINOVA_TOPIC,
    iiwa_series,
    kinova_log,
    kinova_series,
    write_series,
)

CONTACT = (2.0, 0.6, (0.0, 40.0, -50.0))  # start s, duration s, force N in F_0: a half sine
PEAK_N = float(np.linalg.norm(CONTACT[2]))  # 64.0 N
TRACKING = 0.1  # ftaudit's e follows a 0.6 s half-sine a few ms late (tests/test_vendor_estimate)


def agreement_bound(tau_ext: np.ndarray) -> np.ndarray:
    """Largest RMS difference per joint (N m) when both estimates see the true external torque
    ``tau_ext`` (N, 7): TRACKING of its RMS plus the written estimate's own noise, with a
    margin (as tests/test_vendor_estimate.py bounds Franka's)."""
    return TRACKING * np.sqrt(np.mean(tau_ext**2, axis=0)) + 1.3 * JOINT_NOISE


def analyze(path: Path, out: Path, robot: str) -> dict[str, Any]:
    """summary.json of ``analyze --robot``, valid and without errors; its report's text under
    ``"report"``."""
    r = CliRunner().invoke(app, ["analyze", str(path), "-o", str(out), "-q", "--robot", robot])
    assert r.exit_code == 0, r.output
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    jsonschema.validate(summary, summary_schema())
    assert not [f for f in summary["findings"] if f["severity"] == "error"], summary["findings"]
    return {**summary, "report": (out / "report.html").read_text()}


def one_contact(s: dict[str, Any]) -> None:
    """ftaudit finds the one contact, at its time, with about its peak force."""
    (event,) = s["events"]
    assert CONTACT[0] - 0.05 < event["t_start_s"] < CONTACT[0] + 0.1
    assert event["t_end_s"] < CONTACT[0] + CONTACT[1] + 0.1
    assert event["peak_force_N"] == pytest.approx(PEAK_N, rel=0.1)


@pytest.fixture(scope="module")
def kuka(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """An iiwa7 log in iiwa_stack's separate topics (ROS 1 bag), the same with the robot's
    estimate's sign flipped, and an iiwa14 log with JointPositionVelocity (MCAP, ROS 1)."""
    d = tmp_path_factory.mktemp("kuka")
    out: dict[str, Any] = {}
    result, log = simulated("iiwa7", contacts=(CONTACT,), duration_s=4.0, seed=2)
    for name, ext in (("agree", log.tau_ext), ("flipped", -log.tau_ext)):
        path = write_series(d / f"{name}.bag", LogFormat.ROS1_BAG, iiwa_series(log.joints, ext))
        out[name] = analyze(path, d / name, "iiwa7")
    out["truth7"] = result.truth.tau_ext
    result, log = simulated("iiwa14", contacts=(CONTACT,), duration_s=4.0, seed=3)
    series = iiwa_series(log.joints, log.tau_ext, combined=True)
    out["iiwa14"] = analyze(write_series(d / "iiwa14.mcap", LogFormat.MCAP_ROS1, series),
                            d / "iiwa14", "iiwa14")  # fmt: skip
    out["truth14"] = result.truth.tau_ext
    return out


RUNS = [("agree", "truth7", "JointPosition"), ("iiwa14", "truth14", "JointPositionVelocity")]


@pytest.mark.parametrize(("run", "truth", "position"), RUNS, ids=[r[0] for r in RUNS])
def test_kukas_estimate_beside_ftaudits(
    kuka: dict[str, Any], run: str, truth: str, position: str
) -> None:
    """The written external torque is the truth plus its own noise: the RMS difference is at
    that noise level (and under the agreement bound), the robot's RMS outside ftaudit's events
    is its noise; no thresholds, so no robot events; ftaudit finds the contact."""
    s = kuka[run]
    assert s["sensors"]["joints"]["topic"] == f"{IIWA_STATE}/{position}"
    v = s["vendor_estimate"]
    assert (v["vendor"], v["topic"], v["estimate_field"]) == (
        "kuka", f"{IIWA_STATE}/ExternalJointTorque", "ExternalJointTorque")  # fmt: skip
    assert (v["msgtype"], v["joint_names_from"]) == ("iiwa_msgs/msg/JointTorque", "topic")
    assert v["channels"] == [f"iiwa_joint_{k}" for k in range(1, 8)]
    assert v["samples"] > 3800  # of the 4 s at 1 kHz, less the grid's edges
    rms = np.array(v["rms_difference_Nm"])
    assert np.all(rms >= 0.8 * JOINT_NOISE), rms
    assert np.all(rms <= agreement_bound(kuka[truth])), rms
    np.testing.assert_allclose(v["robot_rms_outside_events_Nm"], JOINT_NOISE, rtol=0.15)
    assert v["robot_thresholds_Nm"] == [None] * 7 and "no default collision" in (
        v["robot_thresholds_source"])  # fmt: skip
    assert (v["robot_events"], v["matched"], v["only_ftaudit"], v["only_robot"]) == ([], [], [], [])
    assert not [f for f in s["findings"] if f["id"].startswith("vendor_estimate.")]
    assert "<code>ExternalJointTorque</code>, kuka, of" in s["report"]
    assert "estimate is itself model-based (the controller&#39;s model" in s["report"]
    assert "KUKA publishes no default collision thresholds" in s["report"]
    assert "found by the robot only" not in s["report"]
    one_contact(s)


def test_a_flipped_kuka_estimate_shows(kuka: dict[str, Any]) -> None:
    """The robot's estimate with the opposite sign: the RMS difference is about twice the
    contact's torque on every joint it loads, past the agreement bound."""
    true_rms = np.sqrt(np.mean(kuka["truth7"] ** 2, axis=0))
    flipped = np.array(kuka["flipped"]["vendor_estimate"]["rms_difference_Nm"])
    loaded = true_rms > 10 * JOINT_NOISE
    assert loaded.sum() >= 3
    assert np.all(flipped[loaded] > 1.8 * true_rms[loaded]), (flipped, true_rms)
    assert np.all(flipped[loaded] > agreement_bound(kuka["truth7"])[loaded])


@pytest.mark.parametrize(("fmt", "name"), [(LogFormat.ROS1_BAG, "gen3.bag"),
                                           (LogFormat.MCAP_ROS1, "gen3.mcap")])  # fmt: skip
def test_a_kinova_log_on_the_gen3(tmp_path: Path, fmt: LogFormat, name: str) -> None:
    """The feedback's degrees, deg/s and torques, stamped with the log time, analysed on the
    built-in Gen3: ftaudit finds the contact at its time and force; the tool wrench (the
    contact's, written as the robot's estimate) is not compared, and an info finding says so."""
    result, log = simulated("gen3", contacts=(CONTACT,), duration_s=4.0, seed=2)
    js = log.joints
    wrench = result.truth.load_F[0]
    path = write_series(tmp_path / name, fmt, [kinova_series(kinova_log(js, wrench))])
    s = analyze(path, tmp_path / "out", "gen3")
    assert s["sensors"]["joints"]["topic"] == KINOVA_TOPIC
    assert s["vendor_estimate"] is None and 'id="vendor-estimate"' not in s["report"]
    (note,) = [f for f in s["findings"] if f["id"].startswith("vendor_estimate.")]
    assert (note["id"], note["severity"]) == ("vendor_estimate.wrench_only", "info")
    assert note["message"].startswith(f"{KINOVA_TOPIC}: ") and "tool's external wrench" in (
        note["message"])  # fmt: skip
    one_contact(s)
