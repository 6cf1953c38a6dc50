"""The command line with typer's CliRunner: each command, and each error class's line and code."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ftaudit import ingest
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.records import JointStream, LogFormat, WrenchStream
from ftaudit.text import printable

from .conftest import noisy_config
from .corpus_strings import JOINT_TOPIC, hostile_names_log

runner = CliRunner()


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "demo.mcap"
    cfg = noisy_config(duration_s=4.0)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return path


def _error_line(result) -> str:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("ftaudit: error: ")
    assert "Traceback" not in result.output
    return lines[0]


def test_analyze_writes_outputs(demo, tmp_path):
    out = tmp_path / "out"
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(out)])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema"] == "ftaudit.summary/1"
    assert summary["robot"]["name"] == "lwa4d"
    assert summary["robot"]["source"] == "log"  # the URDF recorded on /robot_description
    assert summary["sensors"]["joints"]["present"] and summary["sensors"]["base"]["present"]
    assert summary["sensors"]["base"]["frame"] == sim.BASE_FRAME
    assert len(summary["model_fit"]["joints"]["rms"]) == 7
    assert len(summary["model_fit"]["base"]["rms"]) == 6
    assert abs(summary["alignment"]["clock_offset_s"] - 0.002) < 2e-4
    frame = pd.read_parquet(out / "residuals.parquet")
    assert len(frame) == summary["alignment"]["grid"]["samples"]
    for ch in [*summary["robot"]["joints"], "base_fx", "base_mz"]:
        for suffix in ("meas", "pred", "res"):
            assert f"{ch}_{suffix}" in frame.columns
    np.testing.assert_allclose(
        frame["base_fz_res"], frame["base_fz_meas"] - frame["base_fz_pred"], rtol=0, atol=1e-12
    )
    for col in ("mdf_joints_N", "mdf_base_N", "sigma_min_joints", "base_fx_ext", "event"):
        assert col in frame.columns
    assert np.all(frame["mdf_base_N"] > 0) and np.isfinite(frame["mdf_base_N"]).all()
    det = summary["detectability"]
    assert det["params"]["detection_probability"] == 0.99
    assert {r["layout"] for r in det["iso_ts_15066"]} == {"joints", "base"}
    assert summary["observability"]["base"]["sigma_min_min"] >= 1.0 - 1e-9
    assert isinstance(summary["observability"]["joints"]["blind_intervals"], list)
    html = (out / "report.html").read_text()
    assert "Model fit" in html and "data:image/svg+xml;base64," in html
    assert "approximate" in html
    assert "ISO/TS 15066 body-region limits" in html and "Observability and detectability" in html


def test_inspect_json_matches_summary_topics(demo, tmp_path):
    out = tmp_path / "o"
    assert runner.invoke(app, ["analyze", str(demo), "-o", str(out), "-q"]).exit_code == 0
    r = runner.invoke(app, ["inspect", str(demo), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    summary = json.loads((out / "summary.json").read_text())
    logged = summary["log"]["topics"]
    assert info["topics"].keys() == logged.keys()
    for name, t in info["topics"].items():
        assert (t["type"], t["count"]) == (logged[name]["type"], logged[name]["count"])
        # inspect's rate comes from the periods, summary.json's from the span: alike here
        if logged[name]["rate_hz"] is None:
            assert t["rate_hz"] is None
        else:
            assert t["rate_hz"] == pytest.approx(logged[name]["rate_hz"], rel=1e-3)
    assert info["topics"]["/joint_states"]["count"] == 4000
    assert info["topics"]["/robot_description"]["count"] == 1


def test_inspect_text(demo):
    r = runner.invoke(app, ["inspect", str(demo)])
    assert r.exit_code == 0
    assert "/ft_base/wrench" in r.stdout and "sensor_msgs/msg/JointState" in r.stdout


def test_missing_topic_lists_candidates(demo, tmp_path):
    r = runner.invoke(app, ["analyze", str(demo), "--base-topic", "/ft", "-o", str(tmp_path / "x")])
    assert r.exit_code == 3
    line = _error_line(r)
    assert "'/ft'" in line and "/ft_base/wrench" in line and "[sensors.base]" in line
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_ambiguous_topics_ask_for_the_cell_file(tmp_path):
    cfg = noisy_config(duration_s=1.0)
    res = sim.simulate(cfg)
    assert res.base is not None
    second = replace(res.base, topic="/ft_other/wrench")
    path = tmp_path / "two.mcap"
    ingest.write_log(path, LogFormat.ROS2_MCAP, joints=[res.joints], wrenches=[res.base, second])
    r = runner.invoke(app, ["analyze", str(path), "--robot", "lwa4d", "-o", str(tmp_path / "o")])
    assert r.exit_code == 3
    line = _error_line(r)
    assert "/ft_other/wrench" in line and "/ft_base/wrench" in line
    cell = tmp_path / "cell.toml"
    cell.write_text('[robot]\nname = "lwa4d"\n[sensors.base]\ntopic = "/ft_other/wrench"\n')
    r = runner.invoke(app, ["analyze", str(path), "-c", str(cell), "-o", str(tmp_path / "o"), "-q"])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["sensors"]["base"]["topic"] == "/ft_other/wrench"


def test_joint_names_that_do_not_match(tmp_path):
    cfg = noisy_config(duration_s=1.0)
    res = sim.simulate(cfg)
    js = res.joints
    renamed = JointStream(
        topic=js.topic,
        names=tuple(f"axis{i}" for i in range(len(js.names))),
        log_ns=js.log_ns,
        header_ns=js.header_ns,
        position=js.position,
        velocity=js.velocity,
        effort=js.effort,
    )
    path = tmp_path / "renamed.bag"
    ingest.write_log(path, LogFormat.ROS1_BAG, joints=[renamed], wrenches=[res.base])
    r = runner.invoke(app, ["analyze", str(path), "--robot", "lwa4d", "-o", str(tmp_path / "o")])
    assert r.exit_code == 4
    line = _error_line(r)
    assert "axis0" in line and js.names[0] in line


def test_unknown_robot(demo, tmp_path):
    r = runner.invoke(app, ["analyze", str(demo), "--robot", "r2d2", "-o", str(tmp_path / "o")])
    assert r.exit_code == 4
    line = _error_line(r)
    assert "r2d2" in line and "lwa4d" in line and "panda" in line


def test_unreadable_file(tmp_path):
    bad = tmp_path / "junk.mcap"
    bad.write_bytes(b"this is not an mcap file at all")
    r = runner.invoke(app, ["analyze", str(bad), "-o", str(tmp_path / "o")])
    assert r.exit_code == 3
    assert "junk.mcap" in _error_line(r)
    r = runner.invoke(app, ["analyze", str(tmp_path / "missing.bag"), "-o", str(tmp_path / "o")])
    assert r.exit_code == 3
    assert "missing.bag" in _error_line(r)
    assert not (tmp_path / "o").exists()


def test_empty_log(tmp_path):
    path = tmp_path / "empty.mcap"
    ingest.write_log(path, LogFormat.ROS2_MCAP)
    r = runner.invoke(app, ["analyze", str(path), "-o", str(tmp_path / "o")])
    assert r.exit_code == 3
    assert "no messages" in _error_line(r)


def test_no_joint_states(tmp_path):
    cfg = noisy_config(duration_s=1.0)
    res = sim.simulate(cfg)
    assert res.base is not None
    path = tmp_path / "ft_only.mcap"
    ingest.write_log(path, LogFormat.ROS2_MCAP, wrenches=[res.base])
    r = runner.invoke(app, ["analyze", str(path), "--robot", "lwa4d", "-o", str(tmp_path / "o")])
    assert r.exit_code == 3
    assert "JointState" in _error_line(r)


def test_bad_config(demo, tmp_path):
    cell = tmp_path / "cell.toml"
    cell.write_text("[robot]\nname = 'lwa4d'\nmass = 3\n")
    r = runner.invoke(app, ["analyze", str(demo), "-c", str(cell), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert "unknown key" in _error_line(r)
    cell.write_text("[robot\n")
    r = runner.invoke(app, ["analyze", str(demo), "-c", str(cell), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert "not valid TOML" in _error_line(r)


def test_table_input_needs_a_robot(tmp_path):
    cfg = noisy_config(duration_s=1.0)
    path = tmp_path / "t.csv"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.CSV, cfg)
    r = runner.invoke(app, ["analyze", str(path), "-o", str(tmp_path / "o")])
    assert r.exit_code == 4
    assert "--robot" in _error_line(r)
    r = runner.invoke(app, ["analyze", str(path), "--robot", "lwa4d", "-o", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output


def test_simulate_command_is_deterministic(tmp_path):
    a, b = tmp_path / "a.bag", tmp_path / "b.bag"
    for p in (a, b):
        r = runner.invoke(app, ["simulate", str(p), "--duration", "1", "--seed", "5"])
        assert r.exit_code == 0, r.output
    la, lb = ingest.load_log(a), ingest.load_log(b)
    np.testing.assert_array_equal(
        la.joints["/joint_states"].effort, lb.joints["/joint_states"].effort
    )
    wa: WrenchStream = la.wrenches[sim.BASE_TOPIC]
    np.testing.assert_array_equal(wa.wrench, lb.wrenches[sim.BASE_TOPIC].wrench)
    assert (tmp_path / "a.bag.truth.npz").exists() and (tmp_path / "a.bag.truth.json").exists()
    assert la.robot_description and "<robot" in la.robot_description


def test_simulate_bad_contact(tmp_path):
    r = runner.invoke(app, ["simulate", str(tmp_path / "x.mcap"), "--contact", "ee:1:2"])
    assert r.exit_code == 2
    assert "FRAME:START_S" in _error_line(r)


def test_robots_and_version():
    r = runner.invoke(app, ["robots"])
    assert r.exit_code == 0 and "lwa4d" in r.stdout.split()
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.startswith("ftaudit ")


def test_analyze_announces_its_steps(demo):
    """The progress bar's length is the number of stages analyze() announces."""
    from ftaudit import pipeline
    from ftaudit.config import CellConfig

    said: list[str] = []
    pipeline.analyze(demo, CellConfig(), progress=said.append)
    assert len(said) == pipeline.ANALYZE_STEPS, said


