"""What ``inspect`` says of a log and what ``init`` builds on: per topic its span, rate and
fields, the robots the log describes, and the topics and model ``analyze`` would use and why.

The choices are the pipeline's own rules run on the first messages of each topic
(:func:`ftaudit.ingest.survey.survey_log`): ``pipeline.pick_topic`` for the joint and wrench
topics, ``pipeline.robot_spec`` (and so ``descriptions.choose``) for the model, and
``model.map_joints`` / ``model.unpublished_joints`` for the joint names.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ftaudit import model, pipeline, urdf_check
from ftaudit.config import CellConfig
from ftaudit.errors import ConfigError, InputError, ModelError
from ftaudit.ingest.survey import Survey, survey_log
from ftaudit.records import Log, LogFormat
from ftaudit.summary import index_summary
from ftaudit.text import printable

_ROS1 = (LogFormat.ROS1_BAG, LogFormat.MCAP_ROS1)


def type_name(msgtype: str, fmt: LogFormat) -> str:
    """A message type as the log's ROS version spells it: ``sensor_msgs/JointState`` in a ROS 1
    log (ftaudit's index keeps ROS 2 names, ``sensor_msgs/msg/JointState``, throughout)."""
    if fmt in _ROS1:
        return "|".join(t.replace("/msg/", "/", 1) for t in msgtype.split("|"))
    return msgtype


def utc(t_ns: int | None) -> str | None:
    """A log time (ns since the Unix epoch) as UTC ISO 8601 with microseconds."""
    if t_ns is None:
        return None
    return datetime.fromtimestamp(t_ns / 1e9, tz=UTC).isoformat(timespec="microseconds")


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
        topic = pipeline.pick_topic(kind, wanted, candidates, log.index.path, section, flag)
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
    """The topic of the log's URDF that ``pipeline.robot_spec`` uses (None: another source)."""
    r = cfg.robot
    if r.name or r.urdf or r.dh:
        return None
    from ftaudit import descriptions

    topic, _ = descriptions.choose(log.robot_descriptions, r.description_topic, names,
                                   r.joint_map)  # fmt: skip
    return topic


def robot_choice(log: Log, cfg: CellConfig, names: tuple[str, ...]) -> RobotChoice:
    """The model analyze would load (``pipeline.robot_spec``) and its joints against ``names``;
    ``error`` holds the one-line reason when it cannot load one."""
    try:
        spec, _ = pipeline.robot_spec(cfg.robot, log, cfg.base.pose(), names)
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


def described_robots(log: Log) -> dict[str, dict[str, Any]]:
    """Per robot-description topic: the URDF's robot name and its movable joints."""
    out: dict[str, dict[str, Any]] = {}
    for topic, text in sorted(log.robot_descriptions.items()):
        try:
            root = urdf_check.parse_urdf(text, f"the URDF on {topic}")
        except ModelError as err:
            out[topic] = {"name": None, "joints": [], "error": str(err)}
            continue
        joints = [str(j.get("name")) for j in root.iter("joint")
                  if j.get("name") and j.get("type") not in (None, "fixed")]  # fmt: skip
        out[topic] = {"name": root.get("name"), "joints": joints}
    return out


def overview(path: Path, cfg: CellConfig | None = None) -> tuple[dict[str, Any], Survey, Choices]:
    """``inspect --json``'s object (keys in the README), the survey it came from and the
    choices analyze would make under ``cfg`` (default: no cell file)."""
    s = survey_log(path)
    cfg = cfg or CellConfig()
    choices = choose(s.sample, cfg)
    index, fmt = s.index, s.index.format
    t0 = index.t0_ns
    info = index_summary(index)
    robots = described_robots(s.sample)
    topics: dict[str, Any] = {}
    for name, t in sorted(index.topics.items()):
        first, last = t.first_ns, t.last_ns
        row: dict[str, Any] = {
            "type": type_name(t.type, fmt),
            "count": t.count,
            "rate_hz": s.rates[name].hz,
            "rate_basis": s.rates[name].basis,
            "start_s": (first - t0) * 1e-9 if first is not None and t0 is not None else None,
            "end_s": (last - t0) * 1e-9 if last is not None and t0 is not None else None,
            "start_utc": utc(first),
            "end_utc": utc(last),
            "duration_s": (last - first) * 1e-9 if first is not None and last is not None else None,
        }
        if name in s.sample.joints:
            js = s.sample.joints[name]
            row["joint_names"] = list(js.names)
            row["fields"] = {k: bool((~_nan(getattr(js, k))).any()) if len(js) else False
                             for k in ("position", "velocity", "effort")}  # fmt: skip
        if name in s.sample.wrenches:
            row["frame_id"] = s.sample.wrenches[name].frame_id
            row["stamped"] = s.sample.wrenches[name].stamped
        if name in robots:
            row["robot"] = robots[name]
        topics[name] = row
    out: dict[str, Any] = {
        "path": str(path),
        "format": fmt.value,
        "t0_ns": t0,
        "start_utc": utc(t0),
        "end_utc": utc(index.t1_ns),
        "duration_s": info["duration_s"],
        "topics": topics,
        "undecodable": {n: t.reason for n, t in sorted(index.topics.items()) if not t.decodable},
        "analyze": choices_dict(choices),
        "findings": [f.as_dict() for f in (*index.findings, *s.sample.findings)],
    }
    return out, s, choices


def _nan(a: Any) -> Any:
    import numpy as np

    return np.isnan(a)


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


def _rate_text(row: dict[str, Any]) -> str:
    if row["rate_hz"] is None:
        return "-"
    mark = "" if row["rate_basis"] == "median period" else "~"  # ~: a mean, not a period
    return f"{mark}{row['rate_hz']:.2f}"


def _short(names: list[str]) -> str:
    return ", ".join(names) if len(names) <= 4 else f"{names[0]}, {names[1]} .. {names[-1]}"


def _seconds(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def lines(out: dict[str, Any]) -> list[str]:
    """``inspect``'s text: the log's span, a table of topics, each decoded topic's fields and
    what analyze would use."""
    text = [f"{out['path']}  format: {out['format']}  duration: {out['duration_s']:.3f} s"]
    topics = out["topics"]
    width = max([len(printable(n)) for n in topics] + [5])
    tw = max([len(printable(r["type"])) for r in topics.values()] + [4])
    text.append(f"{'topic':<{width}}  {'type':<{tw}} {'count':>9} {'rate [Hz]':>10} "
                f"{'start [s]':>10} {'end [s]':>10}")  # fmt: skip
    for name, r in topics.items():
        text.append(f"{printable(name):<{width}}  {printable(r['type']):<{tw}} {r['count']:>9} "
                    f"{_rate_text(r):>10} {_seconds(r['start_s']):>10} "
                    f"{_seconds(r['end_s']):>10}")  # fmt: skip
    text.append(f"start {out['start_utc'] or '-'}  end {out['end_utc'] or '-'} (log time, UTC; "
                "start [s] and end [s] count from the start)")  # fmt: skip
    if any(r["rate_basis"] not in (None, "median period") for r in topics.values()):
        text.append("(~: a mean rate; the topic's messages come in bursts or its stamps are "
                    "not indexed)")  # fmt: skip
    for name, r in topics.items():
        if "joint_names" in r:
            filled = [k for k, v in r["fields"].items() if v]
            empty = [k for k, v in r["fields"].items() if not v]
            text.append(
                f"{name}: {len(r['joint_names'])} joints ({_short(r['joint_names'])}); filled: "
                f"{', '.join(filled) or 'none'}" + (f"; empty: {', '.join(empty)}" if empty else "")
            )
        if "frame_id" in r:
            stamped = "" if r["stamped"] else " (bare Wrench: no header, no frame)"
            text.append(f"{name}: frame_id {r['frame_id']!r}{stamped}")
        if "robot" in r:
            rb = r["robot"]
            if rb.get("error"):
                text.append(f"{name}: not a URDF ftaudit reads ({rb['error']})")
            else:
                text.append(f"{name}: robot {rb['name']!r}, {len(rb['joints'])} movable joints "
                            f"({_short(rb['joints'])})")  # fmt: skip
    a = out["analyze"]
    text.append("analyze would use:")
    for label, key in (("joints", "joint_topic"), ("base  ", "base_topic")):
        c = a[key]
        frame = f", frame_id {c['frame_id']!r}" if c.get("frame_id") is not None else ""
        text.append(f"  {label} {c['topic'] or '-'} ({c['why']}){frame}")
    rb = a["robot"]
    if rb["error"]:
        text.append(f"  model  none: {rb['error']}")
    else:
        m = f"  model  {rb['name']} ({rb['source']}), EE frame {rb['ee_frame']}, " + (
            f"{len(rb['matched'])} of its {len(rb['joints'])} joints in the log"
        )
        text.append(m)
        if rb["missing_in_log"]:
            text.append(f"         model joints the log lacks: {rb['missing_in_log']}")
        if rb["not_in_model"]:
            text.append(f"         log joints the model lacks or locks: {rb['not_in_model']}")
        if rb["locked"]:
            text.append(f"         locked (unpublished beyond the log's joints): "
                        f"{list(rb['locked'])}")  # fmt: skip
    if rb["builtins_with_the_log_joints"]:
        text.append(f"  built-ins with the log's joints: {rb['builtins_with_the_log_joints']}")
    text += [f"cannot decode {n}: {why}" for n, why in out["undecodable"].items()]
    text += [f"{f['severity']}: {f['message']}" for f in out["findings"]]
    return text
