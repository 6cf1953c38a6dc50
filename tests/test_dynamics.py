"""Expected wrenches: fast path == reference, the contact identities (docs/method.md §3.4),
signs."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ftaudit.dynamics as dyn
from ftaudit.dynamics import (
    contact_effect,
    expected_wrenches,
    expected_wrenches_reference,
    frame_positions,
    rnea_with_contacts,
)
from ftaudit.errors import ModelError
from ftaudit.model import Payload, RobotSpec, builtin_robots, load_robot

G = 9.81


def _sensor_pose() -> np.ndarray:
    """A non-trivial T_0^b: base rotated about a skew axis and offset from the sensor origin."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = 0.7
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    T[:3, 3] = [0.05, -0.12, 0.08]
    return T


PAYLOAD = Payload(
    mass=1.7,
    com=np.array([0.01, -0.02, 0.06]),
    inertia=np.array([[0.012, 0.001, 0.0], [0.001, 0.015, -0.002], [0.0, -0.002, 0.009]]),
)


def _motion(rng: np.random.Generator, n: int, dof: int):
    return (
        rng.uniform(-math.pi, math.pi, (n, dof)),
        rng.uniform(-2, 2, (n, dof)),
        rng.uniform(-6, 6, (n, dof)),
    )


def _close(actual: np.ndarray, expected: np.ndarray, rel: float = 1e-9) -> None:
    np.testing.assert_allclose(
        actual, expected, rtol=0, atol=rel * max(1.0, np.abs(expected).max())
    )


@pytest.mark.parametrize("name", builtin_robots())
def test_fast_path_equals_reference(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dyn, "CHUNK", 64)  # several chunks, one partial
    robot = load_robot(RobotSpec(name=name, payload=PAYLOAD, sensor_pose=_sensor_pose()))
    q, v, a = _motion(np.random.default_rng(11), 150, robot.dof)
    fast = expected_wrenches(robot, q, v, a, threads=2)
    ref = expected_wrenches_reference(robot, q, v, a)
    for x in (fast.tau, fast.base, ref.tau, ref.base):
        assert x.dtype == np.float64 and x.flags.c_contiguous
    assert fast.tau.shape == (150, robot.dof) and fast.base.shape == (150, 6)
    _close(fast.tau, ref.tau)
    _close(fast.base, ref.base)


def test_empty_batch_and_bad_shapes() -> None:
    robot = load_robot(RobotSpec(name="lwa4d"))
    z = np.zeros((0, 7))
    for e in (expected_wrenches(robot, z, z, z), expected_wrenches_reference(robot, z, z, z)):
        assert e.tau.shape == (0, 7) and e.base.shape == (0, 6)
    with pytest.raises(ModelError, match=r"shape \(N, 7\)"):
        expected_wrenches(robot, np.zeros((3, 6)), np.zeros((3, 6)), np.zeros((3, 6)))
    with pytest.raises(ModelError, match="same number of samples"):
        expected_wrenches(robot, np.zeros((3, 7)), np.zeros((2, 7)), np.zeros((3, 7)))
    with pytest.raises(ModelError, match="no frame"):
        contact_effect(robot, np.zeros((1, 7)), "nose", np.zeros(3), np.zeros(6))


def test_outputs_are_fresh_copies() -> None:
    robot = load_robot(RobotSpec(name="lwa4d"))
    q, v, a = _motion(np.random.default_rng(0), 3, 7)
    q0 = q.copy()
    e1 = expected_wrenches_reference(robot, q, v, a)
    e2 = expected_wrenches_reference(robot, q + 0.1, v, a)
    assert not np.allclose(e1.tau, e2.tau)
    np.testing.assert_array_equal(q, q0)


def _contacts(robot, rng):
    """EE contact and a contact on an intermediate link (frame of the 3rd joint's body)."""
    model = robot.pin_model
    mid = next(f.name for f in model.frames if f.parentJoint == 3 and f.type.name == "BODY")
    return [(robot.ee_frame, rng.normal(size=3) * 0.05), (mid, rng.normal(size=3) * 0.05)]


