"""SVG figures: a grid of panels (rows x columns, the x axis shared or not), each with linear or
log axes, ticks and their labels, axis labels, a title, a grid, a legend and its marks
(``marks``); written as one SVG document and embedded as a data URL
(``data:image/svg+xml;base64,...``, which the pages' ``img-src data:`` allows).

The margins are fixed: no text is measured, a label's width is estimated from its characters.
Every text is escaped (``marks.escape``)."""

from __future__ import annotations

import base64
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ftaudit.report.axes import (
    FONT,
    GAP,
    LEFT,
    RIGHT,
    TICK_PX,
    TICKS_H,
    TITLE_H,
    WIDTH,
    XLABEL_H,
    Text,
    draw_panel,
)
from ftaudit.report.marks import Mark, Style, color, escape, num
from ftaudit.report.scale import Scale, Ticks, date_ticks, limits, linear_ticks, log_ticks

Color = str | int | None  # marks.color's forms; None: the panel's next colour of tab10


@dataclass
class Panel:
    """One plot of a figure: its marks, texts and axes' settings."""

    xlog: bool = False
    ylog: bool = False
    title: str = ""
    title_left: bool = False
    xlabel: str = ""
    ylabel: str = ""
    grid: bool = False
    categories: tuple[np.ndarray, list[str]] | None = None  # x tick positions and labels
    rotation: float = 0.0  # of the x tick labels, degrees
    marks: list[Mark] = field(default_factory=list)
    texts: list[Text] = field(default_factory=list)
    legend_at: str = ""  # "upper right", "upper left", "lower right", "lower left"
    legend_ncol: int = 1
    xlim: tuple[float, float] | None = None  # the axes' limits, instead of the marks' extent
    ylim: tuple[float, float] | None = None
    _cycle: int = 0

    def _style(self, c: Color, width: float, dash: str = "", opacity: float = 1.0) -> Style:
        if c is None:
            c, self._cycle = self._cycle, self._cycle + 1
        return Style(color(c), width, dash, opacity)

    def line(
        self,
        x: ArrayLike,
        y: ArrayLike,
        c: Color = None,
        width: float = 1.0,
        dash: str = "",
        label: str = "",
        opacity: float = 1.0,
        step: bool = False,
    ) -> None:
        """A polyline through (x, y) (a NaN breaks it); ``step``: post steps."""
        style = self._style(c, width, dash, opacity)
        self.marks.append(Mark("step" if step else "line", _a(x), _a(y), style, label))

    def band(
        self,
        x: ArrayLike,
        lo: ArrayLike,
        hi: ArrayLike,
        c: Color = None,
        opacity: float = 0.2,
        label: str = "",
    ) -> None:
        """The area between lo and hi over x."""
        self.marks.append(
            Mark("band", _a(x), _a(lo), self._style(c, 0, "", opacity), label, y2=_a(hi))
        )

    def hline(
        self, y: float, c: Color = "k", width: float = 1.0, dash: str = "", label: str = ""
    ) -> None:
        """A horizontal line across the plot at y."""
        self.marks.append(Mark("hline", _a([]), _a([y]), self._style(c, width, dash), label))

    def vline(self, x: float, c: Color = "k", width: float = 1.0, dash: str = "") -> None:
        """A vertical line across the plot at x."""
        self.marks.append(Mark("vline", _a([x]), _a([]), self._style(c, width, dash)))

    def vspans(
        self, spans: list[tuple[float, float]], c: Color = "tab:red", opacity: float = 0.15
    ) -> None:
        """Shade the plot's height over each span (start, end) of x (one path for all)."""
        if spans:
            a, b = np.array(spans, dtype=np.float64).T
            self.marks.append(Mark("vspan", a, _a([]), self._style(c, 0, "", opacity), y2=b))

    def points(
        self,
        x: ArrayLike,
        y: ArrayLike,
        c: Color = None,
        size: float = 4.0,
        marker: str = "o",
        hollow: bool = False,
        width: float = 1.0,
        label: str = "",
        opacity: float = 1.0,
    ) -> None:
        """Markers of diameter ``size`` px: 'o', 's' (square) or 'dot' (many: one a cell of the
        dot's size)."""
        style = self._style(c, width, "", opacity)
        self.marks.append(
            Mark("points", _a(x), _a(y), style, label, marker=marker, size=size, hollow=hollow)
        )

    def bars(
        self, x: ArrayLike, heights: ArrayLike, width: float, c: Color = None, label: str = ""
    ) -> None:
        """Bars centred on x, ``width`` wide (x units), from 0 (log: the axis) to heights."""
        self.marks.append(Mark("bars", _a(x), _a(heights), self._style(c, 0), label, size=width))

    def text(self, x: float, y: float, s: str, **kw: object) -> None:
        """A text at (x, y) (``Text``'s options: size, color, anchor, axes)."""
        self.texts.append(Text(x, y, s, **kw))  # type: ignore[arg-type]

    def legend(self, at: str = "upper right", ncol: int = 1) -> None:
        """Show the labelled marks in a legend at a corner of the plot."""
        self.legend_at, self.legend_ncol = at, ncol

    def extent(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The x and y values of the panel's marks (what its axes' limits cover)."""
        xs: list[np.ndarray] = []
        ys: list[np.ndarray] = []
        for m in self.marks:
            x, y = m.extent()
            xs += x
            ys += y
        if self.categories is not None:
            xs += [self.categories[0] - 0.5, self.categories[0] + 0.5]
        return xs, ys


def plot_width(cols: int = 1, width: int = WIDTH) -> int:
    """Pixels across a panel's plot in a figure ``width`` px wide of ``cols`` columns."""
    return int((width - cols * (LEFT + RIGHT)) / cols)


