"""Link surfaces: sampled points lie on the collision geometry with outward unit normals.

Meshes are checked against trimesh's own reading of the files (area, distance to the triangles)
and a generalised winding number (inside/outside, independent of the file's winding); primitives
against their analytic surfaces, with the URDF origin's rotation built by scipy.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ftaudit import model
from ftaudit.contact import surfaces
from ftaudit.contact.surfaces import CAPSULE_RADIUS_M, LinkSurface, link_surfaces
from ftaudit.errors import ModelError

SPACING = 0.01  # m

_INERTIAL = (
    "<inertial><mass value='{m}'/>"
    "<inertia ixx='0.01' iyy='0.01' izz='0.01' ixy='0' ixz='0' iyz='0'/></inertial>"
)


def _chain(base: str = "", link1: str = "", link2: str = "", tool: str = "") -> str:
    """A 2-joint chain: link1 0.1 m above the base, link2 0.3 m along link1's z, the tool 0.2 m
    along link2's x (the EE frame)."""
    limit = "<axis xyz='0 0 1'/><limit effort='10' velocity='1' lower='-3' upper='3'/>"
    return f"""<robot name="two">
  <link name="base_link">{base}</link>
  <link name="link1">{_INERTIAL.format(m=2.0)}{link1}</link>
  <link name="link2">{_INERTIAL.format(m=1.0)}{link2}</link>
  <link name="tool">{tool}</link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/>{limit}</joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3" rpy="1.5707963267948966 0 0"/>{limit}</joint>
  <joint name="tool_joint" type="fixed"><parent link="link2"/><child link="tool"/>
    <origin xyz="0.2 0 0"/></joint>
</robot>"""


def _collision(geometry: str, xyz: str = "0 0 0", rpy: str = "0 0 0") -> str:
    return (
        f"<collision><origin xyz='{xyz}' rpy='{rpy}'/><geometry>{geometry}</geometry></collision>"
    )


def _load(tmp_path: Path, text: str, name: str = "two.urdf") -> tuple[model.RobotModel, Path]:
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return model.load_robot(model.RobotSpec(urdf_path=path)), path


def _local(s: LinkSurface, xyz: tuple[float, ...], rpy: tuple[float, ...]) -> tuple:
    """Points and normals of a surface in a collision element's frame (URDF rpy: extrinsic
    x, y, z)."""
    R = Rotation.from_euler("xyz", rpy).as_matrix()
    return (s.points - np.array(xyz)) @ R, s.normals @ R