@pytest.mark.parametrize(
    "args",
    [
        ["inspect", "{demo}", "-q"],
        ["noise", "{demo}", "-q"],
        ["simulate", "{tmp}/q.mcap", "--duration", "1", "-q"],
        ["analyze", "{demo}", "-o", "{tmp}/out", "-q"],
    ],
)
def test_quiet_prints_nothing(demo, tmp_path, args):
    r = runner.invoke(app, [a.format(demo=demo, tmp=tmp_path) for a in args])
    assert r.exit_code == 0, r.output
    assert r.output == ""


@pytest.mark.parametrize(
    "args",
    [
        ["inspect", "{demo}", "--json"],
        ["noise", "{demo}", "--json"],
        ["simulate", "{tmp}/j.mcap", "--duration", "1", "--json"],
        ["analyze", "{demo}", "-o", "{tmp}/out", "--json"],
        ["robots", "--json"],
    ],
)
def test_json_output_is_one_json_document(demo, tmp_path, args):
    r = runner.invoke(app, [a.format(demo=demo, tmp=tmp_path) for a in args])
    assert r.exit_code == 0, r.output
    json.loads(r.stdout)  # nothing but the document on stdout


def test_every_command_has_an_example_in_its_help():
    for cmd in ("inspect", "analyze", "noise", "simulate", "robots"):
        r = runner.invoke(app, [cmd, "--help"])
        assert r.exit_code == 0 and "Example: ftaudit " + cmd in r.stdout, cmd


