"""Each robot link's surface as points with outward normals, from the URDF's collision geometry.

A contact touches the robot somewhere on a link's surface; the contact's estimate searches these
points. A link's surface is all its ``<collision>`` elements (box, cylinder, sphere, mesh with its
``scale``), in the link's own frame (the pinocchio BODY frame named like the URDF link, also for a
link merged into its moving parent's body). A moving link without usable geometry gets a capsule
of radius ``CAPSULE_RADIUS_M`` around its segment (its frame's origin to the next joint's, or to
the EE frame for the last link), and a finding says where the surfaces are approximate.

Sampling: every surface is cut into parts, each with an area-preserving map from the unit square
(triangle, parallelogram, cylinder side, disk, hemisphere, sphere), so points are exact on
primitives. A link of area A gets N = round(A / s^2) points (s = spacing), shared out over its
parts by their cumulative area C (systematic allocation: part i gets round(N C_i / A) -
round(N C_{i-1} / A)), and a part's n points sit on a Fibonacci lattice u_k = (k + 1/2) / n,
v_k = frac((k + 1/2) / phi): deterministic and even, without a random seed.

Mesh normals are the faces' normals turned outward: all flipped together when their signed volume
sum(a_i n_i . (c_i - g)) = 3 V is negative; for a mesh whose winding is not consistent, each face
is turned away from the area centroid g (exact for convex collision hulls).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftaudit import model
from ftaudit.contact import stl
from ftaudit.errors import ModelError
from ftaudit.model import ModelSource, RobotModel
from ftaudit.records import Finding, Severity
from ftaudit.urdf_check import parse_urdf

__all__ = ["CAPSULE_RADIUS_M", "LinkSurface", "Surfaces", "link_surfaces"]

CAPSULE_RADIUS_M = 0.05  # m, about a cobot link's radius (10-14 cm across); where no geometry is
MAX_POINTS = 2_000_000  # a robot's points at most (96 MB of points and normals)
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # 1 / golden ratio, the lattice's irrational step


@dataclass(frozen=True)
class LinkSurface:
    """One link's surface: points (N, 3) m and outward unit normals (N, 3), both in the local
    coordinates of pin frame ``frame`` (= ``link``); area_m2 its area; source "mesh" (any
    element a mesh), "primitive" (boxes, cylinders, spheres) or "capsule" (the fallback)."""

    link: str
    frame: str
    points: np.ndarray
    normals: np.ndarray
    area_m2: float
    source: str


@dataclass(frozen=True)
class Surfaces:
    """The surfaces of a robot's links with geometry (or a capsule), base to tip in the model's
    frame order, and the findings on links that fell back to capsules or lack a surface."""

    links: tuple[LinkSurface, ...]
    findings: tuple[Finding, ...]

    def of(self, link: str) -> LinkSurface:
        """The surface of one link; a ModelError names the links that have one."""
        for s in self.links:
            if s.link == link:
                return s
        raise ModelError(
            f"link '{link}' has no surface; links with one: {[s.link for s in self.links]}"
        )


_Mesh = tuple[np.ndarray, np.ndarray, bool]  # vertices (V, 3) m, triangles (F, 3), consistent
_Place = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class _Parts:
    """Parts of one collision element: areas (P,) m^2, and place(i, u, v): points and outward
    unit normals (n, 3) at (u, v) in [0, 1)^2 of parts i, an area-preserving map, in the
    element's frame, which ``pose`` (4, 4) places in the link frame."""

    areas: np.ndarray
    place: _Place
    pose: np.ndarray


