"""``ftaudit init``: the cell file it writes parses back to the defaults plus its choices, lists
every key of the cell file, and ``analyze -c`` accepts it unchanged, on logs made by ``ftaudit
simulate``, by the writers, by other projects (../shared/fixtures) and by real robots."""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import config, ingest, model
from ftaudit.cli import app
from ftaudit.config import BaseSensorConfig, CellConfig, JointSensorConfig, RobotConfig
from ftaudit.records import JointStream, LogFormat

runner = CliRunner()
FIXTURES = Path(__file__).parents[1].parent / "shared" / "fixtures"
REAL = Path(os.environ.get("FTAUDIT_REAL_LOGS", Path.home() / ".cache" / "ftaudit-real-logs"))


def _run(*args: str) -> tuple[int, str]:
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.output
    return r.exit_code, r.output


def _analyze_codes(log: Path, cell: Path, tmp: Path, *extra: str) -> tuple[int, int]:
    """Exit codes of analyze with the cell file and without one."""
    with_cell, _ = _run("analyze", log, "-c", cell, "-o", tmp / "with", "--no-report", "-q")
    without, _ = _run("analyze", log, "-o", tmp / "without", "--no-report", "-q", *extra)
    return with_cell, without


SIMULATED = [
    ("lwa4d", ()),
    ("panda", ("--layout", "joints")),
    ("fr3", ()),
    ("fr3", ("--layout", "joints", "--format", "ros1")),
    ("lwa4d", ("--static", "--format", "ros2-sqlite3")),
]


@pytest.mark.parametrize(("robot", "options"), SIMULATED, ids=lambda x: "-".join(x) or "both")
def test_init_on_simulated_logs(tmp_path: Path, robot: str, options: tuple[str, ...]) -> None:
    """A simulated log (several robots, with and without base F/T, a static one): the cell
    file parses to the defaults plus the log's URDF, topics and locks, and analyze -c runs."""
    log = tmp_path / ("log.bag" if "ros1" in options else "log.mcap")
    if "ros2-sqlite3" in options:
        log = tmp_path / "log"
    code, out = _run("simulate", log, "--robot", robot, "--duration", "4", "--seed", "2",
                     "-q", *options)  # fmt: skip
    assert code == 0, out
    cell = tmp_path / "cell.toml"
    code, out = _run("init", log, "-o", cell)
    assert code == 0, out
    assert f"ftaudit analyze {log} -c {cell}" in out
    cfg = config.load_config(cell)
    base = None if "joints" in options else "/ft_base/wrench"
    locked = _unpublished(log)
    expected = CellConfig(
        robot=RobotConfig(from_log=True, locked_joints=locked),
        joints=JointSensorConfig(topic="/joint_states"),
        base=BaseSensorConfig(topic=base),
        source=cell,
    )
    assert cfg == expected
    with_cell, without = _analyze_codes(log, cell, tmp_path)
    assert with_cell in (0, without)


def _unpublished(log: Path) -> dict[str, float]:
    """The URDF's movable joints that the log's JointState does not name (fingers), at 0, less
    the ones its built-in twin locks anyway: what init proposes to lock."""
    loaded = ingest.load_log(log)
    names = set(loaded.joints["/joint_states"].names)
    robot = model.load_robot(model.RobotSpec(urdf_text=loaded.robot_description))
    return {j: 0.0 for j in robot.joint_names if j not in names}