def test_shell_completion():
    """The bash completion script, and a completion through it (without relying on detecting
    the parent shell, which --show-completion does)."""
    env = {"_FTAUDIT_COMPLETE": "source_bash"}
    r = runner.invoke(app, [], env=env, prog_name="ftaudit")
    assert r.exit_code == 0 and "complete -o default -F _ftaudit_completion ftaudit" in r.stdout
    env = {"_FTAUDIT_COMPLETE": "complete_bash", "COMP_WORDS": "ftaudit ana", "COMP_CWORD": "1"}
    r = runner.invoke(app, [], env=env, prog_name="ftaudit")
    assert r.exit_code == 0 and r.stdout.split() == ["analyze"]


def test_analyze_export_mcap_flag(demo, tmp_path):
    """--export-mcap writes results.mcap beside the report, readable by the mcap library."""
    from mcap.reader import make_reader

    out = tmp_path / "out"
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(out), "--export-mcap", "-q"])
    assert r.exit_code == 0, r.output
    with open(out / "results.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {"/ftaudit/joints/residual", "/ftaudit/base/external", "/ftaudit/events"} <= topics


def test_a_joint_state_definition_that_lacks_a_field(tmp_path):
    """A bag written with its own JointState definition whose ``velocity`` is misspelt: inspect
    names the topic as undecodable with the missing field; analyze is one line, exit 3."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    header = "uint32 seq\ntime stamp\nstring frame_id\n"
    text = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocitx\n"
    text += "float64[] effort\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" + header
    ts = get_typestore(Stores.EMPTY)
    ts.register(dict(get_types_from_msg(text, "sensor_msgs/msg/JointState")))
    ts.register(dict(get_types_from_msg(header, "std_msgs/msg/Header")))
    js, hd, tm = (
        ts.types[t]
        for t in (
            "sensor_msgs/msg/JointState",
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time",
        )
    )
    path = tmp_path / "bad.bag"
    z = np.zeros(1)
    with Writer(path) as w:
        c = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for i in range(100):
            msg = js(hd(i, tm(1, i * 1_000_000), "x"), ["a"], z, z, z)
            w.write(c, 10**9 + i * 10**6, ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))
    r = runner.invoke(app, ["inspect", str(path)])
    assert r.exit_code == 0 and "lacks velocity" in r.output
    r = runner.invoke(app, ["analyze", str(path), "-o", str(tmp_path / "out"), "--robot", "ur5"])
    assert r.exit_code == 3
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "cannot decode its JointState topic" in lines[0]
    assert "lacks velocity" in lines[0]


def test_no_report_writes_the_tables_only(demo, tmp_path):
    """--no-report: summary.json and residuals.parquet as without it, no report.html (and a
    report.html of an earlier run in the folder goes, so the folder never mixes two runs)."""
    full, lean = tmp_path / "full", tmp_path / "lean"
    assert runner.invoke(app, ["analyze", str(demo), "-o", str(full), "-q"]).exit_code == 0
    assert runner.invoke(app, ["analyze", str(demo), "-o", str(lean), "-q"]).exit_code == 0
    assert (lean / "report.html").exists()
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(lean), "-q", "--no-report"])
    assert r.exit_code == 0, r.output
    assert not (lean / "report.html").exists()
    assert (lean / "residuals.parquet").read_bytes() == (full / "residuals.parquet").read_bytes()
    a, b = (json.loads((d / "summary.json").read_text()) for d in (full, lean))
    for s in (a, b):
        s.pop("command", None)
        s.pop("stage_seconds", None)
        s.get("run", {}).pop("started", None)
    assert a.keys() == b.keys() and a["events"] == b["events"] and a["model_fit"] == b["model_fit"]


RAW_CONTROLS = "\x1b\x07\r\x08\x9b\u202e"  # what corpus_strings.JOINT_TOPIC holds


@pytest.fixture(scope="module")
def hostile_log(tmp_path_factory) -> Path:
    return hostile_names_log(tmp_path_factory.mktemp("names"))


def test_inspect_shows_control_characters_escaped(hostile_log):
    """A topic named with a terminal escape (window title), a carriage return, a backspace, a
    C1 control and a bidi override is listed with those characters as escapes; --json keeps
    the exact name (JSON escapes them itself)."""
    r = runner.invoke(app, ["inspect", str(hostile_log)])
    assert r.exit_code == 0, r.output
    assert not any(c in r.stdout for c in RAW_CONTROLS), repr(r.stdout)
    assert r"/joint_states\x1b]0;pwned\x07\x0d\x08\x1b[2K\x9b[red]x[/red]\u202e" in r.stdout
    assert "/ft<script>alert(1)</script>$\\frac$" in r.stdout
    rows = r.stdout.splitlines()[2:5]
    type_column = {re.search(r" ([a-z]+_msgs/)", ln).start(1) for ln in rows}
    assert len(type_column) == 1, rows  # the columns line up with the names escaped
    r = runner.invoke(app, ["inspect", str(hostile_log), "--json"])
    assert r.exit_code == 0
    assert JOINT_TOPIC in json.loads(r.stdout)["topics"]


def test_error_line_shows_a_given_name_escaped(hostile_log, tmp_path):
    """An error that names a topic from the command line (or a log) is still one line with no
    raw control character."""
    r = runner.invoke(
        app, ["analyze", str(hostile_log), "--base-topic", "/ft\x1b[2J\n", "-o", str(tmp_path)]
    )
    assert r.exit_code == 3
    line = _error_line(r)
    assert r"'/ft\x1b[2J\x0a'" in line and "\x1b" not in r.stderr


def test_printable_escapes_what_a_terminal_would_act_on():
    """C0 and C1 controls, DEL, bidi overrides and isolates, zero-width and line separators are
    escapes; letters of any script, symbols, spaces and backslashes are kept."""
    hidden = "\x00\x07\x1b\x7f\x85\x9b\u200b\u200f\u2028\u202e\u2066\ufeff"
    assert printable(hidden) == r"\x00\x07\x1b\x7f\x85\x9b\u200b\u200f\u2028\u202e\u2066\ufeff"
    kept = "σ_min τ 日本 \\x1b a b/c"
    assert printable(kept) == kept
    assert printable("a\nb\tc", keep="\n") == "a\nb\\x09c"


def _wrote(result) -> tuple[Path, list[str]]:
    """The folder and the file names of analyze's last line, ``wrote DIR/a, b, c``."""
    last = result.stdout.strip().splitlines()[-1]
    assert last.startswith("wrote "), result.stdout
    first, *rest = last.removeprefix("wrote ").split(", ")
    return Path(first).parent, [Path(first).name, *rest]


@pytest.mark.parametrize(
    "flags",
    [[], ["--no-report", "--export-mcap"], ["--no-report"]],
    ids=["default", "mcap", "lean"],
)
def test_analyze_lists_exactly_the_files_it_wrote(demo, tmp_path, flags):
    out = tmp_path / "out"
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(out), *flags])
    assert r.exit_code == 0, r.output
    folder, names = _wrote(r)
    assert folder == out
    on_disk = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert sorted(names) == on_disk
    assert ("report.html" in names) == ("--no-report" not in flags)
    assert ("results.mcap" in names) == ("--export-mcap" in flags)


