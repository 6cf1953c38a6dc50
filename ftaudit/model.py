"""Robot models: built-in arms, URDF files or text, and Denavit–Hartenberg tables.

The model is a fixed-base ``pinocchio.Model``; pinocchio lives only here and in ``dynamics``.
Frames: ``F_0`` is the model's root (the URDF root link, or DH frame 0); ``F_b`` is the base F/T
sensor frame, and ``sensor_pose`` = ``T_0^b`` is the pose of ``F_0`` in ``F_b``.

Built-in robots (URDFs of example-robot-data, and those packaged in ``ftaudit/robots/``, each
naming its source, commit and licence in its header):

=======  ===  ==========================  ============================================
name     dof  EE frame                    notes
=======  ===  ==========================  ============================================
panda    7    ``panda_hand``              finger joints locked at 0 (hand on flange)
ur3      6    ``tool0``                   ur_description ``ur3_robot.urdf``
ur5      6    ``tool0``                   ur_description ``ur5_robot.urdf``
ur10     6    ``tool0``                   ur_description ``ur10_robot.urdf``
kinova   6    ``j2s6s200_end_effector``   the j2s6s200 (6-DOF) shipped by e-r-d 6.0,
                                          fingers are fixed joints there
xarm7    7    ``link_eef``                xarm_description ``xarm7.urdf``
z1       6    ``gripperStator``           gripper joint locked at 0
lwa4d    7    ``arm_ee_link``             ftaudit/robots/lwa4d.urdf, approximate inertia
fr3      7    ``fr3_hand``                Franka Research 3 with the Franka Hand
                                          (franka_description), fingers locked at 0;
                                          franka_ros/franka_ros2 names ``fr3_joint1..7``
iiwa14   7    ``iiwa_link_ee_kuka``       KUKA LBR iiwa 14 R820 (Drake's URDF), flange;
                                          approximate inertia
iiwa7    7    ``iiwa_link_ee``            KUKA LBR iiwa 7 R800 (iiwa_stack), flange;
                                          approximate inertia, placeholder limits
gen3     7    ``end_effector_link``       Kinova Gen3 7-DOF with vision module
                                          (ros_kortex), names ``joint_1..joint_7``
=======  ===  ==========================  ============================================

Both iiwa models use iiwa_stack's names (``iiwa_joint_1..iiwa_joint_7``, which Drake's models
keep), not kuka_experimental's ``joint_a1..joint_a7``. Both EE frames are the flange with link 7's
axes; a recorded URDF with those joints gets the first of them it has (Drake's
``iiwa_link_ee_kuka``, else iiwa_stack's ``iiwa_link_ee``). The FR3 has one built-in, with the
hand: an arm without one is best loaded from its own URDF (or the log's), whose flange
``fr3_link8`` is then the default EE.

DH tables (TOML, see :func:`load_dh_table` for the format) use standard (distal, Craig's
"classic") or modified (proximal, Craig) Denavit–Hartenberg parameters, chosen by the required
``convention`` key.

URDF joints of type ``continuous`` are read as ``revolute`` (joint angle q in rad, not the
(cos, sin) pair pinocchio would use), so that every model joint has one q, one v and one tau.
"""

from __future__ import annotations

import enum
import functools
import importlib.metadata
import math
import os
import re
import tempfile
import tomllib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ftaudit.errors import ModelError
from ftaudit.safe_read import read_text
from ftaudit.urdf_check import (
    MAX_INERTIA,
    MAX_LENGTH_M,
    MAX_MASS_KG,
    MAX_URDF_BYTES,
    MAX_URDF_ELEMENTS,
    check_body,
    check_inertial,
    check_joint,
    check_moving_mass,
    parse_urdf,
)
from ftaudit.validation import Choice, Flag, Invalid, Number, Rows, Table, Text, Vector, check

__all__ = [
    "ModelSource",
    "Payload",
    "RobotModel",
    "RobotSpec",
    "builtin_robots",
    "builtin_urdf_path",
    "effort_limits",
    "load_robot",
    "lwa4d_dh_path",
    "lwa4d_urdf_path",
    "map_joints",
    "middle_link_frame",
    "position_limits",
    "velocity_limits",
]

GRAVITY = 9.81  # m/s^2, the magnitude used for DH tables without a ``gravity`` key


class ModelSource(enum.Enum):
    """Where a robot model came from."""

    BUILTIN = "builtin"
    URDF = "urdf"
    LOG = "log"
    DH = "dh"