def _a(v: ArrayLike) -> np.ndarray:
    """The values as a flat float64 array (a column (n, 1) as its n values)."""
    return np.asarray(v, dtype=np.float64).ravel()


class Figure:
    """Panels in rows and columns, ``height`` px of plot each; with ``sharex`` every panel has
    the same x limits and only the bottom row its tick labels; ``dates``: x is UTC time in s
    since 1970. ``bottom``: px under the bottom row's plots (tick labels and the x label)."""

    def __init__(
        self,
        rows: int = 1,
        cols: int = 1,
        *,
        height: int = 130,
        width: int = WIDTH,
        sharex: bool = True,
        title: str = "",
        xlog: bool = False,
        ylog: bool = False,
        dates: bool = False,
        bottom: int = TICKS_H + XLABEL_H,
    ) -> None:
        self.rows, self.cols, self.height, self.width = rows, cols, height, width
        self.sharex, self.title, self.dates, self.bottom = sharex, title, dates, bottom
        self.panels = [[Panel(xlog, ylog) for _ in range(cols)] for _ in range(rows)]

    def __getitem__(self, rc: tuple[int, int]) -> Panel:
        return self.panels[rc[0]][rc[1]]

    @property
    def plot_width(self) -> int:
        """Pixels across one panel's plot: one decimation bucket each."""
        return plot_width(self.cols, self.width)

    def svg(self) -> str:
        """The figure as an SVG document."""
        shared = self._shared_x()
        body: list[str] = []
        y = 8 + (22 if self.title else 0)
        for r, row in enumerate(self.panels):
            y += TITLE_H if any(p.title for p in row) else 0
            labelled = r == self.rows - 1 or not self.sharex
            for c, p in enumerate(row):
                x0 = c * (self.width / self.cols) + LEFT
                xlim = shared or p.xlim or limits(p.extent()[0], p.xlog)
                ylim = p.ylim or limits(p.extent()[1], p.ylog)
                sx = Scale(*xlim, x0, x0 + self.plot_width, p.xlog)
                sy = Scale(*ylim, y + self.height, y, p.ylog)
                body.append(draw_panel(p, sx, sy, self._xticks(p, sx), labelled, f"c{r}_{c}"))
            y += self.height + (self.bottom if labelled else GAP)
        h = y + 4
        head = (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.width}" height="{h}" '
            f'viewBox="0 0 {self.width} {h}" font-family="{FONT}" font-size="{TICK_PX}">'
            f'<rect width="{self.width}" height="{h}" fill="#ffffff"/>'
        )
        if self.title:
            head += (
                f'<text x="{num(self.width / 2)}" y="22" font-size="13" '
                f'text-anchor="middle">{escape(self.title)}</text>'
            )
        return head + "".join(body) + "</svg>"

    def data_url(self) -> str:
        """The figure as a data URL (base64 of its UTF-8 SVG)."""
        return "data:image/svg+xml;base64," + base64.b64encode(self.svg().encode()).decode()

    def _shared_x(self) -> tuple[float, float] | None:
        if not self.sharex:
            return None
        xs = [x for row in self.panels for p in row for x in p.extent()[0]]
        return limits(xs, self.panels[0][0].xlog)

    def _xticks(self, p: Panel, sx: Scale) -> Ticks:
        most = max(2, int(self.plot_width // (120 if self.dates else 50 if sx.log else 90)))
        if p.categories is not None:
            return Ticks(p.categories[0], list(p.categories[1]), np.empty(0))
        if self.dates:
            return date_ticks(sx.lo, sx.hi, most)
        return log_ticks(sx.lo, sx.hi, most) if sx.log else linear_ticks(sx.lo, sx.hi, most)
