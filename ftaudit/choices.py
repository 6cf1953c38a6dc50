"""What ``analyze`` would take from a log, and why: the joint and wrench topics and the robot
model with the log's joint names matched against it (``inspect`` shows it, ``init`` writes it).

The pipeline's own rules decide, run on the first messages of each topic
(:func:`ftaudit.ingest.survey.survey_log`): ``sources.pick_topic`` for the topics,
``sources.robot_spec`` (and so ``descriptions.choose``) for the model, ``model.unpublished_joints``
for the joints it locks.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from ftaudit import descriptions, model, sources
from ftaudit.config import CellConfig
from ftaudit.errors import ConfigError, InputError, ModelError
from ftaudit.records import Log


@dataclass(frozen=True)
class TopicChoice:
    """The topic analyze would read for one stream kind (None: none), and why."""

    topic: str | None
    why: str


@dataclass(frozen=True)
class JointMatch:
    """The log's joint names against the model's: ``matched`` model joints the log publishes,
    ``missing_in_log`` model joints it does not (a chain broken: analyze refuses),
    ``not_in_model`` log joints the model lacks or locks, ``locked`` the unpublished joints
    beyond the published ones that analyze locks at these values (rad or m)."""

    matched: tuple[str, ...] = ()
    missing_in_log: tuple[str, ...] = ()
    not_in_model: tuple[str, ...] = ()
    locked: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RobotChoice:
    """The model analyze would use: where it comes from, its name and joints (locked ones
    removed), or ``error`` saying why there is none."""

    source: str | None  # "the cell file or --robot", "the URDF on <topic>"
    name: str | None = None
    description_topic: str | None = None  # the log's URDF used, when it is one
    joints: tuple[str, ...] = ()
    ee_frame: str | None = None
    match: JointMatch = field(default_factory=JointMatch)
    error: str | None = None


@dataclass(frozen=True)
class Choices:
    """What analyze would take from a log under a configuration."""

    joints: TopicChoice
    base: TopicChoice
    base_frame: str | None
    robot: RobotChoice
    joint_names: tuple[str, ...]  # the joint topic's names as logged
    builtins: tuple[str, ...]  # built-in robots whose joints the log publishes
    config: CellConfig  # the configuration the choices were made under


def _pick(kind: str, wanted: str | None, candidates: list[str], log: Log, section: str,
          flag: str) -> TopicChoice:  # fmt: skip
    try:
        topic = sources.pick_topic(kind, wanted, candidates, log.index.path, section, flag)
    except InputError as err:
        return TopicChoice(None, str(err))
    if topic is None:
        return TopicChoice(None, f"no decodable {kind} topic with messages")
    if wanted is not None:
        return TopicChoice(topic, f"named by [{section}] topic")
    return TopicChoice(topic, f"the only {kind} topic")


def choose(log: Log, cfg: CellConfig) -> Choices:
    """The joint and wrench topics and the model analyze would use for ``log`` under ``cfg``."""
    joints = _pick("JointState", cfg.joints.topic, sorted(log.joints), log, "sensors.joints",
                   "--joint-topic")  # fmt: skip
    base = _pick("wrench", cfg.base.topic, sorted(log.wrenches), log, "sensors.base",
                 "--base-topic")  # fmt: skip
    if base.topic is None and not log.wrenches:
        base = TopicChoice(None, "no wrench topic: the base layout is not analysed")
    frame = log.wrenches[base.topic].frame_id if base.topic is not None else None
    names = log.joints[joints.topic].names if joints.topic is not None else ()
    mapped = [cfg.robot.joint_map.get(n, n) for n in names]
    builtins = model.builtins_with_joints(mapped) if names else ()
    return Choices(joints, base, frame, robot_choice(log, cfg, names), names, builtins, cfg)


def _description(cfg: CellConfig, log: Log, names: tuple[str, ...]) -> str | None:
    """The topic of the log's URDF that ``sources.robot_spec`` uses (None: another source)."""
    r = cfg.robot
    if r.name or r.urdf or r.dh:
        return None
    topic, _ = descriptions.choose(log.robot_descriptions, r.description_topic, names,
                                   r.joint_map)  # fmt: skip
    return topic


def robot_choice(log: Log, cfg: CellConfig, names: tuple[str, ...]) -> RobotChoice:
    """The model analyze would load (``sources.robot_spec``) and its joints against ``names``;
    ``error`` holds the one-line reason when it cannot load one."""
    try:
        spec, _ = sources.robot_spec(cfg.robot, log, cfg.base.pose(), names)
        robot = model.load_robot(spec)
        topic = _description(cfg, log, names)
        match = match_joints(spec, robot, names, cfg)
    except (ModelError, ConfigError) as err:
        return RobotChoice(None, error=str(err))
    source = f"the URDF on {topic}" if topic else "the cell file or --robot"
    return RobotChoice(source, robot.name, topic, robot.joint_names, robot.ee_frame, match)


def match_joints(
    spec: model.RobotSpec, robot: model.RobotModel, names: tuple[str, ...], cfg: CellConfig
) -> JointMatch:
    """The log's joint names against the model's, as analyze maps them: the unpublished joints
    beyond the published ones locked (``model.unpublished_joints``), the rest matched by name
    through ``[robot] joint_map``."""
    mapping = cfg.robot.joint_map
    locked = model.unpublished_joints(robot, names, mapping) if names else {}
    if locked:
        robot = model.load_robot(replace(spec, locked_joints={**spec.locked_joints, **locked}))
    mapped = {mapping.get(n, n): n for n in names}
    return JointMatch(
        matched=tuple(j for j in robot.joint_names if j in mapped),
        missing_in_log=tuple(j for j in robot.joint_names if j not in mapped),
        not_in_model=tuple(n for m, n in mapped.items() if m not in robot.joint_names),
        locked=locked,
    )


def choices_dict(c: Choices) -> dict[str, Any]:
    """The ``analyze`` object of ``inspect --json``."""
    r = c.robot
    return {
        "joint_topic": {"topic": c.joints.topic, "why": c.joints.why},
        "base_topic": {"topic": c.base.topic, "why": c.base.why, "frame_id": c.base_frame},
        "robot": {
            "source": r.source,
            "description_topic": r.description_topic,
            "name": r.name,
            "ee_frame": r.ee_frame,
            "joints": list(r.joints),
            "matched": list(r.match.matched),
            "missing_in_log": list(r.match.missing_in_log),
            "not_in_model": list(r.match.not_in_model),
            "locked": dict(r.match.locked),
            "error": r.error,
            "builtins_with_the_log_joints": list(c.builtins),
        },
    }
