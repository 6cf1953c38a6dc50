"""Hostile corpus cases. Validation at the door: cell files and URDF inertials that must be refused
with one line.

A cell-file case writes the simulated log and ``bad.toml`` beside it (passed as ``-c @bad.toml``);
a URDF case records an edited copy of the simulated robot's URDF on /robot_description.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

from ftaudit import ingest
from ftaudit.records import LogFormat

from .corpus import Analysis, Case, Error, simulated, write


def _cell(text: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / "bad.toml").write_text(text, encoding="utf-8")
        return write(folder / "log.mcap", LogFormat.ROS2_MCAP)

    return make


def _fifo(name: str) -> Callable[[Path], Path]:
    """The simulated log and a FIFO named ``name`` beside it (a reader would block forever)."""

    def make(folder: Path) -> Path:
        os.mkfifo(folder / name)
        return write(folder / "log.mcap", LogFormat.ROS2_MCAP)

    return make


def _urdf(edit: Callable[[str], str]) -> Callable[[Path], Path]:
    """The simulated log, its /robot_description edited."""

    def make(folder: Path) -> Path:
        res = simulated()
        assert res.robot_description is not None and res.base is not None
        path = folder / "log.mcap"
        ingest.write_log(
            path,
            LogFormat.ROS2_MCAP,
            joints=[res.joints],
            wrenches=[res.base],
            robot_description=edit(res.robot_description),
        )
        return path

    return make


def _inertial(mass: str, inertia: tuple[str, ...] | None = None) -> Callable[[str], str]:
    """The third link with an <inertial> gets this mass (and inertia ixx iyy izz ixy ixz iyz)."""

    def edit(text: str) -> str:
        root = ET.fromstring(text)
        link = [x for x in root.findall("link") if x.find("inertial") is not None][2]
        inertial = link.find("inertial")
        assert inertial is not None
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        assert mass_el is not None and inertia_el is not None
        mass_el.set("value", mass)
        for key, value in zip(
            ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"), inertia or (), strict=False
        ):
            inertia_el.set(key, value)
        return ET.tostring(root, encoding="unicode")

    return edit


def chain_urdf(n: int) -> str:
    """A URDF of a serial chain of n links (unit masses and inertias, revolute joints)."""
    body = '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" '
    body += 'iyz="0"/></inertial>'
    parts = ['<robot name="chain"><link name="l0"/>']
    for i in range(1, n):
        parts.append(
            f'<link name="l{i}">{body}</link><joint name="j{i}" type="revolute">'
            f'<parent link="l{i - 1}"/><child link="l{i}"/>'
            '<limit effort="1" velocity="1" lower="-1" upper="1"/></joint>'
        )
    return "".join(parts) + "</robot>"


def _chain(n: int) -> Callable[[str], str]:
    """A serial chain of n links instead of the arm."""
    return lambda _: chain_urdf(n)


def _doctype(text: str) -> str:
    head = '<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]>'
    return head + text[text.index("<robot") :].replace("<robot ", '<robot alias="&b;" ', 1)


def _duplicate_link(text: str) -> str:
    root = ET.fromstring(text)
    first = root.find("link")
    assert first is not None
    return text.replace("</robot>", f'<link name="{first.get("name")}"/></robot>')


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    bad = ("-c", "@bad.toml")
    return [
        # cell files: one line naming the dotted key (a traceback before, or read wrongly)
        Case(
            "cell-string-for-number",
            _cell('[alignment]\naccel_window_s = "51 ms"\n'),
            Error(2, "alignment.accel_window_s must be a finite number > 0 (s), found '51 ms'"),
            bad,
        ),
        Case(
            "cell-fractional-polyorder",
            _cell("[alignment]\naccel_polyorder = 3.5\n"),
            Error(2, "alignment.accel_polyorder must be a whole number"),
            bad,
        ),
        Case(
            "cell-nan-clock-offset",
            _cell("[alignment]\nclock_offset_s = nan\n"),
            Error(2, "alignment.clock_offset_s must be a finite number (s), found nan"),
            bad,
        ),
        Case(
            "cell-inf-max-offset",
            _cell("[alignment]\nmax_clock_offset_s = inf\n"),
            Error(2, "alignment.max_clock_offset_s"),
            bad,
        ),
        Case(
            "cell-inf-margin",
            _cell("[detection]\nmargin_s = inf\n"),
            Error(2, "detection.margin_s"),
            bad,
        ),
        Case(
            "cell-string-passes",
            _cell('[detection]\npasses = "4"\n'),
            Error(2, "detection.passes must be a whole number"),
            bad,
        ),
        Case(
            "cell-string-false",
            _cell('[noise]\nstatic = "false"\n'),
            Error(2, "noise.static must be true or false"),
            bad,
        ),
        Case(
            "cell-string-no-from-log",
            _cell('[robot]\nfrom_log = "no"\n'),
            Error(2, "robot.from_log must be true or false"),
            bad,
        ),
        Case(
            "cell-locked-joint-nan",
            _cell("[robot]\nlocked_joints = { arm_7_joint = nan }\n"),
            Error(2, "robot.locked_joints.arm_7_joint"),
            bad,
        ),
        Case(
            "cell-joint-map-number",
            _cell("[robot]\njoint_map = { arm_1_joint = 1 }\n"),
            Error(2, "robot.joint_map.arm_1_joint must be a non-empty string"),
            bad,
        ),
        Case(
            "cell-nested-arrays",
            _cell("[sensors.base]\nrange = " + "[" * 200 + "]" * 200 + "\n"),
            Error(2, "sensors.base.range must be a number or a list"),
            bad,
        ),
        Case(
            "cell-nesting-past-the-parser",
            _cell("[sensors.base]\nrange = " + "[" * 20_000 + "]" * 20_000 + "\n"),
            Error(2, "too deeply"),
            bad,
        ),
        Case("cell-file-fifo", _fifo("bad.toml"), Error(2, "a FIFO"), bad),
        Case("urdf-file-fifo", _fifo("arm.urdf"), Error(4, "a FIFO"), ("--robot", "@arm.urdf")),
        # the recorded URDF: refused with one line (NaN masses were dropped silently, a negative
        # mass gave 1e63 N m with exit 0, 10 000 links crashed pinocchio with SIGSEGV); an inertia
        # off the triangle inequality is analysed with the inertias called approximate
        Case("urdf-negative-mass", _urdf(_inertial("-1.5")), Error(4, "mass must be > 0 kg")),
        Case("urdf-nan-mass", _urdf(_inertial("nan")), Error(4, "<mass value> must be finite")),
        Case("urdf-inf-mass", _urdf(_inertial("inf")), Error(4, "found 'inf'")),
        Case(
            "urdf-negative-inertia",
            _urdf(_inertial("1.0", ("-0.01", "0.01", "0.01"))),
            Error(4, "principal moments"),
        ),
        Case(
            "urdf-inertia-triangle",
            _urdf(_inertial("1.0", ("0.05", "0.01", "0.01", "0", "0", "0"))),
            Analysis(("model.approximate_inertia",)),
        ),
        Case("urdf-10000-links", _urdf(_chain(10_000)), Error(4, "at most 512")),
        Case("urdf-entities", _urdf(_doctype), Error(4, "<!DOCTYPE> or <!ENTITY>")),
        Case(
            "urdf-parser-error",
            _urdf(_duplicate_link),
            Error(4, "the URDF parser reported"),
        ),
    ]
