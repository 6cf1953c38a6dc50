"""The marks of the report's SVG figures (polylines and steps, bands, reference lines, spans,
points, bars), their colours and styles, and the SVG element each is drawn as (its path data
from ``paths``); the escaping of every text a figure holds."""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.report.paths import band_data, dot_data, path_data
from ftaudit.text import printable

if TYPE_CHECKING:
    from ftaudit.report.scale import Scale

TAB10 = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
NAMED = {
    "k": "#000000",
    "blue": TAB10[0],
    "orange": TAB10[1],
    "green": TAB10[2],
    "red": TAB10[3],
    "purple": TAB10[4],
    "gray": TAB10[7],
}
DASHES: dict[str, tuple[float, ...]] = {
    "": (),
    "--": (3.7, 1.6),
    ":": (1.0, 1.65),
    "-.": (6.4, 1.6, 1.0, 1.6),
}  # dash patterns in units of the stroke width


def color(c: str | int) -> str:
    """A colour as SVG writes it: an int or 'C3' indexes tab10, 'tab:red' names one of it,
    '0.4' is a grey level, 'k' black; any other string is taken as written (#rrggbb)."""
    if isinstance(c, int):
        return TAB10[c % 10]
    if c.startswith("C") and c[1:].isdigit():
        return TAB10[int(c[1:]) % 10]
    if c.startswith("tab:"):
        return NAMED[c[4:]]
    try:
        level = float(c)
    except ValueError:
        return NAMED.get(c, c)
    return "#" + f"{round(255 * level):02x}" * 3


def escape(s: str) -> str:
    """``s`` as the text of an SVG element: printable (``text.printable``: no control character,
    which XML cannot hold) and XML-escaped (& < > and both quotes)."""
    return html.escape(printable(s), quote=True)


def num(v: float) -> str:
    """A pixel value at 0.1 px, without a trailing .0."""
    s = f"{round(float(v), 1):.1f}".removesuffix(".0")
    return "0" if s == "-0" else s


@dataclass(frozen=True)
class Style:
    """How a mark is drawn: colour, stroke width (px), dash ('', '--', ':', '-.'), opacity."""

    color: str = TAB10[0]
    width: float = 1.0
    dash: str = ""
    opacity: float = 1.0

    def stroke(self) -> str:
        """The attributes of a stroked, unfilled shape."""
        out = f'fill="none" stroke="{self.color}" stroke-width="{num(self.width)}"'
        if DASHES[self.dash]:
            out += f' stroke-dasharray="{" ".join(num(d * self.width) for d in DASHES[self.dash])}"'
        return out + self.alpha()

    def fill(self) -> str:
        """The attributes of a filled shape without an outline."""
        return f'fill="{self.color}" stroke="none"' + self.alpha()

    def alpha(self) -> str:
        return f' opacity="{self.opacity:g}"' if self.opacity < 1 else ""


