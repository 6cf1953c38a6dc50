"""The seed's scenario end to end: the report's robot (built-in lwa4d), a rest phase
then sinusoidal joint motion, realistic noisy joint torque sensors and base F/T sensor with a
clock offset, and the demo's two contacts (a transient EE bump and a slow clamp on a middle
link). One CLI run of ``ftaudit analyze``; every report section and every number of the
noise / observability / detectability contract is there, with the truth where it is known."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app

SECTIONS = (
    "summary", "findings", "data", "alignment", "model-fit", "events", "noise",
    "observability", "conventions", "reproduction",
)  # fmt: skip


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenario")
    log = d / "cell.mcap"
    runner = CliRunner()
    r = runner.invoke(
        app,
        ["simulate", str(log), "--robot", "lwa4d", "--duration", "15", "--rest", "4",
         "--seed", "1", "--noise", "realistic", "--clock-offset-ms", "2.0"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    out = d / "report"
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out)])
    assert r.exit_code == 0, r.output
    return log, out, json.loads((out / "summary.json").read_text())


def test_every_report_section_is_there(scenario):
    _, out, _ = scenario
    html = (out / "report.html").read_text()
    ids = set(re.findall(r'<h2 id="([^"]+)"', html))
    assert set(SECTIONS) <= ids, set(SECTIONS) - ids
    for title in ("Detectability versus noise", "ISO/TS 15066 body-region limits"):
        assert title in html
    # every figure, embedded: motion, fits, filter, detection, Allan/PSD, observability, MDF, sweep
    alts = ["joint positions", "detection statistic and NIS", "observability",
            "minimum detectable force", "detectability versus noise"]  # fmt: skip
    for title in ("Joint torque sensors", "Base F/T sensor"):
        alts += [f"{title}: {x}" for x in ("Allan deviation", "bias", "filtered external effect")]
    for alt in alts:
        assert f'<img alt="{alt}" src="data:image/svg+xml;base64,' in html, alt


def test_the_contacts_are_the_events(scenario):
    """The bump (5.25 .. 5.55 s) and the clamp (10.5 .. 12.5 s), nothing else, each within
    20 ms at both ends (the clamp builds from zero: its start is where the force ramps up)."""
    _, _, s = scenario
    spans = [(e["t_start_s"], e["t_end_s"]) for e in s["events"]]
    assert len(spans) == 2, spans
    for (a, b), (ta, tb) in zip(spans, [(5.25, 5.55), (10.5, 12.5)], strict=True):
        assert abs(a - ta) < 0.02 and abs(b - tb) < 0.02, spans


def test_noise_observability_detectability_contract(scenario):
    _, _, s = scenario
    for layout, white in (("joints", 0.05), ("base", None)):
        n = s["noise"][layout]
        assert n["static_segments_s"] == pytest.approx(4.0, abs=0.1)
        if white is not None:  # the simulator's white noise: 0.05 N m on every joint sensor
            assert np.allclose(n["std"], white, rtol=0.1)
        for key in ("white_density", "bias_instability", "random_walk"):
            assert len(n[key]) == len(n["channels"])
    o = s["observability"]
    assert o["joints"]["sigma_min_min"] is not None
    assert o["base"]["sigma_min_min"] >= 1.0 - 1e-9
    d = s["detectability"]
    assert d["params"]["detection_probability"] == 0.99
    for layout in ("joints", "base"):
        m = d[layout]["mdf_N"]
        assert 0 < m["min"] <= m["median"] <= m["p95"]
        sweep = d["versus_noise"][layout]
        i = sweep["factors"].index(1.0)
        assert sweep["sensor_noise"]["p95_N"][i] == pytest.approx(m["p95"], rel=1e-9)
        assert sweep["split"].startswith("sensor part from the static")
        assert sweep["target"]["required_sensor_factor"] > 0
    rows = d["iso_ts_15066"]
    assert {r["layout"] for r in rows} == {"joints", "base"}
    assert all(0 <= r["share_met"] <= 1 for r in rows if r["share_met"] is not None)