@pytest.mark.parametrize("name", ["lwa4d", "panda", "ur5", "kinova"])
def test_residual_equals_direct_transfer(name: str) -> None:
    """The direct transfer: dtau = tau(F) - tau(0) = -J^T F and
    dF_base = +[f; mu + p x f] moved to F_b, to ~1e-9, for EE and mid-link contacts."""
    robot = load_robot(RobotSpec(name=name, payload=PAYLOAD, sensor_pose=_sensor_pose()))
    rng = np.random.default_rng(5)
    n = 40
    q, v, a = _motion(rng, n, robot.dof)
    free = expected_wrenches(robot, q, v, a)
    for frame, point in _contacts(robot, rng):
        F = np.hstack([rng.normal(0, 30, (n, 3)), rng.normal(0, 3, (n, 3))])
        truth = rnea_with_contacts(robot, q, v, a, [(frame, point, F)])
        direct = contact_effect(robot, q, frame, point, F)
        _close(truth.tau - free.tau, direct.tau)
        _close(truth.base - free.base, direct.base)
        jid = robot.pin_model.frames[robot.pin_model.getFrameId(frame)].parentJoint
        assert np.all(direct.tau[:, jid:] == 0.0)  # joints distal to the contact do not respond
        assert np.abs(direct.tau[:, :jid]).max() > 1.0


def test_two_contacts_superpose() -> None:
    robot = load_robot(RobotSpec(name="xarm7", sensor_pose=_sensor_pose()))
    rng = np.random.default_rng(9)
    q, v, a = _motion(rng, 20, 7)
    (f1, p1), (f2, p2) = _contacts(robot, rng)
    F1, F2 = rng.normal(0, 20, (20, 6)), rng.normal(0, 20, (20, 6))
    both = rnea_with_contacts(robot, q, v, a, [(f1, p1, F1), (f2, p2, F2)])
    free = expected_wrenches_reference(robot, q, v, a)
    d1, d2 = contact_effect(robot, q, f1, p1, F1), contact_effect(robot, q, f2, p2, F2)
    _close(both.tau - free.tau, d1.tau + d2.tau)
    _close(both.base - free.base, d1.base + d2.base)


def test_base_sign_at_rest() -> None:
    """Robot-on-mount, identity sensor pose: gravity gives fz = -m g (excluding the base link);
    pushing the EE down (-z force on the robot) makes fz more negative by the force."""
    robot = load_robot(RobotSpec(name="panda"))
    model = robot.pin_model
    mass = sum(model.inertias[j].mass for j in range(1, model.njoints))
    q = np.array([[0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8]])
    z = np.zeros_like(q)
    rest = expected_wrenches(robot, q, z, z)
    assert rest.base[0, 2] == pytest.approx(-mass * G, rel=1e-12)
    np.testing.assert_allclose(rest.base[0, :2], 0.0, atol=1e-9)
    push = rnea_with_contacts(
        robot, q, z, z, [(robot.ee_frame, np.zeros(3), np.array([0, 0, -20.0, 0, 0, 0]))]
    )
    assert push.base[0, 2] - rest.base[0, 2] == pytest.approx(-20.0, rel=1e-12)
    # the moment about the base origin: the push at p gives p x f
    p = frame_positions(robot, q, robot.ee_frame)[0]
    np.testing.assert_allclose(
        push.base[0, 3:] - rest.base[0, 3:], np.cross(p, [0, 0, -20.0]), atol=1e-9
    )


def test_sensor_pose_moves_the_base_wrench() -> None:
    """The base reading: f_b = R f_0, m_b = R m_0 + r x f_b for the robot-on-mount wrench."""
    T = _sensor_pose()
    plain = load_robot(RobotSpec(name="ur10"))
    mounted = load_robot(RobotSpec(name="ur10", sensor_pose=T))
    q, v, a = _motion(np.random.default_rng(2), 10, 6)
    w0 = expected_wrenches(plain, q, v, a).base
    wb = expected_wrenches(mounted, q, v, a).base
    R, r = T[:3, :3], T[:3, 3]
    fb = w0[:, :3] @ R.T
    _close(wb[:, :3], fb)
    _close(wb[:, 3:], w0[:, 3:] @ R.T + np.cross(r, fb))


