"""Built-in arms with joint torque sensors (fr3, iiwa7, iiwa14, gen3): kinematics against the
vendors' published Denavit–Hartenberg tables and dimensions, gravity torques against a plain sum
over the URDF's link masses, names, recorded-URDF twins and the CLI."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.dynamics import expected_wrenches, expected_wrenches_reference, frame_positions
from ftaudit.model import RobotModel, RobotSpec, load_robot, map_joints

G = 9.81  # m/s^2, pinocchio's default gravity magnitude (the URDF models keep it)
PI = math.pi
ARMS = {
    # name: (joint names as the ROS drivers publish them, EE frame, approximate inertia)
    "fr3": (tuple(f"fr3_joint{i}" for i in range(1, 8)), "fr3_hand", False),
    "iiwa7": (tuple(f"iiwa_joint_{i}" for i in range(1, 8)), "iiwa_link_ee", True),
    "iiwa14": (tuple(f"iiwa_joint_{i}" for i in range(1, 8)), "iiwa_link_ee_kuka", True),
    "gen3": (tuple(f"joint_{i}" for i in range(1, 8)), "end_effector_link", False),
}
runner = CliRunner()


# --------------------------------------------------------------------------------------------
# plain numpy: elementary transforms, DH chains, the URDF's own tree


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: R = I + sin(t) K + (1 - cos(t)) K^2 for the unit axis k."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _T(R: np.ndarray | None = None, p: tuple[float, ...] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = p
    return T


X, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _rx(a: float) -> np.ndarray:
    return _T(_rot(X, a))


def _rz(a: float) -> np.ndarray:
    return _T(_rot(Z, a))


def _tx(d: float) -> np.ndarray:
    return _T(p=(d, 0.0, 0.0))


def _tz(d: float) -> np.ndarray:
    return _T(p=(0.0, 0.0, d))


def _standard_dh(rows: list[tuple[float, float, float, float]], q: np.ndarray) -> np.ndarray:
    """Rows (theta_offset, d, a, alpha): T = prod Rz(theta + q_i) Tz(d) Tx(a) Rx(alpha)."""
    T = np.eye(4)
    for (theta, d, a, alpha), qi in zip(rows, q, strict=True):
        T = T @ _rz(theta + qi) @ _tz(d) @ _tx(a) @ _rx(alpha)
    return T


def _modified_dh(rows: list[tuple[float, float, float]], q: np.ndarray) -> np.ndarray:
    """Craig's rows (a_{i-1}, d_i, alpha_{i-1}): T = prod Rx(alpha) Tx(a) Rz(q_i) Tz(d)."""
    T = np.eye(4)
    for (a, d, alpha), qi in zip(rows, q, strict=True):
        T = T @ _rx(alpha) @ _tx(a) @ _rz(qi) @ _tz(d)
    return T


def _pose(robot: RobotModel, q: np.ndarray, frame: str) -> np.ndarray:
    import pinocchio as pin  # only to read a frame's orientation in this test

    model = robot.pin_model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.asarray(data.oMf[model.getFrameId(frame)].homogeneous)


def _floats(text: str | None, default: str = "0 0 0") -> np.ndarray:
    return np.array([float(x) for x in (text or default).split()])