def test_help_shows_square_brackets_and_no_bool_placeholders():
    """Help text is shown as written (no rich markup eating '[ray]' or '[robot.payload]'), and
    flags read as flags: no '<bool>', no '--no-no-...'."""
    import typer.main

    group: Any = typer.main.get_command(app)
    for name, command in group.commands.items():
        r = runner.invoke(app, [name, "--help"], terminal_width=400)
        assert r.exit_code == 0, name
        text = " ".join(r.stdout.split())
        assert "<bool>" not in text and "--no-no-" not in text, name
        helps = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        for h in helps:
            for bracketed in re.findall(r"\[[^\]]*\]", h):
                assert bracketed in text, (name, bracketed)
    r = runner.invoke(app, ["batch", "--help"], terminal_width=400)
    assert "pip install 'ftaudit[ray]'" in r.stdout
    r = runner.invoke(app, ["identify", "--help"], terminal_width=400)
    assert "payload.toml ([robot.payload])" in " ".join(r.stdout.split())


def test_simulate_flags_read_naturally(tmp_path):
    """--no-contacts and --no-velocity as before; --contacts and --velocity are the defaults."""
    path = tmp_path / "plain.mcap"
    args = ["simulate", str(path), "--duration", "1", "--no-contacts", "--no-velocity", "--json"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["contacts"] == []
    log = ingest.load_log(path)
    assert np.isnan(log.joints["/joint_states"].velocity).all()


def test_robots_lists_what_each_model_is():
    from ftaudit import model

    r = runner.invoke(app, ["robots"])
    assert r.exit_code == 0, r.output
    rows = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:]}
    assert set(rows) == set(model.builtin_robots())
    assert "arm_ee_link" in rows["lwa4d"] and "approximate" in rows["lwa4d"]
    assert " 7 " in rows["panda"] and "panda_joint1 .. panda_joint7" in rows["panda"]
    r = runner.invoke(app, ["robots", "--json"])
    info = {x["name"]: x for x in json.loads(r.stdout)}
    assert info["lwa4d"]["approximate_inertia"] is True and info["ur5"]["dof"] == 6
    assert info["ur5"]["ee_frame"] == "tool0" and len(info["ur5"]["joints"]) == 6
    r = runner.invoke(app, ["robots", "-q"])
    assert r.exit_code == 0 and r.output == ""


