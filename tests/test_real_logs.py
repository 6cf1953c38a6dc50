"""Real robots' logs that no one here wrote (fetched into FTAUDIT_REAL_LOGS, default
``~/.cache/ftaudit-real-logs``; every test skips when a file is absent)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ftaudit.cli import app

REAL = Path(os.environ.get("FTAUDIT_REAL_LOGS", Path.home() / ".cache" / "ftaudit-real-logs"))
pytestmark = pytest.mark.real


def _file(name: str) -> Path:
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"{path} absent (the real logs are fetched by hand)")
    return path


def _summary(tmp_path: Path, *args: str) -> dict[str, object]:
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", *args, "-o", str(out), "-q", "--no-report"])
    assert r.exit_code == 0, r.output
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    return summary


@pytest.mark.parametrize(
    ("log", "robot"),
    [("kuka_lwr_test.bag", "kuka_lwr_spoon.urdf"), ("panda_at_rest.bag", "panda")],
)
def test_real_sensors_are_sane(tmp_path: Path, log: str, robot: str) -> None:
    """Real joint torque sensors (the LWR's quantised to 0.01 N m at 100 Hz, the Panda's at
    30 Hz) are not taken for stuck, constant or saturated ones."""
    model = str(_file(robot)) if robot.endswith(".urdf") else robot
    s = _summary(tmp_path, str(_file(log)), "--robot", model)
    ids = [f["id"] for f in s["findings"]]  # type: ignore[attr-defined]
    assert not [i for i in ids if i.startswith("sensors.joints.")], ids
    health = s["sensor_health"]["joints"]  # type: ignore[index]
    assert max(health["stuck_s"]) < 1.0 and max(health["saturated_share"]) < 0.01


def test_lwr_joint_layout_not_assessable(tmp_path: Path) -> None:
    """The LWR log with the spoon URDF's placeholder inertias: the model leaves several N m of
    contact-free residual against a noise sigma of hundredths, so the joint layout is not
    assessable, and identification is the next step."""
    s = _summary(
        tmp_path, str(_file("kuka_lwr_test.bag")), "--robot", str(_file("kuka_lwr_spoon.urdf"))
    )
    v = s["verdicts"]["joints"]  # type: ignore[index]
    assert v["status"] == "not_assessable"
    assert "model_fit.joints.unexplained" in [r["id"] for r in v["reasons"]]
    assert "ftaudit identify LOG --robot URDF -o model/" in v["next"]
    fit = s["model_fit"]["joints"]  # type: ignore[index]
    ratio = [r / n for r, n in zip(fit["rms"], fit["noise_sigma"], strict=True)]
    assert max(ratio) > 10.0