class _Tree:
    """The URDF's links and joints, read with ElementTree: poses by the URDF's own rules
    (origin rpy is R = Rz(y) Ry(p) Rx(r); a revolute joint turns its child about the axis)."""

    def __init__(self, urdf: str) -> None:
        root = ET.fromstring(urdf)
        self.joint_of: dict[str, ET.Element] = {}  # child link -> joint
        for j in root.findall("joint"):
            child = j.find("child")
            assert child is not None
            self.joint_of[str(child.get("link"))] = j
        self.mass: dict[str, tuple[float, np.ndarray]] = {}
        for link in root.findall("link"):
            inertial = link.find("inertial")
            if inertial is not None:
                m = inertial.find("mass")
                o = inertial.find("origin")
                assert m is not None
                self.mass[str(link.get("name"))] = (
                    float(str(m.get("value"))),
                    _floats(o.get("xyz") if o is not None else None),
                )

    def _origin(self, j: ET.Element) -> np.ndarray:
        o = j.find("origin")
        xyz = _floats(o.get("xyz") if o is not None else None)
        r, p, y = _floats(o.get("rpy") if o is not None else None)
        R = _rot(Z, y) @ _rot(np.array([0.0, 1.0, 0.0]), p) @ _rot(X, r)
        return _T(R, tuple(xyz))

    def _axis(self, j: ET.Element) -> np.ndarray:
        a = j.find("axis")
        return _floats(a.get("xyz") if a is not None else None, "1 0 0")

    def joint_frame(self, link: str, q: dict[str, float]) -> np.ndarray:
        """World pose of the joint above ``link``, before its own motion."""
        j = self.joint_of[link]
        parent = j.find("parent")
        assert parent is not None
        return self.pose(str(parent.get("link")), q) @ self._origin(j)

    def pose(self, link: str, q: dict[str, float]) -> np.ndarray:
        """World pose of a link; joints not in q (fixed, locked) sit at 0."""
        if link not in self.joint_of:
            return np.eye(4)
        j = self.joint_of[link]
        T = self.joint_frame(link, q)
        value = q.get(str(j.get("name")), 0.0)
        if j.get("type") in ("revolute", "continuous"):
            T = T @ _T(_rot(self._axis(j), value))
        elif j.get("type") == "prismatic":
            T = T @ _T(p=tuple(value * self._axis(j)))
        return T

    def below(self, joint: str) -> list[str]:
        """The links that joint moves (its child and everything after it)."""
        out = []
        for link in self.mass:
            up = link
            while up in self.joint_of:
                if self.joint_of[up].get("name") == joint:
                    out.append(link)
                    break
                parent = self.joint_of[up].find("parent")
                assert parent is not None
                up = str(parent.get("link"))
        return out

    def child_of(self, joint: str) -> str:
        return next(c for c, j in self.joint_of.items() if j.get("name") == joint)


def _gravity_torques(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """tau_j = sum over links i after joint j of m_i g (z_j x (c_i - p_j)) . e_z: the torque
    that holds the links' weights (g along -e_z), from the URDF's masses and COMs alone."""
    assert robot.urdf is not None
    tree = _Tree(robot.urdf)
    angles = dict(zip(robot.joint_names, q, strict=True))
    tau = np.zeros(robot.dof)
    for k, joint in enumerate(robot.joint_names):
        J = tree.joint_frame(tree.child_of(joint), angles)
        z_j = J[:3, :3] @ tree._axis(tree.joint_of[tree.child_of(joint)])
        p_j = J[:3, 3]
        for link in tree.below(joint):
            m, com = tree.mass[link]
            c = (tree.pose(link, angles) @ np.append(com, 1.0))[:3]
            tau[k] += m * G * np.cross(z_j, c - p_j) @ Z
    return tau


def _random_poses(robot: RobotModel, n: int, seed: int) -> np.ndarray:
    """n configurations inside the joint limits (+-pi for continuous joints)."""
    m = robot.pin_model
    lo = np.where(np.abs(m.lowerPositionLimit) < 1e8, m.lowerPositionLimit, -PI)
    hi = np.where(np.abs(m.upperPositionLimit) < 1e8, m.upperPositionLimit, PI)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, robot.dof))


# --------------------------------------------------------------------------------------------
# names, defaults, twins


@pytest.mark.parametrize("name", list(ARMS))
def test_loads_by_name_with_the_drivers_joint_names(name: str) -> None:
    joints, ee, approximate = ARMS[name]
    robot = load_robot(RobotSpec(name=name))
    assert robot.dof == 7
    assert robot.joint_names == joints
    assert robot.ee_frame == ee
    assert robot.approximate_inertia is approximate
    assert robot.urdf is not None and robot.urdf.lstrip().startswith("<?xml")