def test_cell_file_lists_every_key_and_its_defaults(tmp_path: Path) -> None:
    """Every section and key of config.SCHEMA is in the file, set or as '# key = value'; the
    default lines uncommented parse to the same configuration."""
    log = tmp_path / "log.mcap"
    assert _run("simulate", log, "--duration", "2", "-q")[0] == 0
    cell = tmp_path / "cell.toml"
    assert _run("init", log, "-o", cell)[0] == 0
    text = cell.read_text()
    found: set[tuple[str, str]] = set()
    section = ""
    for line in text.splitlines():
        if m := re.match(r"^(?:# )?\[([a-z_.]+)\]", line):
            section = m.group(1)
        elif m := re.match(r"^(?:# )?([a-z_A-Z]+) = ", line):
            found.add((section, m.group(1)))
    wanted = set(_schema_keys(config.SCHEMA, ""))
    assert wanted <= found, wanted - found
    unset = {"clock_offset_s", "velocity_lag_s", "target_mdf_N"}
    defaults = [
        ln[2:]
        if _section_of(text, k) in ("alignment", "filter", "detection", "noise")
        and ln.startswith("# ")
        and re.match(r"# ([a-z_]+) = ", ln)
        and re.match(r"# ([a-z_]+) = ", ln).group(1) not in unset
        else ln
        for k, ln in enumerate(text.splitlines())
    ]
    uncommented = tmp_path / "uncommented.toml"
    uncommented.write_text("\n".join(defaults) + "\n")
    assert replace(config.load_config(uncommented), source=cell) == config.load_config(cell)
    assert sum(a != b for a, b in zip(defaults, text.splitlines(), strict=True)) >= 15


def _section_of(text: str, line: int) -> str:
    for ln in reversed(text.splitlines()[:line]):
        if m := re.match(r"^(?:# )?\[([a-z_.]+)\]", ln):
            return m.group(1)
    return ""


def _schema_keys(table: config.Table, prefix: str) -> list[tuple[str, str]]:
    out = []
    for key, rule in table.keys.items():
        if isinstance(rule, config.Table):
            out += _schema_keys(rule, f"{prefix}.{key}".strip("."))
        else:
            out.append((prefix, key))
    return out


def _panda_log(path: Path, names: tuple[str, ...]) -> Path:
    n = 300
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    q = np.zeros((n, len(names)))
    js = JointStream("/joint_states", names, t, t.copy(), q, q.copy(), q.copy())
    ingest.write_log(path, LogFormat.ROS1_BAG, joints=[js])
    return path


PANDA = (*(f"panda_joint{k}" for k in range(1, 8)), "panda_finger_joint1", "panda_finger_joint2")


def test_init_picks_the_builtin_with_the_log_joints(tmp_path: Path) -> None:
    """No /robot_description: the one built-in whose joints the log publishes (panda)."""
    log = _panda_log(tmp_path / "p.bag", PANDA)
    cell = tmp_path / "cell.toml"
    code, out = _run("init", log, "-o", cell)
    assert code == 0, out
    cfg = config.load_config(cell)
    assert cfg.robot == RobotConfig(name="panda")
    assert cfg.joints.topic == "/joint_states" and cfg.base.topic is None


def test_init_robot_option_and_urdf_path(tmp_path: Path) -> None:
    """--robot FILE.urdf: the file's absolute path, which the cell file keeps wherever it goes."""
    log = _panda_log(tmp_path / "l.bag", tuple(f"arm_{k}_joint" for k in range(1, 8)))
    urdf = tmp_path / "arm.urdf"
    shutil.copy(model.lwa4d_urdf_path(), urdf)
    cell = tmp_path / "sub" / "cell.toml"
    cell.parent.mkdir()
    code, out = _run("init", log, "--robot", str(urdf), "-o", cell)
    assert code == 0, out
    assert config.load_config(cell).robot == RobotConfig(urdf=urdf.resolve())
    code, _ = _run("init", log, "--robot", "lwa4d", "-o", cell, "--force")
    assert code == 0 and config.load_config(cell).robot == RobotConfig(name="lwa4d")


