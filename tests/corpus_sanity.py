"""Hostile corpus cases. Sensor sanity: constant, stuck or saturated channels, which withhold
their layout's verdict.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ftaudit.records import JointStream, LogFormat, WrenchStream

from .corpus import Analysis, Case, Error, _messages, _t0, _with_base, _with_joints

GRIPPER_URDF = """<robot name="gripper">
  <link name="palm"><inertial><mass value="0.5"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="finger"><inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="finger_joint" type="prismatic"><parent link="palm"/><child link="finger"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
</robot>
"""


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


def _gripper_description(folder: Path) -> Path:
    """The arm's URDF on /robot_description and, a second later, a gripper's on
    /gripper/robot_description (which once replaced the arm's model)."""

    def extra(store):  # type: ignore[no-untyped-def]
        msg = store.types["std_msgs/msg/String"](data=GRIPPER_URDF)
        yield "/gripper/robot_description", "std_msgs/msg/String", _t0() + 10**9, msg

    return _messages(folder, "two-descriptions.mcap", extra)


def _gripper_cell(folder: Path) -> str:
    cell = folder / "cell.toml"
    cell.write_text('[robot]\ndescription_topic = "/gripper/robot_description"\n')
    return str(cell)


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
        Case(
            "two-robot-descriptions",
            _gripper_description,
            Analysis(("model.several_descriptions",)),
        ),
        Case(
            "description-topic-named",
            _gripper_description,
            Error(4, "finger_joint"),
            ("-c", "@gripper-cell"),
        ),
    ]