@pytest.mark.parametrize("name", list(ARMS))
def test_a_recorded_urdf_with_their_joints_gets_the_builtins_defaults(name: str) -> None:
    """A log whose /robot_description is this URDF needs no cell file: the URDF's joints name the
    built-in (iiwa14 and iiwa7 share iiwa_stack's names; their EE frames tell them apart), the
    FR3's fingers are locked and the EE frame is the built-in's. The JointState names map, also
    with the fingers franka_ros publishes beside the arm's joints."""
    builtin = load_robot(RobotSpec(name=name))
    assert builtin.urdf is not None
    tree = ET.fromstring(builtin.urdf)
    movable = tuple(str(j.get("name")) for j in tree.findall("joint") if j.get("type") != "fixed")
    recorded = load_robot(RobotSpec(urdf_text=builtin.urdf))
    assert recorded.joint_names == builtin.joint_names
    assert recorded.ee_frame == builtin.ee_frame
    log_names = list(reversed(movable))  # any order, fingers included
    idx = map_joints(recorded, log_names)
    assert [log_names[i] for i in idx] == list(ARMS[name][0])


def test_a_urdf_with_gen3s_joint_names_but_not_its_frames_keeps_its_own_ee() -> None:
    """joint_1..joint_7 are common names; a twin's EE default applies only where the URDF has
    that frame (before, loading such a URDF failed on the missing frame)."""
    gen3 = load_robot(RobotSpec(name="gen3"))
    assert gen3.urdf is not None
    other = gen3.urdf.replace('"end_effector_link"', '"flange"')
    robot = load_robot(RobotSpec(urdf_text=other))
    assert robot.joint_names == gen3.joint_names
    assert robot.ee_frame != "end_effector_link"


def test_an_fr3_without_the_hand_defaults_to_its_flange() -> None:
    """The arm-only URDF (franka_description with hand=false) has no twin; its default EE is
    the flange fr3_link8, and no hand mass is in the model."""
    fr3 = load_robot(RobotSpec(name="fr3"))
    assert fr3.urdf is not None
    root = ET.fromstring(fr3.urdf)
    hand = ("fr3_hand", "fr3_hand_tcp", "fr3_leftfinger", "fr3_rightfinger")
    for el in list(root):
        child = el.find("child")
        if el.get("name") in hand or (child is not None and child.get("link") in hand):
            root.remove(el)
    arm = load_robot(RobotSpec(urdf_text=ET.tostring(root, encoding="unicode")))
    assert arm.joint_names == fr3.joint_names
    assert arm.ee_frame == "fr3_link8"
    mass = sum(arm.pin_model.inertias[j].mass for j in range(1, 8))
    assert mass == pytest.approx(15.4948010262, abs=1e-9)  # links 1-7 of fr3/inertials.yaml


def test_robots_command_lists_them() -> None:
    r = runner.invoke(app, ["robots"])
    assert r.exit_code == 0
    assert set(ARMS) <= set(r.stdout.split())
    r = runner.invoke(app, ["robots", "--json"])
    assert r.exit_code == 0
    listed = {row["name"]: row for row in json.loads(r.stdout)}
    for name, (joints, ee, approximate) in ARMS.items():
        assert listed[name]["dof"] == 7 and tuple(listed[name]["joints"]) == joints
        assert listed[name]["ee_frame"] == ee
        assert listed[name]["approximate_inertia"] is approximate


