"""The report's pictures of where each event touched the robot (``report.contact_figures``):
the arm drawn at the pose of the estimate's strongest sample, its skeleton where pinocchio's
kinematics put the joints, each layout's point where the estimate says, one scale in the three
views, the largest events first; and the report shows them."""

from __future__ import annotations

import base64
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pytest

from ftaudit import dynamics, report
from ftaudit import simulate as sim
from ftaudit.config import CellConfig
from ftaudit.contact.surfaces import link_surfaces
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat
from ftaudit.report.contact_figures import MOST, VIEWS, chosen, contact_picture
from ftaudit.summary import summary

from .conftest import noisy_config


@pytest.fixture(scope="module")
def a(tmp_path_factory):
    cfg = noisy_config(duration_s=6.0, rest_s=1.5, robot="panda")
    path = tmp_path_factory.mktemp("contact_figures") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return analyze(path, CellConfig())


def test_the_skeleton_and_the_frames_are_where_the_compiled_kinematics_put_them(a):
    """arm_pose's joint origins equal the compiled kinematics pass's positions of the joints'
    frames, and its frame placements frame_motion's, at the event's pose."""
    robot = a.robot
    q = np.array(a.events.events[0].contact["fused"].q_rad)
    frames = [s.frame for s in link_surfaces(robot).links]
    skeleton, placed = dynamics.arm_pose(robot, q, frames)
    model = robot.pin_model
    assert skeleton.shape == (model.njoints - 1, 2, 3)
    for j in range(1, model.njoints):
        end = dynamics.frame_positions(robot, q[None], model.names[j], compiled=True)[0]
        np.testing.assert_allclose(skeleton[j - 1, 1], end, atol=1e-9)
        np.testing.assert_allclose(skeleton[j - 1, 0], skeleton[model.parents[j] - 1, 1]
                                   if model.parents[j] else np.zeros(3), atol=1e-12)  # fmt: skip
    for frame in frames:
        R, t, _, _ = dynamics.frame_motion(robot, q[None], frame)
        np.testing.assert_allclose(placed[frame][:3, :3], R[0], atol=1e-12)
        np.testing.assert_allclose(placed[frame][:3, 3], t[0], atol=1e-12)


def test_a_picture_shows_the_pose_and_the_points_to_one_scale(a):
    """Each view spans the same length across and up, holds every layout's point and the arm's
    surface points, and draws the point of each layout where its estimate puts it in F_0."""
    surfaces = link_surfaces(a.robot)
    drawn = chosen(a.events.events)
    assert drawn
    for n, e in drawn:
        pic = contact_picture(a.robot, surfaces, n, e)
        assert pic.number == n and pic.at_s == e.contact["fused"].at_s
        assert pic.link == e.contact["fused"].best.link
        points = {k: np.array(c.best.point_world_m) for k, c in e.contact.items()
                  if c.best is not None and c.best.point_world_m is not None}  # fmt: skip
        assert points
        for col, (_, i, j) in enumerate(VIEWS):
            p = pic.figure[0, col]
            (x0, x1), (y0, y1) = p.xlim, p.ylim
            assert x1 - x0 == pytest.approx(y1 - y0, rel=1e-12)
            marks = [m for m in p.marks if m.kind == "points" and m.marker != "dot"]
            assert len(marks) == len(points)
            for m, x in zip(marks, points.values(), strict=True):
                assert (m.x[0], m.y[0]) == (x[i], x[j])
                assert x0 < x[i] < x1 and y0 < x[j] < y1
            dots = np.concatenate([m.x for m in p.marks if m.marker == "dot"])
            assert x0 <= dots.min() and dots.max() <= x1
        ET.fromstring(pic.figure.svg())


def test_the_largest_events_are_drawn_first_and_at_most_a_dozen(a):
    """Of many events the ones with the largest peak force are drawn, largest first; an event
    without a pose (no finite sample) is not drawn."""
    e = a.events.events[0]
    forces = np.random.default_rng(4).permutation(np.arange(1.0, MOST + 6))
    many = [replace(e, peak_force_N=float(f)) for f in forces]
    blind = {k: replace(c, q_rad=None, at_s=None) for k, c in e.contact.items()}
    many.append(replace(e, peak_force_N=1e6, contact=blind))
    got = chosen(many)
    assert len(got) == MOST
    assert [ev.peak_force_N for _, ev in got] == sorted(forces, reverse=True)[:MOST]
    assert [n for n, _ in got] == [int(np.flatnonzero(forces == ev.peak_force_N)[0]) + 1
                                   for _, ev in got]  # fmt: skip


def test_the_report_shows_a_picture_per_located_event(a):
    """The report holds one picture per drawable event, each an SVG, with its caption naming
    the event's time and link; figure keys follow the peak force."""
    figs = report.figures(a)
    keys = [k for k in figs if k.startswith("contact_")]
    expect = [f"contact_{n}" for n, _ in chosen(a.events.events)]
    assert keys == expect and keys
    s = summary(a)
    estimates = [c for e in s["events"] for c in e["contact"].values()]
    assert estimates and all(c["supported"] and not c["not_assessable"] for c in estimates)
    html = report.render_html(s, figs)
    assert "Not supported by this log" not in html and "Untrusted:" not in html
    for n, e in chosen(a.events.events):
        assert f'alt="event {n}: where the contact was"' in html
        assert f"Event {n} at {e.contact['fused'].at_s:.3f} s" in html
        url = figs[f"contact_{n}"]
        ET.fromstring(base64.b64decode(url.split(",", 1)[1]))
