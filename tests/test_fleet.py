"""The fleet table over folders of other versions or damaged by hand: a summary.json without a
section the fleet reads, or of another schema, is analysed again when its log is an input and
is an 'unreadable' row otherwise; the batch never fails on it."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from ftaudit import fleet
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.fleet import batch
from ftaudit.outputs import summary_problem
from ftaudit.records import LogFormat

from .conftest import noisy_config

runner = CliRunner()


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> tuple[Path, Path]:
    """A log and a fleet folder holding its analysis."""
    root = tmp_path_factory.mktemp("fleet")
    log = root / "cell-v" / "run.mcap"
    log.parent.mkdir()
    cfg = noisy_config(duration_s=3.5)  # more than 2 s outside its two contacts
    sim.write_simulation(sim.simulate(cfg), log, LogFormat.ROS2_MCAP, cfg)
    out = root / "fleet"
    r = runner.invoke(app, ["batch", str(log), "-o", str(out), "--workers", "1", "--no-report"])
    assert r.exit_code == 0, r.output
    return log, out


def _copy(analysed: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path, Path]:
    log, out = analysed
    mine = tmp_path / "fleet"
    shutil.copytree(out, mine, symlinks=True)
    return log, mine, mine / "logs" / batch.log_key(log)


def _edit(folder: Path, edit: Any) -> None:
    path = folder / "summary.json"
    s = json.loads(path.read_text())
    edit(s)
    path.write_text(json.dumps(s))


def _run(log: Path, out: Path) -> dict[str, Any]:
    r = runner.invoke(app, ["batch", str(log), "-o", str(out), "--workers", "1", "--no-report",
                            "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    info: dict[str, Any] = json.loads(r.stdout)
    return info


DAMAGES = {
    "no detectability": lambda s: s.pop("detectability"),
    "detectability null": lambda s: s.update(detectability=None),
    "another version": lambda s: s.update(schema="ftaudit.summary/2"),
    "no schema": lambda s: s.pop("schema"),
}


@pytest.mark.parametrize("damage", ["no detectability", "another version"])
def test_a_summary_the_fleet_cannot_read_is_analysed_again(analysed, tmp_path, damage):
    """The log is among the inputs: analysed again (not skipped), exit 0, an ok row."""
    log, out, folder = _copy(analysed, tmp_path)
    _edit(folder, DAMAGES[damage])
    info = _run(log, out)
    assert [o["status"] for o in info["outcomes"]] == ["analysed"]
    s = json.loads((folder / "summary.json").read_text())
    assert summary_problem(s) is None
    table = pd.read_parquet(out / "fleet.parquet")
    assert list(table["status"]) == ["ok"]


def test_a_readable_summary_is_skipped(analysed, tmp_path):
    log, out, _ = _copy(analysed, tmp_path)
    assert [o["status"] for o in _run(log, out)["outcomes"]] == ["skipped"]


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_an_unreadable_summary_of_another_log_is_a_row(analysed, tmp_path, damage):
    """A log folder whose log is not among the inputs (here a copy under another key) with a
    summary the fleet cannot read: exit 0, an 'unreadable' row saying why and what to do, in
    fleet.parquet and fleet.html; the readable log's row is ok."""
    log, out, folder = _copy(analysed, tmp_path)
    other = folder.parent / ("f" * 64)
    shutil.copytree(folder, other)
    _edit(other, DAMAGES[damage])
    _run(log, out)
    table = pd.read_parquet(out / "fleet.parquet").set_index("sha256")
    assert table.loc[folder.name, "status"] == "ok"
    row = table.loc[other.name]
    assert row["status"] == "unreadable" and row["cell"] == "cell-v"
    expected = "schema" if damage in ("another version", "no schema") else "'detectability'"
    assert expected in row["error"] and fleet.RERUN_HINT in row["error"]
    html = (out / "fleet.html").read_text()
    assert "Failed and unreadable logs" in html and "unreadable (see above)" in html


JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=4),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(x: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into a JSON value."""
    out = [prefix]
    items = x.items() if isinstance(x, dict) else enumerate(x) if isinstance(x, list) else ()
    for k, v in items:
        out += _paths(v, (*prefix, k))
    return out


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fleet_table_survives_any_damaged_value(analysed, tmp_path_factory, data):
    """Any value of summary.json or batch.json replaced by any JSON value (or removed): the
    fleet table is built, written (fleet.parquet) and rendered (fleet.html, without its figures)
    and the row is ok or unreadable, never an exception."""
    _, out = analysed
    src = next((out / "logs").iterdir())
    mine = tmp_path_factory.mktemp("fuzz")
    folder = mine / "logs" / src.name
    folder.mkdir(parents=True)
    docs = {n: json.loads((src / n).read_text()) for n in ("summary.json", "batch.json")}
    name = data.draw(st.sampled_from(sorted(docs)))
    doc = copy.deepcopy(docs[name])
    path = data.draw(st.sampled_from(_paths(doc)[1:]))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if data.draw(st.booleans()) and isinstance(parent, dict):
        parent.pop(path[-1])
    else:
        parent[path[-1]] = data.draw(JSON)
    docs[name] = doc
    for n, d in docs.items():
        (folder / n).write_text(json.dumps(d))
    fl = fleet.load_fleet(mine)
    assert list(fl.table["status"]) in (["ok"], ["unreadable"])
    fleet.write_table(mine / "fleet.parquet", fl.table)  # the figures are drawn from its columns
    assert pd.read_parquet(mine / "fleet.parquet")["sha256"].tolist() == [src.name]
    assert "</html>" in fleet.render_html(fl, {})


def test_a_layout_not_assessable_is_in_no_verdict(analysed, tmp_path):
    """A log whose base layout the analysis found not assessable: its base share is null, the
    log's verdict is the joints', and with both layouts withheld the log and its cell say
    "not assessable" instead of a share."""
    _, out, folder = _copy(analysed, tmp_path)
    s = json.loads((folder / "summary.json").read_text())
    assert s["verdicts"]["base"]["status"] == "assessed"
    row = fleet.load_fleet(out).table.iloc[0]
    assert row["base_status"] == "assessed" and pd.notna(row["base_iso_share"])

    def withhold(*layouts: str):
        def edit(s: dict[str, Any]) -> None:
            for layout in layouts:
                s["verdicts"][layout] = {"status": "not_assessable", "reasons": [], "next": "x"}

        return edit

    _edit(folder, withhold("base"))
    fl = fleet.load_fleet(out)
    row = fl.table.iloc[0]
    assert row["base_status"] == "not_assessable" and pd.isna(row["base_iso_share"])
    assert pd.notna(row["joints_iso_share"])
    assert list(fleet.cell_verdicts(fl)[0]["layouts"]) == ["joints"]
    _edit(folder, withhold("joints", "base"))
    fl = fleet.load_fleet(out)
    assert fl.table.iloc[0]["iso_verdict"] == "not assessable"
    cell = fleet.cell_verdicts(fl)[0]
    assert cell["layouts"] == {} and cell["not_assessable"] == 1
    assert cell["verdict"].startswith("not assessable")
    fleet.render_html(fl, {})  # the page renders the withheld cell