def link_surfaces(
    robot: RobotModel, spacing_m: float = 0.01, urdf_path: Path | None = None
) -> Surfaces:
    """The surface of every link with geometry (or a capsule), about one point per spacing_m^2.

    urdf_path: the URDF file the robot came from, for mesh paths relative to it (a built-in's is
    known). Results are cached per robot, URDF text, spacing and package search path.
    """
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ModelError(f"surface spacing must be a finite length > 0 m, found {spacing_m}")
    if urdf_path is None and robot.source is ModelSource.BUILTIN:
        urdf_path = model.builtin_urdf_path(robot.name)
    frames = robot.pin_model.frames
    bodies = tuple(str(f.name) for f in frames if f.type.name == "BODY")
    ends = tuple((name, tuple(2.0 * mid)) for name, mid in model.link_midpoints(robot))
    env = tuple(os.environ.get(k, "") for k in ("ROS_PACKAGE_PATH", "AMENT_PREFIX_PATH"))
    folder = str(Path(urdf_path).resolve().parent) if urdf_path is not None else None
    return _surfaces(robot.name, robot.urdf, float(spacing_m), folder, bodies, ends, env)


@functools.lru_cache(maxsize=16)
def _surfaces(
    name: str,
    urdf: str | None,
    spacing_m: float,
    folder: str | None,
    bodies: tuple[str, ...],
    ends: tuple[tuple[str, tuple[float, ...]], ...],
    env: tuple[str, ...],
) -> Surfaces:
    """link_surfaces on hashable values: body frame names in order, each moving link's segment
    end (m, link frame), and ROS_PACKAGE_PATH, AMENT_PREFIX_PATH."""
    where = Path(folder) if folder is not None else None
    elements = _collisions(urdf, name) if urdf is not None else {}
    segments = dict(ends)
    problems: dict[str, list[tuple[str, str]]] = {}
    outcome: dict[str, str] = {}
    out: list[LinkSurface] = []
    meshes: dict[Path, _Mesh | str] = {}
    total = 0
    for link in bodies:
        parts: list[_Parts] = []
        source = "primitive"
        for element in elements.get(link, ()):
            got = _element_parts(element, where, env, meshes)
            if isinstance(got, _Parts):
                parts.append(got)
                source = "mesh" if element.find("geometry/mesh") is not None else source
            else:
                problems.setdefault(got[0], []).append((link, got[1]))
        areas = sum(float(p.areas.sum()) for p in parts)
        if areas <= 0 and link in segments:
            reason = "no_urdf" if urdf is None else "no_collision"
            if link not in {k for v in problems.values() for k, _ in v}:
                problems.setdefault(reason, []).append((link, ""))
            parts, source = [_capsule(np.array(segments[link]))], "capsule"
            areas = sum(float(p.areas.sum()) for p in parts)
        outcome[link] = "capsule" if source == "capsule" else "partial" if areas > 0 else "none"
        if areas <= 0:
            continue
        count = max(1, round(areas / spacing_m**2))
        total += count
        if total > MAX_POINTS:
            raise ModelError(
                f"surfaces of {name} at {spacing_m} m spacing need more than {MAX_POINTS} points; "
                "use a larger spacing"
            )
        points, normals = _sample(parts, areas, count)
        out.append(LinkSurface(link, link, points, normals, areas, source))
    return Surfaces(tuple(out), _findings(name, problems, outcome))


def _collisions(urdf: str, name: str) -> dict[str, list[ET.Element]]:
    root = parse_urdf(urdf, f"the URDF of {name}")
    return {str(link.get("name")): link.findall("collision") for link in root.findall("link")}


