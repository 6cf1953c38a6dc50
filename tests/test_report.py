"""Report figures: every figure of an analysis is well-formed SVG, drawn the same each time; names
from a log or a cell file are drawn as written (escaped text, never markup), in the report and
the fleet; a log's unused topics are summarised."""

from __future__ import annotations

import base64
import json
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import model, report
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.config import CellConfig
from ftaudit.identify import ChannelCheck, HeldOut
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat
from ftaudit.summary import summary
from ftaudit.text import figure_text

from .conftest import noisy_config
from .corpus import _messages as corpus_messages
from .corpus import _t0, write
from .corpus_strings import JOINTS, hostile_names_log


@pytest.fixture(scope="module")
def a(tmp_path_factory):
    cfg = noisy_config(duration_s=4.0, rest_s=1.5)
    path = tmp_path_factory.mktemp("report") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return analyze(path, CellConfig())


SVG_URL = "data:image/svg+xml;base64,"


def svg_of(url: str) -> ET.Element:
    """The SVG document of a figure's data URL, parsed (raises when it is not well-formed)."""
    assert url.startswith(SVG_URL), url[:40]
    root = ET.fromstring(base64.b64decode(url.removeprefix(SVG_URL)))
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert float(root.get("width", 0)) > 0 and float(root.get("height", 0)) > 0
    return root


def test_every_figure_is_valid_svg(a):
    """Every figure of a real analysis parses as SVG, holds its lines as paths and no element
    but SVG's drawing ones, and is drawn the same each time."""
    figs = report.figures(a)
    assert len(figs) >= 12
    assert {"motion", "joints", "base", "detection", "ext_joints", "bias_base"} <= set(figs)
    for key, url in figs.items():
        root = svg_of(url)
        tags = {e.tag.rsplit("}", 1)[-1] for e in root.iter()}
        assert tags <= {"svg", "rect", "path", "text", "g", "clipPath"}, key
        assert sum(1 for _ in root.iter("{http://www.w3.org/2000/svg}path")) >= 3, key
    assert report.figures(a) == figs


def test_filter_figures_nis_series_equals_the_plain_one(a):
    """The NIS series made beside the filter figures (one recomputation of the outputs) is
    nis_series's, made from its own recomputation a few seconds at a time."""
    t_s = (a.grid.t_ns - a.grid.t_ns[0]) * 1e-9
    dt = a.grid.period_ns * 1e-9
    assert a.events.filters
    for f in a.events.filters.values():
        _, got = report.filter_figures(t_s, f, [], "t", a.events.mask)
        want = report.nis_series(f, a.events.mask, dt)
        assert got is not None and got[1:] == want[1:]
        assert got[0].size == want[0].size > 0
        np.testing.assert_array_equal(got[0], want[0])


def test_figure_text_is_printable_as_written():
    """A name with dollars or markup is drawn as it is written (the SVG writer escapes it);
    control characters are shown as their escapes."""
    for name in ("j$1", r"a$\frac$b", "$x$", r"a\$b$", "$$", "</svg><b>&", "plain"):
        assert figure_text(name) == name
    assert figure_text("a\x1b]0;t\x07\u202e") == r"a\x1b]0;t\x07\u202e"


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """A log whose joint, link, topic and frame names hold mathtext, terminal escapes and HTML,
    with a static stretch (so the noise study draws its channels too)."""
    cfg = noisy_config(duration_s=4.0, rest_s=1.5)
    folder = tmp_path_factory.mktemp("hostile")
    return analyze(hostile_names_log(folder, res=sim.simulate(cfg)), CellConfig())


def test_figures_draw_hostile_names(hostile):
    """Every figure of the report renders for names with mathtext, markup and terminal escapes:
    each is well-formed SVG with no element but its own, and shows the joint names as text."""
    assert set(JOINTS.values()) <= set(hostile.robot.joint_names)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figs = report.figures(hostile)
    assert {"motion", "joints", "base", "observability", "allan_joints"} <= set(figs)
    texts = set()
    for url in figs.values():
        root = svg_of(url)
        assert not [e for e in root.iter() if e.tag.rsplit("}", 1)[-1] in ("script", "b")]
        texts |= {e.text for e in root.iter("{http://www.w3.org/2000/svg}text")}
    assert set(JOINTS.values()) <= texts  # the legend of the motion, the fit's y labels
    assert any("<b>arm_5</b>$y$" == t for t in texts)  # a link's name in observability


