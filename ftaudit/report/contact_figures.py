"""The report's pictures of where the contacts were: per event, the arm at the pose of the
event's strongest sample (each link's collision surface as dots, the touched link darker, the
joints' skeleton), each layout's contact point and the force pushing on the robot there, seen
from the front (x-z), the side (y-z) and the top (x-y) of ``F_0``, to one scale in all three."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ftaudit import dynamics
from ftaudit.contact.arrows import arrow_tail
from ftaudit.contact.locate import Candidate, ContactEstimate
from ftaudit.contact.surfaces import Surfaces
from ftaudit.detect.records import Event
from ftaudit.model import RobotModel
from ftaudit.report.svg import Figure, Panel, plot_width

MOST = 12  # pictures in a report: the events with the largest peak forces
VIEWS = (("front", 0, 2), ("side", 1, 2), ("top", 0, 1))  # title, the axes drawn across, up
AXES = "xyz"
# per layout: marker, colour, diameter (px) and hollow, so that points that coincide all show
MARKS = {
    "joints": ("s", "tab:blue", 11.0, True),
    "base": ("o", "tab:orange", 9.0, True),
    "fused": ("o", "tab:red", 5.0, False),
}
SURFACE, TOUCHED = "0.8", "0.45"  # grey levels of the links' dots
PREFERRED = ("fused", "joints", "base")  # whose link is drawn touched and whose force drawn


@dataclass(frozen=True)
class ContactPicture:
    """One event's picture: the event's number in the log (from 1), its strongest sample's
    time (s from the log's start), the link drawn as touched, and the figure."""

    number: int
    at_s: float
    link: str | None
    figure: Figure


def chosen(events: Sequence[Event], most: int = MOST) -> list[tuple[int, Event]]:
    """The events to draw, as (number from 1, event): those with a contact estimate at a known
    pose, the largest peak force first, at most ``most``."""
    drawable = [(n, e) for n, e in enumerate(events, 1) if _pose_of(e) is not None]
    drawable.sort(key=lambda ne: -(ne[1].peak_force_N or 0.0))
    return drawable[:most]


def contact_picture(
    robot: RobotModel, surfaces: Surfaces, number: int, event: Event
) -> ContactPicture:
    """The picture of one event (which has a contact estimate at a known pose)."""
    pose = _pose_of(event)
    assert pose is not None, "chosen() keeps the events with a pose"
    at_s, q = pose
    touched = _touched(event.contact)
    skeleton, placed = dynamics.arm_pose(robot, np.asarray(q), [s.frame for s in surfaces.links])
    clouds = {s.link: _placed(placed[s.frame], s.points) for s in surfaces.links}
    best = {name: est.best for name, est in event.contact.items()}
    located = {name: b for name, b in best.items() if b is not None and b.point_world_m is not None}
    arrow = _arrow(located)
    everything = [*clouds.values(), skeleton.reshape(-1, 3)]
    everything += [np.asarray([b.point_world_m]) for b in located.values()]
    if arrow is not None:
        everything.append(arrow)
    lims = _cube(np.vstack(everything))
    fig = Figure(1, 3, sharex=False, height=plot_width(3))
    for col, (title, i, j) in enumerate(VIEWS):
        p = fig[0, col]
        p.title = f"{title} ({AXES[i]}-{AXES[j]})"
        p.xlabel, p.ylabel = f"{AXES[i]} [m]", f"{AXES[j]} [m]"
        p.xlim, p.ylim = lims[i], lims[j]
        _draw_view(p, i, j, clouds, touched, skeleton, located, arrow)
    return ContactPicture(number, at_s, touched, fig)


def _pose_of(event: Event) -> tuple[float, tuple[float, ...]] | None:
    """The time and joint positions of the strongest sample the contact estimate used."""
    for est in event.contact.values():
        if est.q_rad is not None and est.at_s is not None:
            return est.at_s, est.q_rad
    return None


def _touched(contact: dict[str, ContactEstimate]) -> str | None:
    """The link drawn as touched: the most probable one of the fused estimate, else of the
    joints', else of the base's."""
    for name in PREFERRED:
        est = contact.get(name)
        if est is not None and est.best is not None:
            return est.best.link
    return None


def _placed(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points given in a frame, in ``F_0`` (T the frame's placement in ``F_0``)."""
    placed: np.ndarray = np.asarray(points) @ T[:3, :3].T + T[:3, 3]
    return placed


def _arrow(located: dict[str, Candidate]) -> np.ndarray | None:
    """The force arrow as its tail and tip in ``F_0`` ((2, 3) m, ``contact.arrows``): into the
    point of the fused estimate (else the joints', else the base's); None without a point with
    a force."""
    for name in PREFERRED:
        b = located.get(name)
        if b is not None and b.force_world_N is not None and b.point_world_m is not None:
            return np.array([arrow_tail(b.point_world_m, b.force_world_N), b.point_world_m])
    return None


def _cube(points: np.ndarray) -> list[tuple[float, float]]:
    """Limits of x, y and z that span the same length, the largest extent and 10 % more."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    half = 0.55 * max(float((hi - lo).max()), 0.1)
    mid = (lo + hi) / 2
    return [(float(m - half), float(m + half)) for m in mid]


def _draw_view(
    p: Panel,
    i: int,
    j: int,
    clouds: dict[str, np.ndarray],
    touched: str | None,
    skeleton: np.ndarray,
    located: dict[str, Candidate],
    arrow: np.ndarray | None,
) -> None:
    """One view: the axes ``i`` across and ``j`` up."""
    for link, pts in clouds.items():
        if link != touched:
            p.points(pts[:, i], pts[:, j], c=SURFACE, size=2, marker="dot")
    if touched in clouds:
        pts = clouds[touched]
        p.points(pts[:, i], pts[:, j], c=TOUCHED, size=2, marker="dot")
    nan = np.full((len(skeleton), 1), np.nan)
    xs = np.hstack([skeleton[:, :, i], nan]).ravel()
    ys = np.hstack([skeleton[:, :, j], nan]).ravel()
    p.line(xs, ys, c="k", width=1.5)
    if arrow is not None:
        _draw_arrow(p, arrow[:, [i, j]])
    for name, b in located.items():
        marker, c, size, hollow = MARKS[name]
        x = np.asarray(b.point_world_m)
        p.points([x[i]], [x[j]], c=c, size=size, marker=marker, hollow=hollow, width=1.5)


def _draw_arrow(p: Panel, ends: np.ndarray) -> None:
    """A force arrow from its tail to its tip (2-D, m), its head a quarter of it long; only the
    shaft's projection, whatever its length in this view."""
    tail, tip = ends
    p.line([tail[0], tip[0]], [tail[1], tip[1]], c="tab:red", width=2.0)
    d = tip - tail
    if float(np.hypot(*d)) < 1e-9:
        return
    back = -0.25 * d
    for turn in (0.45, -0.45):
        c, s = np.cos(turn), np.sin(turn)
        head = tip + np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]])
        p.line([tip[0], head[0]], [tip[1], head[1]], c="tab:red", width=2.0)
