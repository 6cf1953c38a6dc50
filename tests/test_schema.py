"""summary.json against the JSON Schema shipped in the package (ftaudit/schemas), for every
sensor layout; the schema rejects what it should."""

from __future__ import annotations

import copy
import json

import jsonschema
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.export import summary_schema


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