@pytest.mark.parametrize("name", list(ARMS))
def test_a_simulated_log_is_analysed_as_the_arm_without_a_cell_file(
    name: str, tmp_path: Path
) -> None:
    """simulate records the built-in's URDF on /robot_description; analyze, given nothing else,
    builds the model from it with the built-in's locked joints and EE frame."""
    log = tmp_path / f"{name}.mcap"
    args = ["simulate", str(log), "--robot", name, "--duration", "1", "--rate", "200", "-q"]
    r = runner.invoke(app, [*args, "--no-contacts"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["analyze", str(log), "-o", str(tmp_path / "out"), "-q"])
    assert r.exit_code == 0, r.output
    robot = json.loads((tmp_path / "out" / "summary.json").read_text())["robot"]
    joints, ee, approximate = ARMS[name]
    assert robot["source"] == "log" and robot["dof"] == 7
    assert tuple(robot["joints"]) == joints and robot["ee_frame"] == ee
    assert robot["approximate_inertia"] is approximate


# --------------------------------------------------------------------------------------------
# kinematics against published tables


def test_fr3_matches_frankas_dh_table() -> None:
    """Franka's documentation (Robot and interface specifications, Denavit–Hartenberg
    parameters: Craig's modified convention) gives for FR3 (a, d, alpha) per joint:
    (0, 0.333, 0), (0, 0, -pi/2), (0, 0.316, pi/2), (0.0825, 0, pi/2), (-0.0825, 0.384, -pi/2),
    (0, 0, pi/2), (0.088, 0, pi/2), flange (0, 0.107, 0); the hand frame is the flange turned by
    -pi/4 about its z, and its TCP 0.1034 m further along z."""
    robot = load_robot(RobotSpec(name="fr3"))
    rows = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -PI / 2),
        (0.0, 0.316, PI / 2),
        (0.0825, 0.0, PI / 2),
        (-0.0825, 0.384, -PI / 2),
        (0.0, 0.0, PI / 2),
        (0.088, 0.0, PI / 2),
        (0.0, 0.107, 0.0),
    ]
    for q in [np.zeros(7), *_random_poses(robot, 5, seed=1)]:
        flange = _modified_dh(rows, np.append(q, 0.0))
        hand = flange @ _rz(-PI / 4)
        tcp = hand @ _tz(0.1034)
        for frame, T in (("fr3_link8", flange), ("fr3_hand", hand), ("fr3_hand_tcp", tcp)):
            np.testing.assert_allclose(_pose(robot, q, frame), T, atol=1e-12, err_msg=frame)
    p0 = frame_positions(robot, np.zeros((1, 7)), "fr3_link8")[0]
    np.testing.assert_allclose(p0, [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)


@pytest.mark.parametrize(
    ("name", "d1", "d3", "d5", "flange"),
    [("iiwa7", 0.34, 0.40, 0.40, 0.126), ("iiwa14", 0.36, 0.42, 0.40, 0.126)],
)
def test_iiwa_flange_from_kukas_dimensions(
    name: str, d1: float, d3: float, d5: float, flange: float
) -> None:
    """KUKA's specification of the LBR iiwa 7 R800 and 14 R820 (dimension drawings): base to
    shoulder (axis 2) d1 = 340 / 360 mm, shoulder to elbow (axis 4) 400 / 420 mm, elbow to wrist
    (axis 6) 400 mm, wrist to flange 126 mm; so at q = 0 the flange is 1.266 / 1.306 m straight
    above the base. The axes alternate as a standard DH chain with twists -pi/2, pi/2, pi/2,
    -pi/2, -pi/2, pi/2, 0; the EE frame is the flange with link 7's axes."""
    robot = load_robot(RobotSpec(name=name))
    p0 = frame_positions(robot, np.zeros((1, 7)), robot.ee_frame)[0]
    np.testing.assert_allclose(p0, [0.0, 0.0, d1 + d3 + d5 + flange], atol=1e-12)
    twists = (-PI / 2, PI / 2, PI / 2, -PI / 2, -PI / 2, PI / 2, 0.0)
    rows = [(0.0, d, 0.0, al) for d, al in zip((d1, 0, d3, 0, d5, 0, flange), twists, strict=True)]
    for q in _random_poses(robot, 5, seed=2):
        np.testing.assert_allclose(
            _pose(robot, q, robot.ee_frame), _standard_dh(rows, q), atol=1e-12
        )


def test_gen3_matches_kinovas_dh_table() -> None:
    """Kinova's Gen3 user guide (classic DH parameters, 7-DOF arm): from the base frame (turned
    by alpha = pi about x) rows (theta, d, a, alpha) = (q1, -(0.1564 + 0.1284), 0, pi/2),
    (q2 + pi, -(0.0054 + 0.0064), 0, pi/2), (q3 + pi, -(0.2104 + 0.2104), 0, pi/2),
    (q4 + pi, -(0.0064 + 0.0064), 0, pi/2), (q5 + pi, -(0.2084 + 0.1059), 0, pi/2),
    (q6 + pi, 0, 0, pi/2), (q7 + pi, -(0.1059 + 0.0615), 0, pi) to the tool interface.
    The table rounds lengths to 0.1 mm and leaves out the wrist's 0.175 mm offsets, which the
    URDF keeps, and the URDF's angles are 3.1416 and 1.5708: so 1 mm and 1e-4 here."""
    robot = load_robot(RobotSpec(name="gen3"))
    d = (-(0.1564 + 0.1284), -(0.0054 + 0.0064), -(0.2104 + 0.2104), -(0.0064 + 0.0064))
    d += (-(0.2084 + 0.1059), 0.0, -(0.1059 + 0.0615))
    rows = [(0.0 if i == 0 else PI, d[i], 0.0, PI if i == 6 else PI / 2) for i in range(7)]
    p0 = frame_positions(robot, np.zeros((1, 7)), robot.ee_frame)[0]
    assert p0[2] == pytest.approx(0.2848 + 0.4208 + 0.3143 + 0.1674, abs=1e-3)
    for q in [np.zeros(7), *_random_poses(robot, 5, seed=3)]:
        T = _rx(PI) @ _standard_dh(rows, q)
        P = _pose(robot, q, robot.ee_frame)
        np.testing.assert_allclose(P[:3, 3], T[:3, 3], atol=1e-3)
        np.testing.assert_allclose(P[:3, :3], T[:3, :3], atol=1e-4)


# --------------------------------------------------------------------------------------------
# gravity and mass


STATED_POSES = {
    # franka_ros's "ready" pose, the start of its example controllers
    "fr3": (0.0, -PI / 4, 0.0, -3 * PI / 4, 0.0, PI / 2, PI / 4),
    # elbow bent, wrist out: every joint but 1 and 7 carries a lever
    "iiwa7": (0.3, PI / 4, -0.2, -PI / 2, 0.5, PI / 4, 0.0),
    "iiwa14": (0.3, PI / 4, -0.2, -PI / 2, 0.5, PI / 4, 0.0),
    # Kinova's Home position (0, 15, 180, 230, 0, 55, 90) deg, joint 4 as -130 deg in its limits
    "gen3": tuple(math.radians(a) for a in (0.0, 15.0, 180.0, -130.0, 0.0, 55.0, 90.0)),
}


@pytest.mark.parametrize("name", list(ARMS))
def test_gravity_torques_equal_the_sum_over_link_weights(name: str) -> None:
    """At rest the joint torques are g(q); both RNEA paths equal the plain sum over the URDF's
    link masses and COMs (the locked FR3 fingers at 0 included) to 1e-9 N m, at the stated
    pose and at random ones."""
    robot = load_robot(RobotSpec(name=name))
    q = np.vstack([np.array(STATED_POSES[name]), _random_poses(robot, 3, seed=4)])
    z = np.zeros_like(q)
    ref = expected_wrenches_reference(robot, q, z, z).tau
    fast = expected_wrenches(robot, q, z, z).tau
    plain = np.array([_gravity_torques(robot, qi) for qi in q])
    np.testing.assert_allclose(ref, plain, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-9)
    assert np.abs(plain[0]).max() > 1.0  # the stated pose loads the arm


# the sources' own numbers: no datasheet mass is in the description repositories, so these are
# the sums of the masses they publish (the base link's stays on the mount)
MOVING_MASS = {
    # fr3/inertials.yaml links 1-7, then franka_hand/inertials.yaml: hand and two fingers
    "fr3": sum((2.9274653454, 2.9355370338, 2.2449013699, 2.6155955791, 2.3271207594))
    + sum((1.8170376524, 0.6271432862, 0.6544, 0.0291, 0.0291)),
    "iiwa7": sum((3.4525, 3.4821, 4.05623, 3.4822, 2.1633, 2.3466, 3.129)),
    "iiwa14": sum((5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2)),
    "gen3": sum((1.3773, 1.1636, 1.1636, 0.9302, 0.6781, 0.6781, 0.5)),
}


@pytest.mark.parametrize("name", list(ARMS))
def test_the_moving_mass_weighs_on_the_mount(name: str) -> None:
    """The base force at rest is -g times the moving mass: the sources' masses, summed by hand
    and read from the URDF, and the model's bodies agree."""
    robot = load_robot(RobotSpec(name=name))
    assert robot.urdf is not None
    tree = _Tree(robot.urdf)
    urdf_sum = sum(tree.mass[link][0] for link in tree.below(robot.joint_names[0]))
    assert urdf_sum == pytest.approx(MOVING_MASS[name], abs=1e-9)
    q = np.array([STATED_POSES[name]])
    z = np.zeros_like(q)
    base = expected_wrenches_reference(robot, q, z, z).base[0]
    np.testing.assert_allclose(base[:3], [0.0, 0.0, -G * MOVING_MASS[name]], atol=1e-9)
