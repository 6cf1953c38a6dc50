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
  change.

The per-sample topics have one message per valid sample (``valid_joints`` / ``valid_base``);
invalid samples are not published.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftaudit import __version__
from ftaudit.atomic import atomic_write
from ftaudit.detect import EventAnalysis
from ftaudit.outputs.results_encoding import LayoutResults, Results, write_results
from ftaudit.residuals import Layout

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
            {**event_dict(e), "t_start_ns": int(t_ns[e.start]), "t_end_ns": int(t_ns[e.end])},
            allow_nan=False,
        )
        for e in ev.events
    )
    inputs = {f"input_{k}": f"{i.path} sha256:{i.sha256}" for k, i in enumerate(a.inputs)}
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
    )


def write_results_mcap(a: Analysis, path: Path) -> None:
    """results.mcap: the analysis as ROS 2 topics (module docstring), written atomically."""
    results = results_record(a)
    atomic_write(path, lambda p: write_results(p, results))
