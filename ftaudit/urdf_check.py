"""URDF text checked before the model library sees it: size, no DTD or entities, bounded link
and joint counts, finite numbers in origins, axes and limits, and every link's <inertial> one
rigid body (the same body check serves the DH tables of ftaudit.model).

A mass of 0 with a zero inertia is a massless frame (URDFs mark tool and flange frames so); any
other body has a mass > 0 and an inertia about its COM that is positive semi-definite (a point
mass, zero inertia, is one). An inertia that breaks the triangle inequality (a principal moment
larger than the sum of the other two) is not refused but noted: the model's inertias are then
approximate (published descriptions often carry such placeholders; none of the built-in arms).

A description whose links moved by the joints carry no mass at all (no <inertial>, or only
massless frames, on every link downstream of a revolute or prismatic joint) is refused: such a
model predicts zero torque and zero base wrench whatever the motion, so every residual would be
the measurement itself. A massless base link or tool frame alone is fine.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import xml.parsers.expat as expat
from collections.abc import Sequence
from typing import Any

import numpy as np

from ftaudit.errors import ModelError

__all__ = [
    "MAX_INERTIA",
    "MAX_LENGTH_M",
    "MAX_MASS_KG",
    "MAX_URDF_BYTES",
    "MAX_URDF_ELEMENTS",
    "check_body",
    "check_inertial",
    "check_joint",
    "check_moving_mass",
    "parse_urdf",
]

MAX_URDF_BYTES = 16 * 1024 * 1024
MAX_URDF_ELEMENTS = 512  # links, and joints: far above any arm, far below pinocchio's limits
MAX_MASS_KG = 1e5
MAX_INERTIA = 1e5  # kg m^2
MAX_LENGTH_M = 1e3
INERTIA_TOL = 1e-6  # relative to the largest principal moment (values printed to ~6 digits)
INERTIA_ABS_TOL = 1e-12  # kg m^2: rounding in exported descriptions (a 1e-20 product of inertia)


class _Doctype(Exception):
    """A DTD (and so maybe entities) in a URDF: refused before anything expands it."""


def parse_urdf(text: str, origin: str) -> ET.Element:
    """The URDF's XML root, after bounding its size and refusing DTDs and entities."""
    if len(text) > MAX_URDF_BYTES:
        raise ModelError(
            f"{origin} is {len(text)} characters; a URDF is at most {MAX_URDF_BYTES} "
            "(meshes belong in separate files)"
        )
    scan = expat.ParserCreate()

    def refuse(*_: Any) -> None:
        raise _Doctype

    scan.StartDoctypeDeclHandler = refuse
    scan.EntityDeclHandler = refuse
    try:
        scan.Parse(text, True)
        root = ET.fromstring(text)
    except _Doctype:
        raise ModelError(
            f"{origin} has a <!DOCTYPE> or <!ENTITY> declaration; ftaudit reads URDFs without "
            "a DTD (expand the macros, e.g. with xacro, and remove the DOCTYPE)"
        ) from None
    except (expat.ExpatError, ET.ParseError) as err:
        raise ModelError(f"{origin} is not valid XML: {err}") from err
    if root.tag != "robot":
        raise ModelError(f"{origin} is not a URDF: root element is <{root.tag}>, not <robot>")
    for tag in ("link", "joint"):
        n = len(root.findall(tag))
        if n > MAX_URDF_ELEMENTS:
            raise ModelError(
                f"{origin} has {n} <{tag}> elements; ftaudit models arms of at most "
                f"{MAX_URDF_ELEMENTS} (is this the right robot description?)"
            )
    return root


def check_joint(joint: ET.Element, links: set[str | None], origin: str) -> None:
    """A joint's parent, child, type and numbers; a continuous joint becomes revolute."""
    jname, jtype = joint.get("name"), joint.get("type")
    parent, child = joint.find("parent"), joint.find("child")
    if parent is None or child is None:
        raise ModelError(f"{origin}: joint '{jname}' lacks a <parent> or <child> element")
    for end in (parent.get("link"), child.get("link")):
        if end not in links:
            raise ModelError(f"{origin}: joint '{jname}' refers to unknown link '{end}'")
    if jtype in ("floating", "planar"):
        raise ModelError(
            f"{origin}: joint '{jname}' is {jtype}; ftaudit models fixed-base arms only, "
            "remove the joint (or the mobile base) from the URDF"
        )
    where = f"{origin}: joint {_label(jname)}"
    _numbers_of(joint.find("origin"), ("xyz", "rpy"), where, MAX_LENGTH_M)
    (axis,) = _numbers_of(joint.find("axis"), ("xyz",), where, MAX_LENGTH_M)
    moving = jtype in ("revolute", "prismatic", "continuous")
    if axis.size and moving and (axis.shape != (3,) or not np.linalg.norm(axis) > 1e-9):
        raise ModelError(
            f"{where}: <axis xyz> must be three numbers, not all 0, found {axis.tolist()}; "
            "fix the robot description"
        )
    _numbers_of(joint.find("limit"), ("lower", "upper", "effort", "velocity"), where, 1e300)
    if jtype == "continuous":
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
        limit.set("lower", "-1e9")  # a continuous joint has no position limits
        limit.set("upper", "1e9")
    elif jtype in ("revolute", "prismatic") and joint.find("limit") is None:
        raise ModelError(f"{origin}: {jtype} joint '{jname}' has no <limit> element")
    elif jtype not in ("revolute", "prismatic", "fixed"):
        raise ModelError(f"{origin}: joint '{jname}' has unknown type '{jtype}'")


