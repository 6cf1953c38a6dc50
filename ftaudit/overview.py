"""What ``inspect`` says of a log: per topic its span, rate and fields, the robots the log
describes, and what analyze would use (``ftaudit.choices``), as ``inspect --json``'s object and
as lines of text."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import urdf_check
from ftaudit.choices import Choices, choices_dict, choose
from ftaudit.config import CellConfig
from ftaudit.errors import ModelError
from ftaudit.ingest.survey import RateBasis, Survey, survey_log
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
            "rate_basis": _value(s.rates[name].basis),
            "start_s": (first - t0) * 1e-9 if first is not None and t0 is not None else None,
            "end_s": (last - t0) * 1e-9 if last is not None and t0 is not None else None,
            "start_utc": utc(first),
            "end_utc": utc(last),
            "duration_s": (last - first) * 1e-9 if first is not None and last is not None else None,
        }
        if name in s.sample.joints:
            js = s.sample.joints[name]
            row["joint_names"] = list(js.names)
            row["fields"] = {k: bool(np.isfinite(getattr(js, k)).any()) if len(js) else False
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


def _value(basis: RateBasis | None) -> str | None:
    return basis.value if basis is not None else None


def _rate_text(row: dict[str, Any]) -> str:
    if row["rate_hz"] is None:
        return "-"
    mark = "" if row["rate_basis"] == RateBasis.PERIOD.value else "~"  # ~: a mean, not a period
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
    if any(r["rate_basis"] not in (None, RateBasis.PERIOD.value) for r in topics.values()):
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
