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


def test_identify_refuses_on_the_lwr_log(tmp_path: Path) -> None:
    """identify on the LWR log (events over most of it, few combinations excited) writes no
    model: exit 5, one line naming the combinations not excited (the model it wrote raised
    joint 1's residual from 6.3 to 17 N m). With --segment 0:41 (once a LinAlgError) it is
    one line and exit 5, or a model whose every joint's whole-log residual is lower."""
    log, urdf = str(_file("kuka_lwr_test.bag")), str(_file("kuka_lwr_spoon.urdf"))
    out = tmp_path / "m"
    r = CliRunner().invoke(app, ["identify", log, "--robot", urdf, "-o", str(out), "-q"])
    assert r.exit_code == 5, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no model written" in lines[0] and "not excited: " in lines[0]
    assert not out.exists() or not any(out.iterdir())
    seg = tmp_path / "seg"
    r = CliRunner().invoke(
        app, ["identify", log, "--robot", urdf, "-o", str(seg), "-q", "--segment", "0:41"]
    )
    assert r.exception is None or isinstance(r.exception, SystemExit), r.output
    assert r.exit_code in (0, 5), r.output
    if r.exit_code == 5:
        assert len(r.stderr.strip().splitlines()) == 1
        return
    info = json.loads((seg / "identify.json").read_text())
    assert all(c["heldout_rms_after"] < c["heldout_rms_before"] for c in info["whole_log"])
