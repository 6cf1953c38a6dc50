"""The localisation suite's own truth: its pushes act at points on the links' collision surfaces,
into them, and every one of them reaches the truth beside the log; its obstacles are each
touched once, by their link, at a point on its surface, pushing into it, and each is an event.

The surface is checked twice: by the engine (a ray cast back along the normal meets the link
first, at the point) and apart from it, on the URDF's own geometry (the mesh file through trimesh,
the boxes analytically), so that MuJoCo's handling of meshes is not what is being trusted.
"""

from __future__ import annotations

import collections
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ftaudit import dynamics, model
from tests import engine_locate as loc
from tests.engine import record, scene

PUSHES = [(case, i) for case in loc.SUITE for i in range(len(case.surfaces))]
IDS = [f"{case.name}-{case.scenario.pushes[i].link}" for case, i in PUSHES]


def _collision_distance(robot: str, s: loc.Surface) -> tuple[float, np.ndarray]:
    """The distance (m) of the point to the URDF's collision shape it was found on, and that
    shape's outward normal at its closest point (link frame), without the engine."""
    _, urdf = loc.engine(robot)
    c = urdf.collisions[s.link][int(s.geom.rsplit(":", 1)[1])]
    R = Rotation.from_euler("xyz", c.rpy).as_matrix()
    p = R.T @ (np.array(s.point_link) - c.xyz)  # in the collision's frame
    if c.kind == "box":
        half = np.array(c.size) / 2
        out = np.abs(p) - half
        assert out.max() < 1e-6, "outside the box"
        axis = int(np.argmax(out))
        n = np.zeros(3)
        n[axis] = np.sign(p[axis])
        return float(-out.max()), R @ n
    assert c.kind == "mesh", c.kind
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.load_mesh(scene.mesh_file(c.filename))
    v0, v1, v2 = (mesh.vertices[mesh.faces[:, k]] * c.size for k in range(3))
    dist, face = _on_triangles(p, v0, v1, v2)
    e = np.cross(v1[face] - v0[face], v2[face] - v0[face])
    return dist, R @ (e / np.linalg.norm(e))


def _on_triangles(
    p: np.ndarray, v0: np.ndarray, v1: np.ndarray, v2: np.ndarray
) -> tuple[float, int]:
    """The distance of ``p`` to the planes of the triangles its projection falls in (with a
    relative margin of 1e-6 of their sides) and the nearest of them; inf when in none."""
    e1, e2, w = v1 - v0, v2 - v0, p - v0
    nrm = np.cross(e1, e2)
    area = np.linalg.norm(nrm, axis=1)
    ok = area > 0
    height = np.einsum("ij,ij->i", w, nrm) / np.where(ok, area, 1.0)
    # barycentric coordinates of the projection: [e1 e2] (b1, b2) = w - height n
    d00, d01, d11 = (np.einsum("ij,ij->i", a, b) for a, b in ((e1, e1), (e1, e2), (e2, e2)))
    d20, d21 = np.einsum("ij,ij->i", w, e1), np.einsum("ij,ij->i", w, e2)
    den = np.where(ok, d00 * d11 - d01**2, 1.0)
    b1, b2 = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    inside = ok & (b1 >= -1e-6) & (b2 >= -1e-6) & (b1 + b2 <= 1 + 1e-6)
    if not inside.any():
        return math.inf, -1
    face = int(np.flatnonzero(inside)[np.argmin(np.abs(height[inside]))])
    return float(abs(height[face])), face