def test_identify_figures_draw_hostile_channels():
    """The identify report's figures (tick labels and legends from channel names) render."""
    names = [*JOINTS.values(), "\x1b[2Jfx"]
    checks = tuple(ChannelCheck(n, "N m", 0.1, 0.3, 0.12) for n in names)
    rng = np.random.default_rng(0)
    held = HeldOut(
        np.arange(50.0), np.zeros(50), rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = report.fit_check_figure(checks)
        heldout = report.heldout_figure(held, [("Joint torque sensors", 4)], names)
    assert {e.text for e in svg_of(fig).iter("{http://www.w3.org/2000/svg}text")} >= {
        figure_text(n) for n in names
    }
    svg_of(heldout)


def test_many_unused_topics_are_summarised(tmp_path):
    """A log with 400 topics the analysis does not read: the report lists the ones it reads and
    the first OTHER_TOPICS_LISTED others, and says how many others there are and their
    messages; summary.json keeps every topic."""
    n = 400

    def extra(store):
        text = store.types["std_msgs/msg/String"]
        for i in range(n):
            yield f"/unused/t{i:04d}", "std_msgs/msg/String", _t0() + 10**6 + i, text(data="m")

    log = corpus_messages(tmp_path, "topics.mcap", extra)
    s = summary(analyze(log, CellConfig()), argv=["ftaudit"])
    assert len(s["log"]["topics"]) == n + 3
    html = report.render_html(s, {})
    rows = re.findall(r"<tr><td class=\"l\"><code>(/[^<]*)</code>", html.split('id="data"')[1])
    listed = rows[: rows.index("/unused/t0049") + 1]
    assert listed[:3] == ["/ft_base/wrench", "/joint_states", "/robot_description"]
    assert listed[3:] == [f"/unused/t{i:04d}" for i in range(report.OTHER_TOPICS_LISTED)]
    assert "/unused/t0050" not in html
    assert f"{n} other topics ({n} messages) that the analysis does not read, the first 50" in html


def test_fleet_with_a_cell_id_in_dollars_batches_again(tmp_path):
    """A cell id with mathtext in it is drawn as written in fleet.html's trend figures: the
    batch completes, and so does the next one over the same fleet folder (which draws the
    stored cell ids again)."""
    cell = tmp_path / "cell-a"
    cell.mkdir()
    write(cell / "log.mcap", LogFormat.ROS2_MCAP)
    (cell / "cell.toml").write_text("[cell]\nid = 'line $x$ a$\\frac$b'\n")
    fleet = tmp_path / "fleet"
    for _ in range(2):
        r = CliRunner().invoke(
            app, ["batch", str(cell), "-o", str(fleet), "--workers", "1", "--no-report", "-q"]
        )
        assert r.exit_code == 0, r.output
        html = (fleet / "fleet.html").read_text()
        assert r"line $x$ a$\frac$b" in html and SVG_URL in html


def test_report_of_the_shortest_analysable_log(tmp_path):
    """The shortest short-log corpus case that is analysed (10 JointState messages at 100 Hz, no
    wrench topic: under 1 s, so no 1 s NIS mean) gets its HTML report and PDF, with the
    detection figure saying why its NIS panel is empty."""
    from .corpus import Analysis
    from .corpus_short import OUTCOMES, short_log

    assert isinstance(OUTCOMES[(10, 100.0, False)], Analysis)
    path = short_log(10, 100.0, False)(tmp_path)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(path), "-o", str(out), "-q", "--pdf"])
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert html.count(SVG_URL) >= 2 and "Traceback" not in html
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-"
    fig = report.detection_figure(
        np.arange(10) * 0.01,
        {"joints": np.full((10, 1), 0.1)},
        {"joints": (np.array([]), 100, 7)},
        [],
    )
    texts = [e.text for e in svg_of(fig).iter("{http://www.w3.org/2000/svg}text")]
    assert "no 1 s NIS means: the log is shorter than 1 s" in texts


def test_report_of_a_log_that_is_one_event(tmp_path):
    """An unknown 1 kg payload on a 3 s log makes the whole log one event: no contact-free
    sample is left for the fit tables (their RMS null), both layouts are not assessable, and
    the report still renders, saying so."""
    load = model.Payload(mass=1.0, com=np.array([0.0, 0.0, 0.05]), inertia=np.eye(3) * 2e-3)
    cfg = replace(noisy_config(duration_s=3.0), payload=load)
    log = tmp_path / "loaded.mcap"
    sim.write_simulation(sim.simulate(cfg), log, LogFormat.ROS2_MCAP, cfg)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(log), "--robot", "lwa4d", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    s = json.loads((out / "summary.json").read_text())
    assert {v["status"] for v in s["verdicts"].values()} == {"not_assessable"}
    assert "not assessable" in (out / "report.html").read_text()


def test_compiled_templates_are_kept_between_processes(a):
    """The pages' templates are compiled once per machine: jinja's bytecode cache, its files
    named for the environment's module, holds the report's template after a render, and an
    environment that loads it from there writes the same page as one that compiles it."""
    from jinja2 import Environment

    from ftaudit.report import page

    s, figs = summary(a), report.figures(a)
    html = page.render_html(s, figs)
    cache = page._compiled_templates()
    assert cache is not None
    assert list(Path(cache.directory).glob(cache.pattern.replace("%s", "*")))

    def made(bytecode_cache: object) -> Environment:
        env = page.environment()
        out = Environment(
            loader=env.loader, autoescape=env.autoescape, finalize=env.finalize,
            trim_blocks=True, lstrip_blocks=True, bytecode_cache=bytecode_cache,
        )  # fmt: skip
        out.filters.update(env.filters)
        return out

    context = {"s": s, "fig": figs, "plot_points": page.PLOT_POINTS,
               "arrow_m_per_n": page.ARROW_M_PER_N, "arrow_max_m": page.ARROW_MAX_M,
               "topics": page.topic_overview(s)}  # fmt: skip
    cached = made(page._compiled_templates()).get_template("report.html.j2").render(**context)
    assert cached == made(None).get_template("report.html.j2").render(**context) == html