def test_contact_on_base_link_reaches_only_the_base() -> None:
    robot = load_robot(RobotSpec(name="lwa4d", sensor_pose=_sensor_pose()))
    q, v, a = _motion(np.random.default_rng(4), 5, 7)
    F = np.array([5.0, -3.0, 2.0, 0.1, 0.2, -0.3])
    point = np.array([0.05, 0.0, 0.02])
    direct = contact_effect(robot, q, "arm_base_link", point, F)
    assert np.all(direct.tau == 0)
    truth = rnea_with_contacts(robot, q, v, a, [("arm_base_link", point, F)])
    free = expected_wrenches_reference(robot, q, v, a)
    _close(truth.base - free.base, direct.base)


def test_frame_positions_shape() -> None:
    robot = load_robot(RobotSpec(name="lwa4d"))
    p = frame_positions(robot, np.zeros((4, 7)), "arm_ee_link")
    assert p.shape == (4, 3)
    np.testing.assert_allclose(p[:, 2], 0.9734, atol=1e-12)


@pytest.mark.parametrize("name", ["lwa4d", "panda", "ur5", "kinova"])
def test_compiled_frame_positions_equal_pinocchio(name: str) -> None:
    """The EE's positions from the compiled kinematics pass equal pinocchio's forward
    kinematics at random configurations."""
    robot = load_robot(RobotSpec(name=name))
    q = np.random.default_rng(4).uniform(-2.5, 2.5, (50, robot.dof))
    plain = frame_positions(robot, q, robot.ee_frame)
    fast = frame_positions(robot, q, robot.ee_frame, compiled=True)
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-12)
    assert np.ptp(plain, axis=0).min() > 0.05  # the configurations move the EE


def test_point_jacobians_give_the_contact_effect() -> None:
    """tau = -J_p^T F with J_p from point_jacobians equals contact_effect; p is the point
    in F_0; joints that do not support the link have zero columns."""
    from ftaudit.dynamics import contact_effect, point_jacobians
    from ftaudit.model import RobotSpec, link_frames, load_robot

    robot = load_robot(RobotSpec(name="lwa4d"))
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, (5, robot.dof))
    F = rng.normal(0, 10, (5, 6))
    for point in (np.zeros(3), np.array([0.01, -0.02, 0.05])):
        for frame in (link_frames(robot)[3], robot.ee_frame):
            J, p = point_jacobians(robot, q, frame, point)
            direct = contact_effect(robot, q, frame, point, F)
            np.testing.assert_allclose(-np.einsum("kij,ki->kj", J, F), direct.tau, atol=1e-12)
            if not point.any():
                np.testing.assert_allclose(p, frame_positions(robot, q, frame), atol=1e-12)
    J, _ = point_jacobians(robot, q, link_frames(robot)[1], np.zeros(3))
    assert np.all(J[:, :, 2:] == 0)


def test_wrench_transport_equals_contact_effect_base() -> None:
    """The (N, 6, 6) transport applied to a wrench gives contact_effect's base reading."""
    from ftaudit.dynamics import contact_effect, frame_positions, wrench_transport
    from ftaudit.model import RobotSpec, load_robot

    pose = np.eye(4)
    pose[:3, 3] = [0.02, -0.01, 0.05]
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    robot = load_robot(RobotSpec(name="lwa4d", sensor_pose=pose))
    rng = np.random.default_rng(8)
    q = rng.uniform(-1, 1, (6, robot.dof))
    F = rng.normal(0, 10, (6, 6))
    A = wrench_transport(frame_positions(robot, q, robot.ee_frame), robot.sensor_pose)
    direct = contact_effect(robot, q, robot.ee_frame, np.zeros(3), F)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", A, F), direct.base, atol=1e-12)
