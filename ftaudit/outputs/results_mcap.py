"""results.mcap (``write_results_mcap``, encoded by ``results_encoding``): the results as ROS 2
topics to open beside the log in Foxglove or PlotJuggler; header stamp = log
time = the grid time (joint header clock, ns; the F/T clock offset is compensated):

- ``/ftaudit/joints/{expected,residual,external,bias}``: ``sensor_msgs/msg/JointState``, ``name``
  the model's joint names, ``effort`` in N m (position and velocity empty);
- ``/ftaudit/base/{expected,residual,external,bias}``: ``geometry_msgs/msg/WrenchStamped`` in
  the base sensor's frame (``header.frame_id``), N and N m;
- ``/ftaudit/mdf``: ``std_msgs/msg/Float64MultiArray``, minimum detectable EE force (N, worst
  direction, inf where blind) per layout named in ``layout.dim[0].label``, at the evaluated poses
  (at most 2000 along the log);
- ``/ftaudit/events``: ``std_msgs/msg/String``, the summary's event as JSON (plus ``t_start_ns``,
  ``t_end_ns``), published at the event's start;
- ``/ftaudit/in_event``: ``std_msgs/msg/Bool``, the event mask at the first sample and at each
  change;
- ``/ftaudit/contacts``: ``visualization_msgs/msg/MarkerArray``, per event whose contact has a
  point, at its strongest sample: per layout a sphere at the point and the force as an arrow,
  in the touched link's frame (``frame_locked``), and a text; they live as long as the event.

The per-sample topics have one message per valid sample (``valid_joints`` / ``valid_base``);
invalid samples are not published.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftaudit import __version__, dynamics
from ftaudit.atomic import atomic_write
from ftaudit.contact.surfaces import link_surfaces
from ftaudit.detect import Event, EventAnalysis
from ftaudit.model import RobotModel
from ftaudit.outputs.contact_markers import ContactMarker
from ftaudit.outputs.results_encoding import LayoutResults, Results, write_results
from ftaudit.residuals import Layout
from ftaudit.verdicts import Verdict, withheld_for

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis


def _layout_results(lay: Layout | None, ev: EventAnalysis, name: str) -> LayoutResults | None:
    if lay is None:
        return None
    f = ev.filters.get(name)
    out = f.run.outputs(("e", "b")) if f is not None else None
    return LayoutResults(
        names=lay.channels,
        expected=lay.pred,
        residual=lay.res,
        external=out["e"] if out is not None else None,
        bias=out["b"] if out is not None else None,
        valid=lay.valid,
    )


def contact_markers(
    robot: RobotModel,
    events: tuple[Event, ...],
    t_ns: np.ndarray,
    verdicts: Mapping[str, Verdict],
) -> tuple[np.ndarray, tuple[tuple[ContactMarker, ...], ...]]:
    """The markers of the events whose contact estimate places a point: their stamps (grid
    clock, ns: the estimate's strongest sample) and, per event, one marker per layout with a
    point, the point and the force in the touched link's frame at that sample; the text says
    when a layout it rests on is not assessable."""
    stamps: list[int] = []
    arrays: list[tuple[ContactMarker, ...]] = []
    surfaces = link_surfaces(robot) if any(e.contact for e in events) else None
    for number, e in enumerate(events, 1):
        placed = {n: est for n, est in e.contact.items()
                  if est.best is not None and est.best.point_link_m is not None}  # fmt: skip
        first = next(iter(placed.values()), None)
        if surfaces is None or first is None or first.strongest is None or first.q_rad is None:
            continue
        frames = {n: surfaces.of(est.best.link).frame for n, est in placed.items() if est.best}
        _, pose = dynamics.arm_pose(robot, np.asarray(first.q_rad), sorted(set(frames.values())))
        life = int(t_ns[e.end] - t_ns[e.start])
        markers = []
        for name, est in placed.items():
            b = est.best
            assert b is not None and b.point_link_m is not None
            frame = frames[name]
            force = None
            if b.force_world_N is not None:
                f = pose[frame][:3, :3].T @ np.asarray(b.force_world_N)
                force = (float(f[0]), float(f[1]), float(f[2]))
            size = f"{np.linalg.norm(b.force_world_N):.0f} N" if b.force_world_N else "no force"
            text = f"event {number} ({name}): {b.link}, {size}"
            withheld = withheld_for(verdicts, name)
            if withheld:
                text += f" (untrusted: {', '.join(withheld)} not assessable)"
            markers.append(ContactMarker(number, name, frame, b.point_link_m, force, life, text))
        stamps.append(int(t_ns[e.start + first.strongest]))
        arrays.append(tuple(markers))
    return np.array(stamps, dtype=np.int64), tuple(arrays)


def results_record(a: Analysis) -> Results:
    """The arrays of results.mcap from one analysis (grid clock, channel units)."""
    from ftaudit.summary import event_dict  # at call time: the summary imports the pipeline

    t_ns = a.grid.t_ns
    ev = a.events
    det = a.detectability
    layouts = tuple(det.mdf)
    mdf = np.column_stack([det.mdf[k] for k in layouts]) if layouts else np.empty((0, 0))
    posed = a.grid.valid[det.idx] if layouts else np.zeros(0, dtype=bool)
    texts = tuple(
        json.dumps(
            {
                **event_dict(e, a.verdicts),
                "t_start_ns": int(t_ns[e.start]),
                "t_end_ns": int(t_ns[e.end]),
            },
            allow_nan=False,
        )
        for e in ev.events
    )
    inputs = {f"input_{k}": f"{i.path} sha256:{i.sha256}" for k, i in enumerate(a.inputs)}
    contact_t_ns, contacts = contact_markers(a.robot, ev.events, t_ns, a.verdicts)
    return Results(
        t_ns=t_ns,
        joints=_layout_results(a.residuals.joints, ev, "joints"),
        base=_layout_results(a.residuals.base, ev, "base"),
        base_frame=a.base_frame or "",
        mdf_layouts=layouts,
        mdf_t_ns=t_ns[det.idx[posed]] if layouts else np.empty(0, dtype=np.int64),
        mdf_N=mdf[posed],
        event_t_ns=np.array([t_ns[e.start] for e in ev.events], dtype=np.int64),
        event_json=texts,
        in_event=ev.mask,
        metadata={
            "ftaudit_version": __version__,
            **inputs,
            "joint_topic": a.joint_topic,
            "base_topic": a.base_topic or "",
            "clock": "header stamp = log time = grid time (joint header clock, ns)",
        },
        contact_t_ns=contact_t_ns,
        contacts=contacts,
    )


def write_results_mcap(a: Analysis, path: Path) -> None:
    """results.mcap: the analysis as ROS 2 topics (module docstring), written atomically."""
    results = results_record(a)
    atomic_write(path, lambda p: write_results(p, results))
