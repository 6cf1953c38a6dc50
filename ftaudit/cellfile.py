"""``ftaudit init``: a complete, commented cell file (TOML) from what a log holds.

The file lists every section and key of the cell file (``config.SCHEMA``). What init chose from
the log is written as keys: the robot model, the joint and wrench topics, the joints to lock. Every
other key is a comment, ``# key = value``, with ftaudit's default (removing the ``#`` keeps the
configuration as it is), or with an example where the default is to leave it unset. Comments
also give the log's topics with types and rates, the joint names matched against the model, the
wrench frame ids and the sensor pose to fill in.

The robot: ``--robot`` (a built-in name, a URDF, a DH table), else the URDF on the log's
``/robot_description`` (``from_log``), else the one built-in whose joints the log publishes;
otherwise ModelError asking for ``--robot``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import __version__, model, overview
from ftaudit.choices import Choices, choose
from ftaudit.config import (
    AlignmentConfig,
    CellConfig,
    DetectionConfig,
    FilterConfig,
    NoiseConfig,
    with_overrides,
)
from ftaudit.errors import InputError, ModelError, ReportError
from ftaudit.ingest.survey import RateBasis, Survey, survey_log


@dataclass(frozen=True)
class CellDraft:
    """What init wrote: the configuration the file parses to (``source`` unset), the choices it
    was made from, and the file's text."""

    config: CellConfig
    choices: Choices
    text: str
    picked: str  # how the robot was chosen: "--robot", "the log's URDF", "its joint names"


def toml(value: Any) -> str:
    """A TOML value: booleans, numbers (repr: exact round trip), strings (JSON escapes are
    TOML's), arrays and inline tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str | Path):
        return json.dumps(str(value))
    if isinstance(value, dict):
        items = ", ".join(f"{json.dumps(str(k))} = {toml(v)}" for k, v in value.items())
        return f"{{ {items} }}" if items else "{}"
    return "[" + ", ".join(toml(v) for v in value) + "]"


def _robot_config(survey: Survey, robot: str | None) -> tuple[CellConfig, str]:
    """The configuration with init's model source and how it was picked: ``robot``, else the
    log's URDF, else the built-in with the log's joints."""
    cfg = CellConfig()
    if robot:
        return with_overrides(cfg, robot=robot), "--robot"
    log = survey.sample
    if log.robot_descriptions:
        return replace(cfg, robot=replace(cfg.robot, from_log=True)), "the log's URDF"
    if not log.joints:
        raise InputError(
            f"{log.index.path.name} has no sensor_msgs/JointState topic with messages to match "
            f"a robot against; topics there: {sorted(log.index.topics)}; ftaudit needs the joint "
            "motion (with one, or with --robot, init writes the cell file)"
        )
    names = tuple(n for js in log.joints.values() for n in js.names)
    found = model.builtins_with_joints(names)
    if len(found) == 1:
        return with_overrides(cfg, robot=found[0]), "the built-in with the log's joint names"
    topics = sorted(log.joints)
    if found:
        raise ModelError(
            f"{log.index.path.name} has no /robot_description and the joints of {topics} are "
            f"those of the built-ins {list(found)}; pass --robot NAME (one of them) or FILE.urdf"
        )
    raise ModelError(
        f"{log.index.path.name} has no /robot_description and no built-in robot has the joints "
        f"of {topics}; pass --robot "
        f"NAME|FILE.urdf|DH.toml (built-in robots: {', '.join(model.builtin_robots())})"
    )


def draft(log: Path, robot: str | None = None) -> CellDraft:
    """The cell file init writes for ``log`` (ModelError when no model can be chosen or the
    chosen one does not load)."""
    survey = survey_log(log)
    cfg, picked = _robot_config(survey, robot)
    if cfg.robot.urdf is not None:
        cfg = replace(cfg, robot=replace(cfg.robot, urdf=cfg.robot.urdf.resolve()))
    if cfg.robot.dh is not None:
        cfg = replace(cfg, robot=replace(cfg.robot, dh=cfg.robot.dh.resolve()))
    choices = choose(survey.sample, cfg)
    if choices.robot.error is not None:
        raise ModelError(f"init: {choices.robot.error}")
    r = cfg.robot
    cfg = replace(
        cfg,
        robot=replace(r, locked_joints={**r.locked_joints, **choices.robot.match.locked}),
        joints=replace(cfg.joints, topic=choices.joints.topic),
        base=replace(cfg.base, topic=choices.base.topic),
    )
    return CellDraft(cfg, choices, _text(log, survey, cfg, choices, picked), picked)


def write_cell_file(
    log: Path, out: Path, robot: str | None = None, force: bool = False
) -> CellDraft:
    """Write init's cell file for ``log`` to ``out``; ReportError (exit 6) when ``out`` exists
    and not ``force``, before any work."""
    from ftaudit.atomic import write_text

    if (out.exists() or out.is_symlink()) and not force:
        raise ReportError(
            f"init: {out} exists already; pass --force to overwrite it, or give another -o"
        )
    if out.is_dir():
        raise ReportError(f"init: {out} is a folder; give a file name, e.g. -o {out}/cell.toml")
    made = draft(log, robot)
    write_text(out, made.text)
    return made


def _line(key: str, value: Any, doc: str, active: bool = False) -> str:
    text = f"{'' if active else '# '}{key} = {toml(value)}"
    return f"{text:<44} # {doc}" if doc else text


def _names(what: str, names: tuple[str, ...]) -> list[str]:
    """``# what (n): a, b, ...`` wrapped as comment lines of at most 100 characters."""
    import textwrap

    text = f"{what} ({len(names)}): {', '.join(names) if names else '-'}"
    return ["# " + ln for ln in textwrap.wrap(text, 96, subsequent_indent="    ")]