def test_simulate_json_shows_values_not_reprs(tmp_path):
    args = ["simulate", str(tmp_path / "s.mcap"), "--duration", "2", "--json",
            "--contact", "ee:0.35:0.7:10,0,0:clamp"]  # fmt: skip
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    (c,) = json.loads(r.stdout)["contacts"]
    assert c["profile"] == "clamp" and c["start_s"] == 0.35 and c["duration_s"] == 0.7
    assert "Profile." not in r.stdout
    r = runner.invoke(app, ["simulate", str(tmp_path / "d.mcap"), "--duration", "3", "--json"])
    for c in json.loads(r.stdout)["contacts"]:
        for x in (c["start_s"], c["duration_s"], *c["force"]):
            assert x == round(x, 9), c  # no float noise such as 1.0499999999999998
        assert c["profile"] in ("half-sine", "clamp", "step")


def test_simulate_refuses_to_overwrite_without_force(tmp_path, monkeypatch):
    """A path that exists is one line and exit 6 naming --force; with --force it is replaced;
    a folder that does not exist yet is made. The help's example runs in a fresh folder."""
    path = tmp_path / "new" / "deeper" / "s.mcap"
    assert runner.invoke(app, ["simulate", str(path), "--duration", "1", "-q"]).exit_code == 0
    r = runner.invoke(app, ["simulate", str(path), "--duration", "1", "--seed", "2"])
    assert r.exit_code == 6
    line = _error_line(r)
    assert str(path) in line and "--force" in line
    before = path.read_bytes()
    r = runner.invoke(app, ["simulate", str(path), "--duration", "1", "--seed", "2", "--force"])
    assert r.exit_code == 0, r.output
    assert path.read_bytes() != before and sim.truth_path_for(path).exists()
    folder = tmp_path / "plain_folder"
    folder.mkdir()
    (folder / "keep.txt").write_text("x")
    r = runner.invoke(app, ["simulate", str(folder), "--duration", "1", "--force"])
    assert r.exit_code == 6 and (folder / "keep.txt").exists()
    monkeypatch.chdir(tmp_path)
    help_text = runner.invoke(app, ["simulate", "--help"]).stdout
    example = re.search(r"Example: ftaudit (simulate \S+)", help_text)
    assert example is not None
    r = runner.invoke(app, [*example.group(1).split(), "--duration", "1", "-q"])
    assert r.exit_code == 0, r.output