@pytest.mark.parametrize("robot", loc.ROBOTS)
def test_the_links_geometry_changes_no_dynamics_and_touches_only_obstacles(robot: str) -> None:
    text, locked = scene.urdf_text(robot)
    urdf = scene.read_urdf(text, locked)
    bare = mujoco.MjModel.from_xml_string(scene.mjcf(urdf, 1e-3))
    m, _ = loc.engine(robot)
    assert m.ngeom == sum(len(c) for c in urdf.collisions.values()) > bare.ngeom == 0
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos"):
        np.testing.assert_array_equal(getattr(m, field), getattr(bare, field))
    # a sphere through a link's surface: a contact only when the obstacles touch the links,
    # and never one between the links, which overlap at their joints
    case = next(c for c in loc.SUITE if c.scenario.robot == robot)
    s, sc = case.surfaces[0], case.scenario
    plan = record.planned(sc)
    q = plan.q[round(sc.pushes[0].start_s / plan.dt)]
    ball = (("ball", s.point_world, 0.02, 0.01),)
    for touch in (False, True):
        extras = scene.Extras(obstacles=ball, link_geoms=True, link_contacts=touch)
        mm = mujoco.MjModel.from_xml_string(scene.mjcf(urdf, 1e-3, extras))
        d = mujoco.MjData(mm)
        d.qpos[:] = q
        mujoco.mj_fwdPosition(mm, d)
        bodies = {
            mm.body(mm.geom_bodyid[g]).name for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)
        }
        assert bodies == ({"world", scene.BODY + s.link} if touch else set()), bodies


def test_the_suite_spreads_its_pushes_over_every_link() -> None:
    for robot in loc.ROBOTS:
        cases = [c for c in loc.SUITE if c.scenario.robot == robot]
        got = collections.Counter(p.link for c in cases for p in c.scenario.pushes)
        links = loc.surface_links(robot)
        want = 2 if robot == "panda" else 1
        assert set(got) == set(links) and min(got.values()) >= want, got
    # the hand and the last links are in; the mount's links and massless frames are not
    assert {"panda_hand", "panda_link7", "panda_leftfinger"} <= set(loc.surface_links("panda"))
    assert "panda_link0" not in loc.surface_links("panda")
    assert {"base_link", "ee_link"}.isdisjoint(loc.surface_links("ur5"))


@pytest.mark.parametrize("case", loc.SUITE, ids=[c.name for c in loc.SUITE])
def test_each_log_is_a_slow_motion_with_separate_pushes(case: loc.Case) -> None:
    sc = case.scenario
    assert 8.0 <= sc.duration_s <= 12.0 and 0.3 <= sc.speed <= 0.6
    assert 3 <= len(sc.pushes) <= 4 and len({p.link for p in sc.pushes}) == len(sc.pushes)
    for a, b in zip(sc.pushes, sc.pushes[1:], strict=False):
        assert b.start_s - (a.start_s + a.duration_s) >= 1.5
    for p in sc.pushes:
        hold = p.duration_s - 2 * p.rise_s
        assert 0.3 <= hold <= 0.6 and 0.005 <= p.rise_s <= 0.02
        assert 20.0 <= float(np.linalg.norm(p.force)) <= 150.0
    assert sc.pushes[-1].start_s + sc.pushes[-1].duration_s < sc.duration_s


@pytest.mark.parametrize(("case", "i"), PUSHES, ids=IDS)
def test_a_push_acts_on_its_link_surface_into_it(case: loc.Case, i: int) -> None:
    sc, s, p = case.scenario, case.surfaces[i], case.scenario.pushes[i]
    assert p.point == s.point_link and p.link == s.link
    # the engine: at the push's planned start, a ray back along the normal from outside meets
    # the link's geom first, at the point
    m, _ = loc.engine(sc.robot)
    plan = record.planned(sc)
    d = loc._at(m, plan.q[round(p.start_s / plan.dt)])
    body = m.body(scene.BODY + p.link).id
    R = d.xmat[body].reshape(3, 3)
    point = d.xpos[body] + R @ np.array(s.point_link)
    n = R @ np.array(s.normal_link)
    np.testing.assert_allclose(point, s.point_world, atol=1e-12)
    np.testing.assert_allclose(n, s.normal_world, atol=1e-12)
    x, hit, normal = loc.ray(m, d, point + 0.05 * n, -n)
    assert m.geom(hit).name == s.geom and m.geom_bodyid[hit] == body
    assert abs(x - 0.05) < 1e-6
    np.testing.assert_allclose(normal, n, atol=1e-9)
    # the URDF's own geometry: the point is on the shape, the normal is its face's
    dist, face_normal = _collision_distance(sc.robot, s)
    assert dist < 1e-6
    assert float(face_normal @ np.array(s.normal_link)) > math.cos(math.radians(1.0))
    # the force: into the surface, within the friction cone about the inward normal
    F = np.array(p.force)
    assert F @ n < 0
    angle = math.degrees(math.acos(-(F @ n) / np.linalg.norm(F)))
    assert angle <= loc.CONE_DEG + 1e-9


