"""A MuJoCo scene built from a URDF's own text: the independent engine of the calibration suite.

The URDF is read with ``xml.etree`` (not through pinocchio or ftaudit's model): every link
becomes a body placed by its parent joint's origin, every revolute joint a hinge, every fixed or
locked joint a weld (a body without a joint), every ``<inertial>`` the body's inertial. The
robot stands on a mounting plate welded to the world; a force and a torque sensor on the plate's
top site read what the plate passes to the world, which is the wrench of robot-plus-plate on the
mount with the opposite sign (the engine reports the force of the child on the parent in the
site frame; the plate's weight is a constant part of it, as a real sensor's flange is).

Collision geometry is what a scenario adds: a sphere on a link that can touch an obstacle, and
on request every link's own URDF ``<collision>`` geometry (meshes and primitives). The links'
geoms carry no mass (the inertials come from the URDF alone) and never touch each other; they
touch the obstacles only when asked, else they are there for the engine's ray casts.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

BODY = "link:"  # prefix of the bodies' names (a URDF link may be called "world")
GEOM = "collision:"  # prefix of the links' collision geoms' names: "collision:<link>:<i>"
LINK_GROUP = 3  # the geom group of the links' collision geoms (probes and obstacles are in 0)
ERD_PACKAGE = "package://example-robot-data/robots/"
PLATE_MASS = 0.4  # kg, the sensor's tool-side flange under the robot
PLATE_THICKNESS = 0.02  # m; its centre of mass sits this far / 2 below the sensor site


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str  # "revolute" | "continuous" | "prismatic" | "fixed"
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float


@dataclass(frozen=True)
class Inertial:
    mass: float
    xyz: np.ndarray
    rpy: np.ndarray
    inertia: np.ndarray  # 3x3 in the inertial frame


@dataclass(frozen=True)
class Collision:
    """One ``<collision>`` of a link, in the link frame at ``xyz``/``rpy``; ``size`` is the URDF's:
    mesh: its scale, box: the full sides, cylinder: radius and length, sphere: radius (m)."""

    kind: str  # "mesh" | "box" | "cylinder" | "sphere"
    xyz: np.ndarray
    rpy: np.ndarray
    size: tuple[float, ...]
    filename: str = ""  # the mesh's URI as the URDF writes it


@dataclass(frozen=True)
class Urdf:
    name: str
    root: str
    joints: tuple[Joint, ...]
    inertials: dict[str, Inertial]
    moving: tuple[str, ...]  # joint names that move (model order: depth-first from the root)
    collisions: dict[str, tuple[Collision, ...]] = field(default_factory=dict)


def _vec(el: ET.Element | None, attr: str, default: str = "0 0 0") -> np.ndarray:
    text = default if el is None else el.get(attr, default)
    return np.array([float(x) for x in text.split()])


def _collision(el: ET.Element) -> Collision | None:
    """A ``<collision>`` element's geometry (None when it has none the engine can build)."""
    origin, geometry = el.find("origin"), el.find("geometry")
    shape = None if geometry is None else next(iter(geometry), None)
    if shape is None:
        return None
    xyz, rpy = _vec(origin, "xyz"), _vec(origin, "rpy")
    if shape.tag == "mesh":
        scale = tuple(float(x) for x in _vec(shape, "scale", "1 1 1"))
        return Collision("mesh", xyz, rpy, scale, shape.get("filename", ""))
    if shape.tag == "box":
        return Collision("box", xyz, rpy, tuple(float(x) for x in _vec(shape, "size")))
    if shape.tag == "cylinder":
        size = (float(shape.get("radius", "0")), float(shape.get("length", "0")))
        return Collision("cylinder", xyz, rpy, size)
    if shape.tag == "sphere":
        return Collision("sphere", xyz, rpy, (float(shape.get("radius", "0")),))
    return None


