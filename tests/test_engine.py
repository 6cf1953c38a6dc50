"""The independent engine agrees with ftaudit's model before it is used to judge ftaudit.

MuJoCo, built from the URDF's text by ``tests.engine.scene``, runs its own dynamics; on a
noise-free run the engine's actuator torques must be what ftaudit's RNEA computes for the
engine's own q, v and accelerations, and the plate sensor's wrench the model's base wrench plus
a constant (the weights of the plate and of the links welded to the mount).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ftaudit import dynamics, ingest, model
from tests.engine import motion, record

NOISE_FREE = record.NOISE_FREE


@pytest.mark.parametrize("robot", ["panda", "lwa4d", "ur5"])
@pytest.mark.parametrize("kind", [motion.Kind.SINES, motion.Kind.MOVES])
def test_engine_equals_the_model(robot: str, kind: motion.Kind) -> None:
    sc = record.Scenario(robot=robot, duration_s=3.0, seed=4, motion=kind, **NOISE_FREE)
    run = record.simulate(sc)
    rob = model.load_robot(model.RobotSpec(name=robot))
    assert run.joint_names == rob.joint_names
    e = dynamics.expected_wrenches(rob, run.q, run.v, run.qacc)
    assert np.abs(run.v).max() > 0.05  # the arm moves
    assert np.abs(e.tau - run.tau).max() < 1e-8 * max(1.0, np.abs(run.tau).max())
    tare = run.wrench - e.base
    assert np.abs(tare - tare[0]).max() < 1e-8 * max(1.0, np.abs(run.wrench).max())
    # the constant is the weight of what the model does not move: a force along -z only
    assert np.abs(tare[0, :2]).max() < 1e-8 and tare[0, 2] < 0


def test_contacts_reach_the_engine_truth() -> None:
    push = record.Push("panda_link5", 0.5, 0.2, (0.0, 25.0, 0.0), (0.0, 0.0, 0.1))
    sc = record.Scenario(robot="panda", duration_s=1.2, seed=1, pushes=(push,), **NOISE_FREE)
    run = record.simulate(sc)
    rob = model.load_robot(model.RobotSpec(name="panda"))
    e = dynamics.expected_wrenches(rob, run.q, run.v, run.qacc)
    t = run.t_ns * 1e-9
    during = (t > 0.51) & (t < 0.69)
    pushed = (t >= 0.5) & (t <= 0.7)
    # outside the push the engine is the model; during it, the torques and the base wrench
    # differ by the push (the sensors carry it): on the mount, the push's full force
    assert np.abs(e.tau - run.tau)[~pushed].max() < 1e-8 * np.abs(run.tau).max()
    assert np.abs(e.tau - run.tau)[during].min(axis=0).max() > 0.5
    tare = run.wrench - e.base
    np.testing.assert_allclose(tare[during, 1] - tare[0, 1], 25.0, atol=1e-6)
    np.testing.assert_allclose(tare[during][:, [0, 2]] - tare[0, [0, 2]], 0.0, atol=1e-6)
    # the truth: from the first engine step whose force is not 0 (at 0.5 s it is 0) to the end
    # of the last, 0.699 s + one step
    step = float(t[1] - t[0])
    assert run.events[0]["start_s"] == pytest.approx(0.5 + step)
    assert run.events[0]["end_s"] == pytest.approx(0.7)


def test_an_obstacle_impact_is_timed_by_the_engine() -> None:
    ob = record.Obstacle("panda_hand", 1.5, depth=0.02, timeconst_s=0.03, probe=(0, 0, 0.1))
    sc = record.Scenario(robot="panda", duration_s=2.5, seed=1, obstacles=(ob,), **NOISE_FREE)
    run = record.simulate(sc)
    hits = [e for e in run.events if e["kind"] == "obstacle"]
    assert len(hits) == 1
    start, end = float(hits[0]["start_s"]), float(hits[0]["end_s"])  # type: ignore[arg-type]
    assert 1.3 < start < 1.55 and start < end < start + 0.5
    assert float(hits[0]["peak_N"]) > 10.0  # type: ignore[arg-type]
    t = run.t_ns * 1e-9
    assert run.contact_force[(t < start - 1e-6)].max() == 0.0


def test_streams_sample_each_sensor_on_its_own_clock(tmp_path: Path) -> None:
    sc = dataclasses.replace(
        record.Scenario(robot="panda", duration_s=1.0, seed=2, **NOISE_FREE),
        ft_rate_hz=2000.0,
        joint_rate_hz=1000.0,
        clock_offset_s=0.0123,
    )
    path = tmp_path / "run.mcap"
    run = record.write(sc, path)
    log = ingest.load_log(path)
    js = log.joints[record.JOINT_TOPIC]
    ws = log.wrenches[record.BASE_TOPIC]
    assert js.header_ns.size == 1001 and ws.header_ns.size == 2001
    np.testing.assert_array_equal(js.position, run.q[::2])
    np.testing.assert_array_equal(ws.wrench, run.wrench)
    np.testing.assert_array_equal(ws.header_ns - js.header_ns[0], run.t_ns + 12_300_000)
    assert (path.parent / "run.mcap.truth.json").is_file()