def _header(log: Path, survey: Survey, c: Choices) -> list[str]:
    index = survey.index
    fmt = index.format
    out = [
        f"# ftaudit cell file for {log.name}, written by 'ftaudit init' (ftaudit {__version__}, "
        f"{datetime.now(UTC).strftime('%Y-%m-%d')}).",
        "# Keys init chose from the log are set; every other key is a comment '# key = value'",
        "# with ftaudit's default (uncommented it changes nothing) or, where unset by default,",
        "# an example. Check the file with: ftaudit analyze LOG -c THIS_FILE",
        "#",
        f"# The log: {fmt.value}, {overview.utc(index.t0_ns) or '-'} (UTC), "
        f"{((index.t1_ns or 0) - (index.t0_ns or 0)) * 1e-9:.3f} s; topics:",
    ]
    for name, t in sorted(index.topics.items()):
        rate = survey.rates[name]
        hz = "-" if rate.hz is None else f"{rate.hz:.2f} Hz"
        if rate.basis not in (None, RateBasis.PERIOD):
            hz = f"~{hz} ({rate.basis.value})"
        out.append(f"#   {name}  {overview.type_name(t.type, fmt)}  {t.count} messages  {hz}")
    return out


def _robot(cfg: CellConfig, c: Choices, picked: str) -> list[str]:
    r, rc, m = cfg.robot, c.robot, c.robot.match
    out = ["[robot]"]
    out.append(f"# model: {rc.name} ({picked}), EE frame {rc.ee_frame}")
    out += _names("its joints", rc.joints)
    out.append("# the model: one of name, urdf, dh, from_log (unset: the log's URDF if it has one)")
    chosen = {"name": r.name, "urdf": r.urdf, "dh": r.dh, "from_log": r.from_log or None}
    examples = {"name": "panda", "urdf": "arm.urdf", "dh": "arm_dh.toml", "from_log": True}
    docs = {
        "name": "a built-in robot (ftaudit robots)",
        "urdf": "a URDF file (relative to this file)",
        "dh": "a DH table (relative to this file)",
        "from_log": "the URDF the log records",
    }
    for key, value in chosen.items():
        out.append(
            _line(key, examples[key] if value is None else value, docs[key], value is not None)
        )
    out.append(_line("ee_frame", rc.ee_frame or "", "unset: the model's EE frame, as here"))
    out.append(f"# joints of {c.joints.topic or '-'} against the model's:")
    out += _names("  matched", m.matched)
    if m.missing_in_log:
        why = "analyze refuses them: map log names to them in joint_map, or lock them"
        out += _names(f"  model joints the log lacks ({why})", m.missing_in_log)
    if m.not_in_model:
        out += _names("  log joints the model lacks or locks, ignored", m.not_in_model)
    if r.locked_joints:
        out.append("# model joints the log does not publish, beyond those it does: locked here")
        out.append(_line("locked_joints", dict(r.locked_joints), "rad or m", True))
    else:
        out.append(_line("locked_joints", {}, "joint = value (rad or m): held fixed"))
    example = {"log_name": rc.joints[0]} if rc.joints else {}
    out.append(_line("joint_map", example, "log name = model name (unset: the same names)"))
    topic = rc.description_topic or "/robot_description"
    out.append(_line("description_topic", topic, "of several URDFs in the log, the arm's"))
    out += [
        "",
        "# [robot.payload]                          # a known load, rigid on the EE frame",
        _line("mass", 1.0, "kg (required in the section)"),
        _line("com", [0.0, 0.0, 0.0], "m, EE frame"),
        _line("inertia", [0.0] * 6, "kg m^2 about the COM: ixx iyy izz ixy ixz iyz"),
    ]
    return out


