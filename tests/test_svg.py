"""The SVG plotting of the report: data land on the pixels the axes' limits and margins put them
at, ticks of known ranges, NaN breaks a line, min/max decimation and the 1 px reduction keep a
one-sample spike, every text is escaped and the document is well-formed XML."""

from __future__ import annotations

import base64
import datetime as dt
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ftaudit.report import decimate_columns, decimate_minmax
from ftaudit.report.axes import LEFT, TITLE_H
from ftaudit.report.paths import band_data, dot_data, m4, path_data
from ftaudit.report.scale import MARGIN, Scale, date_ticks, limits, linear_ticks, log_ticks
from ftaudit.report.svg import Figure, plot_width

NS = "{http://www.w3.org/2000/svg}"


def points(d: str) -> list[list[tuple[float, float]]]:
    """The absolute points of each subpath of path data made of M (absolute) and l (relative)
    commands, the form ``paths.path_data`` writes."""
    subpaths: list[list[tuple[float, float]]] = []
    for cmd, body in re.findall(r"([Ml])([^Ml]*)", d):
        v = [float(x) for x in body.replace("Z", " ").split()]
        pairs = list(zip(v[0::2], v[1::2], strict=True))
        if cmd == "M":
            subpaths.append([pairs[0]])
            pairs = pairs[1:]  # more pairs after an M are line-tos, absolute
            subpaths[-1] += pairs
        else:
            x, y = subpaths[-1][-1]
            for dx, dy in pairs:
                x, y = x + dx, y + dy
                subpaths[-1].append((x, y))
    return subpaths


def parse(url: str) -> ET.Element:
    assert url.startswith("data:image/svg+xml;base64,")
    return ET.fromstring(base64.b64decode(url.split(",", 1)[1]))


def test_path_data_known_coordinates():
    """Points at 0.1 px: the first absolute, the rest as differences of the rounded points."""
    assert path_data(np.array([10, 20.04, 30]), np.array([5, 5.06, 7])) == "M10 5 l10 0.1 10 1.9"
    assert path_data(np.array([-1.25, 0.0]), np.array([0.0, 0.0])) == "M-1.2 0 l1.2 0"
    x = np.linspace(0, 800, 5000)
    y = 100 + 50 * np.sin(x / 37)
    got = np.array(points(path_data(x, y, reduce=False))[0])
    np.testing.assert_allclose(got, np.column_stack([x, y]), atol=0.05 + 1e-9)


def test_a_line_lands_on_its_pixels():
    """A line from (0, 0) to (10, 1) on one panel: x and y limits widened by MARGIN each side,
    the plot LEFT px from the figure's edge and TITLE_H px under the top (a titled panel)."""
    fig = Figure(1, 1, height=100)
    ax = fig[0, 0]
    ax.line([0.0, 10.0], [0.0, 1.0], "k", label="a line")
    ax.title = "t"
    root = ET.fromstring(fig.svg())
    d = [p.get("d") for p in root.iter(f"{NS}path") if p.get("stroke") == "#000000"
         and p.get("stroke-linejoin") == "round"]  # fmt: skip
    assert len(d) == 1
    (got,) = points(d[0])
    w = plot_width()
    top = 8 + TITLE_H
    span = 1 + 2 * MARGIN
    want = [(LEFT + w * MARGIN / span, top + 100 * (1 - MARGIN / span)),
            (LEFT + w * (1 + MARGIN) / span, top + 100 * MARGIN / span)]  # fmt: skip
    np.testing.assert_allclose(got, want, atol=0.051)


def test_scales_and_limits():
    s = Scale(0.0, 10.0, 100.0, 200.0)
    np.testing.assert_allclose(s.px([0, 5, 10]), [100, 150, 200])
    ls = Scale(1.0, 100.0, 200.0, 0.0, log=True)
    np.testing.assert_allclose(ls.px([1, 10, 100]), [200, 100, 0])
    assert np.isnan(ls.px([0.0, -1.0])).all()  # nothing to draw at or below zero on a log axis
    assert limits([np.array([1.0, 3.0, np.nan])], False) == pytest.approx((0.9, 3.1))
    lo, hi = limits([np.array([1.0, 1000.0, -5.0])], True)  # log: the positive values only
    assert (np.log10(lo), np.log10(hi)) == pytest.approx((-0.15, 3.15))
    assert limits([], False) == (0.0, 1.0) and limits([np.array([2.0])], False) == (1.5, 2.5)


