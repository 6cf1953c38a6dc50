"""What a log gives the analysis to work on: the topics of its streams (the configured ones, or
the only candidates) and the robot model (the configured one, or the URDF it records)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import descriptions, model, vendor_states
from ftaudit.config import CellConfig, RobotConfig
from ftaudit.errors import InputError, ModelError
from ftaudit.records import Finding, JointStream, Log, Severity, WrenchStream


def pick_topic(
    kind: str, wanted: str | None, candidates: list[str], log_path: Path, section: str, flag: str
) -> str | None:
    """The topic to use for one stream kind: the configured one (``flag`` on the command line,
    ``[section] topic`` in the cell file), or the only candidate."""
    if wanted is not None:
        if wanted not in candidates:
            raise InputError(
                f"topic '{wanted}' not in {log_path.name}; {kind} topics there: {candidates}; "
                f"set [{section}] topic in the cell file (analyze: or pass {flag} TOPIC)"
            )
        return wanted
    if len(candidates) > 1:
        raise InputError(
            f"{log_path.name} has several {kind} topics {candidates}; "
            f"set [{section}] topic in the cell file (analyze: or pass {flag} TOPIC)"
        )
    return candidates[0] if candidates else None


def robot_spec(
    cfg: RobotConfig, log: Log, sensor_pose: np.ndarray, joint_names: tuple[str, ...] = ()
) -> tuple[model.RobotSpec, list[Finding]]:
    """The model source: the configured one, else the URDF recorded in the log (the arm's of
    several, by :func:`descriptions.choose` on the JointState stream's ``joint_names``)."""
    payload = None
    if cfg.payload is not None:
        payload = model.Payload(
            mass=cfg.payload.mass,
            com=np.asarray(cfg.payload.com, dtype=float),
            inertia=cfg.payload.inertia_matrix(),
        )
    common: dict[str, Any] = {
        "ee_frame": cfg.ee_frame,
        "locked_joints": dict(cfg.locked_joints),
        "payload": payload,
        "sensor_pose": sensor_pose,
    }
    if cfg.name:
        return model.RobotSpec(name=cfg.name, **common), []
    if cfg.urdf:
        return model.RobotSpec(urdf_path=cfg.urdf, **common), []
    if cfg.dh:
        return model.RobotSpec(dh_path=cfg.dh, **common), []
    topic, found = descriptions.choose(
        log.robot_descriptions, cfg.description_topic, joint_names, cfg.joint_map
    )
    if topic is not None:
        return model.RobotSpec(urdf_text=log.robot_descriptions[topic], **common), found
    if cfg.from_log:
        raise ModelError(
            f"{log.index.path.name} has no /robot_description; pass --robot NAME|FILE.urdf "
            f"(built-in robots: {', '.join(model.builtin_robots())})"
        )
    names = ", ".join(model.builtin_robots())
    raise ModelError(
        f"no robot model: {log.index.path.name} has no /robot_description and none was given; "
        f"pass --robot NAME|FILE.urdf|DH.toml (built-in robots: {names})"
    )


def select_streams(log: Log, cfg: CellConfig) -> tuple[JointStream, WrenchStream | None]:
    path = log.index.path
    topics = vendor_states.joint_topics(log, cfg.joints.topic)
    joint_topic = pick_topic(
        "JointState", cfg.joints.topic, topics, path, "sensors.joints", "--joint-topic"
    )
    if joint_topic is None:
        undecodable = [
            f"{name} ({info.reason})"
            for name, info in sorted(log.index.topics.items())
            if info.type.endswith("JointState") and not info.decodable
        ]
        if undecodable:
            raise InputError(
                f"{path.name}: cannot decode its JointState topic(s): {'; '.join(undecodable)}"
            )
        raise InputError(
            f"{path.name} has no sensor_msgs/JointState topic; topics there: "
            f"{sorted(log.index.topics)}; ftaudit needs the joint motion"
        )
    base_topic = pick_topic(
        "wrench", cfg.base.topic, sorted(log.wrenches), path, "sensors.base", "--base-topic"
    )
    return log.joints[joint_topic], (log.wrenches[base_topic] if base_topic else None)


def robot_for(
    cfg: CellConfig, log: Log, js: JointStream
) -> tuple[model.RobotModel, np.ndarray, JointStream, Log, list[Finding]]:
    """The robot model, with the model joints that the log does not publish beyond the ones it
    does locked (``model.unpublished_joints``), each model joint's column in the log, and the
    joint stream (and log) with the model's names where a vendor's state message carries none
    (``vendor_states.named_for_model``)."""
    spec, findings = robot_spec(cfg.robot, log, cfg.base.pose(), js.names)
    robot = model.load_robot(spec)
    js, log = vendor_states.named_for_model(js, log, robot, cfg.robot.joint_map)
    unpublished = model.unpublished_joints(robot, js.names, cfg.robot.joint_map)
    if unpublished:
        spec = replace(spec, locked_joints={**spec.locked_joints, **unpublished})
        robot = model.load_robot(spec)
        findings.append(
            Finding(
                "model.locked_unpublished",
                Severity.INFO,
                f"{js.topic} does not publish model joints {list(unpublished)} of "
                f"{robot.name}: locked at their neutral values "
                f"({', '.join(f'{v:g}' for v in unpublished.values())}); set [robot] "
                "locked_joints in the cell file if they hold other values",
            )
        )
    idx = model.map_joints(robot, js.names, cfg.robot.joint_map)
    if robot.approximate_inertia:
        findings.append(
            Finding(
                "model.approximate_inertia",
                Severity.WARNING,
                f"robot '{robot.name}' uses approximate link inertias"
                + (f" ({'; '.join(robot.inertia_notes)})" if robot.inertia_notes else "")
                + "; expected torques and base wrench carry model error; give measured inertias "
                "(URDF or DH file) for real cells",
            )
        )
    return robot, idx, js, log, findings