def _numbers_of(
    element: ET.Element | None, attrs: Sequence[str], where: str, bound: float
) -> list[np.ndarray]:
    """The attributes of an element as arrays of finite numbers (at most ``bound`` in size);
    absent attributes (or element) give empty arrays."""
    out = []
    for attr in attrs:
        raw = element.get(attr) if element is not None else None
        if raw is None:
            out.append(np.empty(0))
            continue
        try:
            values = np.array([float(x) for x in raw.split()], dtype=np.float64)
        except ValueError:
            values = np.array([np.nan])
        if not (np.all(np.isfinite(values)) and np.all(np.abs(values) <= bound)):
            tag = element.tag if element is not None else "?"
            raise ModelError(
                f"{where}: <{tag} {attr}> must be finite numbers of magnitude <= {bound:g}, "
                f"found {raw[:60]!r}; fix the robot description"
            )
        out.append(values)
    return out


def _label(name: str | None) -> str:
    """A name from the description as a message shows it: quoted, at most 60 characters."""
    text = repr(str(name))
    return text if len(text) <= 60 else text[:57] + "..."


def check_inertial(link: ET.Element, origin: str) -> str | None:
    """A link's <inertial>: finite numbers, bounded, one body (check_body, whose note it
    returns)."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    where = f"{origin}: link {_label(link.get('name'))}"
    _numbers_of(inertial.find("origin"), ("xyz", "rpy"), where, MAX_LENGTH_M)
    mass_el = inertial.find("mass")
    if mass_el is None or mass_el.get("value") is None:
        raise ModelError(f"{where}: <inertial> has no <mass value=...>; give the mass in kg")
    (mass,) = _numbers_of(mass_el, ("value",), where, MAX_MASS_KG)
    keys = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
    inertia_el = inertial.find("inertia")
    parts = _numbers_of(inertia_el, keys, where, MAX_INERTIA)
    if mass.shape != (1,) or any(p.shape != (1,) for p in parts):
        raise ModelError(
            f"{where}: <inertial> needs one number in <mass value> and in each of <inertia "
            f"{' '.join(keys)}>; fix the robot description"
        )
    ixx, iyy, izz, ixy, ixz, iyz = (float(p[0]) for p in parts)
    J = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return check_body(float(mass[0]), J, where)


_INERTIA_KEYS = (
    ("ixx", 0, 0),
    ("iyy", 1, 1),
    ("izz", 2, 2),
    ("ixy", 0, 1),
    ("ixz", 0, 2),
    ("iyz", 1, 2),
)


def check_body(m: float, J: np.ndarray, where: str) -> str | None:
    """A body: mass >= 0 kg and an inertia J (3, 3) about the COM that is positive semi-definite
    (a point mass, J = 0, is one), or mass 0 with J = 0 (a massless frame); else ModelError.
    Returns a note when J breaks the triangle inequality (a principal moment larger than the sum
    of the other two: no rigid body has it, but many published descriptions do), else None."""
    e = np.linalg.eigvalsh(J)  # principal moments, ascending
    tol = INERTIA_TOL * float(np.abs(e).max()) + INERTIA_ABS_TOL
    if m == 0.0 and float(np.abs(J).max()) <= INERTIA_ABS_TOL:
        return None
    given = ", ".join(f"{k}={J[i, j]:g}" for k, i, j in _INERTIA_KEYS)
    if not m > 0:
        raise ModelError(
            f"{where}: mass must be > 0 kg (or 0 with a zero inertia, a massless frame), "
            f"found {m:g} with inertia ({given}); fix the robot description"
        )
    moments = [float(f"{x:.4g}") for x in e]
    if e[0] < -tol:
        raise ModelError(
            f"{where}: inertia ({given}) has principal moments {moments} kg m^2; expected all "
            ">= 0 (positive semi-definite); fix the robot description"
        )
    if e[2] > e[0] + e[1] + tol:
        return (
            f"{where}: inertia principal moments {moments} kg m^2 break the triangle inequality "
            "(the largest exceeds the sum of the other two)"
        )
    return None


MOVING_JOINTS = ("revolute", "prismatic", "continuous")


def check_moving_mass(root: ET.Element, origin: str) -> None:
    """Refuse a description whose links moved by a joint all have zero mass (ModelError naming
    them): it cannot predict a torque or a base wrench."""
    parent_of = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None:
            parent_of[child.get("link")] = (parent.get("link"), joint.get("type"))
    moving = []
    for link in root.findall("link"):
        name, seen = link.get("name"), set()
        while name in parent_of and name not in seen:  # up the tree to the root
            seen.add(name)
            name, jtype = parent_of[name]
            if jtype in MOVING_JOINTS:
                moving.append(link)
                break
    if not moving or any(_mass(link) > 0 for link in moving):
        return
    names = [str(link.get("name")) for link in moving]
    shown = ", ".join(_label(n) for n in names[:8]) + (
        f" and {len(names) - 8} more" if len(names) > 8 else ""
    )
    raise ModelError(
        f"{origin}: the {len(names)} links moved by its joints ({shown}) carry no mass (no "
        "<inertial>, or mass 0); it cannot predict joint torques or the base wrench; give a "
        "URDF with the links' masses and inertias (the manufacturer's description) or a "
        "built-in --robot"
    )


def _mass(link: ET.Element) -> float:
    """A link's <inertial><mass value>, 0 when absent (values already checked finite)."""
    el = link.find("inertial/mass")
    try:
        return float(el.get("value", "0")) if el is not None else 0.0
    except ValueError:
        return 0.0