def test_linear_ticks():
    t = linear_ticks(0.0, 30.0, 10)
    assert t.labels == ["0", "5", "10", "15", "20", "25", "30"]
    assert linear_ticks(-0.013, 0.021, 5).labels == ["-0.01", "0", "0.01", "0.02"]
    assert linear_ticks(0.0, 1.0, 5).labels == ["0", "0.25", "0.50", "0.75", "1.00"]
    assert linear_ticks(-2e-5, 3e-5, 5).labels == ["-2e-5", "0", "2e-5"]
    assert linear_ticks(1e5, 3e6, 5).labels == ["1e6", "2e6", "3e6"]
    for lo, hi, most in ((0.3, 0.7, 3), (-1e4, 7, 6), (17.0, 17.5, 8)):
        t = linear_ticks(lo, hi, most)
        assert 2 <= t.major.size <= most and lo <= t.major.min() and t.major.max() <= hi


def test_log_ticks():
    """Decades labelled with their minor digits; within one decade, its digits; crowded, every
    other decade labelled."""
    t = log_ticks(1e-3, 1e2, 10)
    assert t.labels == ["0.001", "0.01", "0.1", "1", "10", "100"]
    np.testing.assert_allclose(t.major, 10.0 ** np.arange(-3, 3))
    assert t.minor.size == 5 * 9 + 1 and t.minor.min() == pytest.approx(1e-3)
    assert log_ticks(30.0, 80.0, 8).labels == ["30", "40", "50", "60", "70", "80"]
    assert log_ticks(0.02, 0.9, 6).labels == ["0.02", "0.05", "0.1", "0.2", "0.5"]
    crowded = log_ticks(1e-9, 1e9, 5)
    shown = [s for s in crowded.labels if s]
    assert shown == ["1e-8", "1e-4", "1", "10000", "1e8"]


def test_date_ticks():
    day = dt.datetime(2024, 3, 1, tzinfo=dt.UTC).timestamp()
    t = date_ticks(day - 3600, day + 9 * 86400 + 3600, 6)
    assert t.labels == ["2024-03-02", "2024-03-04", "2024-03-06", "2024-03-08", "2024-03-10"]
    assert np.all(t.major % (2 * 86400) == 0)  # midnights UTC, every other day since 1970
    t = date_ticks(day + 600, day + 5 * 3600, 6)
    assert t.labels[0] == "2024-03-01 01:00" and len(t.labels) == 5


def test_nan_breaks_the_line():
    d = path_data(np.arange(6.0), np.array([0.0, 1.0, np.nan, 3.0, 4.0, 5.0]))
    assert d == "M0 0 l1 1 M3 3 l1 1 1 1"
    assert [len(p) for p in points(d)] == [2, 3]
    assert path_data(np.arange(3.0), np.full(3, np.nan)) == ""


def test_decimation_keeps_a_spike():
    """A one-sample spike in a million samples is in the decimated series, and on its pixel in
    the drawn line (the 1 px reduction keeps each column's extremes)."""
    rng = np.random.default_rng(1)
    n = 1_000_000
    t = np.arange(n) * 1e-3
    y = rng.normal(0.0, 0.1, n)
    y[123_457] = 25.0
    tt, yy = decimate_minmax(t, y, 500)
    assert tt.size == 1000 and yy.max() == 25.0
    _, yc = decimate_columns(t, lambda a, b: y[a:b, None], buckets=plot_width())
    assert yc.max() == 25.0 and yc.shape == (2 * plot_width(), 1)
    fig = Figure(1, 1, height=100)
    fig[0, 0].line(t, y, "k")  # not decimated first: the 1 px reduction alone
    d = next(p.get("d") for p in ET.fromstring(fig.svg()).iter(f"{NS}path")
             if p.get("stroke-linejoin") == "round")  # fmt: skip
    got = np.array(points(d)[0])
    assert got.shape[0] <= 4 * (plot_width() + 1)
    lo, hi = limits([y], False)
    top = 8 + 100 * (1 - (25.0 - lo) / (hi - lo))
    assert got[:, 1].min() == pytest.approx(top, abs=0.051)