def test_init_errors(tmp_path: Path) -> None:
    """One line and the documented exit codes: an existing file (6, unchanged), joints of two
    built-ins or of none (4, naming --robot), no JointState and no URDF (3, as analyze)."""
    log = _panda_log(tmp_path / "p.bag", PANDA)
    cell = tmp_path / "cell.toml"
    cell.write_text("# mine\n")
    code, out = _run("init", log, "-o", cell)
    assert code == 6 and "--force" in out and out.count("\n") == 1
    assert cell.read_text() == "# mine\n"
    iiwa = _panda_log(tmp_path / "i.bag", tuple(f"iiwa_joint_{k}" for k in range(1, 8)))
    code, out = _run("init", iiwa, "-o", tmp_path / "i.toml")
    assert code == 4 and "iiwa14" in out and "iiwa7" in out and "--robot" in out
    assert _run("init", iiwa, "--robot", "iiwa7", "-o", tmp_path / "i.toml")[0] == 0
    none = _panda_log(tmp_path / "n.bag", ("a", "b", "c"))
    code, out = _run("init", none, "-o", tmp_path / "n.toml")
    assert code == 4 and "pass --robot" in out and out.count("\n") == 1
    assert not (tmp_path / "n.toml").exists()
    wrench_only = tmp_path / "w.mcap"
    assert _run("simulate", wrench_only, "--duration", "1", "--layout", "base", "-q")[0] == 0
    no_joints = tmp_path / "w.bag"
    loaded = ingest.load_log(wrench_only)
    ingest.write_log(no_joints, LogFormat.ROS1_BAG, wrenches=list(loaded.wrenches.values()))
    code, out = _run("init", no_joints, "-o", tmp_path / "w.toml")
    assert code == 3 and "JointState" in out and out.count("\n") == 1


def _fixture_logs() -> list[Path]:
    if not FIXTURES.is_dir():
        return []
    found = [*FIXTURES.glob("**/*.bag"), *FIXTURES.glob("**/*.mcap"), *FIXTURES.glob("**/*.db3")]
    found += [p.parent for p in FIXTURES.glob("**/metadata.yaml")]
    out = []
    for p in sorted(set(found)):
        try:
            log = ingest.load_log(p)
        except Exception:  # unreadable fixtures are test_fixtures.py's business
            continue
        if log.joints:
            out.append(p)
    return out


def test_init_on_fixtures(tmp_path: Path) -> None:
    """Every fixture log with a JointState topic that analyze reads: init's file is accepted."""
    logs = _fixture_logs()
    if not logs:
        pytest.skip(f"no fixture with a JointState topic under {FIXTURES}")
    for k, log in enumerate(logs):
        cell = tmp_path / f"{k}.toml"
        code, out = _run("init", log, "-o", cell)
        if code == 4:  # no model for it: as analyze without a cell file
            assert _run("analyze", log, "-o", tmp_path / f"a{k}", "-q")[0] == 4
            continue
        assert code == 0, out
        with_cell, without = _analyze_codes(log, cell, tmp_path / str(k))
        assert with_cell in (0, without), (log, with_cell, without)


@pytest.mark.parametrize(
    ("name", "robot"), [("panda_at_rest.bag", None), ("kuka_lwr_test.bag", "kuka_lwr_spoon.urdf")]
)
def test_init_on_real_logs(tmp_path: Path, name: str, robot: str | None) -> None:
    """A real Panda log (the built-in from its joint names, fingers included) and a real LWR
    log with the recorded URDF: analyze -c runs as it does with the same --robot."""
    log = REAL / name
    if not log.is_file() or (robot and not (REAL / robot).is_file()):
        pytest.skip(f"{log} absent")
    cell = tmp_path / "cell.toml"
    args = ["init", log, "-o", cell] + (["--robot", REAL / robot] if robot else [])
    code, out = _run(*args)
    assert code == 0, out
    extra = ("--robot", str(REAL / robot)) if robot else ("--robot", "panda")
    with_cell, without = _analyze_codes(log, cell, tmp_path, *extra)
    assert with_cell == without, out
    assert config.load_config(cell).joints.topic == "/joint_states"