def _winding(mesh: trimesh.Trimesh, q: np.ndarray) -> np.ndarray:
    """|generalised winding number| of points q (M, 3): 1 inside a closed mesh, 0 outside
    (solid angles by Van Oosterom and Strackee, IEEE Trans. Biomed. Eng. 30, 1983)."""
    out = []
    for chunk in np.array_split(q, max(1, len(q) // 200)):
        t = mesh.triangles[None] - chunk[:, None, None]
        a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("mfi,mfi->mf", a, np.cross(b, c))
        dot = lambda x, y: np.einsum("mfi,mfi->mf", x, y)  # noqa: E731
        den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
        out.append(np.abs(np.arctan2(num, den).sum(axis=1) / (2 * np.pi)))
    return np.concatenate(out)


def _segment_distance(p: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points p (N, 3) from the segment origin..end and the nearest segment points."""
    t = np.clip(p @ end / max(end @ end, 1e-300), 0.0, 1.0)
    nearest = t[:, None] * end
    return np.linalg.norm(p - nearest, axis=1), nearest


def _panda_collisions() -> dict[str, list[tuple[str, np.ndarray]]]:
    """Each panda link's collision meshes: (package URL, (4, 4) origin pose)."""
    robot = model.load_robot(model.RobotSpec(name="panda"))
    assert robot.urdf is not None
    out: dict[str, list[tuple[str, np.ndarray]]] = {}
    for link in ET.fromstring(robot.urdf).findall("link"):
        for c in link.findall("collision"):
            mesh = c.find("geometry/mesh")
            if mesh is None:
                continue
            o = c.find("origin")
            xyz = [float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = Rotation.from_euler("xyz", rpy).as_matrix(), xyz
            out.setdefault(str(link.get("name")), []).append((str(mesh.get("filename")), T))
    return out


def test_panda_meshes() -> None:
    robot = model.load_robot(model.RobotSpec(name="panda"))
    got = link_surfaces(robot, SPACING)
    names = [s.link for s in got.links]
    wanted = [*model.link_frames(robot), "panda_link0", "panda_hand"]
    assert all(got.of(n).source == "mesh" for n in wanted)
    assert names.index("panda_link0") < names.index("panda_link1") < names.index("panda_hand")
    assert not got.findings
    share = model._erd_robots_dir().parent
    collisions = _panda_collisions()
    for name in wanted:
        s = got.of(name)
        assert s.frame == name
        [(url, T)] = collisions[name]
        mesh = trimesh.load(share / url.removeprefix("package://example-robot-data/"), force="mesh")
        mesh.apply_transform(T)
        assert s.area_m2 == pytest.approx(mesh.area, rel=0.02)
        assert len(s.points) == pytest.approx(mesh.area / SPACING**2, rel=0.10)
        _, distance, _ = trimesh.proximity.closest_point_naive(mesh, s.points)
        assert distance.max() < 1e-6, name
        np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-12)
        outside = _winding(mesh, s.points + 0.01 * s.normals) < 0.5
        inside = _winding(mesh, s.points - 0.002 * s.normals) > 0.5
        assert outside.mean() >= 0.99, name
        assert inside.mean() >= 0.99, name
        # spread evenly: every point of the surface is near a sample (a hex lattice's covering
        # radius is spacing / sqrt(3); uniform random samples leave holes of several spacings)
        probe, _ = trimesh.sample.sample_surface(mesh, 2000, seed=7)
        gap, _ = cKDTree(s.points).query(probe)
        assert gap.max() < 1.5 * SPACING, name


def test_primitives_on_analytic_surfaces(tmp_path: Path) -> None:
    box = ((0.01, -0.02, 0.05), (0.1, 0.2, 0.3), np.array([0.3, 0.2, 0.1]))
    cyl = ((0.0, 0.0, 0.15), (0.0, 0.4, 0.0), 0.05, 0.3)
    sph = ((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 0.06)
    cube = ((0.25, 0.0, 0.0), (0.3, -0.2, 0.1), np.array([0.05, 0.05, 0.05]))
    text = _chain(
        base=_collision("<box size='0.3 0.2 0.1'/>", "0.01 -0.02 0.05", "0.1 0.2 0.3"),
        link1=_collision("<cylinder radius='0.05' length='0.3'/>", "0 0 0.15", "0 0.4 0"),
        link2=_collision("<sphere radius='0.06'/>", "0.1 0 0")
        + _collision("<box size='0.05 0.05 0.05'/>", "0.25 0 0", "0.3 -0.2 0.1"),
    )
    robot, path = _load(tmp_path, text)
    got = link_surfaces(robot, SPACING, urdf_path=path)
    assert [s.link for s in got.links] == ["base_link", "link1", "link2"]
    assert all(s.source == "primitive" for s in got.links) and not got.findings

    def on_box(s: LinkSurface, xyz: tuple, rpy: tuple, size: np.ndarray) -> np.ndarray:
        p, n = _local(s, xyz, rpy)
        h = size / 2
        face = np.abs(np.abs(p) - h) < 1e-9
        ok = (np.abs(p) <= h + 1e-9).all(axis=1) & (face.sum(axis=1) == 1)
        axis = np.argmax(face, axis=1)
        normal = np.zeros_like(p)
        normal[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
        return ok & (np.linalg.norm(n - normal, axis=1) < 1e-9)

    base = got.of("base_link")
    assert base.area_m2 == pytest.approx(2 * (0.3 * 0.2 + 0.2 * 0.1 + 0.1 * 0.3), rel=0.01)
    assert on_box(base, *box).all()

    link1 = got.of("link1")
    r, length = cyl[2], cyl[3]
    assert link1.area_m2 == pytest.approx(2 * np.pi * r * length + 2 * np.pi * r**2, rel=0.01)
    p, n = _local(link1, cyl[0], cyl[1])
    rho = np.hypot(p[:, 0], p[:, 1])
    side = (np.abs(rho - r) < 1e-9) & (np.abs(p[:, 2]) <= length / 2 + 1e-9)
    side &= np.linalg.norm(n - np.column_stack([p[:, :2] / r, 0 * rho]), axis=1) < 1e-9
    cap = (np.abs(np.abs(p[:, 2]) - length / 2) < 1e-9) & (rho <= r + 1e-9)
    cap &= np.linalg.norm(n - np.sign(p[:, 2:3]) * [0, 0, 1], axis=1) < 1e-9
    assert (side | cap).all()
    assert cap.sum() == pytest.approx(2 * np.pi * r**2 / SPACING**2, abs=2)

    link2 = got.of("link2")
    r = sph[2]
    assert link2.area_m2 == pytest.approx(4 * np.pi * r**2 + 6 * 0.05**2, rel=0.01)
    p, n = _local(link2, sph[0], sph[1])
    ball = (np.abs(np.linalg.norm(p, axis=1) - r) < 1e-9) & (
        np.linalg.norm(n - p / r, axis=1) < 1e-9
    )
    assert (ball | on_box(link2, *cube)).all()
    assert ball.sum() == pytest.approx(4 * np.pi * r**2 / SPACING**2, abs=2)
    for s in got.links:
        assert len(s.points) == pytest.approx(s.area_m2 / SPACING**2, rel=0.10)
    # even on the sphere: its points' nearest neighbours are all about one spacing apart
    ring, _ = cKDTree(link2.points[ball]).query(link2.points[ball], k=2)
    assert 0.6 * SPACING < ring[:, 1].min() and ring[:, 1].max() < 1.5 * SPACING


def _cube_stl(size: float, flip: slice) -> str:
    """An ASCII STL of a cube of side size (m) centred at the origin, the faces in ``flip``
    wound inward."""
    cube = trimesh.creation.box(extents=(size, size, size))
    faces = cube.faces.copy()
    faces[flip] = faces[flip, ::-1]
    lines = ["solid cube"]
    for f in faces:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {x:.9f} {y:.9f} {z:.9f}" for x, y, z in cube.vertices[f]]
        lines += ["endloop", "endfacet"]
    return "\n".join([*lines, "endsolid cube", ""])


def test_mesh_files_paths_scale_and_winding(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pkg = tmp_path / "fake_pkg"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "mixed.stl").write_text(_cube_stl(0.1, slice(0, None, 3)))  # inconsistent
    inward = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    inward.invert()
    (pkg / "meshes" / "inward.stl").write_bytes(inward.export(file_type="stl"))  # binary
    (pkg / "meshes" / "cube.obj").write_text(
        trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(file_type="obj")
    )
    text = _chain(
        base=_collision("<mesh filename='../meshes/mixed.stl' scale='2 1 1'/>", "0 0 0.05"),
        link1=_collision("<mesh filename='package://fake_pkg/meshes/inward.stl'/>"),
        link2=_collision(f"<mesh filename='file://{pkg / 'meshes' / 'cube.obj'}'/>", "0.1 0 0"),
    )
    robot, path = _load(tmp_path, text, "fake_pkg/urdf/two.urdf")
    got = link_surfaces(robot, SPACING, urdf_path=path)
    assert [s.source for s in got.links] == ["mesh"] * 3 and not got.findings
    for s, centre, half in [
        (got.of("base_link"), (0, 0, 0.05), (0.1, 0.05, 0.05)),
        (got.of("link1"), (0, 0, 0), (0.05, 0.05, 0.05)),
        (got.of("link2"), (0.1, 0, 0), (0.05, 0.05, 0.05)),
    ]:
        h = np.array(half)
        assert s.area_m2 == pytest.approx(8 * (h[0] * h[1] + h[1] * h[2] + h[0] * h[2]))
        p = s.points - centre
        assert np.abs(np.abs(p) - h).min(axis=1).max() < 1e-9
        assert (np.abs(p) <= h + 1e-9).all()
        assert (np.einsum("ij,ij->i", s.normals, p) > 0).all()  # outward on a centred box
        assert np.allclose(np.abs(s.normals).max(axis=1), 1.0)

    # a URDF without a folder (a log's): package:// found on ROS_PACKAGE_PATH only
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path))
    logged = model.load_robot(model.RobotSpec(urdf_text=text))
    from_log = link_surfaces(logged, SPACING)
    assert from_log.of("link1").source == "mesh"
    assert from_log.of("link2").source == "mesh"  # absolute file:// path
    [missing] = from_log.findings
    assert missing.id == "surfaces.mesh_missing" and "../meshes/mixed.stl" in missing.message


def test_missing_and_unreadable_meshes_fall_back_to_capsules(tmp_path: Path) -> None:
    url = "package://ghost_description/meshes/absent.stl"
    (tmp_path / "garbage.stl").write_bytes(b"not a mesh" * 20)
    text = _chain(
        base=_collision("<mesh filename='garbage.stl'/>"),
        link1=_collision(f"<mesh filename='{url}'/>"),
        link2=_collision(f"<mesh filename='{url}'/>"),
    )
    robot, path = _load(tmp_path, text)
    got = link_surfaces(robot, SPACING, urdf_path=path)
    assert [(s.link, s.source) for s in got.links] == [("link1", "capsule"), ("link2", "capsule")]
    found = {f.id: f.message for f in got.findings}
    assert set(found) == {"surfaces.mesh_missing", "surfaces.mesh_unreadable"}
    assert (
        "'absent.stl'" in found["surfaces.mesh_missing"] and url in found["surfaces.mesh_missing"]
    )
    assert (
        "link1" in found["surfaces.mesh_missing"]
        and "approximate" in found["surfaces.mesh_missing"]
    )
    assert "garbage.stl" in found["surfaces.mesh_unreadable"]
    assert "no surface for base_link" in found["surfaces.mesh_unreadable"]
    R = CAPSULE_RADIUS_M
    for link, end in [("link1", np.array([0.0, 0.0, 0.3])), ("link2", np.array([0.2, 0.0, 0.0]))]:
        s = got.of(link)
        distance, nearest = _segment_distance(s.points, end)
        np.testing.assert_allclose(distance, R, atol=1e-9)
        np.testing.assert_allclose(s.normals, (s.points - nearest) / R, atol=1e-9)
        L = np.linalg.norm(end)
        assert s.area_m2 == pytest.approx(2 * np.pi * R * L + 4 * np.pi * R**2, rel=0.01)
        assert len(s.points) == pytest.approx(s.area_m2 / SPACING**2, rel=0.10)


def test_lwa4d_has_capsules_and_one_finding() -> None:
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    got = link_surfaces(robot, SPACING)
    assert [s.link for s in got.links] == list(model.link_frames(robot))
    assert {s.source for s in got.links} == {"capsule"}
    [finding] = got.findings
    assert finding.id == "surfaces.no_collision"
    assert all(link in finding.message for link in model.link_frames(robot))
    for s, (_, mid) in zip(got.links, model.link_midpoints(robot), strict=True):
        distance, _ = _segment_distance(s.points, 2 * mid)
        np.testing.assert_allclose(distance, CAPSULE_RADIUS_M, atol=1e-9)


def test_dh_table_robot_is_all_capsules() -> None:
    robot = model.load_robot(model.RobotSpec(dh_path=model.lwa4d_dh_path()))
    got = link_surfaces(robot, 0.02)
    assert [s.source for s in got.links] == ["capsule"] * robot.dof
    assert [f.id for f in got.findings] == ["surfaces.no_urdf"]


@pytest.mark.parametrize("name", ["ur5", "fr3", "iiwa14", "gen3", "iiwa7"])
def test_every_moving_link_of_builtins_has_a_surface(name: str) -> None:
    robot = model.load_robot(model.RobotSpec(name=name))
    got = link_surfaces(robot, SPACING)
    for link in model.link_frames(robot):
        s = got.of(link)
        assert len(s.points) >= 1 and s.points.shape == s.normals.shape
        np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-12)
    capsules = [s.link for s in got.links if s.source == "capsule"]
    assert bool(capsules) == any(f.id == "surfaces.no_collision" for f in got.findings)


def test_same_points_twice_and_cached() -> None:
    robot = model.load_robot(model.RobotSpec(name="panda"))
    first = link_surfaces(robot, SPACING)
    assert link_surfaces(robot, SPACING) is first
    surfaces._surfaces.cache_clear()
    again = link_surfaces(robot, SPACING)
    assert again is not first
    for a, b in zip(first.links, again.links, strict=True):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.normals, b.normals)
    assert not first.links[0].points.flags.writeable
    coarse = link_surfaces(robot, 0.02)
    assert len(coarse.of("panda_link1").points) == pytest.approx(
        first.of("panda_link1").area_m2 / 0.02**2, abs=1
    )


def test_bad_spacing_and_unknown_link() -> None:
    robot = model.load_robot(model.RobotSpec(name="panda"))
    with pytest.raises(ModelError, match="spacing"):
        link_surfaces(robot, 0.0)
    with pytest.raises(ModelError, match="more than"):
        link_surfaces(robot, 1e-4)
    with pytest.raises(ModelError, match=r"panda_link8.*panda_link0"):
        link_surfaces(robot).of("panda_link8")