def read_urdf(text: str, locked: tuple[str, ...] = ()) -> Urdf:
    """The kinematic tree, the inertials and the collision geometry of a URDF; ``locked`` joints
    become fixed."""
    robot = ET.fromstring(text)
    inertials: dict[str, Inertial] = {}
    collisions: dict[str, tuple[Collision, ...]] = {}
    for link in robot.findall("link"):
        shapes = tuple(c for c in map(_collision, link.findall("collision")) if c is not None)
        if shapes:
            collisions[link.get("name", "")] = shapes
        el = link.find("inertial")
        if el is None:
            continue
        i = el.find("inertia")
        assert i is not None
        g = {k: float(i.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array(
            [
                [g["ixx"], g["ixy"], g["ixz"]],
                [g["ixy"], g["iyy"], g["iyz"]],
                [g["ixz"], g["iyz"], g["izz"]],
            ]
        )
        mass = el.find("mass")
        assert mass is not None
        origin = el.find("origin")
        inertials[link.get("name", "")] = Inertial(
            float(mass.get("value", "0")), _vec(origin, "xyz"), _vec(origin, "rpy"), inertia
        )
    joints = []
    for el in robot.findall("joint"):
        origin, axis, limit = el.find("origin"), el.find("axis"), el.find("limit")
        kind = el.get("type", "fixed")
        if el.get("name") in locked:
            kind = "fixed"
        parent, child = el.find("parent"), el.find("child")
        assert parent is not None and child is not None
        joints.append(
            Joint(
                name=el.get("name", ""),
                kind=kind,
                parent=parent.get("link", ""),
                child=child.get("link", ""),
                xyz=_vec(origin, "xyz"),
                rpy=_vec(origin, "rpy"),
                axis=_vec(axis, "xyz", "1 0 0"),
                lower=float(limit.get("lower", "-3.14")) if limit is not None else -3.14,
                upper=float(limit.get("upper", "3.14")) if limit is not None else 3.14,
                velocity=float(limit.get("velocity", "1")) if limit is not None else 1.0,
            )
        )
    children = {j.child for j in joints}
    roots = [
        link.get("name", "") for link in robot.findall("link") if link.get("name") not in children
    ]
    assert len(roots) == 1, roots
    by_parent: dict[str, list[Joint]] = {}
    for j in joints:
        by_parent.setdefault(j.parent, []).append(j)
    order: list[str] = []

    def walk(link: str) -> None:
        for j in by_parent.get(link, []):
            if j.kind != "fixed":
                order.append(j.name)
            walk(j.child)

    walk(roots[0])
    return Urdf(
        robot.get("name", "robot"), roots[0], tuple(joints), inertials, tuple(order), collisions
    )


def _quat(rpy: np.ndarray) -> str:
    """URDF rpy (fixed axes x, y, z) as a MuJoCo quaternion "w x y z"."""
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"


def _f(v: np.ndarray) -> str:
    return " ".join(f"{x:.17g}" for x in v)


@dataclass(frozen=True)
class Extras:
    """What a scenario adds to the robot: sites, contact spheres on links (probes), compliant
    spheres fixed in the world (obstacles) that the probes touch, and the links' own collision
    geometry (``link_geoms``; the obstacles touch it too when ``link_contacts``)."""

    sites: dict[str, tuple[str, tuple[float, float, float]]] = field(default_factory=dict)
    probes: tuple[tuple[str, str, tuple[float, float, float]], ...] = ()  # name, link, position
    probe_radius: float = 0.01
    obstacles: tuple[tuple[str, tuple[float, ...], float, float], ...] = ()
    # name, centre (world), radius, the contact's time constant (s; its stiffness)
    link_geoms: bool = False
    link_contacts: bool = False


def mesh_file(uri: str) -> Path:
    """The file of a collision mesh's URI: example-robot-data's ``package://`` URIs against its
    installed robots folder, ``file://`` and absolute paths as they are."""
    from ftaudit import model

    if uri.startswith(ERD_PACKAGE):
        path = model._erd_robots_dir() / uri.removeprefix(ERD_PACKAGE)
    else:
        path = Path(uri.removeprefix("file://"))
    if not path.is_absolute() or not path.is_file():
        raise FileNotFoundError(
            f"collision mesh {uri!r} not found (looked for {path}); the engine resolves "
            f"{ERD_PACKAGE}... and absolute paths"
        )
    return path


def _link_geoms(urdf: Urdf, extras: Extras) -> tuple[str, dict[str, str]]:
    """The ``<asset>`` of the links' meshes and each link's collision geoms (MJCF text).

    The geoms are massless (``inertiafromgeom="false"`` keeps the URDF's inertials anyway) and
    of contype 2, conaffinity 0: no two links touch, the probes (conaffinity 0) never touch a
    link, and the obstacles (contype 0) touch one only when their conaffinity has bit 2."""
    meshes: dict[tuple[str, tuple[float, ...]], str] = {}
    geoms: dict[str, str] = {}
    if not extras.link_geoms:
        return "", geoms
    for link, shapes in urdf.collisions.items():
        out = ""
        for i, c in enumerate(shapes):
            if c.kind == "mesh":
                key = (str(mesh_file(c.filename)), c.size)
                mesh = meshes.setdefault(key, f"mesh{len(meshes)}")
                shape = f'type="mesh" mesh="{mesh}"'
            elif c.kind == "box":
                shape = f'type="box" size="{_f(np.array(c.size) / 2)}"'
            elif c.kind == "cylinder":
                shape = f'type="cylinder" size="{c.size[0]:.17g} {c.size[1] / 2:.17g}"'
            else:
                shape = f'type="sphere" size="{c.size[0]:.17g}"'
            out += (
                f'<geom name="{GEOM}{link}:{i}" {shape} pos="{_f(c.xyz)}" quat="{_quat(c.rpy)}" '
                f'group="{LINK_GROUP}" contype="2" conaffinity="0" mass="0"/>'
            )
        geoms[link] = out
    asset = "".join(
        f'<mesh name="{name}" file="{file}" scale="{_f(np.array(scale))}" inertia="shell"/>'
        for (file, scale), name in meshes.items()
    )
    return f"<asset>{asset}</asset>" if asset else "", geoms


def mjcf(urdf: Urdf, timestep: float, extras: Extras = Extras()) -> str:
    """MJCF text of the robot on its plate (RK4 at ``timestep`` s, one motor per moving joint)."""
    by_parent: dict[str, list[Joint]] = {}
    for j in urdf.joints:
        by_parent.setdefault(j.parent, []).append(j)

    def inertial(link: str) -> str:
        i = urdf.inertials.get(link)
        if i is None or i.mass <= 0:
            return ""
        R = Rotation.from_euler("xyz", i.rpy).as_matrix()
        Ic = R @ i.inertia @ R.T  # in the body frame, about the COM
        full = np.array([Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]])
        return f'<inertial pos="{_f(i.xyz)}" mass="{i.mass:.17g}" fullinertia="{_f(full)}"/>'

    asset, geoms = _link_geoms(urdf, extras)

    def extras_of(link: str) -> str:
        out = geoms.get(link, "")
        for name, lk, pos in extras.probes:
            if lk == link:
                out += (
                    f'<geom name="{name}" type="sphere" size="{extras.probe_radius}" '
                    f'pos="{_f(np.array(pos))}" contype="1" conaffinity="0"/>'
                )
        for name, (lk, pos) in extras.sites.items():
            if lk == link:
                out += f'<site name="{name}" pos="{_f(np.array(pos))}"/>'
        return out

    def body(j: Joint) -> str:
        inner = inertial(j.child) + extras_of(j.child)
        if j.kind in ("revolute", "continuous"):
            inner = f'<joint name="{j.name}" type="hinge" axis="{_f(j.axis)}"/>' + inner
        elif j.kind == "prismatic":
            inner = f'<joint name="{j.name}" type="slide" axis="{_f(j.axis)}"/>' + inner
        inner += "".join(body(c) for c in by_parent.get(j.child, []))
        return (
            f'<body name="{BODY}{j.child}" pos="{_f(j.xyz)}" quat="{_quat(j.rpy)}">{inner}</body>'
        )

    root = urdf.root
    robot = (
        f'<body name="{BODY}{root}" pos="0 0 0">{inertial(root)}{extras_of(root)}'
        + "".join(body(c) for c in by_parent.get(root, []))
        + "</body>"
    )
    plate_i = PLATE_MASS * PLATE_THICKNESS**2 / 6
    plate = (
        f'<body name="mount_plate" pos="0 0 0">'
        f'<inertial pos="0 0 {-PLATE_THICKNESS / 2}" mass="{PLATE_MASS}" '
        f'diaginertia="{plate_i} {plate_i} {plate_i}"/>'
        f'<site name="ft_site" pos="0 0 0"/>{robot}</body>'
    )
    touches = 3 if extras.link_geoms and extras.link_contacts else 1
    box = "".join(
        f'<geom name="{name}" type="sphere" pos="{_f(np.array(c))}" size="{r}" contype="0" '
        f'conaffinity="{touches}" solref="{tc} 1" solimp="0.9 0.95 0.001"/>'
        for name, c, r, tc in extras.obstacles
    )
    motors = "".join(f'<motor name="m_{n}" joint="{n}" gear="1"/>' for n in urdf.moving)
    torques = "".join(f'<actuatorfrc name="tau_{n}" actuator="m_{n}"/>' for n in urdf.moving)
    flag = "" if extras.obstacles else '<flag contact="disable"/>'
    return (
        f'<mujoco model="{urdf.name}"><compiler angle="radian" inertiafromgeom="false"/>'
        f'<option timestep="{timestep:.17g}" integrator="RK4" gravity="0 0 -9.81">{flag}</option>'
        f"{asset}<worldbody>{box}{plate}</worldbody><actuator>{motors}</actuator>"
        f'<sensor><force name="ft_force" site="ft_site"/><torque name="ft_torque" site="ft_site"/>'
        f"{torques}</sensor></mujoco>"
    )


def urdf_text(robot: str) -> tuple[str, tuple[str, ...]]:
    """A built-in robot's URDF text (as ftaudit ships or finds it) and its locked joints."""
    from ftaudit import model

    path = model.builtin_urdf_path(robot)
    return path.read_text(encoding="utf-8"), tuple(model._BUILTINS[robot].locked)