def _element_parts(
    element: ET.Element,
    folder: Path | None,
    env: tuple[str, ...],
    meshes: dict[Path, _Mesh | str],
) -> _Parts | tuple[str, str]:
    """The parts of one ``<collision>``, or (problem kind, what went wrong)."""
    try:
        pose = _pose(element.find("origin"))
        geometry = element.find("geometry")
        shape = next(iter(geometry), None) if geometry is not None else None
        if shape is None:
            return "unusable", "a <collision> without geometry"
        if shape.tag == "box":
            return _box(np.array(_floats(shape.get("size"), 3)), pose)
        if shape.tag == "cylinder":
            r, length = _floats(shape.get("radius"), 1)[0], _floats(shape.get("length"), 1)[0]
            return _round(
                [
                    ("side", r, -length / 2, length / 2),
                    ("disk", r, length / 2, 1.0),
                    ("disk", r, -length / 2, -1.0),
                ],
                pose,
            )
        if shape.tag == "sphere":
            r = _floats(shape.get("radius"), 1)[0]
            return _round([("ball", r, 0.0, 0.0)], pose)
        if shape.tag != "mesh":
            return "unusable", f"<{shape.tag}> geometry, which ftaudit does not sample"
        scale = np.array(_floats(shape.get("scale") or "1 1 1", 3), dtype=np.float64)
    except ValueError as err:
        return "unusable", f"a <collision> with {err}"
    url = str(shape.get("filename", ""))
    if not url:
        return "unusable", "a <mesh> without a filename"
    path = _resolve(url, folder, env)
    if path is None:
        return "mesh_missing", f"'{Path(url).name}' ({url})"
    if path not in meshes:
        meshes[path] = _load_mesh(path)
    mesh = meshes[path]
    if isinstance(mesh, str):
        return "mesh_unreadable", f"'{path}': {mesh}"
    vertices, faces, consistent = mesh
    return _mesh_parts(vertices * scale, faces, consistent, pose)


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    """n finite numbers from an attribute (one number stands for n equal ones, as scale's)."""
    values = tuple(float(x) for x in (text or "").split())
    if len(values) == 1 and n > 1:
        values *= n
    if len(values) != n or not all(math.isfinite(x) for x in values):
        raise ValueError(f"{text!r} where {n} finite numbers belong")
    return values


def _pose(origin: ET.Element | None) -> np.ndarray:
    """The (4, 4) pose of a URDF ``<origin xyz rpy>``: R = Rz(y) Ry(p) Rx(r)."""
    T = np.eye(4)
    if origin is None:
        return T
    r, p, y = _floats(origin.get("rpy") or "0 0 0", 3)
    T[:3, 3] = _floats(origin.get("xyz") or "0 0 0", 3)
    (cr, cp, cy), (sr, sp, sy) = ([f(x) for x in (r, p, y)] for f in (math.cos, math.sin))
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return T


def _resolve(url: str, folder: Path | None, env: tuple[str, ...]) -> Path | None:
    """The file a mesh URL names: ``package://NAME/rest`` through the package folders,
    ``file://`` and bare paths (relative ones against the URDF's folder); None if absent."""
    if url.startswith("package://"):
        package, _, rest = url.removeprefix("package://").partition("/")
        found = (p / rest for p in _package_dirs(package, folder, env))
        return next((p for p in found if p.is_file()), None)
    path = Path(url.removeprefix("file://"))
    if not path.is_absolute():
        if folder is None:
            return None
        path = folder / path
    return path if path.is_file() else None


def _package_dirs(package: str, folder: Path | None, env: tuple[str, ...]) -> Iterator[Path]:
    """Where package NAME may be: example-robot-data's share folder, ROS_PACKAGE_PATH folders
    (or folders in them named NAME), AMENT_PREFIX_PATH's ``share/NAME``, then the URDF folder's
    ancestors that hold a folder NAME."""
    if package == "example-robot-data":
        with contextlib.suppress(ModelError):  # not installed: the other places may hold it
            yield model._erd_robots_dir().parent
    ros, ament = env
    for d in filter(None, ros.split(os.pathsep)):
        yield from (Path(d), Path(d) / package) if Path(d).name == package else (Path(d) / package,)
    yield from (Path(d) / "share" / package for d in filter(None, ament.split(os.pathsep)))
    if folder is not None:
        yield from (a / package for a in (folder, *folder.parents))


def _load_mesh(path: Path) -> _Mesh | str:
    """The mesh in a file (vertices (V, 3) m, triangles (F, 3), whether their winding is
    consistent), or why it cannot be read: STL read here (``ftaudit.contact.stl``), other
    formats with trimesh (imported only for them: it takes most of a second)."""
    if path.suffix.lower() == ".stl":
        try:
            vertices, faces = stl.read_stl(path)
        except (OSError, ValueError) as err:
            return str(err)
        return vertices, faces, stl.winding_consistent(faces)
    try:
        import trimesh

        mesh = trimesh.load(str(path), force="mesh")
    except Exception as err:  # trimesh's loaders raise many types (ImportError for DAE too)
        return f"{type(err).__name__}: {err}"
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        return "no triangles in it"
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    return v, f, bool(mesh.is_winding_consistent)