def test_a_log_is_written_once_with_its_contacts(tmp_path: Path) -> None:
    case = loc.scenario("panda", 2, count=1)
    path = loc.log_for(case, tmp_path)
    truth = json.loads(Path(str(path) + ".truth.json").read_text(encoding="utf-8"))
    (c,) = truth["contacts"]
    assert c["link"] == case.scenario.pushes[0].link and c["moved_by"]
    (ev,) = truth["events"]
    assert (c["start_s"], c["end_s"]) == (ev["start_s"], ev["end_s"])
    stamp = path.stat().st_mtime_ns, Path(str(path) + ".truth.json").stat().st_mtime_ns
    assert loc.log_for(case, tmp_path) == path
    assert (path.stat().st_mtime_ns, Path(str(path) + ".truth.json").stat().st_mtime_ns) == stamp


def test_the_base_sensor_carries_the_force_that_turns_with_the_link() -> None:
    """Noise-free: the plate's wrench minus the model's base wrench is the truth's force, which
    at the peak is not the world force of the start (the link has turned)."""
    case = loc.scenario("panda", 3, count=1, noise_free=True)
    run = record.simulate(case.scenario, link_forces=True)
    (c,) = loc._push_truth(case, run)
    rob = model.load_robot(model.RobotSpec(name="panda"))
    tare = run.wrench - dynamics.expected_wrenches(rob, run.q, run.v, run.qacc).base
    k = round(c["peak_s"] / (float(run.t_ns[1] - run.t_ns[0]) * 1e-9))
    np.testing.assert_allclose(tare[k, :3] - tare[0, :3], c["force_world_N"], atol=1e-6)
    turned = np.subtract(c["force_world_N"], c["force_world_start_N"])
    assert np.linalg.norm(turned) > 0.05 * c["peak_N"]


@pytest.mark.slow
@pytest.mark.parametrize("case", loc.SUITE, ids=[c.name for c in loc.SUITE])
def test_the_truth_holds_every_contact(case: loc.Case) -> None:
    path = loc.log_for(case)
    assert path.is_file()
    truth = json.loads(Path(str(path) + ".truth.json").read_text(encoding="utf-8"))
    pushes = [e for e in truth["events"] if e["kind"] == "push"]
    assert len(truth["contacts"]) == len(case.scenario.pushes) == len(pushes)
    assert [e["kind"] for e in truth["events"]] == ["push"] * len(pushes)  # nothing else touched
    for c, p, s, ev in zip(
        truth["contacts"], case.scenario.pushes, case.surfaces, pushes, strict=True
    ):
        assert c["kind"] == "push" and c["link"] == p.link == s.link
        assert (c["start_s"], c["end_s"]) == (ev["start_s"], ev["end_s"])
        assert c["start_s"] < c["peak_s"] < c["end_s"]
        np.testing.assert_allclose(c["point_link_m"], s.point_link, atol=0)
        np.testing.assert_allclose(c["force_world_start_N"], p.force, rtol=1e-12, atol=1e-12)
        # the engine tracks the plan until the push: its point is where it was planned
        np.testing.assert_allclose(c["point_world_start_m"], s.point_world, atol=1e-3)
        # the force turns with the link: into the surface, within the cone, start to peak
        for when in ("start", "peak"):
            n = np.array(c[f"normal_world_{when}"])
            F = np.array(c["force_world_N" if when == "peak" else "force_world_start_N"])
            assert F @ n < 0
            assert math.degrees(math.acos(-(F @ n) / np.linalg.norm(F))) <= loc.CONE_DEG + 0.5
        assert c["cone_deg"] <= loc.CONE_DEG + 0.5
        np.testing.assert_allclose(np.linalg.norm(c["force_link_N"]), c["peak_N"], rtol=1e-12)


