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
    """The LWR with its placeholder-inertia URDF: the model leaves several N m of residual
    against a noise sigma of hundredths (more than 10 sigma), and events cover a fifth of the
    log or more; the joint layout is not assessable, with identification as the next step,
    and its ISO/TS 15066 rows give no verdict."""
    s = _summary(
        tmp_path, str(_file("kuka_lwr_test.bag")), "--robot", str(_file("kuka_lwr_spoon.urdf"))
    )
    v = s["verdicts"]["joints"]  # type: ignore[index]
    assert v["status"] == "not_assessable"
    assert "ftaudit identify" in v["next"]
    rows = s["detectability"]["iso_ts_15066"]  # type: ignore[index]
    assert {r["verdict"] for r in rows if r["limit_N"] is not None} == {"not assessable"}
    reasons = {r["id"]: r["message"] for r in v["reasons"]}
    assert "model_fit.joints.unexplained" in reasons
    assert "ftaudit identify LOG --robot URDF -o model/" in v["next"]
    fit = s["model_fit"]["joints"]  # type: ignore[index]
    everywhere = fit["all_samples"]
    ratio = [r / n for r, n in zip(everywhere["rms"], fit["noise_sigma"], strict=True)]
    assert max(ratio) > 10.0
    share = 1.0 - fit["samples"] / everywhere["samples"]
    assert share > 0.2  # the model's error is found as contacts over much of the log


def test_lwr_contact_places_are_not_given_as_conclusions(tmp_path: Path) -> None:
    """On the LWR log the model does not explain the motion, so the events it finds are its
    own error: every event's contact estimate says the log does not support it, and the
    report says so above the table and under each picture."""
    out = tmp_path / "out"
    log, urdf = str(_file("kuka_lwr_test.bag")), str(_file("kuka_lwr_spoon.urdf"))
    r = CliRunner().invoke(app, ["analyze", log, "--robot", urdf, "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    estimates = [c for e in s["events"] for c in e["contact"].values()]
    assert len(s["events"]) >= 10 and estimates
    assert {(c["supported"], tuple(c["not_assessable"])) for c in estimates} == {
        (False, ("joints",))
    }
    html = (out / "report.html").read_text()
    assert "Not supported by this log</b>: joints is not assessable" in html
    pictures = html.count(": where the contact was")
    assert pictures >= 1 and html.count("Untrusted: joints not assessable.") == pictures


def test_panda_at_rest_not_assessable(tmp_path: Path) -> None:
    """The Panda never moves: no verdict on detection during motion."""
    s = _summary(tmp_path, str(_file("panda_at_rest.bag")), "--robot", "panda")
    v = s["verdicts"]["joints"]  # type: ignore[index]
    assert v["status"] == "not_assessable"
    assert [r["id"] for r in v["reasons"]] == ["verdicts.joints.no_motion"]


def test_real_urdf_without_inertias_is_refused(tmp_path: Path) -> None:
    """The Panda description with no <inertial> at all (a massless arm) is refused with exit 4
    and one line naming its links, instead of a "largest estimated force 0.0 N"."""
    urdf, log = _file("panda_no_inertia.urdf"), _file("panda_at_rest.bag")
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(log), "--robot", str(urdf), "-o", str(out), "-q"])
    assert r.exit_code == 4, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "carry no mass" in lines[0] and "'panda_link1'" in lines[0]
    assert not (out / "summary.json").exists()


def test_real_panda_at_rest_claims_no_load(tmp_path: Path) -> None:
    """The Panda at rest (one pose for 33 s) with the built-in model: a persistent load is not
    separable from the sensor biases there (before, an 11.9 kN "persistent external load"); no
    load is reported, a finding says why, and summary.json gives no wrench."""
    s = _summary(tmp_path, str(_file("panda_at_rest.bag")), "--robot", "panda")
    ids = [f["id"] for f in s["findings"]]  # type: ignore[attr-defined]
    assert "filter.static_load_unidentifiable" in ids and "filter.static_load" not in ids
    load = s["filter"]["static_load"]  # type: ignore[index]
    assert load["identifiable"] is False and load["significant"] is False
    assert load["wrench_at_ee"] is None and max(load["variation"]) < 1e-6


def test_identify_refuses_on_the_lwr_log(tmp_path: Path) -> None:
    """identify on the LWR log (a placeholder model whose error is found as contacts over much
    of it) writes no model that makes the fit worse: exit 5 and one line saying why (the
    combinations not excited, a held-out fit no better, or too few contact-free samples left:
    the events cover about 39 of its 41 s; a model written regardless had raised joint 1's
    residual from 6.3 to 17 N m), or a model whose every joint's held-out
    residual is lower, with the warning that rigid-body inertias do not explain the readings.
    With --segment 0:41 (once a LinAlgError) the same."""
    log, urdf = str(_file("kuka_lwr_test.bag")), str(_file("kuka_lwr_spoon.urdf"))
    out = tmp_path / "m"
    r = CliRunner().invoke(app, ["identify", log, "--robot", urdf, "-o", str(out), "-q"])
    assert r.exit_code in (0, 5), r.output
    if r.exit_code == 5:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, lines
        assert "no model written" in lines[0] or "contact-free samples" in lines[0], lines
        assert not out.exists() or not any(out.iterdir())
    else:  # a model only where it lowers every joint's held-out residual, with the warning
        assert "rigid-body inertias do not explain these readings" in r.output
        info = json.loads((out / "identify.json").read_text())
        assert all(c["heldout_rms_after"] < c["heldout_rms_before"] for c in info["whole_log"])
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
