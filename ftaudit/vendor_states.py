"""Vendor state topics in the analysis: which joint topic to read when a log has both
``sensor_msgs/JointState`` and a vendor's state messages, and the vendor stream's joint names
once the robot model is known."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from ftaudit import model
from ftaudit.records import JointStream, Log


def joint_topics(log: Log, wanted: str | None) -> list[str]:
    """The joint topics to choose from: all of them when one is ``wanted`` (``--joint-topic``
    or ``[sensors.joints] topic``); else the ``sensor_msgs/JointState`` ones when the log has
    any (a driver that publishes its state messages publishes /joint_states beside them, as
    franka_ros does, and a log that was analysable before stays so), else the vendor state
    topics."""
    plain = sorted(t for t in log.joints if t not in log.estimates)
    return sorted(log.joints) if wanted is not None or not plain else plain


def named_for_model(
    js: JointStream, log: Log, robot: model.RobotModel, joint_map: Mapping[str, str]
) -> tuple[JointStream, Log]:
    """The joint stream (and its estimate) under the model's joint names when they came from a
    vendor message that names no joints (``ExternalEstimate.names_from`` "topic" or
    "default") and do not match the model: column k becomes the model's joint k (the vendor's
    order is base to flange, as the model's chain). Unchanged otherwise, or with a joint map."""
    est = log.estimates.get(js.topic)
    if est is None or est.names_from == "message" or joint_map:
        return js, log
    if set(js.names) <= set(robot.joint_names) or len(robot.joint_names) < len(js.names):
        return js, log
    names = tuple(robot.joint_names[: len(js.names)])
    renamed = replace(est, names=names, names_from="model")
    return replace(js, names=names), replace(log, estimates={**log.estimates, js.topic: renamed})