MU_CONE_DEG = 55.0  # the engine's pyramidal friction cone at friction 1: atan(sqrt(2)) at its edges


@pytest.mark.slow
def test_each_obstacle_contact_is_on_its_link_surface_pushing_into_it() -> None:
    """Obstacles (built on first use, hence one test): each is touched once, by its link only,
    at a point on the link's collision surface, with a force into it; the arm goes on after."""
    suite = loc.obstacle_suite()
    balls = [b for case in suite for b in case.balls]
    assert (
        len(balls) >= 10 and len({(c.scenario.robot, b.link) for c in suite for b in c.balls}) >= 4
    )
    for case in suite:
        path = loc.log_for(case)
        truth = json.loads(Path(str(path) + ".truth.json").read_text(encoding="utf-8"))
        assert [e["kind"] for e in truth["events"]] == ["obstacle"] * len(case.balls)
        assert len(truth["contacts"]) == len(case.balls)
        m, _ = loc.engine(case.scenario.robot)
        for i, (c, ball, ev) in enumerate(
            zip(truth["contacts"], case.balls, truth["events"], strict=True)
        ):
            assert c["obstacle"] == f"ball{i}" and c["link"] == ball.link, (
                c["obstacle"],
                c["link"],
            )
            assert c["links_touched"] == [ball.link] and c["kind"] == "obstacle"
            assert (c["start_s"], c["end_s"]) == (ev["start_s"], ev["end_s"])
            assert c["start_s"] <= c["peak_s"] < c["end_s"]
            # the link frame's pose is the engine's at the peak's posture
            d = loc._at(m, np.array(c["q_peak"]))
            body = m.body(scene.BODY + c["link"]).id
            x, R = d.xpos[body], d.xmat[body].reshape(3, 3)
            np.testing.assert_allclose(c["link_origin_m"], x, atol=1e-9)
            np.testing.assert_allclose(c["link_rotation"], R, atol=1e-9)
            p, n = np.array(c["point_world_m"]), np.array(c["normal_world"])
            np.testing.assert_allclose(x + R @ np.array(c["point_link_m"]), p, atol=1e-9)
            # on the link's surface: a ray back along the normal meets the link there (the
            # point is halfway through the overlap)
            hit_x, hit, _ = loc.ray(m, d, p + 0.05 * n, -n)
            assert m.geom_bodyid[hit] == body
            assert abs(hit_x - 0.05) <= c["depth_m"] / 2 + 0.003, hit_x
            # the obstacle pushes the link: away from its centre, into the surface, in the cone
            F = np.array(c["force_world_N"])
            assert F @ (p - np.array(ball.centre)) > 0 and F @ n < 0
            assert c["cone_deg"] <= MU_CONE_DEG
            assert loc.FORCE_N[0] <= c["peak_N"] <= loc.FORCE_N[1], c["peak_N"]
            assert c["tracking_after_rad"] < 0.01  # not stuck, not thrown off


@pytest.mark.slow
def test_every_obstacle_contact_is_an_event() -> None:
    obstacles = [r for r in loc.located() if r.kind is loc.Kind.OBSTACLE]
    assert len({r.log for r in obstacles}) == len(loc.obstacle_suite())
    assert len(obstacles) == 3 * sum(len(c.balls) for c in loc.obstacle_suite())
    assert all(r.found for r in obstacles), [(r.log, r.link) for r in obstacles if not r.found]
