"""The PDF report: paged with xhtml2pdf from the HTML report's own template; every
section of the HTML is in it, and every figure, drawn as vectors (its texts are the PDF's);
pages convert to PNG with poppler's pdftoppm; names from a log are text in both."""

from __future__ import annotations

import base64
import html as htmllib
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest
from typer.testing import CliRunner

from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.records import LogFormat

from .conftest import noisy_config
from .corpus_strings import hostile_names_log

SVG = "{http://www.w3.org/2000/svg}"


needs_poppler = pytest.mark.skipif(
    not (shutil.which("pdftoppm") and shutil.which("pdftotext")),
    reason="poppler-utils (pdftoppm, pdftotext) not installed",
)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    d = tmp_path_factory.mktemp("pdf")
    cfg = noisy_config(duration_s=6.0, rest_s=2.0)
    log = d / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), log, LogFormat.ROS2_MCAP, cfg)
    out = d / "out"
    r = CliRunner().invoke(app, ["analyze", str(log), "-o", str(out), "--pdf", "-q"])
    assert r.exit_code == 0, r.output
    assert r.output == ""  # --quiet: the layout engine's notes do not reach the terminal
    return out


def test_pdf_is_a_pdf_with_pages(reports):
    data = (reports / "report.pdf").read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")


@needs_poppler
def test_every_html_section_is_in_the_pdf(reports, tmp_path):
    page = tmp_path / "page"
    subprocess.run(["pdftoppm", "-r", "30", "-png", str(reports / "report.pdf"), str(page)],
                   check=True, timeout=120)  # fmt: skip
    pngs = sorted(tmp_path.glob("page*.png"))
    assert len(pngs) >= 5
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in pngs)
    text = subprocess.run(
        ["pdftotext", "-layout", str(reports / "report.pdf"), "-"],
        check=True, capture_output=True, text=True, timeout=120,
    ).stdout  # fmt: skip
    html = (reports / "report.html").read_text()
    titles = [htmllib.unescape(t) for t in re.findall(r'<h2 id="[^"]+">([^<]+)</h2>', html)]
    assert len(titles) >= 10
    flat = " ".join(text.split())
    missing = [t for t in titles if t not in flat]
    assert not missing, missing
    # the figures are vector drawings in the PDF (svglib): every panel title of every figure
    # is text on the pages, at a readable size (a drawing scaled to nothing leaves it ~0 pt)
    figures = re.findall(r'<img alt="[^"]*" src="data:image/svg\+xml;base64,([^"]+)"', html)
    assert len(figures) == html.count("<img ") >= 10
    for fig in figures:
        root = ET.fromstring(base64.b64decode(fig))
        panel_titles = [e.text for e in root.iter(f"{SVG}text") if e.get("font-size") == "12"]
        assert panel_titles
        assert all(" ".join(t.split()) in flat for t in panel_titles), panel_titles
    bbox = subprocess.run(
        ["pdftotext", "-bbox", str(reports / "report.pdf"), "-"],
        check=True, capture_output=True, text=True, timeout=120,
    ).stdout  # fmt: skip
    word = r'<word xMin="[\d.]+" yMin="([\d.]+)" xMax="[\d.]+" yMax="([\d.]+)">positions</word>'
    heights = [float(y1) - float(y0) for y0, y1 in re.findall(word, bbox)]
    assert heights and min(heights) > 3.0  # pt: "Joint positions", the motion figure's title


def test_hostile_names_are_escaped_in_the_html_and_the_pdf(tmp_path):
    """Names with HTML, mathtext and control characters (a bidi override, terminal escapes) go
    into report.html as text: no tag, no raw control character; the PDF is laid out, and the
    override does not reverse the line it is on."""
    out = tmp_path / "out"
    log = hostile_names_log(tmp_path)
    r = CliRunner().invoke(app, ["analyze", str(log), "-o", str(out), "--pdf", "-q"])
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert "<script" not in html and "<b>arm_5" not in html
    assert "/ft&lt;script&gt;alert(1)&lt;/script&gt;$\\frac$" in html
    assert "&lt;b&gt;arm_5&lt;/b&gt;$y$" in html and "a$\\frac$b" in html
    assert not any(c in html for c in "\x1b\x07\x08\x9b\u202e"), "a raw control character"
    assert r"/joint_states\x1b]0;pwned\x07\x0d\x08\x1b[2K\x9b[red]x[/red]\u202e" in html
    data = (out / "report.pdf").read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], check=True,
                              capture_output=True, text=True, timeout=120).stdout  # fmt: skip
        assert "/ft<script>alert(1)</script>$\\frac$" in text
        assert "tpircs" not in text  # "script" reversed by the override
