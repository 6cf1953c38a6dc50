"""Hostile corpus cases. Hostile strings: names that must reach the figures, the terminal, the HTML
and file names harmlessly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from ftaudit import simulate as sim
from ftaudit.records import LogFormat

from .corpus import Analysis, Case, simulated

# mathtext a mathtext parser fails on (\frac without arguments), a plain pair of dollars, markup
JOINTS = {"arm_1_joint": "j$1", "arm_2_joint": r"a$\frac$b", "arm_3_joint": "$x$ [red]j3[/red]"}
LINKS = {"arm_4_link": r"arm_4$\frac$link", "arm_5_link": "<b>arm_5</b>$y$"}
# a terminal escape that sets the window title, a carriage return, backspace, bell, an erase
# line, a C1 control, a bidi override and rich markup
JOINT_TOPIC = "/joint_states\x1b]0;pwned\x07\r\x08\x1b[2K\x9b[red]x[/red]\u202e"
BASE_TOPIC = "/ft<script>alert(1)</script>$\\frac$"
BASE_FRAME = "ft$x$\x1b[31m<script>"


def hostile_names_log(
    folder: Path, fmt: LogFormat = LogFormat.ROS2_MCAP, res: sim.SimResult | None = None
) -> Path:
    """The simulated log (or ``res``) with hostile joint, link, topic and frame names (its URDF
    renamed to match): mathtext, terminal escapes, bidi overrides, rich markup, HTML."""
    res = res if res is not None else simulated()
    assert res.base is not None and res.robot_description is not None
    urdf = res.robot_description
    for old, new in (JOINTS | LINKS).items():
        assert f'"{old}"' in urdf
        urdf = urdf.replace(f'"{old}"', f'"{escape_xml(new)}"')
    js = replace(
        res.joints, topic=JOINT_TOPIC, names=tuple(JOINTS.get(n, n) for n in res.joints.names)
    )
    ws = replace(res.base, topic=BASE_TOPIC, frame_id=BASE_FRAME)
    from ftaudit import ingest

    path = folder / ("hostile-names.bag" if fmt is LogFormat.ROS1_BAG else "hostile-names.mcap")
    ingest.write_log(path, fmt, joints=[js], wrenches=[ws], robot_description=urdf)
    return path


def escape_xml(s: str) -> str:
    """``s`` as an XML attribute value."""
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def _names(fmt: LogFormat) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        return hostile_names_log(folder, fmt)

    return make


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return [
        Case("names-mathtext-escapes-mcap", _names(LogFormat.ROS2_MCAP), Analysis(),
             ("--robot", "log")),
        Case("names-mathtext-escapes-bag", _names(LogFormat.ROS1_BAG), Analysis(),
             ("--robot", "log")),
    ]  # fmt: skip
