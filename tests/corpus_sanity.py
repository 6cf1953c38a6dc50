"""Hostile corpus cases. Sensor sanity: constant, stuck or saturated channels, which withhold
their layout's verdict.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ftaudit.records import JointStream, LogFormat, WrenchStream

from .corpus import Analysis, Case, _with_base, _with_joints


def _dead_base(ws: WrenchStream) -> WrenchStream:
    """A base sensor that reads exactly 0 throughout (disconnected, a driver publishing zeros)."""
    return replace(ws, wrench=np.zeros_like(ws.wrench))


def _stuck_joint(js: JointStream) -> JointStream:
    """Joint 3's effort frozen at its last value for 1.5 s in the middle of the 3-s log."""
    effort = js.effort.copy()
    k = effort.shape[0] // 4
    n = round(1.5 / float(np.median(np.diff(js.header_ns))) * 1e9)
    effort[k : k + n, 2] = effort[k, 2]
    return replace(js, effort=effort)


def _clipped_base(ws: WrenchStream) -> WrenchStream:
    """The base fz clipped at a level that its noise crosses a third of the time (no range in
    the cell file: the flat extreme gives it away)."""
    w = ws.wrench.copy()
    w[:, 2] = np.minimum(w[:, 2], np.quantile(w[:, 2], 0.66))
    return replace(ws, wrench=w)


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return [
        Case(
            "dead-base-sensor",
            _with_base("dead.mcap", LogFormat.ROS2_MCAP, _dead_base),
            Analysis(("sensors.base.constant",)),
        ),
        Case(
            "stuck-joint-torque",
            _with_joints("stuck.bag", LogFormat.ROS1_BAG, _stuck_joint),
            Analysis(("sensors.joints.stuck",)),
        ),
        Case(
            "clipped-base-force",
            _with_base("clipped.mcap", LogFormat.MCAP_ROS1, _clipped_base),
            Analysis(("sensors.base.saturated",)),
        ),
    ]