@dataclass(frozen=True)
class Payload:
    """A rigid payload on the EE frame.

    mass: kg; com: (3,) m in the EE frame; inertia: (3, 3) kg m^2 about the COM, EE-frame axes.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class RobotSpec:
    """What the user asked for: exactly one of ``name``, ``urdf_path``, ``urdf_text``, ``dh_path``.

    ee_frame: frame name (default: the robot's documented EE, else the last frame of the chain).
    locked_joints: joint name -> locked value (rad or m); merged over a built-in's defaults.
    sensor_pose: (4, 4) ``T_0^b``, pose of the robot base frame ``F_0`` in the sensor frame ``F_b``.
    """

    name: str | None = None
    urdf_path: Path | None = None
    urdf_text: str | None = None
    dh_path: Path | None = None
    ee_frame: str | None = None
    locked_joints: Mapping[str, float] = field(default_factory=dict)
    payload: Payload | None = None
    sensor_pose: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class RobotModel:
    """A loaded robot: joints in model (q) order, EE frame, sensor pose and the pinocchio model.

    ``pin_model`` is a fixed-base ``pinocchio.Model`` with locked joints removed and the payload
    merged into the EE's parent body; only ``model`` and ``dynamics`` touch it. ``inertia_notes``
    names the URDF links whose inertia breaks the triangle inequality (then
    ``approximate_inertia`` is set).
    """

    name: str
    source: ModelSource
    joint_names: tuple[str, ...]
    ee_frame: str
    approximate_inertia: bool
    sensor_pose: np.ndarray
    urdf: str | None
    pin_model: Any = field(repr=False, compare=False)
    inertia_notes: tuple[str, ...] = ()  # bodies whose inertia is not a rigid body's

    @property
    def dof(self) -> int:
        """Number of actuated (unlocked) joints."""
        return len(self.joint_names)


@dataclass(frozen=True)
class _Builtin:
    urdf: str  # path below example-robot-data's robots/ folder, or "ftaudit:<file>"
    ee_frame: str
    locked: Mapping[str, float] = field(default_factory=dict)
    approximate: bool = False


_BUILTINS: dict[str, _Builtin] = {
    "panda": _Builtin(
        "panda_description/urdf/panda.urdf",
        "panda_hand",
        {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    ),
    "ur3": _Builtin("ur_description/urdf/ur3_robot.urdf", "tool0"),
    "ur5": _Builtin("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "ur10": _Builtin("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "kinova": _Builtin("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "xarm7": _Builtin("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "z1": _Builtin("z1_description/urdf/z1.urdf", "gripperStator", {"jointGripper": 0.0}),
    "lwa4d": _Builtin("ftaudit:lwa4d.urdf", "arm_ee_link", approximate=True),
    "fr3": _Builtin(
        "ftaudit:fr3.urdf", "fr3_hand", {"fr3_finger_joint1": 0.0, "fr3_finger_joint2": 0.0}
    ),
    # iiwa14 before iiwa7: a recorded URDF with their joints is iiwa14's twin when it has
    # Drake's flange frame iiwa_link_ee_kuka, else iiwa7's (iiwa_stack's flange iiwa_link_ee)
    "iiwa14": _Builtin("ftaudit:iiwa14.urdf", "iiwa_link_ee_kuka", approximate=True),
    "iiwa7": _Builtin("ftaudit:iiwa7.urdf", "iiwa_link_ee", approximate=True),
    "gen3": _Builtin("ftaudit:gen3.urdf", "end_effector_link"),
}


APPROXIMATE_MARKER = "INERTIAS ARE APPROXIMATE"
"""A URDF whose text holds this phrase (as ftaudit's lwa4d.urdf does, also when it is recorded on
/robot_description by a simulated log) is reported as having approximate inertias."""


@functools.lru_cache(maxsize=1)
def _builtin_joint_sets() -> dict[tuple[str, ...], tuple[str, ...]]:
    """Joint names (model order, nothing locked) of each built-in URDF -> the built-ins with
    those joints, in ``_BUILTINS`` order."""
    out: dict[tuple[str, ...], tuple[str, ...]] = {}
    for name in _BUILTINS:
        path = builtin_urdf_path(name)
        m, _ = _model_from_urdf(_read_text(path, "URDF"), path.name)
        joints = tuple(m.names[1:])
        out[joints] = (*out.get(joints, ()), name)
    return out


def _matching_builtin(model: Any) -> str | None:
    """The built-in robot whose URDF has exactly this model's joints, if any; of several (ur3,
    ur5, ur10; iiwa14, iiwa7), the first whose EE frame the model has, else the first."""
    names = _builtin_joint_sets().get(tuple(model.names[1:]), ())
    frames = {f.name for f in model.frames}
    return next((n for n in names if _BUILTINS[n].ee_frame in frames), next(iter(names), None))


def builtin_robots() -> tuple[str, ...]:
    """Names accepted by ``RobotSpec(name=...)``."""
    return tuple(_BUILTINS)


def lwa4d_urdf_path() -> Path:
    """The packaged URDF of the SCHUNK LWA 4D (approximate inertias)."""
    return _package_file("lwa4d.urdf")


def lwa4d_dh_path() -> Path:
    """The packaged standard-DH table of the SCHUNK LWA 4D, equivalent to its URDF."""
    return _package_file("lwa4d_dh.toml")


def builtin_urdf_path(name: str) -> Path:
    """The URDF file of built-in robot ``name`` (packaged with ftaudit, or in
    example-robot-data's robots/ folder)."""
    b = _BUILTINS[name]
    if b.urdf.startswith("ftaudit:"):
        return _package_file(b.urdf.removeprefix("ftaudit:"))
    return _erd_robots_dir() / b.urdf


def _package_file(name: str) -> Path:
    return Path(str(resources.files("ftaudit").joinpath("robots", name)))


@functools.lru_cache(maxsize=1)
def _erd_robots_dir() -> Path:
    """example-robot-data's ``robots/`` folder, found from the installed distribution's files."""
    marker = "share/example-robot-data/robots/"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:
        raise ModelError(
            "built-in robots need the 'example-robot-data' package, which is not installed; "
            "install it or load the robot from a URDF file"
        ) from err
    for f in dist.files or ():
        s = f.as_posix()
        i = s.find(marker)
        if i >= 0:
            return Path(str(dist.locate_file(s[: i + len(marker)])))
    raise ModelError(
        f"example-robot-data {dist.version} has no '{marker}' folder; "
        "load the robot from a URDF file instead"
    )


@dataclass(frozen=True)
class _Source:
    """The model a spec names, before locking, EE and payload."""

    source: ModelSource
    model: Any
    name: str
    urdf: str | None
    locked: Mapping[str, float]
    default_ee: str | None
    approximate: bool
    notes: tuple[str, ...]


def _source_model(spec: RobotSpec) -> _Source:
    """Build the model of a spec's one source, with its default locked joints and EE frame."""
    locked: dict[str, float] = {}
    default_ee: str | None = None
    approximate = False
    urdf: str | None = None
    notes: tuple[str, ...] = ()
    if spec.name is not None:
        source = ModelSource.BUILTIN
        builtin = _BUILTINS.get(spec.name)
        if builtin is None:
            raise ModelError(
                f"unknown robot '{spec.name}'; built-in robots: {list(builtin_robots())}; "
                "or give a URDF file or a DH table"
            )
        path = builtin_urdf_path(spec.name)
        urdf = _read_text(path, "URDF")
        model, notes = _model_from_urdf(urdf, path.name)
        name = spec.name
        locked.update(builtin.locked)
        default_ee = builtin.ee_frame
        approximate = builtin.approximate
    elif spec.urdf_path is not None:
        source = ModelSource.URDF
        path = Path(spec.urdf_path)
        urdf = _read_text(path, "URDF")
        model, notes = _model_from_urdf(urdf, path.name)
        name = model.name or path.stem
    elif spec.urdf_text is not None:
        source = ModelSource.LOG
        urdf = spec.urdf_text
        model, notes = _model_from_urdf(urdf, "the URDF text (robot_description)")
        name = model.name or "robot"
    else:
        assert spec.dh_path is not None
        source = ModelSource.DH
        model, name, default_ee, approximate = load_dh_table(Path(spec.dh_path))
    if source in (ModelSource.URDF, ModelSource.LOG):
        twin = _matching_builtin(model)
        if twin is not None:
            # A URDF with a built-in's joints (e.g. a panda's, recorded by robot_state_publisher)
            # gets that built-in's defaults: its locked fingers and its EE frame, where it has
            # that frame (names like gen3's joint_1..joint_7 are common to other arms).
            locked.update(_BUILTINS[twin].locked)
            if any(f.name == _BUILTINS[twin].ee_frame for f in model.frames):
                default_ee = _BUILTINS[twin].ee_frame
    return _Source(source, model, name, urdf, locked, default_ee, approximate, notes)


def load_robot(spec: RobotSpec) -> RobotModel:
    """Build the fixed-base model a spec asks for: source, locked joints, EE, payload, pose."""
    given = {
        k: getattr(spec, k)
        for k in ("name", "urdf_path", "urdf_text", "dh_path")
        if getattr(spec, k) is not None
    }
    if len(given) != 1:
        raise ModelError(
            "a robot spec needs exactly one of name, urdf_path, urdf_text, dh_path; "
            f"got {sorted(given) or 'none'}"
        )
    sensor_pose = _check_pose(spec.sensor_pose)
    src = _source_model(spec)
    model, name, urdf = src.model, src.name, src.urdf
    locked = dict(src.locked)
    locked.update({str(k): float(v) for k, v in spec.locked_joints.items()})
    if locked:
        model = _lock_joints(model, locked, name)
    _check_joints(model, name)
    ee = spec.ee_frame or src.default_ee or _default_ee(model)
    ee_id = _frame_id(model, ee, name)
    if spec.payload is not None:
        _add_payload(model, ee_id, spec.payload, name)
    approximate = (
        src.approximate
        or bool(src.notes)
        or _placeholder_inertias(model)
        or (urdf is not None and APPROXIMATE_MARKER in urdf)
    )
    return RobotModel(
        name=name,
        source=src.source,
        joint_names=tuple(model.names[1:]),
        ee_frame=ee,
        approximate_inertia=approximate,
        sensor_pose=sensor_pose,
        urdf=urdf,
        pin_model=model,
        inertia_notes=src.notes,
    )


def map_joints(
    robot: RobotModel, log_names: Sequence[str], mapping: Mapping[str, str] | None = None
) -> np.ndarray:
    """Column index of each model joint in a log: ``log[:, idx[k]]`` holds model joint ``k``.

    mapping: log name -> model name, for logs whose names differ. Log joints that match no model
    joint (unknown, or locked in the model) are ignored, but every model joint must be found.
    Returns an int64 array (dof,).
    """
    mapping = mapping or {}
    log_names = list(log_names)
    column: dict[str, int] = {}
    for i, log_name in enumerate(log_names):
        model_name = mapping.get(log_name, log_name)
        if model_name in column:
            raise ModelError(
                f"log joints '{log_names[column[model_name]]}' and '{log_name}' both map to "
                f"model joint '{model_name}' of {robot.name}; fix the joint mapping"
            )
        column[model_name] = i
    missing = [j for j in robot.joint_names if j not in column]
    if missing:
        unused = [k for k in mapping if k not in log_names]
        hint = f"; mapping keys not in the log: {unused}" if unused else ""
        raise ModelError(
            f"model joints of {robot.name} not found in the log: {missing}; "
            f"model joints: {list(robot.joint_names)}; log joints: {log_names}{hint}; "
            "map log names to model names with [robot] joint_map in a cell file (-c FILE), or "
            "lock model joints that no log publishes with [robot] locked_joints"
        )
    return np.array([column[j] for j in robot.joint_names], dtype=np.int64)


def unpublished_joints(
    robot: RobotModel, log_names: Sequence[str], mapping: Mapping[str, str] | None = None
) -> dict[str, float]:
    """Model joints that no log joint names and beyond which none is named (a gripper's fingers
    published on another topic, or not at all): name -> the model's neutral value, to lock them
    there. Empty when every model joint is named, when none is, or when a joint that is not
    named carries one that is (then the arm's kinematics are unknown: :func:`map_joints` says
    which)."""
    mapping = mapping or {}
    named = {mapping.get(n, n) for n in log_names}
    model = robot.pin_model
    ids = range(1, model.njoints)
    if not any(model.names[j] in named for j in ids):
        return {}
    neutral = pin.neutral(model)
    out: dict[str, float] = {}
    for j in ids:
        if model.names[j] in named:
            continue
        if any(model.names[k] in named for k in model.subtrees[j]):
            return {}
        out[str(model.names[j])] = float(neutral[model.joints[j].idx_q])
    return out


def position_limits(robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Joint position limits (lower, upper), (dof,) rad or m; +-inf where the joint has none."""
    lo = np.array(robot.pin_model.lowerPositionLimit, dtype=np.float64)
    hi = np.array(robot.pin_model.upperPositionLimit, dtype=np.float64)
    none = (np.abs(lo) >= 1e8) | (np.abs(hi) >= 1e8) | (lo >= hi)
    return np.where(none, -np.inf, lo), np.where(none, np.inf, hi)


def velocity_limits(robot: RobotModel) -> np.ndarray:
    """Joint speed limits, (dof,) rad/s or m/s; inf where the description gives none (0)."""
    v = np.array(robot.pin_model.velocityLimit, dtype=np.float64)
    return np.where(v > 0, v, np.inf)


def effort_limits(robot: RobotModel) -> np.ndarray:
    """Joint effort limits, (dof,) N m or N; inf where the description gives none (0)."""
    e = np.array(robot.pin_model.effortLimit, dtype=np.float64)
    return np.where(e > 0, e, np.inf)


def link_frames(robot: RobotModel) -> tuple[str, ...]:
    """The body frame of the link each joint moves, in joint (q) order."""
    model = robot.pin_model
    out = []
    for jid in range(1, robot.dof + 1):
        frames = [f for f in model.frames if f.parentJoint == jid]
        bodies = [f for f in frames if f.type == pin.FrameType.BODY]
        out.append(str((bodies or frames)[0].name))
    return tuple(out)


def link_midpoints(robot: RobotModel) -> tuple[tuple[str, np.ndarray], ...]:
    """Contact points along the chain: for each link, the middle of its segment to the next joint
    (or to the EE frame for the last link), in the link frame's local coordinates (m)."""
    m = robot.pin_model
    frames = link_frames(robot)
    out = []
    for k, name in enumerate(frames):
        here = m.frames[_frame_id(m, name, robot.name)].placement
        if k + 1 < robot.dof:
            nxt = m.jointPlacements[k + 2]  # placement of joint k+2 in joint k+1's frame
        else:
            # a frame name may be both a joint's and a body's (z1's gripperStator): the body's
            nxt = m.frames[_frame_id(m, robot.ee_frame, robot.name)].placement
        mid = here.actInv(nxt).translation / 2.0
        out.append((name, np.array(mid, dtype=float)))
    return tuple(out)


def middle_link_frame(robot: RobotModel) -> str:
    """A body frame half-way along the chain (on joint ceil(dof/2)), for mid-link contacts."""
    return link_frames(robot)[(robot.dof + 1) // 2 - 1]


# --------------------------------------------------------------------------------------------
# URDF


def _read_text(path: Path, what: str) -> str:
    if not path.exists():
        raise ModelError(f"{what} file '{path}' does not exist")
    return read_text(path, f"{what} file", limit=MAX_URDF_BYTES, error=ModelError)


def _model_from_urdf(text: str, origin: str) -> tuple[Any, tuple[str, ...]]:
    """Check a URDF's structure and values (for a useful message), then let pinocchio build it.
    Returns the model and the notes on its inertias (urdf_check.check_inertial)."""
    root = parse_urdf(text, origin)
    links = {link.get("name") for link in root.findall("link")}
    if not links:
        raise ModelError(f"{origin} has no <link> elements")
    notes = tuple(n for link in root.findall("link") if (n := check_inertial(link, origin)))
    for joint in root.findall("joint"):
        check_joint(joint, links, origin)
    check_moving_mass(root, origin)
    return _build_from_xml(ET.tostring(root, encoding="unicode"), origin), notes


def _build_from_xml(xml: str, origin: str) -> Any:
    """pinocchio's model of a checked URDF; anything urdfdom prints on stderr (its errors and
    warnings go there, not to an exception) or warns in Python is a ModelError."""
    failed: Exception | None = None
    with tempfile.TemporaryFile() as err_file, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        saved = os.dup(2)
        try:
            os.dup2(err_file.fileno(), 2)
            model = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as err:
            failed = err
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        err_file.seek(0)
        printed = err_file.read(4096).decode("utf-8", errors="replace")
    said = [ln.strip() for ln in printed.splitlines() if ln.strip() and not ln.startswith(" ")]
    said += [f"{w.category.__name__}: {w.message}" for w in caught]
    if said:
        more = f" (and {len(said) - 1} more)" if len(said) > 1 else ""
        raise ModelError(
            f"{origin}: the URDF parser reported {said[0][:200]!r}{more}; fix the robot description"
        ) from failed
    if failed is not None:
        raise ModelError(f"{origin}: pinocchio cannot build a model from it: {failed}") from failed
    return model


# --------------------------------------------------------------------------------------------
# DH tables

_PI_EXPR = re.compile(  # "[-][k*]pi[/m]"
    r"^\s*([+-])?\s*(\d+(?:\.\d*)?|\.\d+)?\s*\*?\s*pi\s*(?:/\s*(\d+(?:\.\d*)?))?\s*$"
)


def load_dh_table(path: Path) -> tuple[Any, str, str, bool]:
    """Build a pinocchio model from a DH table (TOML). Returns (model, name, ee_frame, approximate).

    Format::

        name = "myarm"                 # optional, default: the file stem
        convention = "standard"        # required: "standard" (distal) or "modified" (proximal)
        gravity = [0, 0, -9.81]        # optional, m/s^2 in F_0
        approximate_inertia = false    # optional: mark the inertias as placeholders
        [[joint]]                      # one per joint i = 1..n, base to tip; holds link i too
        name = "joint_1"               # optional, default "joint_<i>"
        link = "link_1"                # optional name of DH frame i (a BODY frame), "link_<i>"
        type = "revolute"              # "revolute" | "prismatic"
        d = 0.24                       # m
        theta = 0.0                    # rad, offset added to q_i (revolute)
        a = 0.0                        # m
        alpha = "-pi/2"                # rad; angles may be numbers or "[-][k*]pi[/m]" strings
        lower = -3.1                   # optional limits, effort, velocity
        mass = 3.6                     # kg, link i
        com = [0, 0.075, 0]            # m, link i's COM in DH frame i
        inertia = [ixx, iyy, izz, ixy, ixz, iyz]   # kg m^2 about the COM, DH frame i axes
        [tool]                         # optional: EE frame relative to DH frame n
        name = "tool"
        xyz = [0, 0, 0]
        rpy = [0, 0, 0]                # rad, URDF convention (R = Rz(y) Ry(p) Rx(r))

    Standard DH (frame i at the distal end of link i, joint i turns about z_{i-1}):
    ``T_i^{i-1} = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.
    Modified DH (frame i on joint i's axis): ``T_i^{i-1} = Rx(alpha_i) Tx(a_i) Rz(theta_i + q_i)
    Tz(d_i)``, i.e. row i holds Craig's ``alpha_{i-1}, a_{i-1}, theta_i, d_i``.
    A prismatic joint adds q_i to d_i instead. Frame 0 is the robot base frame F_0.
    """
    fname = path.name
    text = _read_text(path, "DH table")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ModelError(f"DH table '{fname}' is not valid TOML: {err}") from err
    except RecursionError as err:
        raise ModelError(f"DH table '{fname}' nests arrays too deeply to parse") from err

    def bad(msg: str) -> ModelError:
        return ModelError(f"DH table '{fname}': {msg}")

    table = check(raw, _DH_SCHEMA, bad)
    name = table.get("name", path.stem)
    model = pin.Model()
    model.name = name
    model.gravity = pin.Motion(np.array(table.get("gravity", (0.0, 0.0, -GRAVITY))), np.zeros(3))
    parent = 0
    prev = pin.SE3.Identity()  # standard DH: frame i-1 relative to the parent joint's frame
    approximate = table.get("approximate_inertia", False)
    for i, row in enumerate(table["joint"], start=1):
        parent, prev, note = _add_dh_joint(model, parent, prev, i, row, table["convention"], bad)
        approximate = approximate or note is not None
    tool = table.get("tool", {})
    tool_name = tool.get("name", "tool")
    xyz, rpy = (np.array(tool.get(k, (0.0, 0.0, 0.0))) for k in ("xyz", "rpy"))
    tool_pose = prev * pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)
    try:
        model.addFrame(pin.Frame(tool_name, parent, tool_pose, pin.FrameType.OP_FRAME))
    except (ValueError, RuntimeError) as err:
        raise bad(f"tool frame '{tool_name}': pinocchio rejected it: {err}") from err
    return model, name, tool_name, approximate


def _add_dh_joint(
    model: Any, parent: int, prev: Any, i: int, row: dict[str, Any], convention: str, bad: Any
) -> tuple[int, Any, str | None]:
    """Add DH row i (checked) to the model: joint i on ``parent`` and link i's body and frame.
    Returns the new joint id, DH frame i in it (the next row's ``prev``) and the body's note
    (urdf_check.check_body)."""
    jname = row.get("name", f"joint_{i}")
    where = f"joint[{i}] ('{jname}')"
    ixx, iyy, izz, ixy, ixz, iyz = row["inertia"]
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    try:
        note = check_body(row["mass"], inertia, where)
    except ModelError as err:
        raise bad(str(err).removesuffix("; fix the robot description")) from None
    body = pin.Inertia(row["mass"], np.array(row["com"]), inertia)
    d, theta, a, alpha = (row[k] for k in ("d", "theta", "a", "alpha"))
    rz = pin.SE3(_rot("z", theta), np.zeros(3))
    tz = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
    tx = pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
    rx = pin.SE3(_rot("x", alpha), np.zeros(3))
    if convention == "standard":
        placement = prev  # joint i turns about z_{i-1}
        link = rz * tz * tx * rx  # DH frame i in joint i's frame
    else:
        placement = rx * tx * rz * tz  # joint i's frame = DH frame i
        link = pin.SE3.Identity()
    jmodel = pin.JointModelRZ() if row["type"] == "revolute" else pin.JointModelPZ()
    limits = [
        np.array([row.get(k, default)])
        for k, default in (("effort", 0.0), ("velocity", 0.0), ("lower", -1e9), ("upper", 1e9))
    ]
    try:
        jid = model.addJoint(parent, jmodel, placement, jname, *limits)
        model.appendBodyToJoint(jid, link.act(body), pin.SE3.Identity())
        model.addJointFrame(jid, -1)
        model.addBodyFrame(row.get("link", f"link_{i}"), jid, link, -1)
    except (ValueError, RuntimeError) as err:
        raise bad(f"{where}: pinocchio rejected it: {err}") from err
    return jid, link, note


class _Angle:
    """A finite angle or length: a number, or a "[-][k*]pi[/m]" string."""

    expected = 'a finite number or like "-pi/2"'

    def convert(self, value: Any) -> float:
        number: float | None = None
        if isinstance(value, int | float) and not isinstance(value, bool):
            number = float(value) if abs(value) <= 1e300 else None
        elif isinstance(value, str) and len(value) <= 40:
            try:
                number = float(value)
            except ValueError:
                m = _PI_EXPR.match(value)
                if m and float(m.group(3) or 1.0) != 0:
                    sign = -1.0 if m.group(1) == "-" else 1.0
                    number = sign * float(m.group(2) or 1.0) * math.pi / float(m.group(3) or 1.0)
        if number is None or not math.isfinite(number):
            raise Invalid(self.expected)
        return number


_ANGLE = _Angle()
_DH_ROW = Table(
    {
        "name": Text(),
        "link": Text(),
        "type": Choice(("revolute", "prismatic")),
        **{k: _ANGLE for k in ("d", "theta", "a", "alpha", "lower", "upper")},
        "effort": Number(ge=0),
        "velocity": Number(ge=0),
        "mass": Number(ge=0, le=MAX_MASS_KG, unit="kg"),
        "com": Vector(3, Number(ge=-MAX_LENGTH_M, le=MAX_LENGTH_M)),
        "inertia": Vector(6, Number(ge=-MAX_INERTIA, le=MAX_INERTIA)),
    },
    required=frozenset({"type", "d", "theta", "a", "alpha", "mass", "com", "inertia"}),
)
_DH_SCHEMA = Table(
    {
        "name": Text(),
        "convention": Choice(("standard", "modified")),
        "gravity": Vector(3),
        "approximate_inertia": Flag(),
        "joint": Rows(_DH_ROW, MAX_URDF_ELEMENTS),
        "tool": Table({"name": Text(), "xyz": Vector(3), "rpy": Vector(3)}),
    },
    required=frozenset({"convention", "joint"}),
)


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# Model editing and checks


def _lock_joints(model: Any, locked: Mapping[str, float], name: str) -> Any:
    q_ref = pin.neutral(model)
    ids = []
    for jname, value in locked.items():
        if not model.existJointName(jname):
            raise ModelError(
                f"cannot lock joint '{jname}': {name} has no such joint; "
                f"joints: {list(model.names[1:])}"
            )
        jid = model.getJointId(jname)
        joint = model.joints[jid]
        if joint.nq != 1:
            raise ModelError(
                f"cannot lock joint '{jname}' of {name}: it has {joint.nq} coordinates"
            )
        q_ref[joint.idx_q] = value
        ids.append(jid)
    try:
        return pin.buildReducedModel(model, ids, q_ref)
    except (ValueError, RuntimeError) as err:
        raise ModelError(f"cannot lock joints {list(locked)} of {name}: {err}") from err


def _check_joints(model: Any, name: str) -> None:
    if model.njoints < 2:
        raise ModelError(f"{name} has no movable joints")
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq != 1 or joint.nv != 1:
            raise ModelError(
                f"joint '{model.names[jid]}' of {name} is a {joint.shortname()} with "
                f"nq={joint.nq}, nv={joint.nv}; ftaudit supports 1-DOF joints only"
            )


def _default_ee(model: Any) -> str:
    """The last BODY (else any) frame on the last joint: the tip of a serial chain."""
    tip = model.njoints - 1
    frames = [f for f in model.frames if f.parentJoint == tip]
    bodies = [f for f in frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
    return str((bodies or frames)[-1].name)


def _frame_id(model: Any, frame: str, name: str) -> int:
    """Index of a frame by name; a BODY/OP frame wins over a JOINT frame of the same name."""
    matches = [i for i, f in enumerate(model.frames) if f.name == frame]
    if not matches:
        names = [f.name for f in model.frames if f.type != pin.FrameType.JOINT]
        raise ModelError(f"{name} has no frame '{frame}'; frames: {names}")
    rank = {pin.FrameType.BODY: 0, pin.FrameType.OP_FRAME: 1, pin.FrameType.FIXED_JOINT: 2}
    return min(matches, key=lambda i: (rank.get(model.frames[i].type, 3), i))


def _add_payload(model: Any, ee_id: int, payload: Payload, name: str) -> None:
    """Merge the payload into the EE's parent body, at the EE frame placement."""
    mass = float(payload.mass)
    com = np.asarray(payload.com, dtype=np.float64)
    inertia = np.asarray(payload.inertia, dtype=np.float64)
    if not (math.isfinite(mass) and mass >= 0):
        raise ModelError(f"payload mass must be a finite number >= 0 kg, found {payload.mass}")
    if com.shape != (3,) or inertia.shape != (3, 3):
        raise ModelError(
            f"payload com must be (3,) and inertia (3, 3); found {com.shape} and {inertia.shape}"
        )
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
        raise ModelError("payload com and inertia must be finite")
    symmetric = np.allclose(inertia, inertia.T, atol=1e-12)
    if not symmetric or np.linalg.eigvalsh(inertia).min() < -1e-12:
        raise ModelError("payload inertia must be symmetric positive semi-definite (kg m^2)")
    frame = model.frames[ee_id]
    if frame.parentJoint == 0:
        raise ModelError(
            f"EE frame '{frame.name}' of {name} is on the fixed base; no payload there"
        )
    body = pin.Inertia(mass, com, inertia)
    jid = frame.parentJoint
    model.inertias[jid] = model.inertias[jid] + frame.placement.act(body)


def _placeholder_inertias(model: Any) -> bool:
    """True when all moving bodies carry the same mass (a typical placeholder description)."""
    masses = [model.inertias[j].mass for j in range(1, model.njoints)]
    return len(masses) >= 2 and max(masses) - min(masses) <= 1e-9 * max(1.0, max(masses))


def _check_pose(pose: Any) -> np.ndarray:
    try:
        T = np.array(pose, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ModelError(f"sensor_pose must be a 4x4 homogeneous transform: {err}") from err
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ModelError(f"sensor_pose must be a finite 4x4 transform, found shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
        or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        or np.linalg.det(R) < 0
    ):
        raise ModelError(
            "sensor_pose must be a homogeneous transform (rotation with det +1, last row 0 0 0 1)"
        )
    return np.ascontiguousarray(T)


# --------------------------------------------------------------------------------------------
# Link inertial parameters (identification, ftaudit.identify; perturbed simulation)


def body_links(robot: RobotModel) -> tuple[str, ...]:
    """The URDF link of each moving body, model joint order: the joint's child link (the first
    BODY frame on the joint). Links fixed to it (and locked joints' links) are merged into it."""
    model = robot.pin_model
    out = []
    for j in range(1, model.njoints):
        bodies = [
            f.name for f in model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY
        ]
        out.append(bodies[0] if bodies else model.names[j])
    return tuple(out)


def body_parameters(robot: RobotModel) -> np.ndarray:
    """(dof, 10) dynamic parameters of each moving body (pinocchio order ``m, mcx, mcy, mcz,
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz``; kg, kg m, kg m^2 about the joint origin, joint frame)."""
    model = robot.pin_model
    return np.array(
        [np.asarray(model.inertias[j].toDynamicParameters()) for j in range(1, model.njoints)]
    ).reshape(robot.dof, 10)


def with_body_parameters(robot: RobotModel, pi: np.ndarray) -> RobotModel:
    """A copy of the robot whose moving bodies have the dynamic parameters pi (dof, 10)."""
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (robot.dof, 10) or not np.all(np.isfinite(pi)):
        raise ModelError(
            f"body parameters must be a finite ({robot.dof}, 10) array, found {pi.shape}"
        )
    model = robot.pin_model.copy()
    for j in range(1, model.njoints):
        model.inertias[j] = pin.Inertia.FromDynamicParameters(pi[j - 1])
    return RobotModel(
        name=robot.name,
        source=robot.source,
        joint_names=robot.joint_names,
        ee_frame=robot.ee_frame,
        approximate_inertia=robot.approximate_inertia,
        sensor_pose=robot.sensor_pose,
        urdf=robot.urdf,
        pin_model=model,
    )


def urdf_with_inertias(robot: RobotModel, pi: np.ndarray, note: str = "") -> str:
    """The robot's URDF with each moving body's ``<inertial>`` replaced by pi (dof, 10).

    A body's parameters go to its joint's child link (the URDF joint frame is the child link's
    frame, where pinocchio keeps the body); links merged into the body (fixed joints, locked
    joints) lose their ``<inertial>``, since the body already holds them. Every body must be
    physically consistent (positive mass, inertia about the COM positive semi-definite).
    ``note`` becomes an XML comment at the top. The APPROXIMATE_MARKER comment of the input is
    not kept (comments are dropped).
    """
    if robot.urdf is None:
        raise ModelError(
            f"{robot.name} was built from a DH table: no URDF to write the identified inertias "
            "into; give the robot as a URDF"
        )
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (robot.dof, 10):
        raise ModelError(f"body parameters must be ({robot.dof}, 10), found {pi.shape}")
    root = ET.fromstring(robot.urdf)
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list[str]] = {}
    for joint in root.findall("joint"):
        p, c = joint.find("parent"), joint.find("child")
        if p is not None and c is not None:
            children.setdefault(str(p.get("link")), []).append(str(c.get("link")))
    joint_child = {
        j.get("name"): str(c.get("link"))
        for j in root.findall("joint")
        if (c := j.find("child")) is not None
    }
    moving = set(robot.joint_names)
    targets = {}
    for k, jname in enumerate(robot.joint_names):
        child = joint_child.get(jname)
        if child is None or child not in links:
            raise ModelError(f"URDF of {robot.name} has no joint '{jname}' with a child link")
        targets[child] = pi[k]
    merged: set[str] = set()
    child_joint = {v: k for k, v in joint_child.items()}
    for target in targets:
        stack = list(children.get(target, []))
        while stack:
            name = stack.pop()
            if child_joint.get(name) in moving:
                continue
            merged.add(name)
            stack += children.get(name, [])
    for name in merged:
        for inertial in links[name].findall("inertial"):
            links[name].remove(inertial)
    for name, p in targets.items():
        body = pin.Inertia.FromDynamicParameters(p)
        mass, com, Ic = float(body.mass), np.asarray(body.lever), np.asarray(body.inertia)
        if not (mass > 0 and np.linalg.eigvalsh(0.5 * (Ic + Ic.T)).min() >= -1e-12):
            raise ModelError(
                f"identified body '{name}' is not physically consistent (mass {mass:.4g} kg, "
                "inertia not positive semi-definite); cannot write it as a URDF"
            )
        element = links[name]
        for old in element.findall("inertial"):
            element.remove(old)
        inertial = ET.Element("inertial")
        ET.SubElement(
            inertial, "origin", {"xyz": " ".join(f"{x:.17g}" for x in com), "rpy": "0 0 0"}
        )
        ET.SubElement(inertial, "mass", {"value": f"{mass:.17g}"})
        keys = (("ixx", 0, 0), ("ixy", 0, 1), ("ixz", 0, 2), ("iyy", 1, 1), ("iyz", 1, 2))
        attrs = {k: f"{Ic[i, j]:.17g}" for k, i, j in keys} | {"izz": f"{Ic[2, 2]:.17g}"}
        ET.SubElement(inertial, "inertia", attrs)
        element.insert(0, inertial)
    ET.indent(root)
    text = ET.tostring(root, encoding="unicode")
    head = '<?xml version="1.0"?>\n'
    if note:
        head += "<!--\n  " + note.replace("--", "- -").replace("\n", "\n  ") + "\n-->\n"
    return head + text + "\n"


def builtins_with_joints(names: Sequence[str]) -> tuple[str, ...]:
    """The built-in robots whose joints, less the ones they lock by default (fingers), are all
    among ``names`` (a log's joint names), in ``builtin_robots()`` order."""
    have = set(names)
    out = []
    for joints, robots in _builtin_joint_sets().items():
        for name in robots:
            if {j for j in joints if j not in _BUILTINS[name].locked} <= have:
                out.append(name)
    return tuple(n for n in _BUILTINS if n in out)
