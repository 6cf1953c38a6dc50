"""summary.json against the JSON Schema shipped in the package (ftaudit/schemas), for every
sensor layout; the schema rejects what it should."""

from __future__ import annotations

import copy
import json

import jsonschema
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.outputs import summary_schema


@pytest.fixture(scope="module")
def summaries(tmp_path_factory):
    d = tmp_path_factory.mktemp("schema")
    runner = CliRunner()
    out = {}
    for name, extra in (("both", ["--rest", "1"]), ("joints", ["--layout", "joints"]),
                        ("base", ["--layout", "base", "--no-velocity"])):  # fmt: skip
        log = d / f"{name}.mcap"
        r = runner.invoke(app, ["simulate", str(log), "--duration", "3", "--seed", "4", *extra])
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["analyze", str(log), "-o", str(d / name), "-q"])
        assert r.exit_code == 0, r.output
        out[name] = json.loads((d / name / "summary.json").read_text())
    return out


def test_schema_is_valid_draft_2020_12():
    jsonschema.Draft202012Validator.check_schema(summary_schema())


@pytest.mark.parametrize("layout", ["both", "joints", "base"])
def test_summaries_validate(summaries, layout):
    jsonschema.validate(summaries[layout], summary_schema())


def test_schema_rejects_missing_and_unknown_keys(summaries):
    schema = summary_schema()
    s = copy.deepcopy(summaries["both"])
    del s["detectability"]["params"]
    with pytest.raises(jsonschema.ValidationError, match="params"):
        jsonschema.validate(s, schema)
    s = copy.deepcopy(summaries["both"])
    s["undocumented"] = 1
    with pytest.raises(jsonschema.ValidationError, match="undocumented"):
        jsonschema.validate(s, schema)
    s = copy.deepcopy(summaries["both"])
    s["events"] = "none"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(s, schema)


def test_summary_of_a_cell_file_validates(tmp_path):
    """A summary whose configuration sets what the defaults leave null (model, topics, ranges,
    clock offset, filter noise, MDF target, payload, cell id, cell file) is valid; so are
    locked joints and a joint map."""
    runner = CliRunner()
    log = tmp_path / "log.mcap"
    r = runner.invoke(app, ["simulate", str(log), "--duration", "3", "--seed", "4"])
    assert r.exit_code == 0, r.output
    cell = tmp_path / "cell.toml"
    cell.write_text(
        '[cell]\nid = "cell-07"\n'
        '[robot]\nname = "lwa4d"\nee_frame = "arm_7_link"\n'
        "[robot.payload]\nmass = 0.0\n"
        '[sensors.joints]\ntopic = "/joint_states"\nrange = [300.0]\n'
        '[sensors.base]\ntopic = "/ft_base/wrench"\nrange = [2000.0]\n'
        "[alignment]\nclock_offset_s = 0.002\n"
        "[filter.base]\nbias_rw = 0.01\n"
        "[detection]\ntarget_mdf_N = 50.0\n"
    )
    out = tmp_path / "out"
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q", "-c", str(cell)])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    config = s["config"]
    assert config["cell_id"] == "cell-07" and config["robot"]["name"] == "lwa4d"
    assert config["source"] == str(cell) and config["robot"]["payload"]["mass"] == 0.0
    jsonschema.validate(s, summary_schema())
    config["robot"]["locked_joints"] = {"finger_joint1": 0.0}
    config["robot"]["joint_map"] = {"a1": "arm_1_joint"}
    jsonschema.validate(s, summary_schema())
    config["robot"]["locked_joints"] = {"finger_joint1": "open"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(s, summary_schema())


def test_summary_with_a_vendor_estimate_validates(tmp_path):
    """A Franka state log's summary (vendor_estimate filled) is valid; a vendor_estimate
    without its RMS differences, or with a joint-name source it does not know, is not."""
    from ftaudit.records import LogFormat
    from tests.franka_logs import simulated, write_franka

    _, log = simulated(contacts=((1.5, 0.5, (0.0, 60.0, -80.0)),), duration_s=3.0)
    path = write_franka(tmp_path / "franka.bag", LogFormat.ROS1_BAG, log)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(path), "-o", str(out), "-q", "--robot", "panda"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["vendor_estimate"]["vendor"] == "franka"
    schema = summary_schema()
    jsonschema.validate(s, schema)
    bad = copy.deepcopy(s)
    del bad["vendor_estimate"]["rms_difference_Nm"]
    with pytest.raises(jsonschema.ValidationError, match="rms_difference_Nm"):
        jsonschema.validate(bad, schema)
    bad = copy.deepcopy(s)
    bad["vendor_estimate"]["joint_names_from"] = "guessed"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_summaries_without_a_vendor_estimate_say_null(summaries):
    assert all(s["vendor_estimate"] is None for s in summaries.values())