def _sensors(cfg: CellConfig, survey: Survey, c: Choices) -> list[str]:
    out = [
        "[sensors.joints]",
        f"# {c.joints.topic}: {c.joints.why}" if c.joints.topic else f"# {c.joints.why}",
    ]
    if c.joints.topic is not None:
        js = survey.sample.joints[c.joints.topic]
        filled = [
            k for k in ("position", "velocity", "effort") if np.isfinite(getattr(js, k)).any()
        ]
        out.append(f"#   its fields: {', '.join(filled) or 'none'} (the torques are its effort)")
        out.append(_line("topic", c.joints.topic, "the JointState topic", True))
    else:
        out.append(_line("topic", "/joint_states", "the JointState topic: name one"))
    n = len(c.robot.joints) or 1
    out += [
        _line("range", 100.0, "N m, saturation (one, or per joint; unset: none)"),
        _line("sign", [1] * n, "+-1: measured effort x sign x scale (unset: 1)"),
        _line("scale", 1.0, "> 0, gear ratio or unit (one, or per joint)"),
        "",
        "[sensors.base]",
        f"# {c.base.topic}: {c.base.why}" if c.base.topic else f"# {c.base.why}",
    ]
    if c.base.topic is not None:
        out.append(f"#   its frame_id: {c.base_frame!r} (the sensor frame F_b)")
        out.append(_line("topic", c.base.topic, "the base F/T wrench topic", True))
        out.append("# FILL IN the sensor pose T_0^b: the robot base frame F_0 in the sensor frame")
        active = True
    else:
        others = sorted(survey.sample.wrenches)
        out.append(_line("topic", others[0] if others else "/ft_base/wrench", "the wrench topic"))
        active = False
    b = cfg.base
    out += [
        _line("xyz", list(b.xyz), "m, origin of F_0 in F_b", active),
        _line("rpy", list(b.rpy), "rad, roll-pitch-yaw of F_0 relative to F_b", active),
        _line(
            "range", [500.0, 500.0, 1000.0, 40.0, 40.0, 40.0], "N, N m, saturation (unset: none)"
        ),
        _line("sign", 1, "+-1, one or six (fx..mz) (unset: 1)"),
        _line("scale", 1.0, "> 0, one or six (unset: 1)"),
    ]
    return out


def _defaults() -> list[str]:
    a, f, d, n = AlignmentConfig(), FilterConfig(), DetectionConfig(), NoiseConfig()
    out = [
        "[alignment]",
        _line("accel_window_s", a.accel_window_s, "s, Savitzky-Golay window of accelerations"),
        _line("accel_polyorder", a.accel_polyorder, "2..6; 5 follows fast moves better"),
        _line("max_clock_offset_s", a.max_clock_offset_s, "s, F/T clock offset search range"),
        _line("gap_factor", a.gap_factor, "an interval over gap_factor x period is a gap"),
        _line("time_source", a.time_source.value, '"header" (stamps) or "log" (recorder)'),
        _line("clock_offset_s", 0.002, "s, fix the F/T clock offset (unset: estimated)"),
        _line("velocity_lag_s", 0.0005, "s, fix the velocities' lag (unset: estimated)"),
        "",
        "[filter]",
        _line("ext_time_constant_s", f.ext_time_constant_s, "s, external effect in events"),
        _line("drift_time_s", f.drift_time_s, "s: drift q_d = q_b / drift_time_s^2"),
    ]
    for layout, example in (("joints", 0.05), ("base", 0.3)):
        out += [
            "",
            f"{f'[filter.{layout}]':<44} # unset: the noise estimated from the log",
            _line("noise_std", example, "white noise sigma (one or one per channel)"),
            _line("bias_rw", 0.01, "bias random walk, unit/sqrt(s)"),
            _line("drift_rw", 1e-5, "drift-rate random walk, unit/s/sqrt(s)"),
        ]
    out += [
        "",
        "[detection]",
        _line("false_alarms_per_hour", d.false_alarms_per_hour, "the budget of the threshold"),
        _line("detection_probability", d.detection_probability, "of the minimum detectable force"),
        _line("windows_s", list(d.windows_s), "s, the GLR test windows"),
        _line("release_probability", d.release_probability, "an event ends below this quantile"),
        _line("margin_s", d.margin_s, "s, the bias stays frozen this long around an event"),
        _line("passes", d.passes, "detection passes"),
        _line("window_s", d.window_s, "s, contact duration the MDF assumes"),
        _line("target_mdf_N", 65.0, "N, the noise sweep's target (unset: 65 N, ISO face)"),
        "",
        "[noise]",
        _line("static_velocity", n.static_velocity, "rad/s: slower on every joint is at rest"),
        _line("min_static_s", n.min_static_s, "s, shortest static segment"),
        _line("static", n.static, "the whole log is at rest (a noise recording)"),
    ]
    return out


def _text(log: Path, survey: Survey, cfg: CellConfig, c: Choices, picked: str) -> str:
    cell = [
        "[cell]",
        _line("id", log.resolve().parent.name or "cell", "unset: the log's folder name"),
    ]
    parts = [
        _header(log, survey, c),
        cell,
        _robot(cfg, c, picked),
        _sensors(cfg, survey, c),
        _defaults(),
    ]
    return "\n\n".join("\n".join(p) for p in parts) + "\n"
