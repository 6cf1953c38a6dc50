"""The cell file: defaults, TOML parsing, validation, CLI overrides."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ftaudit.align import corrected
from ftaudit.config import CellConfig, TimeSource, load_config, pose_matrix, with_overrides
from ftaudit.errors import ConfigError


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cell.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_defaults():
    cfg = load_config(None)
    assert cfg == CellConfig()
    assert cfg.alignment.time_source is TimeSource.HEADER
    assert cfg.alignment.clock_offset_s is None
    np.testing.assert_array_equal(cfg.base.pose(), np.eye(4))


def test_full_file(tmp_path):
    p = _write(
        tmp_path,
        """
[robot]
urdf = "arm.urdf"
ee_frame = "tool0"
locked_joints = { finger = 0.01 }
joint_map = { "a/j1" = "j1" }
[robot.payload]
mass = 1.5
com = [0, 0, 0.05]
inertia = [0.01, 0.02, 0.03, 0.001, 0.0, 0.0]
[sensors.joints]
topic = "/js"
[sensors.base]
topic = "/ft"
xyz = [0.0, 0.0, 0.1]
rpy = [0.0, 0.0, 1.5707963267948966]
[alignment]
time_source = "log"
clock_offset_s = 0.001
""",
    )
    cfg = load_config(p)
    assert cfg.robot.urdf == tmp_path / "arm.urdf"  # relative to the cell file
    assert cfg.robot.locked_joints == {"finger": 0.01}
    assert cfg.robot.joint_map == {"a/j1": "j1"}
    assert cfg.robot.payload is not None
    assert cfg.robot.payload.inertia_matrix()[0, 1] == 0.001
    assert cfg.joints.topic == "/js" and cfg.base.topic == "/ft"
    assert cfg.alignment.time_source is TimeSource.LOG
    assert cfg.alignment.clock_offset_s == 0.001
    T = cfg.base.pose()
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    assert T[2, 3] == 0.1
    d = cfg.as_dict()
    assert d["alignment"]["time_source"] == "log" and d["robot"]["urdf"].endswith("arm.urdf")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[robot]\nname = 'x'\nurdf = 'y.urdf'\n", "only one model source"),
        ("[robot]\nnmae = 'x'\n", "unknown key"),
        ("[sensors.base]\nxyz = [0, 0]\n", "list of 3 numbers"),
        ("[alignment]\ngap_factor = 0.5\n", "gap_factor"),
        ("[alignment]\ntime_source = 'gps'\n", "time_source"),
        ("[robot.payload]\nmass = -1\n", "mass"),
        ("robot = 3\n", "must be a table"),
        ("[robot\n", "not valid TOML"),
    ],
)
def test_bad_files(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")


def test_overrides():
    cfg = with_overrides(CellConfig(), robot="panda", base_topic="/ft")
    assert cfg.robot.name == "panda" and cfg.base.topic == "/ft"
    assert with_overrides(cfg, robot="a.urdf").robot.urdf == Path("a.urdf")
    assert with_overrides(cfg, robot="a.toml").robot.dh == Path("a.toml")
    assert with_overrides(cfg, robot="log").robot.from_log


def test_pose_matrix_is_urdf_rpy():
    """R = Rz(yaw) Ry(pitch) Rx(roll): roll then pitch then yaw about fixed axes."""
    T = pose_matrix((1, 2, 3), (0.3, -0.2, 0.7))
    r, p, y = 0.3, -0.2, 0.7
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(T[:3, :3], rz @ ry @ rx, atol=1e-15)
    np.testing.assert_array_equal(T[:3, 3], [1, 2, 3])


@pytest.mark.parametrize(
    ("text", "key", "found"),
    [
        (
            "[alignment]\naccel_window_s = '51 ms'\n",
            "alignment.accel_window_s",
            "'51 ms' (a string)",
        ),
        ("[alignment]\naccel_polyorder = 3.5\n", "alignment.accel_polyorder", "3.5 (a float)"),
        ("[alignment]\nclock_offset_s = nan\n", "alignment.clock_offset_s", "nan (a float)"),
        ("[alignment]\nmax_clock_offset_s = inf\n", "alignment.max_clock_offset_s", "inf"),
        ("[detection]\nmargin_s = inf\n", "detection.margin_s", "inf (a float)"),
        ("[detection]\npasses = '4'\n", "detection.passes", "'4' (a string)"),
        ("[detection]\npasses = 99999999999999999999999\n", "detection.passes", "an integer"),
        ("[detection]\nwindow_s = -inf\n", "detection.window_s", "-inf"),
        ("[detection]\ndetection_probability = 1.0\n", "detection.detection_probability", "1.0"),
        ("[noise]\nstatic = 'false'\n", "noise.static", "'false' (a string)"),
        ("[noise]\nstatic = 0\n", "noise.static", "0 (an integer)"),
        ("[robot]\nfrom_log = 'no'\n", "robot.from_log", "'no' (a string)"),
        ("[robot]\nlocked_joints = { j1 = nan }\n", "robot.locked_joints.j1", "nan"),
        ("[robot]\nlocked_joints = { j1 = '0' }\n", "robot.locked_joints.j1", "'0' (a string)"),
        ("[robot]\njoint_map = { a = 3 }\n", "robot.joint_map.a", "3 (an integer)"),
        ("[robot]\nname = 7\n", "robot.name", "7 (an integer)"),
        ("[robot.payload]\ncom = [0, 0, 0]\n", "robot.payload.mass is required", "kg"),
        ("[robot.payload]\nmass = 1\ncom = [0, nan, 0]\n", "robot.payload.com", "nan"),
        ("[sensors.base]\nrange = " + "[" * 40 + "]" * 40 + "\n", "sensors.base.range", "[[["),
        ("[sensors.base]\nrange = [1, true]\n", "sensors.base.range", "[1, True]"),
        ("[filter.base]\nnoise_std = [0.1, inf]\n", "filter.base.noise_std", "inf"),
        ("[cell]\nid = 'a/b'\n", "cell.id", "'a/b'"),
        ("[cell]\nid = 3\n", "cell.id", "3 (an integer)"),
        ('[cell]\nid = "a\\u001b]0;x\\u0007b"\n', "cell.id", "'a\\x1b]0;x\\x07b' (a string)"),
        ("[robot]\nee_frame = '" + "x" * 2000 + "'\n", "robot.ee_frame", "x...x"),
        ("[sensors.joints]\nsign = [1, 0, 1]\n", "sensors.joints.sign", "[1, 0, 1]"),
        ("[sensors.joints]\nsign = 2\n", "sensors.joints.sign", "2 (an integer)"),
        ("[sensors.base]\nsign = true\n", "sensors.base.sign", "True (a boolean)"),
        ("[sensors.base]\nscale = [1, -2]\n", "sensors.base.scale", "[1, -2]"),
        ("[sensors.joints]\nscale = 0\n", "sensors.joints.scale", "0 (an integer)"),
        ("[sensors.joints]\nscale = nan\n", "sensors.joints.scale", "nan"),
    ],
)
def test_each_key_is_typed(tmp_path, text, key, found):
    """A wrong type, a non-finite number or a value out of range: one line naming the dotted
    key, what it must be and what came."""
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, text))
    msg = str(info.value)
    assert msg.startswith(f"cell file '{tmp_path / 'cell.toml'}': {key}"), msg
    assert found in msg and "\n" not in msg


def test_values_are_shown_bounded(tmp_path):
    """A long or deeply nested value is cut in the message; nesting past the parser's depth is
    refused without a traceback."""
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, f"[robot]\nee_frame = {list(range(5000))}\n"))
    assert len(str(info.value)) < 200 + len(str(tmp_path))
    deep = "x = " + "[" * 5000 + "]" * 5000 + "\n"
    with pytest.raises(ConfigError, match="too deeply"):
        load_config(_write(tmp_path, deep))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['x'\] in \[top level\]"):
        load_config(_write(tmp_path, "x = " + "[" * 50 + "]" * 50 + "\n"))


def test_whole_floats_and_booleans(tmp_path):
    """A whole number given as a float is an integer; TOML booleans are read as such."""
    cfg = load_config(
        _write(
            tmp_path,
            "[alignment]\naccel_polyorder = 4.0\n[detection]\npasses = 2\n"
            "[noise]\nstatic = false\n[robot]\nfrom_log = true\n",
        )
    )
    assert cfg.alignment.accel_polyorder == 4 and isinstance(cfg.alignment.accel_polyorder, int)
    assert cfg.detection.passes == 2 and cfg.noise.static is False and cfg.robot.from_log is True


def test_only_regular_files_are_read(tmp_path):
    """A FIFO named cell.toml (a reader would block forever) and a link to /dev/zero (never
    ends) are refused with one line before they are opened; so is an oversized file."""
    import os

    fifo = tmp_path / "cell.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="a FIFO"):
        load_config(fifo)
    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    with pytest.raises(ConfigError, match="a character device"):
        load_config(zero)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (2 * 1024 * 1024) + "\n")
    with pytest.raises(ConfigError, match="more than the 1048576 allowed"):
        load_config(big)


def test_sensor_sign_and_scale(tmp_path):
    """[sensors.*] sign (1 or -1) and scale (> 0), one value or one per channel, multiply the
    measured values; a list of the wrong length is one line naming the section and the count."""
    cfg = load_config(
        _write(
            tmp_path,
            "[sensors.joints]\nsign = [1, -1, 1]\nscale = 2.5\n"
            "[sensors.base]\nsign = -1\nscale = [1, 1, 1, 0.001, 0.001, 0.001]\n",
        )
    )
    assert cfg.joints.sign == (1.0, -1.0, 1.0) and cfg.joints.scale == (2.5,)
    assert cfg.base.sign == (-1.0,) and cfg.base.scale == (1, 1, 1, 0.001, 0.001, 0.001)
    assert CellConfig().joints.sign is None and CellConfig().base.scale is None
    x = np.arange(6.0).reshape(2, 3) + 1
    got = corrected(x, cfg.joints.sign, cfg.joints.scale, "[sensors.joints]", 3)
    np.testing.assert_array_equal(got, x * [2.5, -2.5, 2.5])
    assert corrected(x, None, None, "[sensors.joints]", 3) is x
    w = np.ones((4, 6))
    got = corrected(w, cfg.base.sign, cfg.base.scale, "[sensors.base]", 6)
    np.testing.assert_array_equal(got[0], [-1, -1, -1, -0.001, -0.001, -0.001])
    with pytest.raises(ConfigError) as info:
        corrected(w, (1.0, -1.0), None, "[sensors.base]", 6)
    assert str(info.value) == (
        "[sensors.base] sign has 2 values; the layout has 6 channels; give one value or one "
        "per channel"
    )
    assert cfg.as_dict()["joints"]["sign"] == [1.0, -1.0, 1.0]
