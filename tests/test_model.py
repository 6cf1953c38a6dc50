"""Robot models: built-ins, URDF and DH sources, locked joints, payload, joint mapping, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ftaudit.dynamics import expected_wrenches_reference, frame_positions
from ftaudit.errors import ModelError
from ftaudit.model import (
    ModelSource,
    Payload,
    RobotSpec,
    builtin_robots,
    effort_limits,
    load_robot,
    lwa4d_dh_path,
    lwa4d_urdf_path,
    map_joints,
    middle_link_frame,
    position_limits,
    unpublished_joints,
    velocity_limits,
)

G = 9.81
EXPECTED_DOF = {
    "panda": 7,
    "ur3": 6,
    "ur5": 6,
    "ur10": 6,
    "kinova": 6,
    "xarm7": 7,
    "z1": 6,
    "lwa4d": 7,
    "fr3": 7,
    "iiwa7": 7,
    "iiwa14": 7,
    "gen3": 7,
}


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def test_builtins_load_with_documented_dof() -> None:
    assert set(EXPECTED_DOF) <= set(builtin_robots())
    for name in builtin_robots():
        robot = load_robot(RobotSpec(name=name))
        assert robot.source is ModelSource.BUILTIN
        assert robot.dof == EXPECTED_DOF[name] == len(robot.joint_names)
        assert robot.urdf is not None and "<robot" in robot.urdf
        assert robot.approximate_inertia == (name in ("lwa4d", "iiwa7", "iiwa14"))
        frame_positions(robot, np.zeros((1, robot.dof)), robot.ee_frame)


def test_panda_fingers_locked_by_default() -> None:
    robot = load_robot(RobotSpec(name="panda"))
    assert robot.dof == 7
    assert not any("finger" in j for j in robot.joint_names)
    assert robot.ee_frame == "panda_hand"


def test_lwa4d_ee_height_at_zero() -> None:
    """The LWA 4D's published kinematics: EE height at q = 0 is 0.9734 m, straight above the
    base."""
    for spec in (RobotSpec(name="lwa4d"), RobotSpec(dh_path=lwa4d_dh_path())):
        robot = load_robot(spec)
        p = frame_positions(robot, np.zeros((1, 7)), robot.ee_frame)[0]
        np.testing.assert_allclose(p, [0.0, 0.0, 0.9734], atol=1e-12)


def test_lwa4d_total_mass_weighs_on_the_mount() -> None:
    robot = load_robot(RobotSpec(name="lwa4d"))
    z = np.zeros((1, 7))
    base = expected_wrenches_reference(robot, z, z, z).base[0]
    assert base[2] == pytest.approx(-(3.6 + 2.0 + 2.0 + 1.2 + 1.2 + 1.9 + 0.05) * G, rel=1e-12)


def _ee_pose(robot, q: np.ndarray) -> np.ndarray:
    import pinocchio as pin  # only to read the pose in this test

    model = robot.pin_model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(robot.ee_frame)].homogeneous.copy()


def test_lwa4d_dh_form_agrees_with_urdf() -> None:
    """Same forward kinematics and the same RNEA torques and base wrench at random q, v, a."""
    urdf = load_robot(RobotSpec(name="lwa4d"))
    dh = load_robot(RobotSpec(dh_path=lwa4d_dh_path()))
    assert dh.source is ModelSource.DH
    assert dh.joint_names == urdf.joint_names
    assert dh.approximate_inertia
    assert dh.ee_frame == urdf.ee_frame == "arm_ee_link"
    rng = np.random.default_rng(7)
    n = 200
    q = rng.uniform(-math.pi, math.pi, (n, 7))
    v = rng.uniform(-2, 2, (n, 7))
    a = rng.uniform(-5, 5, (n, 7))
    for k in range(20):
        np.testing.assert_allclose(_ee_pose(dh, q[k]), _ee_pose(urdf, q[k]), atol=1e-12)
    eu = expected_wrenches_reference(urdf, q, v, a)
    ed = expected_wrenches_reference(dh, q, v, a)
    np.testing.assert_allclose(ed.tau, eu.tau, atol=1e-9 * np.abs(eu.tau).max())
    np.testing.assert_allclose(ed.base, eu.base, atol=1e-9 * np.abs(eu.base).max())


def _modified_dh_table_from(robot) -> str:
    """A modified-DH TOML of the LWA 4D, derived from its URDF joint axes at q = 0.

    Craig's frames: frame i on joint axis i, at its intersection with axis i + 1 (all consecutive
    LWA 4D axes meet at the next URDF joint origin), x_i along z_i x z_{i+1} (or x_{i-1} when
    the axes coincide). Link inertias are re-expressed in those frames.
    """
    import pinocchio as pin

    model = robot.pin_model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    n = model.njoints - 1
    joint = [data.oMi[j].homogeneous for j in range(n + 1)]
    frames = [np.eye(4)]
    for i in range(1, n + 1):
        z = joint[i][:3, 2]
        origin = joint[i + 1][:3, 3] if i < n else joint[i][:3, 3]
        x = np.cross(z, joint[i + 1][:3, 2]) if i < n else joint[i][:3, 0]
        if np.linalg.norm(x) < 1e-9:
            x = frames[-1][:3, 0] - (frames[-1][:3, 0] @ z) * z
        x = x / np.linalg.norm(x)
        frames.append(_pose(np.column_stack([x, np.cross(z, x), z]), origin))
    lines = ['convention = "modified"', 'name = "derived"']
    for i in range(1, n + 1):
        A = np.linalg.inv(frames[i - 1]) @ frames[i]  # = Rx(alpha) Tx(a) Rz(theta) Tz(d)
        R, p = A[:3, :3], A[:3, 3]
        alpha = math.atan2(-R[1, 2], R[2, 2])
        theta = math.atan2(-R[0, 1], R[0, 0])
        a = float(p[0])
        d = float(p @ _rot("x", alpha)[:, 2])
        np.testing.assert_allclose(
            _pose(_rot("x", alpha), [a, 0, 0]) @ _pose(_rot("z", theta), [0, 0, d]), A, atol=1e-12
        )
        X = pin.SE3(np.linalg.inv(joint[i]) @ frames[i])  # constant: both frames ride link i
        body = X.actInv(model.inertias[i])
        inr = body.inertia
        six = [inr[0, 0], inr[1, 1], inr[2, 2], inr[0, 1], inr[0, 2], inr[1, 2]]
        lines += [
            "[[joint]]",
            f'name = "{model.names[i]}"',
            'type = "revolute"',
            f"d = {d!r}",
            f"theta = {theta!r}",
            f"a = {a!r}",
            f"alpha = {alpha!r}",
            f"mass = {body.mass!r}",
            f"com = {[float(x) for x in body.lever]}",
            f"inertia = {[float(x) for x in six]}",
        ]
    tool = np.linalg.inv(frames[n]) @ data.oMf[model.getFrameId(robot.ee_frame)].homogeneous
    rpy = pin.rpy.matrixToRpy(tool[:3, :3])
    lines += [
        "[tool]",
        'name = "ee"',
        f"xyz = {[float(x) for x in tool[:3, 3]]}",
        f"rpy = {[float(x) for x in rpy]}",
    ]
    return "\n".join(lines) + "\n"


def test_modified_dh_convention_agrees_with_urdf(tmp_path: Path) -> None:
    urdf = load_robot(RobotSpec(name="lwa4d"))
    path = tmp_path / "mdh.toml"
    path.write_text(_modified_dh_table_from(urdf))
    dh = load_robot(RobotSpec(dh_path=path))
    assert dh.ee_frame == "ee"
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (50, urdf.dof))
    v = rng.uniform(-2, 2, (50, urdf.dof))
    a = rng.uniform(-5, 5, (50, urdf.dof))
    np.testing.assert_allclose(
        frame_positions(dh, q, "ee"), frame_positions(urdf, q, urdf.ee_frame), atol=1e-12
    )
    eu = expected_wrenches_reference(urdf, q, v, a)
    ed = expected_wrenches_reference(dh, q, v, a)
    np.testing.assert_allclose(ed.tau, eu.tau, atol=1e-9 * np.abs(eu.tau).max())
    np.testing.assert_allclose(ed.base, eu.base, atol=1e-9 * np.abs(eu.base).max())


def test_dh_prismatic_joint_and_pi_strings(tmp_path: Path) -> None:
    """A vertical prismatic joint holding 2 kg: its force is m g, the base reads -m g."""
    path = tmp_path / "lift.toml"
    path.write_text(
        'convention = "standard"\n'
        "[[joint]]\n"
        'type = "prismatic"\nd = 0.1\ntheta = "pi/2"\na = 0.0\nalpha = "-0.5*pi"\n'
        "mass = 2.0\ncom = [0, 0, 0]\ninertia = [0.01, 0.01, 0.01, 0, 0, 0]\n"
    )
    robot = load_robot(RobotSpec(dh_path=path))
    assert robot.joint_names == ("joint_1",)
    assert robot.ee_frame == "tool"
    z = np.zeros((1, 1))
    e = expected_wrenches_reference(robot, np.full((1, 1), 0.3), z, z)
    assert e.tau[0, 0] == pytest.approx(2.0 * G)
    assert e.base[0, 2] == pytest.approx(-2.0 * G)
    np.testing.assert_allclose(
        frame_positions(robot, np.full((1, 1), 0.3), "tool")[0], [0, 0, 0.4], atol=1e-12
    )


def test_urdf_path_and_text_sources() -> None:
    by_path = load_robot(RobotSpec(urdf_path=lwa4d_urdf_path()))
    assert by_path.source is ModelSource.URDF
    assert by_path.ee_frame == "arm_ee_link"  # default: last frame of the chain
    text = lwa4d_urdf_path().read_text()
    by_text = load_robot(RobotSpec(urdf_text=text))
    assert by_text.source is ModelSource.LOG
    assert by_text.urdf == text
    assert by_text.joint_names == by_path.joint_names


def test_continuous_joint_is_one_angle(tmp_path: Path) -> None:
    text = (
        lwa4d_urdf_path()
        .read_text()
        .replace(
            '<joint name="arm_1_joint" type="revolute">',
            '<joint name="arm_1_joint" type="continuous">',
        )
    )
    robot = load_robot(RobotSpec(urdf_text=text))
    assert robot.pin_model.nq == 7
    ref = load_robot(RobotSpec(name="lwa4d"))
    q = np.full((1, 7), 0.4)
    np.testing.assert_allclose(
        frame_positions(robot, q, robot.ee_frame), frame_positions(ref, q, ref.ee_frame), atol=1e-14
    )


def test_locked_joints_reduce_dof() -> None:
    robot = load_robot(
        RobotSpec(name="lwa4d", locked_joints={"arm_7_joint": 0.3, "arm_3_joint": -0.2})
    )
    assert robot.dof == 5
    assert "arm_3_joint" not in robot.joint_names and "arm_7_joint" not in robot.joint_names
    full = load_robot(RobotSpec(name="lwa4d"))
    q5 = np.array([[0.1, 0.2, 0.3, 0.4, 0.5]])
    q7 = np.array([[0.1, 0.2, -0.2, 0.3, 0.4, 0.5, 0.3]])
    np.testing.assert_allclose(
        frame_positions(robot, q5, robot.ee_frame),
        frame_positions(full, q7, full.ee_frame),
        atol=1e-12,
    )
    with pytest.raises(ModelError, match="no such joint"):
        load_robot(RobotSpec(name="lwa4d", locked_joints={"elbow": 0.0}))


def test_payload_changes_static_torques_by_weight_times_lever() -> None:
    """LWA 4D with joint 2 at pi/2: the arm is horizontal; a point payload m at the EE adds
    m g x (horizontal distance from joint 2's axis) to joint 2, and m g to the base's -z force."""
    m = 2.5
    payload = Payload(mass=m, com=np.zeros(3), inertia=np.zeros((3, 3)))
    bare = load_robot(RobotSpec(name="lwa4d"))
    loaded = load_robot(RobotSpec(name="lwa4d", payload=payload))
    q = np.array([[0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0]])
    z = np.zeros_like(q)
    eb = expected_wrenches_reference(bare, q, z, z)
    el = expected_wrenches_reference(loaded, q, z, z)
    ee = frame_positions(bare, q, bare.ee_frame)[0]
    lever = 0.328 + 0.323 + 0.0824
    assert ee[2] == pytest.approx(0.24, abs=1e-12)
    assert math.hypot(ee[0], ee[1]) == pytest.approx(lever, abs=1e-12)
    dtau = el.tau[0] - eb.tau[0]
    assert abs(dtau[1]) == pytest.approx(m * G * lever, rel=1e-12)
    assert el.base[0, 2] - eb.base[0, 2] == pytest.approx(-m * G, rel=1e-12)
    # the payload's COM offset along the EE z axis (horizontal here) lengthens the lever
    off = load_robot(
        RobotSpec(name="lwa4d", payload=Payload(m, np.array([0, 0, 0.1]), np.eye(3) * 1e-3))
    )
    eo = expected_wrenches_reference(off, q, z, z)
    assert abs(eo.tau[0, 1] - eb.tau[0, 1]) == pytest.approx(m * G * (lever + 0.1), rel=1e-12)


def test_map_joints_by_name_and_mapping() -> None:
    robot = load_robot(RobotSpec(name="ur5"))
    log = ["wrist_3_joint", "gripper", *reversed(robot.joint_names[:5])]
    idx = map_joints(robot, log)
    assert [log[i] for i in idx] == list(robot.joint_names)
    renamed = [f"ur/{n}" for n in log]
    idx2 = map_joints(robot, renamed, {f"ur/{n}": n for n in robot.joint_names})
    np.testing.assert_array_equal(idx2, idx)
    assert idx.dtype == np.int64


def test_map_joints_error_lists_both_sides() -> None:
    robot = load_robot(RobotSpec(name="ur5"))
    log = ["shoulder_pan_joint", "elbow", "gripper"]
    with pytest.raises(ModelError) as info:
        map_joints(robot, log)
    msg = str(info.value)
    assert "shoulder_lift_joint" in msg and "wrist_3_joint" in msg  # model side, missing
    assert "'elbow'" in msg and "'gripper'" in msg  # log side
    with pytest.raises(ModelError, match="both map"):
        map_joints(robot, [*robot.joint_names, "x"], {"x": "elbow_joint"})


def test_unknown_robot_lists_builtins() -> None:
    with pytest.raises(ModelError) as info:
        load_robot(RobotSpec(name="lwa5"))
    for name in builtin_robots():
        assert name in str(info.value)


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("<robot name='x'><link name='a'/>", "not valid XML"),
        ("<model/>", "not a URDF"),
        (
            "<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
            "<child link='b'/><limit effort='1' velocity='1'/></joint></robot>",
            "unknown link 'b'",
        ),
        (
            "<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
            "<parent link='a'/><child link='b'/></joint></robot>",
            "no <limit>",
        ),
        (
            "<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='floating'>"
            "<parent link='a'/><child link='b'/></joint></robot>",
            "fixed-base",
        ),
    ],
)
def test_bad_urdf_file(tmp_path: Path, text: str, what: str) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=r"broken\.urdf") as info:
        load_robot(RobotSpec(urdf_path=path))
    assert what in str(info.value)


def test_missing_files_and_bad_specs(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        load_robot(RobotSpec(urdf_path=tmp_path / "nope.urdf"))
    with pytest.raises(ModelError, match="does not exist"):
        load_robot(RobotSpec(dh_path=tmp_path / "nope.toml"))
    with pytest.raises(ModelError, match="exactly one"):
        load_robot(RobotSpec(name="ur5", urdf_path=lwa4d_urdf_path()))
    with pytest.raises(ModelError, match="exactly one"):
        load_robot(RobotSpec())
    with pytest.raises(ModelError, match="no frame 'flange'"):
        load_robot(RobotSpec(name="ur5", ee_frame="flange"))
    with pytest.raises(ModelError, match="sensor_pose"):
        load_robot(RobotSpec(name="ur5", sensor_pose=np.ones((4, 4))))
    with pytest.raises(ModelError, match="payload"):
        load_robot(RobotSpec(name="ur5", payload=Payload(-1.0, np.zeros(3), np.eye(3))))


_ROW = "[[joint]]\ntype='revolute'\nd=0\ntheta=0\na=0\nalpha=0\n"
_BODY = "mass=1\ncom=[0,0,0]\ninertia=[1,1,1,0,0,0]\n"


@pytest.mark.parametrize(
    ("body", "what"),
    [
        ("convention = 'standard'\n[[joint\n", "not valid TOML"),
        ("[[joint]]\ntype='revolute'\n", "convention is required"),
        ("convention = 'standard'\n", "joint is required"),
        ("convention = 'standard'\n[[joint]]\ntype='revolute'\nd=0\ntheta=0\na=0\n", "alpha"),
        ("convention = 'standard'\n[[joint]]\ntype='screw'\n", "joint[1].type must be"),
        (
            "convention = 'standard'\n" + _ROW.replace("alpha=0", "alpha='x/2'") + _BODY,
            "joint[1].alpha must be a finite number or like",
        ),
        (
            "convention = 'standard'\n" + _ROW + _BODY.replace("[0,0,0]", "[0,0]"),
            "joint[1].com must be a list of 3",
        ),
        (
            "convention = 'standard'\n" + _ROW + _BODY.replace("[1,1,1,", "[-1,1,1,"),
            "principal moments [-1.0, 1.0, 1.0]",
        ),
        ("convention = 'standard'\n" + _ROW + _BODY.replace("mass=1", "mass=-1"), "mass"),
        ("convention = 'standard'\n" + _ROW + _BODY.replace("mass=1", "mass=nan"), "found nan"),
        ("convention = 'standard'\n" + _ROW + _BODY.replace("mass=1", "mass='3'"), "a string"),
        ("convention = 'standard'\n" + _ROW.replace("d=0", "d=inf") + _BODY, "joint[1].d"),
        ("convention = 'standard'\napproximate_inertia = 'yes'\n" + _ROW + _BODY, "boolean"),
        ("convention = 'standard'\ngravity = [0, 0, nan]\n" + _ROW + _BODY, "gravity"),
        ("convention = 'standard'\n" + _ROW + _BODY + "[tool]\nxyz = [0, 0, inf]\n", "tool.xyz"),
    ],
)
def test_bad_dh_table(tmp_path: Path, body: str, what: str) -> None:
    path = tmp_path / "arm.toml"
    path.write_text(body)
    with pytest.raises(ModelError, match=r"arm\.toml") as info:
        load_robot(RobotSpec(dh_path=path))
    assert what in str(info.value)


def test_limits_and_middle_link() -> None:
    robot = load_robot(RobotSpec(name="lwa4d"))
    lo, hi = position_limits(robot)
    np.testing.assert_allclose(
        hi, [math.pi - 0.02, 2.12, math.pi - 0.02, 2.16, math.pi - 0.02, 2.07, 2.94]
    )
    np.testing.assert_allclose(lo, -hi)
    np.testing.assert_allclose(velocity_limits(robot)[[0, 6]], [0.43633, 1.2566])
    np.testing.assert_allclose(effort_limits(robot)[[0, 3, 6]], [216, 81.5, 15])
    assert middle_link_frame(robot) == "arm_4_link"
    text = (
        lwa4d_urdf_path()
        .read_text()
        .replace(
            '<joint name="arm_1_joint" type="revolute">',
            '<joint name="arm_1_joint" type="continuous">',
        )
    )
    lo, hi = position_limits(load_robot(RobotSpec(urdf_text=text)))
    assert lo[0] == -np.inf and hi[0] == np.inf


@pytest.mark.parametrize(
    ("name", "dof", "ee"), [("panda", 7, "panda_hand"), ("z1", 6, "gripperStator")]
)
def test_urdf_of_a_builtin_gets_its_defaults(name: str, dof: int, ee: str) -> None:
    """A built-in's URDF recorded in a log locks the same fingers and picks the same EE."""
    builtin = load_robot(RobotSpec(name=name))
    assert builtin.urdf is not None
    from_log = load_robot(RobotSpec(urdf_text=builtin.urdf))
    assert from_log.dof == dof and from_log.joint_names == builtin.joint_names
    assert from_log.ee_frame == ee
    # an explicit EE still wins
    other = load_robot(RobotSpec(urdf_text=builtin.urdf, ee_frame=builtin.joint_names[-1]))
    assert other.ee_frame == builtin.joint_names[-1]


def test_a_urdf_from_a_log_reads_no_file_it_names(tmp_path: Path) -> None:
    """A recorded URDF's mesh filenames and an external XML entity name files; building the
    model opens none of them (seen by their access time: on a relatime mount a read of a file
    whose atime is older than its mtime updates it; a control read shows the mount does). The
    entity is refused with one clear ModelError; the meshes are not needed for dynamics."""
    import os

    def bait(name: str) -> Path:
        p = tmp_path / name
        p.write_text("<robot name='x'/>\n")
        os.utime(p, (1_000_000_000, 1_500_000_000))  # atime older than mtime
        return p

    control = bait("control.txt")
    control.read_text()
    if os.stat(control).st_atime == 1_000_000_000:
        pytest.skip("this mount does not update access times")
    mesh, entity = bait("mesh.stl"), bait("entity.xml")
    builtin = load_robot(RobotSpec(name="ur5"))
    assert builtin.urdf is not None
    import xml.etree.ElementTree as ET

    tree = ET.fromstring(builtin.urdf)
    children = {c.get("link") for j in tree.findall("joint") for c in j.findall("child")}
    root = next(x.get("name") for x in tree.findall("link") if x.get("name") not in children)
    link = (
        f'<link name="bait"><visual><geometry><mesh filename="file://{mesh}"/></geometry>'
        f'</visual><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>'
        f'<joint name="bait_joint" type="fixed"><parent link="{root}"/><child link="bait"/>'
        "</joint>"
    )
    text = builtin.urdf.replace("</robot>", link + "</robot>")
    robot = load_robot(RobotSpec(urdf_text=text))
    assert robot.dof == builtin.dof
    doctype = f'<!DOCTYPE robot [<!ENTITY ext SYSTEM "file://{entity}">]>\n<robot '
    hostile = text.replace("<robot ", doctype, 1).replace('name="bait"', 'name="&ext;"')
    with pytest.raises(ModelError, match="<!DOCTYPE> or <!ENTITY>"):
        load_robot(RobotSpec(urdf_text=hostile))
    for p in (mesh, entity):
        assert os.stat(p).st_atime == 1_000_000_000, f"{p.name} was read"


def _one_joint_urdf(mass: str, inertia: str = "1 1 1 0 0 0", extra: str = "") -> str:
    """A one-joint arm whose moving link has this mass and inertia (ixx iyy izz ixy ixz iyz)."""
    ixx, iyy, izz, ixy, ixz, iyz = inertia.split()
    return (
        '<robot name="one"><link name="base"/><link name="arm"><inertial>'
        f'<origin xyz="0.1 0 0"/><mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" '
        f'izz="{izz}" ixy="{ixy}" ixz="{ixz}" iyz="{iyz}"/></inertial></link>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 1 0"/><limit effort="10" velocity="1" lower="-1" upper="1"/></joint>'
        f"{extra}</robot>"
    )


@pytest.mark.parametrize(
    ("mass", "inertia", "what"),
    [
        ("nan", "1 1 1 0 0 0", "<mass value> must be finite numbers"),
        ("inf", "1 1 1 0 0 0", "found 'inf'"),
        ("-1", "1 1 1 0 0 0", "mass must be > 0 kg"),
        ("0", "1 1 1 0 0 0", "mass must be > 0 kg (or 0 with a zero inertia"),
        ("1e9", "1 1 1 0 0 0", "magnitude <= 100000"),
        ("heavy", "1 1 1 0 0 0", "found 'heavy'"),
        ("1", "-1 1 1 0 0 0", "principal moments [-1.0, 1.0, 1.0]"),
        ("1", "1 1 1 2 0 0", "principal moments [-1.0, 1.0, 3.0]"),
        ("1", "nan 1 1 0 0 0", "<inertia ixx>"),
        ("1", "1 1 1 0 0 inf", "<inertia iyz>"),
    ],
)
def test_urdf_inertials_are_checked(mass: str, inertia: str, what: str) -> None:
    """Each link's <inertial> is one rigid body before pinocchio sees it: urdfdom dropped a NaN
    or inf mass silently (a massless link) and took a negative one (torques of 1e63 N m)."""
    with pytest.raises(ModelError) as info:
        load_robot(RobotSpec(urdf_text=_one_joint_urdf(mass, inertia)))
    msg = str(info.value)
    assert "link 'arm'" in msg and what in msg and "\n" not in msg, msg


def test_an_inertia_off_the_triangle_inequality_is_approximate(tmp_path: Path) -> None:
    """A principal moment above the sum of the other two (no rigid body; common in published
    URDFs) is loaded but noted: the link is named and the inertias are approximate."""
    robot = load_robot(RobotSpec(urdf_text=_one_joint_urdf("1", "3 1 1 0 0 0")))
    assert robot.approximate_inertia
    assert len(robot.inertia_notes) == 1 and "link 'arm'" in robot.inertia_notes[0]
    assert "[1.0, 1.0, 3.0]" in robot.inertia_notes[0]
    plain = load_robot(RobotSpec(urdf_text=_one_joint_urdf("1", "1 1 1 0 0 0")))
    assert not plain.approximate_inertia and plain.inertia_notes == ()
    path = tmp_path / "arm.toml"
    path.write_text("convention = 'standard'\n" + _ROW + _BODY.replace("[1,1,1,", "[3,1,1,"))
    assert load_robot(RobotSpec(dh_path=path)).approximate_inertia


def test_massless_frames_and_point_masses_are_bodies() -> None:
    """Mass 0 with a zero inertia is a massless frame; a point mass (zero inertia) is a rigid
    body: both load, and the static torque of the point mass is m g l."""
    frame = '<link name="tip"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" '
    frame += 'ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="t" type="fixed">'
    frame += '<parent link="arm"/><child link="tip"/></joint>'
    robot = load_robot(RobotSpec(urdf_text=_one_joint_urdf("2", "0 0 0 0 0 0", frame)))
    assert robot.dof == 1 and robot.pin_model.inertias[1].mass == 2.0
    import pinocchio as pin

    tau = pin.rnea(robot.pin_model, robot.pin_model.createData(), *np.zeros((3, 1)))
    assert abs(abs(tau[0]) - 2.0 * 9.81 * 0.1) < 1e-9


def test_an_arm_whose_moving_links_have_no_mass_is_refused() -> None:
    """A description whose links moved by a joint carry no mass (no <inertial> at all, or only
    massless frames) predicts zero torque for any motion: refused in one line naming the links;
    one link with mass downstream of the joint is enough, and a massless base is fine."""
    bare = (
        '<robot name="bare"><link name="base"/><link name="arm"/><link name="tip"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 1 0"/><limit effort="10" velocity="1" lower="-1" upper="1"/></joint>'
        '<joint name="t" type="fixed"><parent link="arm"/><child link="tip"/></joint></robot>'
    )
    for text in (bare, _one_joint_urdf("0", "0 0 0 0 0 0")):
        with pytest.raises(ModelError) as info:
            load_robot(RobotSpec(urdf_text=text))
        msg = str(info.value)
        assert "carry no mass" in msg and "'arm'" in msg and "\n" not in msg, msg
        assert "'base'" not in msg  # the root is not moved by any joint
    heavy_tip = bare.replace(
        '<link name="tip"/>',
        '<link name="tip"><inertial><mass value="1"/><inertia ixx="1e-3" iyy="1e-3" '
        'izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>',
    )
    assert load_robot(RobotSpec(urdf_text=heavy_tip)).pin_model.inertias[1].mass == 1.0


def test_urdf_size_entities_and_counts_are_bounded() -> None:
    """A DTD (a billion-laughs entity) is refused before expansion; more than 512 links is one
    ModelError line (a 10 000-link chain crashed pinocchio with SIGSEGV); 511 joints load."""
    laughs = '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">'
    laughs += "".join(f'<!ENTITY a{i} "{"&a;" * 10}">' for i in range(8)) + "]>"
    with pytest.raises(ModelError, match="<!DOCTYPE> or <!ENTITY>"):
        load_robot(RobotSpec(urdf_text=laughs + _one_joint_urdf("1")))

    from tests.corpus_validation import chain_urdf as chain

    with pytest.raises(ModelError, match=r"has 10000 <link> elements; .* at most 512"):
        load_robot(RobotSpec(urdf_text=chain(10_000)))
    with pytest.raises(ModelError, match="has 513 <link> elements"):
        load_robot(RobotSpec(urdf_text=chain(513)))
    assert load_robot(RobotSpec(urdf_text=chain(512))).dof == 511


@pytest.mark.parametrize(
    ("extra", "what"),
    [
        ('<link name="base"/>', "link 'base' is not unique"),
        (
            '<link name="v"><visual><geometry><mesh/></geometry></visual></link>'
            '<joint name="f" type="fixed"><parent link="arm"/><child link="v"/></joint>',
            "Mesh must contain a filename attribute",
        ),
    ],
)
def test_urdf_parser_messages_become_errors(extra: str, what: str) -> None:
    """What urdfdom prints on stderr (it goes on after an error) is a ModelError, never lost."""
    with pytest.raises(ModelError, match="the URDF parser reported") as info:
        load_robot(RobotSpec(urdf_text=_one_joint_urdf("1", extra=extra)))
    assert what in str(info.value)


def test_joint_numbers_are_checked() -> None:
    """A non-finite joint origin or a zero axis would make every torque NaN."""
    text = _one_joint_urdf("1").replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>')
    with pytest.raises(ModelError, match="joint 'j1': <axis xyz> must be three numbers"):
        load_robot(RobotSpec(urdf_text=text))
    text = _one_joint_urdf("1").replace("<axis", '<origin xyz="0 nan 0"/><axis')
    with pytest.raises(ModelError, match="joint 'j1': <origin xyz> must be finite"):
        load_robot(RobotSpec(urdf_text=text))


def test_model_files_must_be_regular(tmp_path: Path) -> None:
    """A URDF or DH path that is a FIFO or a device is refused unopened (exit 4, one line)."""
    import os

    fifo = tmp_path / "arm.urdf"
    os.mkfifo(fifo)
    with pytest.raises(ModelError, match="a FIFO"):
        load_robot(RobotSpec(urdf_path=fifo))
    zero = tmp_path / "arm.toml"
    zero.symlink_to("/dev/zero")
    with pytest.raises(ModelError, match="a character device"):
        load_robot(RobotSpec(dh_path=zero))


# --------------------------------------------------------------------------------------------
# model joints that the log does not publish

GRIPPER = """
  <joint name="gripper_slide" type="prismatic">
    <parent link="arm_ee_link"/><child link="gripper_finger"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="50" velocity="0.1"/>
  </joint>
  <link name="gripper_finger">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.3"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
</robot>"""


def _with_gripper(tmp_path: Path) -> Path:
    """ftaudit's LWA 4D with a one-finger gripper joint on its EE (no built-in's twin)."""
    text = lwa4d_urdf_path().read_text().replace("</robot>", GRIPPER)
    path = tmp_path / "lwa4d_gripper.urdf"
    path.write_text(text)
    return path


def test_unpublished_joints_beyond_the_published_ones_are_locked(tmp_path: Path) -> None:
    robot = load_robot(RobotSpec(urdf_path=_with_gripper(tmp_path)))
    arm = [f"arm_{i}_joint" for i in range(1, 8)]
    assert unpublished_joints(robot, arm) == {"gripper_slide": 0.0}
    assert unpublished_joints(robot, [*arm, "gripper_slide"]) == {}
    # a joint missing in the middle of the chain: the kinematics are unknown, nothing is locked
    assert unpublished_joints(robot, [j for j in arm if j != "arm_4_joint"]) == {}
    with pytest.raises(ModelError, match=r"\[robot\] locked_joints"):
        map_joints(robot, [j for j in arm if j != "arm_4_joint"])
    # nothing of the log is a model joint: not a gripper, a wrong model
    assert unpublished_joints(robot, ["a", "b"]) == {}


def test_analyze_locks_a_gripper_the_log_does_not_publish(tmp_path: Path) -> None:
    """A log of the arm's 7 joints, analysed with a URDF that also has a gripper joint: the
    gripper is locked at its neutral value with an info finding, and the analysis is the
    arm's (the finger's 0.3 kg carried at the EE)."""
    from typer.testing import CliRunner

    from ftaudit.cli import app

    runner = CliRunner()
    log = tmp_path / "arm.mcap"
    r = runner.invoke(app, ["simulate", str(log), "--robot", "lwa4d", "--duration", "1",
                            "--rate", "200", "--no-contacts", "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    out = tmp_path / "out"
    r = runner.invoke(app, ["analyze", str(log), "--robot", str(_with_gripper(tmp_path)),
                            "-o", str(out), "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["robot"]["dof"] == 7
    found = [f for f in s["findings"] if f["id"] == "model.locked_unpublished"]
    assert len(found) == 1 and "gripper_slide" in found[0]["message"]
    assert found[0]["severity"] == "info"