def test_event_lines_are_capped():
    from ftaudit import cli

    events = [
        {"t_start_s": 0.1 * k, "t_end_s": 0.1 * k + 0.05, "peak_force_N": float(k * 7 % 30),
         "layouts": ["base"], "link_hint": None, "t_start_uncertainty_s": None}
        for k in range(30)
    ]  # fmt: skip
    lines = cli._event_lines(events)
    listed = [ln for ln in lines if ln.startswith("event ")]
    assert len(listed) == cli.MAX_EVENT_LINES
    assert lines[0] == "30 events; the 20 largest by peak force:"
    assert lines[-1].startswith("... and 10 more") and "summary.json" in lines[-1]
    starts = [float(ln.split()[1]) for ln in listed]
    assert starts == sorted(starts)  # still in time order
    assert all(float(ln.split()[5]) >= 10.0 for ln in listed)  # the 10 left out are below 10 N
    assert len(cli._event_lines(events[:5])) == 5


def test_analyze_lists_at_most_the_cap_of_events(demo, tmp_path, monkeypatch):
    from ftaudit import cli

    monkeypatch.setattr(cli, "MAX_EVENT_LINES", 1)
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "o"), "--no-report"])
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    n = len(summary["events"])
    assert n >= 2
    assert sum(ln.startswith("event ") for ln in r.stdout.splitlines()) == 1
    assert f"... and {n - 1} more" in r.stdout


