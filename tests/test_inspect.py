"""``ftaudit inspect``: spans, rates from the stamps, the fields of the first messages, the
robot of /robot_description, and analyze's choices, on logs written by the real writers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.errors import FtauditError
from ftaudit.ingest import inspect_log, write_log
from ftaudit.ingest.survey import RateBasis, topic_rate
from ftaudit.ingest.typestores import ros2_store
from ftaudit.ingest.write import Encoded, write_mcap
from ftaudit.model import lwa4d_urdf_path
from ftaudit.records import JointStream, LogFormat, TopicInfo, WrenchStream

from . import corpus

runner = CliRunner()
T0 = 1_700_000_000_000_000_000
NAMES = tuple(f"arm_{k}_joint" for k in range(1, 8))


def _streams(n: int = 2000, velocity: bool = True) -> tuple[JointStream, WrenchStream]:
    rng = np.random.default_rng(7)
    t = T0 + np.arange(n, dtype=np.int64) * 1_000_000 + rng.integers(0, 50_000, n)
    vel = rng.normal(size=(n, 7)) if velocity else np.full((n, 7), np.nan)
    js = JointStream("/joint_states", NAMES, t, t.copy(), rng.normal(size=(n, 7)), vel,
                     rng.normal(size=(n, 7)))  # fmt: skip
    w = T0 + 500_000 + np.arange(n // 2, dtype=np.int64) * 2_000_000
    ws = WrenchStream("/ft/wrench", "ft_link", w, w.copy(), rng.normal(size=(n // 2, 6)))
    return js, ws


def _inspect(path: Path) -> dict:
    r = runner.invoke(app, ["inspect", str(path), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


@pytest.mark.parametrize("fmt", [LogFormat.ROS1_BAG, LogFormat.ROS2_SQLITE3, LogFormat.MCAP_ROS1])
def test_inspect_fields_robot_and_choices(tmp_path: Path, fmt: LogFormat) -> None:
    """Span, median-period rate, joint names and filled fields (velocity left empty), the wrench
    frame, the URDF's robot and joints, and the topics and model analyze would use."""
    js, ws = _streams(velocity=False)
    path = tmp_path / ("log.bag" if fmt is LogFormat.ROS1_BAG else "log.mcap")
    if fmt is LogFormat.ROS2_SQLITE3:
        path = tmp_path / "log"
    write_log(
        path, fmt, joints=[js], wrenches=[ws], robot_description=lwa4d_urdf_path().read_text()
    )
    info = _inspect(path)
    joints, wrench = info["topics"]["/joint_states"], info["topics"]["/ft/wrench"]
    ros1 = fmt in (LogFormat.ROS1_BAG, LogFormat.MCAP_ROS1)
    assert joints["type"] == ("sensor_msgs/JointState" if ros1 else "sensor_msgs/msg/JointState")
    assert wrench["type"].endswith("WrenchStamped") and ("/msg/" in wrench["type"]) != ros1
    assert joints["rate_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert joints["rate_basis"] == "median period"
    assert wrench["rate_hz"] == pytest.approx(500.0, rel=1e-9)
    assert joints["start_s"] == pytest.approx((js.log_ns[0] - info["t0_ns"]) * 1e-9)
    assert joints["end_s"] == pytest.approx((js.log_ns[-1] - info["t0_ns"]) * 1e-9)
    assert wrench["duration_s"] == pytest.approx((ws.log_ns[-1] - ws.log_ns[0]) * 1e-9)
    assert info["start_utc"].startswith("2023-11-14T22:13:20") and info["end_utc"]
    assert joints["joint_names"] == list(NAMES)
    assert joints["fields"] == {"position": True, "velocity": False, "effort": True}
    assert wrench["frame_id"] == "ft_link"
    robot = info["topics"]["/robot_description"]["robot"]
    assert robot == {"name": "lwa4d", "joints": list(NAMES)}
    a = info["analyze"]
    assert a["joint_topic"]["topic"] == "/joint_states"
    assert (a["base_topic"]["topic"], a["base_topic"]["frame_id"]) == ("/ft/wrench", "ft_link")
    assert a["robot"]["source"] == "the URDF on /robot_description"
    assert a["robot"]["matched"] == list(NAMES) and not a["robot"]["missing_in_log"]
    text = runner.invoke(app, ["inspect", str(path)]).stdout
    assert "filled: position, effort; empty: velocity" in text
    assert "frame_id 'ft_link'" in text and "robot 'lwa4d'" in text
    assert "joints /joint_states (the only JointState topic)" in text


def test_burst_rate_is_not_the_burst(tmp_path: Path) -> None:
    """100 /rosout messages within 1 ms of a 10 s log: not 99 000 Hz but their count over the
    log (10 Hz), marked as a mean; a 10 Hz topic beside it keeps its period's rate."""
    store = ros2_store()
    msg = store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String")
    burst = T0 + 1_000_000_000 + np.arange(100, dtype=np.int64) * 10_000
    steady = T0 + np.arange(101, dtype=np.int64) * 100_000_000
    path = tmp_path / "burst.mcap"
    write_mcap(path, [Encoded("/rosout", "std_msgs/msg/String", burst, [bytes(msg)] * 100),
                      Encoded("/status", "std_msgs/msg/String", steady, [bytes(msg)] * 101)],
               store)  # fmt: skip
    info = _inspect(path)
    rosout, status = info["topics"]["/rosout"], info["topics"]["/status"]
    assert (rosout["rate_hz"], rosout["rate_basis"]) == (pytest.approx(10.0), "mean over the log")
    assert (status["rate_hz"], status["rate_basis"]) == (pytest.approx(10.0), "median period")
    text = runner.invoke(app, ["inspect", str(path)]).stdout
    row = next(ln for ln in text.splitlines() if ln.startswith("/rosout"))
    assert "~10.00" in row and "99" not in row.split()[3]


def test_rate_gaps_and_duplicates() -> None:
    """A 100 Hz stream with a 2 s gap and doubled messages keeps 100 Hz (median period)."""
    t = np.concatenate([np.arange(500), np.arange(700, 1200)]).astype(np.int64) * 10_000_000
    t = np.sort(np.concatenate([t, t[::50]]))
    info = TopicInfo("/x", "t", t.size, None, first_ns=int(t[0]), last_ns=int(t[-1]))
    rate = topic_rate(t, info, int(t[-1] - t[0]))
    assert (rate.hz, rate.basis) == (pytest.approx(100.0), RateBasis.PERIOD)


def test_rate_of_few_uneven_stamps() -> None:
    """Three stamps 1 ns and 100 ns apart: no period lies near their median (50.5 ns), so the
    median itself; never NaN."""
    t = np.array([0, 1, 101], dtype=np.int64)
    info = TopicInfo("/x", "t", 3, None, first_ns=0, last_ns=101)
    assert topic_rate(t, info, 101).hz == pytest.approx(1e9 / 50.5)


def test_several_joint_topics_and_no_robot(tmp_path: Path) -> None:
    """Two JointState topics: analyze would pick none and inspect says why (the cell-file key);
    no /robot_description: the model line says to pass --robot and names the matching
    built-in."""
    js, _ = _streams(200)
    keys = ("names", "log_ns", "header_ns", "position", "velocity", "effort")
    other = JointStream("/other/joint_states", *[getattr(js, f) for f in keys])
    path = tmp_path / "two.bag"
    write_log(path, LogFormat.ROS1_BAG, joints=[js, other])
    a = _inspect(path)["analyze"]
    assert a["joint_topic"]["topic"] is None
    assert "several JointState topics" in a["joint_topic"]["why"]
    assert "[sensors.joints] topic" in a["joint_topic"]["why"]
    assert a["base_topic"]["topic"] is None
    assert a["robot"]["error"] and "--robot" in a["robot"]["error"]
    assert a["robot"]["builtins_with_the_log_joints"] == []  # no topic chosen, no names
    path1 = tmp_path / "one.bag"
    write_log(path1, LogFormat.ROS1_BAG, joints=[js])
    a = _inspect(path1)["analyze"]
    assert a["robot"]["builtins_with_the_log_joints"] == ["lwa4d"]


def test_inspect_reads_only_the_first_messages(tmp_path: Path) -> None:
    """The fields come from the first SAMPLE messages of a topic; the index still counts every
    message."""
    js, ws = _streams(3000)
    path = tmp_path / "log.mcap"
    write_log(path, LogFormat.ROS2_MCAP, joints=[js], wrenches=[ws])
    from ftaudit.ingest.survey import SAMPLE, survey_log

    s = survey_log(path)
    assert len(s.sample.joints["/joint_states"]) == SAMPLE
    assert s.index.topics["/joint_states"].count == 3000


@pytest.mark.parametrize("case", corpus.cases(), ids=lambda c: c.name)
def test_inspect_on_damaged_logs(case: corpus.Case, tmp_path: Path) -> None:
    """A damaged or hostile log: inspect never gives a traceback, and it reads a log whenever
    the index does (the first messages are best effort), else fails as the index does."""
    if case.skip:
        pytest.skip(case.skip)
    path, _ = corpus.make_case(case, tmp_path)
    try:
        inspect_log(path)
        code = 0
    except FtauditError as err:
        code = err.exit_code
    r = runner.invoke(app, ["inspect", str(path)])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.output
    assert r.exit_code == code, r.output