def _mesh_parts(v: np.ndarray, faces: np.ndarray, consistent: bool, pose: np.ndarray) -> _Parts:
    """Triangles of a mesh (vertices (V, 3) m, faces (F, 3)), normals turned outward."""
    tri = v[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    twice = np.linalg.norm(cross, axis=1)
    areas = twice / 2.0
    n = cross / np.where(twice > 0, twice, 1.0)[:, None]
    centres = tri.mean(axis=1)
    side = np.einsum("ij,ij->i", n, centres - areas @ centres / max(areas.sum(), 1e-300))
    if consistent:
        n = n if areas @ side >= 0 else -n  # sum a_i n_i . (c_i - g) = 3 V
    else:
        n = n * np.where(side < 0, -1.0, 1.0)[:, None]

    def place(i: np.ndarray, u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, w = np.sqrt(u)[:, None], w[:, None]  # uniform on a triangle: a + s(1-w)(b-a) + sw(c-a)
        return (1 - s) * tri[i, 0] + s * (1 - w) * tri[i, 1] + s * w * tri[i, 2], n[i]

    return _Parts(areas, place, pose)


def _box(size: np.ndarray, pose: np.ndarray) -> _Parts:
    """A box's six faces (size (3,) m, centred on its frame), as parallelograms."""
    if not np.all(size > 0):
        raise ValueError(f"box size {size.tolist()} (all must be > 0 m)")
    h, axes = size / 2.0, np.eye(3)
    faces = [
        (
            sign * h[a] * axes[a] - h[j] * axes[j] - h[k] * axes[k],
            size[j] * axes[j],
            size[k] * axes[k],
            sign * axes[a],
        )
        for a, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
        for sign in (1.0, -1.0)
    ]
    corner, e1, e2, normal = (np.array(x) for x in zip(*faces, strict=True))
    areas = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)

    def place(i: np.ndarray, u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return corner[i] + u[:, None] * e1[i] + w[:, None] * e2[i], normal[i]

    return _Parts(areas, place, pose)


def _round(parts: list[tuple[str, float, float, float]], pose: np.ndarray) -> _Parts:
    """Surfaces of revolution about z (m): ("side", r, z0, z1), ("disk", r, z, facing +-1),
    ("dome", r, z, facing +-1), a hemisphere centred at z bulging towards facing * z, and
    ("ball", r, z, 0), a sphere centred at z."""
    kind = np.array([p[0] for p in parts])
    r, a, b = (np.array([p[k] for p in parts], dtype=np.float64) for k in (1, 2, 3))
    if not (np.all(r > 0) and np.all((b > a) | (kind != "side"))):
        raise ValueError(f"round parts {parts} (radius and length must be > 0 m)")
    areas = np.select(
        [kind == "side", kind == "disk", kind == "dome"],
        [2 * np.pi * r * (b - a), np.pi * r**2, 2 * np.pi * r**2],
        4 * np.pi * r**2,
    )

    def place(i: np.ndarray, u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, R, A, B = kind[i], r[i], a[i], b[i]
        side, disk = k == "side", k == "disk"
        c, s = np.cos(2 * np.pi * w), np.sin(2 * np.pi * w)
        # side: z uniform; disk: rho = R sqrt(u); dome, ball: height uniform (Archimedes), so
        # the normal's z, t, is uniform on [0, 1] (facing) or [-1, 1]: a Fibonacci sphere
        t = np.where(k == "ball", 2 * u - 1, B * u)
        nr = np.select([side, disk], [np.ones_like(u), np.zeros_like(u)], np.sqrt(1 - t * t))
        nz = np.select([side, disk], [np.zeros_like(u), B], t)
        rho = np.where(disk, R * np.sqrt(u), R * nr)
        z = np.select([side, disk], [A + u * (B - A), A], A + R * nz)
        return np.stack([rho * c, rho * s, z], 1), np.stack([nr * c, nr * s, nz], 1)

    return _Parts(areas, place, pose)


def _capsule(end: np.ndarray) -> _Parts:
    """A capsule of radius CAPSULE_RADIUS_M around the segment from the origin to end (3,) m
    (a sphere when the segment has no length)."""
    R, length = CAPSULE_RADIUS_M, float(np.linalg.norm(end))
    pose = np.eye(4)
    if length > 1e-9:
        z = end / length
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        return _round(
            [("side", R, 0.0, length), ("dome", R, length, 1.0), ("dome", R, 0.0, -1.0)], pose
        )
    return _round([("ball", R, 0.0, 0.0)], pose)


def _sample(parts: list[_Parts], area: float, n_total: int) -> tuple[np.ndarray, np.ndarray]:
    """n_total points over the parts (of total area m^2), and their normals, in the link frame;
    read-only arrays (N, 3)."""
    areas = np.concatenate([p.areas for p in parts])
    edges = np.floor(np.concatenate([[0.0], np.cumsum(areas)]) * (n_total / area) + 0.5)
    counts = np.diff(edges).astype(np.int64)  # systematic allocation by cumulative area
    points, normals, first = [], [], 0
    for p in parts:
        n = counts[first : first + len(p.areas)]
        first += len(p.areas)
        i = np.repeat(np.arange(len(n)), n)
        k = np.arange(len(i)) - np.repeat(np.cumsum(n) - n, n) + 0.5
        x, nx = p.place(i, k / n[i], (k * _INV_PHI) % 1.0)
        R, t = p.pose[:3, :3], p.pose[:3, 3]
        points.append(x @ R.T + t)
        normals.append(nx @ R.T)
    P, N = np.concatenate(points), np.concatenate(normals)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    P.setflags(write=False)
    N.setflags(write=False)
    return P, N


_KINDS = {  # finding id suffix: (severity, what went wrong)
    "mesh_missing": (Severity.WARNING, "mesh files not found"),
    "mesh_unreadable": (Severity.WARNING, "mesh files that cannot be read"),
    "unusable": (Severity.WARNING, "collision elements that cannot be sampled"),
    "no_collision": (Severity.INFO, "moving links without <collision> geometry"),
    "no_urdf": (Severity.INFO, "no URDF (the robot is a DH table), so no link geometry"),
}
_OUTCOMES = {
    "capsule": f"capsules of radius {CAPSULE_RADIUS_M} m around their segments stand in for "
    "{links}, so contact locations there are approximate",
    "partial": "the surfaces of {links} lack those parts",
    "none": "no surface for {links} (not moving links, so no capsule stands in)",
}
_HINTS = {
    "mesh_missing": "package:// paths are looked up in example-robot-data, ROS_PACKAGE_PATH, "
    "AMENT_PREFIX_PATH (share/NAME) and the URDF file's parent folders, relative paths in the "
    "URDF file's folder (unknown for a URDF from a log); set ROS_PACKAGE_PATH to the folder "
    "that holds the package",
    "mesh_unreadable": "convert the meshes to STL or OBJ",
}


def _findings(
    name: str, problems: dict[str, list[tuple[str, str]]], outcome: dict[str, str]
) -> tuple[Finding, ...]:
    """One finding per kind of problem: the links and files, and what those links got."""
    out = []
    for kind, (severity, what) in _KINDS.items():
        entries = problems.get(kind, [])
        if not entries:
            continue
        text = [f"{name}: {what}"]
        if any(detail for _, detail in entries):
            text[0] += ": " + ", ".join(f"{link} {detail}".strip() for link, detail in entries)
        for got, sentence in _OUTCOMES.items():
            links = list(dict.fromkeys(link for link, _ in entries if outcome[link] == got))
            if links:
                text.append(sentence.format(links=", ".join(links)))
        text += [_HINTS[kind]] if kind in _HINTS else []
        out.append(Finding(f"surfaces.{kind}", severity, "; ".join(text)))
    return tuple(out)