def test_help_documents_the_default_output_folder():
    for cmd in ("analyze", "identify"):
        r = runner.invoke(app, [cmd, "--help"], terminal_width=400)
        assert "default: reports/NAME" in " ".join(r.stdout.split()), cmd


def test_a_joint_map_key_that_is_no_log_joint(demo, tmp_path):
    """A [robot] joint_map key the log does not have is exit 2, naming the key, the cell file,
    the log's joints and what to do."""
    cell = tmp_path / "cell.toml"
    cell.write_text('[robot]\nname = "lwa4d"\njoint_map = { "arm/joint_1" = "arm_1_joint" }\n')
    r = runner.invoke(app, ["analyze", str(demo), "-c", str(cell), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2
    line = _error_line(r)
    assert "'arm/joint_1'" in line and str(cell) in line and "arm_7_joint" in line
    assert "remove the entry" in line and "/joint_states" in line
    assert not (tmp_path / "o").exists()


def test_cold_kernel_cache_is_told(tmp_path):
    """cache_is_cold: True with an empty numba cache (NUMBA_CACHE_DIR, a fresh process), False
    once a kernel is compiled and cached."""
    import os
    import subprocess
    import sys

    code = "\n".join(["from ftaudit import kernels, pipeline", "a = kernels.cache_is_cold()",
                      "kernels.warm_up()", "print(a, kernels.cache_is_cold())"])  # fmt: skip
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nb"), "PYTHONPATH": root}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "False"]


def test_compiling_kernels_is_said_once_not_under_quiet(demo, tmp_path, monkeypatch):
    """On a terminal, one line before the kernels compile; nothing with --quiet, or when they
    are cached, or when stderr is not a terminal."""
    import contextlib

    from ftaudit import cli, kernels

    monkeypatch.setattr(kernels, "cache_is_cold", lambda: True)
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "z"), "--no-report"])
    assert r.exit_code == 0 and cli.COMPILING not in r.output  # stderr not a terminal: no word
    monkeypatch.setattr(cli, "_stderr_is_terminal", lambda: True)
    monkeypatch.setattr(cli, "_progress", lambda quiet, steps: contextlib.nullcontext(len))
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "a"), "--no-report"])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines().count(f"ftaudit: {cli.COMPILING}") == 1
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "b"), "--no-report", "-q"])
    assert r.exit_code == 0 and r.output == ""
    monkeypatch.setattr(kernels, "cache_is_cold", lambda: False)
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "c"), "--no-report"])
    assert cli.COMPILING not in r.output


def test_analyze_a_time_range(demo, tmp_path):
    """--start/--end (s from the log's first message): the grid, the residuals and the events
    cover only that range, and summary.json says which; a range that is empty or outside the
    log is one line, exit 2."""
    full, part = tmp_path / "full", tmp_path / "part"
    assert runner.invoke(app, ["analyze", str(demo), "-o", str(full), "-q"]).exit_code == 0
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(part), "--start", "1",
                            "--end", "3.5", "--no-report"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "(1 .. 3.5 s of it" in r.stdout
    a, b = (json.loads((d / "summary.json").read_text()) for d in (full, part))
    assert b["log"]["range_s"] == [1.0, 3.5] and "range_s" not in a["log"]
    assert b["log"]["duration_s"] == pytest.approx(2.5, abs=1e-6)
    assert b["log"]["t0_ns"] == a["log"]["t0_ns"] + 10**9
    assert abs(b["alignment"]["grid"]["samples"] - 2500) <= 2
    frame = pd.read_parquet(part / "residuals.parquet")
    t0 = a["log"]["t0_ns"]
    assert frame["t_ns"].min() >= t0 + 10**9 - 2 * 10**6
    assert frame["t_ns"].max() <= t0 + 35 * 10**8 + 2 * 10**6
    for e in b["events"]:
        assert -0.01 <= e["t_start_s"] <= e["t_end_s"] <= 2.51
    starts = [e["t_start_s"] - 1.0 for e in a["events"] if 1.05 < e["t_start_s"] < 3.4]
    assert len(b["events"]) >= len(starts) > 0  # the full run's events inside the range
    for bad, words in ((["--start", "3", "--end", "2"], "not after --start"),
                       (["--start", "-1"], "outside"), (["--start", "9"], "outside"),
                       (["--end", "99"], "past the log's end")):  # fmt: skip
        r = runner.invoke(app, ["analyze", str(demo), "-o", str(tmp_path / "x"), *bad])
        assert r.exit_code == 2, (bad, r.output)
        line = _error_line(r)
        assert words in line and "first message" in line and str(demo) in line
    assert not (tmp_path / "x").exists()