def test_m4_keeps_each_columns_extremes():
    rng = np.random.default_rng(2)
    x = np.sort(rng.uniform(0, 50, 5000))
    y = rng.normal(size=x.size)
    start = np.zeros(x.size, dtype=bool)
    start[0] = True
    kept = m4(x, y, start)
    col = np.floor(x)
    for c in np.unique(col):
        sel = np.flatnonzero(col == c)
        k = np.intersect1d(kept, sel)
        assert k.size <= 4
        assert {sel[0], sel[-1], sel[np.argmin(y[sel])], sel[np.argmax(y[sel])]} == set(k)


def test_band_and_dots():
    """A band is one closed subpath per finite run along its envelope; dots, one per cell, each
    from the one before."""
    x = np.repeat(np.arange(10.0), 2)  # decimated: two points per pixel column
    lo, hi = np.tile([60.0, 55.0], 10), np.tile([40.0, 45.0], 10)
    d = band_data(x, lo, hi)
    assert d.count("M") == 1 and d.endswith("Z")
    pts = points(d)[0]
    assert len(pts) == 20 and {p[1] for p in pts} == {60.0, 40.0}
    lo[5] = np.nan
    assert band_data(x, lo, hi).count("M") == 2
    assert dot_data(np.full(1000, 3.1), np.full(1000, 4.0)) == "M3 4 h0"
    got = dot_data(np.array([3.1, 3.2, 5.0, 5.0, np.nan]), np.array([4.0, 4.0, 7.0, 9.4, 1.0]))
    assert got == "M3 4 h0 m2 3 h0 m0 2 h0"
    assert dot_data(np.array([1.1, 1.2, 3.1]), np.zeros(3), cell=2.0) == "M2 0 h0 m2 0 h0"


def test_hostile_text_is_inert():
    """Markup, an ampersand, quotes, mathtext and a control character in every text of a figure:
    the SVG parses, has no element but SVG's own, and shows each text as written (the control
    character escaped)."""
    evil = "</svg><script>alert(1)</script> & \"q\" 'a' $\\frac$ \x1b[2J"
    fig = Figure(1, 2, height=80, title=evil)
    for ax in fig.panels[0]:
        ax.line([0.0, 1.0], [0.0, 1.0], label=evil)
        ax.title = ax.xlabel = ax.ylabel = evil
        ax.text(0.5, 0.5, evil, axes=True)
        ax.categories = (np.array([0.0, 1.0]), [evil, "b"])
        ax.legend()
    url = fig.data_url()
    root = parse(url)
    tags = {e.tag.removeprefix(NS) for e in root.iter()}
    assert tags <= {"svg", "rect", "path", "text", "g", "clipPath"}
    assert "script" not in tags
    shown = evil.replace("\x1b", "\\x1b")
    texts = [e.text for e in root.iter(f"{NS}text")]
    assert texts.count(shown) == 1 + 2 * 6  # the figure's title; per panel 6 texts
    assert b"<script" not in base64.b64decode(url.split(",", 1)[1])


def test_panels_share_x_and_keep_their_own_y():
    fig = Figure(2, 1, height=60)
    fig[0, 0].line([0.0, 1.0], [0.0, 1.0])
    fig[1, 0].line([5.0, 6.0], [100.0, 300.0])
    fig[1, 0].ylog = True
    root = ET.fromstring(fig.svg())
    lines = [points(p.get("d"))[0] for p in root.iter(f"{NS}path")
             if p.get("stroke-linejoin") == "round"]  # fmt: skip
    (a0, a1), (b0, b1) = lines
    assert a0[0] < a1[0] < b0[0] < b1[0]  # one x axis: 0..6
    labels = [e.text for e in root.iter(f"{NS}text")]
    assert "100" in labels and "200" in labels  # log axis of a narrow range: its digits
