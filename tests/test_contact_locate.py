"""The contact's link, point and force from an event's residuals (``ftaudit.contact.locate``),
on residuals made by pinocchio's RNEA with the contact's force acting (``dynamics.
rnea_with_contacts``), on surfaces of points spread over spheres about each link."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ftaudit import dynamics, model
from ftaudit.contact.locate import locate, strong_samples

SIGMA_J = 0.05  # N m
SIGMA_B = np.array([0.3, 0.3, 0.3, 0.02, 0.02, 0.02])  # N, N m


@dataclass(frozen=True)
class Ball:
    """A sphere of points about a link frame's origin (a stand-in surface)."""

    link: str
    frame: str
    points: np.ndarray
    normals: np.ndarray
    area_m2: float
    source: str = "primitive"


def ball(link: str, radius: float, centre: np.ndarray, spacing: float = 0.008) -> Ball:
    n = int(4 * np.pi * radius**2 / spacing**2)
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    theta = np.pi * (1 + 5**0.5) * k
    u = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return Ball(link, link, centre + radius * u, u, 4 * np.pi * radius**2)


@pytest.fixture(scope="module")
def panda() -> model.RobotModel:
    return model.load_robot(model.RobotSpec(name="panda"))


def residuals_of(
    robot: model.RobotModel, link: str, point: np.ndarray, force: np.ndarray, q: np.ndarray,
    rng: np.random.Generator,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:  # fmt: skip
    """The joint and base residuals of a point force (F_0, on the robot) at ``point`` of
    ``link`` (its frame's coordinates), with white noise."""
    zero = np.zeros_like(q)
    F = np.concatenate([force, np.zeros(3)])
    with_contact = dynamics.rnea_with_contacts(robot, q, zero, zero, [(link, point, F)])
    free = dynamics.rnea_with_contacts(robot, q, zero, zero, [])
    sig_j = np.full(robot.dof, SIGMA_J)
    res = {
        "joints": with_contact.tau - free.tau + rng.normal(size=q.shape) * sig_j,
        "base": with_contact.base - free.base + rng.normal(size=(q.shape[0], 6)) * SIGMA_B,
    }
    return res, {"joints": sig_j, "base": SIGMA_B}


def motion(robot: model.RobotModel, K: int = 40) -> np.ndarray:
    q0 = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    t = np.linspace(0, 1, K)[:, None]
    return q0 + 0.15 * np.sin(2 * np.pi * t * np.arange(1, robot.dof + 1) / 3)


def surfaces(robot: model.RobotModel, spacing: float = 0.008) -> list[Ball]:
    frames = [*model.link_frames(robot), "panda_hand"]
    return [ball(f, 0.06, np.array([0.0, 0.0, 0.0]), spacing) for f in frames]


def located(robot, surf, q, res, sig, reference=False):
    """``locate`` with the balls sampled at 3 mm as the fine surfaces."""
    fine = [ball(s.link, 0.06, np.zeros(3), 0.003) for s in surf]
    return locate(robot, surf, q, res, sig, fine=fine, reference=reference)


def inward(normal: np.ndarray, tilt_deg: float, rng: np.random.Generator) -> np.ndarray:
    t = np.cross(normal, rng.normal(size=3))
    t /= np.linalg.norm(t)
    a = np.radians(tilt_deg)
    return -(np.cos(a) * normal + np.sin(a) * t)


@pytest.mark.parametrize("link", ["panda_link5", "panda_link7", "panda_hand"])
def test_a_push_on_a_distal_link_is_placed_by_each_layout(panda, link):
    """A 60 N push into the surface, 15 degrees off its normal, on a link the joints see with
    five or more joints: every layout names the link, the joints and the fused estimate place
    the point within 1.5 cm and the force within 10 %."""
    rng = np.random.default_rng(4)
    q = motion(panda)
    surf = surfaces(panda)
    s = next(x for x in surf if x.link == link)
    i = 137
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    n_world = R[0] @ s.normals[i]
    force = 60.0 * inward(n_world, 15.0, rng)
    res, sig = residuals_of(panda, s.frame, s.points[i], force, q, rng)
    got = located(panda, surf, q, res, sig)
    assert set(got) == {"joints", "base", "fused"}
    for layout in ("joints", "fused"):
        best = got[layout].best
        assert best is not None and got[layout].isolated, layout
        assert best.link == link and best.probability > 0.9, (layout, got[layout].candidates)
        assert best.point_link_m is not None
        err = np.linalg.norm(np.array(best.point_link_m) - s.points[i])
        assert err < 0.015, (layout, err)
        assert abs(np.linalg.norm(best.force_world_N) - 60.0) < 6.0, (layout, best)
    base = got["base"]
    true = [c for c in base.candidates if c.link == link]
    assert true and true[0].point_link_m is not None
    assert np.linalg.norm(np.array(true[0].point_link_m) - s.points[i]) < 0.015


def test_a_push_the_joints_see_with_two_joints_is_named_not_placed(panda):
    """On panda_link2 only two joints respond: the joints name the link and say that they
    place no point; the base wrench (the line of action) still places it."""
    rng = np.random.default_rng(5)
    q = motion(panda)
    surf = surfaces(panda)
    s = next(x for x in surf if x.link == "panda_link2")
    i = 311
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    force = 80.0 * inward(R[0] @ s.normals[i], 10.0, rng)
    res, sig = residuals_of(panda, s.frame, s.points[i], force, q, rng)
    got = located(panda, surf, q, res, sig)
    joints = got["joints"]
    assert not joints.isolated and joints.note is not None and "panda_link2" in joints.note
    assert joints.best is not None and joints.best.point_link_m is None
    for layout in ("base", "fused"):
        true = [c for c in got[layout].candidates if c.link == "panda_link2"]
        assert true and true[0].point_link_m is not None, layout
        assert np.linalg.norm(np.array(true[0].point_link_m) - s.points[i]) < 0.02, layout
    assert got["fused"].best is not None and got["fused"].best.link == "panda_link2"


def test_the_far_side_of_the_line_of_action_is_not_a_contact(panda):
    """The base wrench's line of action crosses a ball twice; the push enters at one point, and
    the point where the line leaves (the force pointing out of the surface) is not chosen."""
    rng = np.random.default_rng(6)
    q = motion(panda)
    surf = [s for s in surfaces(panda) if s.link == "panda_link6"]
    s = surf[0]
    i = 50
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    force = 50.0 * inward(R[0] @ s.normals[i], 0.0, rng)
    res, sig = residuals_of(panda, s.frame, s.points[i], force, q, rng)
    best = located(panda, surf, q, {"base": res["base"]}, {"base": sig["base"]})["base"].best
    assert best is not None and best.point_link_m is not None
    assert np.linalg.norm(np.array(best.point_link_m) - s.points[i]) < 0.015
    opposite = -s.points[i]  # the line through the ball's centre leaves on the other side
    assert np.linalg.norm(np.array(best.point_link_m) - opposite) > 0.1


def test_the_strongest_samples_are_used():
    w = np.array([0.0, 1.0, 5.0, 10.0, 6.0, 4.9, np.nan, 7.0])
    np.testing.assert_array_equal(strong_samples(w), [2, 3, 4, 7])
    many = np.ones(100)
    got = strong_samples(many, most=5)
    np.testing.assert_array_equal(got, [0, 25, 50, 74, 99])


@pytest.mark.parametrize(
    "link, i, layouts",
    [("panda_link5", 137, None), ("panda_link2", 311, None), ("panda_link6", 50, ("base",)),
     ("panda_link4", 400, ("joints",)), ("panda_hand", 20, None)],
)  # fmt: skip
def test_the_two_level_search_agrees_with_every_point_searched(panda, link, i, layouts):
    """The search of every fourth point, then every point about the probable ones, gives the
    plain search's links, points and forces, and its probabilities within 0.01."""
    rng = np.random.default_rng(i)
    q = motion(panda)
    surf = surfaces(panda)
    s = next(x for x in surf if x.link == link)
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    force = 70.0 * inward(R[0] @ s.normals[i], 12.0, rng)
    res, sig = residuals_of(panda, s.frame, s.points[i], force, q, rng)
    if layouts:
        res, sig = {n: res[n] for n in layouts}, {n: sig[n] for n in layouts}
    fast = located(panda, surf, q, res, sig)
    plain = located(panda, surf, q, res, sig, reference=True)
    assert set(fast) == set(plain)
    for name in plain:
        a, b = fast[name], plain[name]
        assert a.isolated == b.isolated and a.note == b.note and a.samples == b.samples
        assert [c.link for c in a.candidates][:1] == [c.link for c in b.candidates][:1]
        x, y = a.candidates[0], b.candidates[0]
        assert x.point_link_m == y.point_link_m and x.force_world_N == y.force_world_N, name
        assert abs(x.probability - y.probability) < 0.01, name


def test_an_analysis_of_a_robot_without_collision_geometry_says_the_surfaces_are_capsules(
    tmp_path,
):
    """The LWA 4D's URDF has no collision elements: its events are placed on capsules about the
    links, each candidate says so, summary.json carries them, and a finding names the links."""
    from ftaudit import simulate as sim
    from ftaudit.config import CellConfig
    from ftaudit.pipeline import analyze
    from ftaudit.records import LogFormat
    from ftaudit.summary import summary
    from tests.conftest import noisy_config

    cfg = noisy_config(duration_s=6.0, rest_s=1.5)
    path = tmp_path / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    a = analyze(path, CellConfig())
    assert a.events.events
    codes = [f.id for f in a.findings]
    assert "surfaces.no_collision" in codes
    s = summary(a)
    for e in s["events"]:
        assert set(e["contact"]) == {"joints", "base", "fused"}
        for est in e["contact"].values():
            assert est["candidates"] and all(c["surface"] == "capsule" for c in est["candidates"])
            assert est["misfit_scale"] >= 1.0


def test_samples_with_gaps_are_left_out_and_none_left_is_said(panda):
    """Rows whose pose or residuals are not finite (a gap) are not used; when none is left,
    each layout says so instead of failing."""
    rng = np.random.default_rng(9)
    q = motion(panda)
    surf = surfaces(panda)
    s = surf[4]
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    force = 60.0 * inward(R[0] @ s.normals[100], 10.0, rng)
    res, sig = residuals_of(panda, s.frame, s.points[100], force, q, rng)
    q_gap = q.copy()
    q_gap[::2] = np.nan
    res["base"][1::4] = np.nan
    got = located(panda, surf, q_gap, res, sig)
    assert got["fused"].isolated and got["fused"].best.link == s.link
    assert got["fused"].samples <= len(q) // 2
    none = located(panda, surf, np.full_like(q, np.nan), res, sig)
    for est in none.values():
        assert not est.isolated and est.samples == 0 and "no sample" in est.note


def test_the_point_uncertainty_counts_the_sampling_and_a_sliding_contact(panda):
    """A 60 N push held at one point is stated to within the fine surface's sampling (at least
    the RMS distance of a square of the area a point stands for, with its error inside twice
    it); the same push sliding 3 cm along the surface during the event is stated with at least
    half the RMS distance of its true points from the estimate."""
    rng = np.random.default_rng(8)
    q = motion(panda)
    surf = surfaces(panda)
    s = next(x for x in surf if x.link == "panda_hand")
    start = s.points[137]
    tangent = np.cross(s.normals[137], [0.0, 0.0, 1.0])
    tangent /= np.linalg.norm(tangent)
    R, _, _, _ = dynamics.frame_motion(panda, q, s.frame)
    fine_area = 4 * np.pi * 0.06**2 / int(4 * np.pi * 0.06**2 / 0.003**2)

    def push(points: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        rows = [residuals_of(panda, s.frame, p, 60.0 * inward(R[k] @ (p / 0.06), 10.0, rng),
                             q[k : k + 1], rng) for k, p in enumerate(points)]  # fmt: skip
        return {n: np.concatenate([r[0][n] for r in rows]) for n in rows[0][0]}, rows[0][1]

    held = np.repeat(start[None], q.shape[0], axis=0)
    t = np.linspace(-0.015, 0.015, q.shape[0])[:, None]
    path = start + t * tangent
    path = 0.06 * path / np.linalg.norm(path, axis=1, keepdims=True)
    for points, sliding in ((held, False), (path, True)):
        res, sig = push(points)
        got = located(panda, surf, q, res, sig)["fused"]
        best = got.best
        assert best is not None and best.link == "panda_hand" and got.isolated
        assert best.point_link_m is not None and best.point_uncertainty_m is not None
        est, unc = np.array(best.point_link_m), best.point_uncertainty_m
        if sliding:
            used = strong_samples(np.ones(q.shape[0]))
            rms = float(np.sqrt(np.mean(np.sum((points[used] - est) ** 2, axis=1))))
            assert unc >= 0.5 * rms > 0.003, (unc, rms)
        else:
            assert unc >= np.sqrt(fine_area / 6) - 1e-12
            assert np.linalg.norm(est - start) <= 2 * unc, (est - start, unc)