def test_analyze_in_blocks_writes_the_same_outputs(demo, tmp_path):
    """``analyze --blocks on``: the same summary.json (but the command and stages' seconds),
    the same residuals.parquet, byte for byte, and a report; its scratch folder removed."""
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    whole, blocks = tmp_path / "whole", tmp_path / "blocks"
    r = runner.invoke(app, ["analyze", str(demo), "-o", str(whole), "-q", "--blocks", "off"])
    assert r.exit_code == 0, r.output
    args = ["analyze", str(demo), "-o", str(blocks), "-q", "--blocks", "on", "--block-s", "1.3"]
    r = runner.invoke(app, [*args, "--scratch", str(scratch)])
    assert r.exit_code == 0, r.output
    one, two = (json.loads((d / "summary.json").read_text()) for d in (blocks, whole))
    for key in ("command", "stage_seconds"):
        one.pop(key), two.pop(key)
    assert one == two and one["events"]
    assert (blocks / "residuals.parquet").read_bytes() == (whole / "residuals.parquet").read_bytes()
    assert "data:image/svg+xml;base64," in (blocks / "report.html").read_text()
    assert list(scratch.iterdir()) == []


def test_analyze_in_blocks_refuses_what_it_does_not_take(demo, tmp_path):
    """A span, results.mcap or a scratch folder that is not there: one line, exit 2."""
    out = str(tmp_path / "o")
    for extra in (["--start", "1"], ["--export-mcap"], ["--scratch", str(tmp_path / "none")]):
        r = runner.invoke(app, ["analyze", str(demo), "-o", out, "--blocks", "on", *extra])
        assert r.exit_code == 2, r.output
        line = _error_line(r)
        assert "blocks" in line, line
    assert not (tmp_path / "o").exists()


def test_the_blocks_announce_their_stages(demo, tmp_path):
    """``analyze_in_blocks`` calls progress once per stage it announces (the bar's steps)."""
    from ftaudit import pipeline
    from ftaudit.config import CellConfig
    from ftaudit.streamed.spill import Spill

    said: list[str] = []
    passes: list[str] = []
    with Spill(tmp_path) as spill:
        got = pipeline.analyze_in_blocks(demo, CellConfig(), spill, progress=said.append,
                                         block_s=2.0, detail=passes.append)  # fmt: skip
    assert len(said) == pipeline.BLOCK_STEPS, said
    detections = [p for p in passes if p.startswith("detection pass")]
    assert passes[:2] == ["surveying the stamps", "fitting the velocities' lag and F/T offset"]
    assert (
        len(detections) == got.events.passes and passes[-1] == "the reported filter and the events"
    )


def test_auto_blocks_fall_back_to_the_whole_log(tmp_path, monkeypatch):
    """A log the blocks do not take (joints without efforts: the lag would be fitted on the base
    wrench): with --blocks auto over the threshold it is analysed whole, with a warning line;
    with --blocks on, one error line, exit 3."""
    from ftaudit import pipeline

    cfg_sim = replace(noisy_config(seed=2, duration_s=4.0), joints_present=False)
    path = tmp_path / "base.mcap"
    sim.write_simulation(sim.simulate(cfg_sim), path, LogFormat.ROS2_MCAP, cfg_sim)
    monkeypatch.setattr(pipeline, "BLOCKS_ABOVE_MESSAGES", 0)
    out = tmp_path / "o"
    r = runner.invoke(app, ["analyze", str(path), "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("ftaudit: warning:")]
    assert len(warned) == 1 and "analysing the log whole" in warned[0], r.stderr
    assert (out / "summary.json").exists()
    r = runner.invoke(app, ["analyze", str(path), "-o", str(tmp_path / "p"), "--blocks", "on"])
    assert r.exit_code == 3 and "velocity_lag_s" in _error_line(r)