@dataclass(frozen=True)
class Mark:
    """One mark in data coordinates. kind: 'line' (x, y), 'step' (post: y[i] held from x[i] to
    x[i + 1]), 'band' (x, y = lo, y2 = hi), 'hline' (y), 'vline' (x), 'vspan' (x = starts,
    y2 = ends), 'points' (x, y; marker 'o', 's' or 'dot', size = diameter px, hollow), 'bars'
    (x = centres, y = heights, size = width in data units); ``label`` names it in the legend."""

    kind: str
    x: np.ndarray
    y: np.ndarray
    style: Style
    label: str = ""
    y2: np.ndarray = field(default_factory=lambda: np.empty(0))
    marker: str = "o"
    size: float = 3.0
    hollow: bool = False

    def extent(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The x and y values the axes' limits cover."""
        if self.kind in ("hline",):
            return [], [self.y]
        if self.kind in ("vline",):
            return [self.x], []
        if self.kind == "vspan":
            return [self.x, self.y2], []
        if self.kind == "band":
            return [self.x], [self.y, self.y2]
        if self.kind == "bars":
            half = self.size / 2
            return [self.x - half, self.x + half], [self.y, np.zeros(1)]
        return [self.x], [self.y]

    def svg(self, sx: Scale, sy: Scale) -> str:
        """The mark's SVG element on the scales sx, sy (the plot spans sx.p0..p1, sy.p1..p0)."""
        st = self.style
        if self.kind in ("line", "step"):
            x, y = _steps(self.x, self.y) if self.kind == "step" else (self.x, self.y)
            d = path_data(sx.px(x), sy.px(y))
            return f'<path d="{d}" {st.stroke()} stroke-linejoin="round"/>' if d else ""
        if self.kind == "hline":
            return "".join(
                f'<path d="M{num(sx.p0)} {num(v)}H{num(sx.p1)}" {st.stroke()}/>'
                for v in sy.px(self.y)
                if np.isfinite(v)
            )
        if self.kind == "vline":
            return "".join(
                f'<path d="M{num(v)} {num(sy.p0)}V{num(sy.p1)}" {st.stroke()}/>'
                for v in sx.px(self.x)
                if np.isfinite(v)
            )
        if self.kind == "band":
            d = band_data(sx.px(self.x), sy.px(self.y), sy.px(self.y2))
            return f'<path d="{d}" {st.fill()}/>' if d else ""
        if self.kind == "vspan":
            top, bottom = num(sy.p1), num(sy.p0)
            d = "".join(
                f"M{num(a)} {top}H{num(b)}V{bottom}H{num(a)}Z"
                for a, b in zip(sx.px(self.x), sx.px(self.y2), strict=True)
            )
            return f'<path d="{d}" {st.fill()}/>' if d else ""
        if self.kind == "bars":
            base = float(sy.px(0.0)) if not sy.log else sy.p0
            half = self.size / 2
            d = "".join(
                f"M{num(a)} {num(base)}H{num(b)}V{num(top)}H{num(a)}Z"
                for a, b, top in zip(
                    sx.px(self.x - half), sx.px(self.x + half), sy.px(self.y), strict=True
                )
                if np.isfinite(top)
            )
            return f'<path d="{d}" {st.fill()}/>' if d else ""
        return self._points(sx.px(self.x), sy.px(self.y))

    def _points(self, px: np.ndarray, py: np.ndarray) -> str:
        st = self.style
        if self.marker == "dot":
            d = dot_data(px, py, cell=self.size)  # dots a diameter apart: they touch
            return (
                (
                    f'<path d="{d}" fill="none" stroke="{st.color}" stroke-width="'
                    f'{num(self.size)}" stroke-linecap="round"{st.alpha()}/>'
                )
                if d
                else ""
            )
        ok = np.isfinite(px) & np.isfinite(py)
        d = "".join(
            _marker(self.marker, x, y, self.size / 2) for x, y in zip(px[ok], py[ok], strict=True)
        )
        paint = st.stroke() if self.hollow else st.fill()
        return f'<path d="{d}" {paint}/>' if d else ""

    def swatch(self, x: float, y: float) -> str:
        """The mark's symbol in a legend: from x to x + 20 px, centred on y."""
        st = self.style
        if self.kind in ("line", "step", "hline", "vline"):
            return f'<path d="M{num(x)} {num(y)}h20" {st.stroke()}/>'
        if self.kind == "points":
            if self.marker == "dot":
                return (
                    f'<path d="M{num(x + 10)} {num(y)}h0" stroke="{st.color}" stroke-width='
                    f'"6" stroke-linecap="round"{st.alpha()}/>'
                )
            paint = st.stroke() if self.hollow else st.fill()
            return f'<path d="{_marker(self.marker, x + 10, y, self.size / 2)}" {paint}/>'
        return f'<path d="M{num(x)} {num(y - 4)}h20v8h-20Z" {st.fill()}/>'


def _marker(marker: str, x: float, y: float, r: float) -> str:
    """A circle ('o', two arcs) or a square ('s') of half-size r around (x, y)."""
    if marker == "s":
        return f"M{num(x - r)} {num(y - r)}h{num(2 * r)}v{num(2 * r)}h{num(-2 * r)}Z"
    return (
        f"M{num(x - r)} {num(y)}a{num(r)} {num(r)} 0 1 0 {num(2 * r)} 0"
        f"a{num(r)} {num(r)} 0 1 0 {num(-2 * r)} 0Z"
    )


def _steps(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The corners of a post step through (x, y): y[i] held from x[i] to x[i + 1]."""
    return np.repeat(x, 2)[1:], np.repeat(y, 2)[:-1]
