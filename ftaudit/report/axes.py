"""One panel of an SVG figure drawn: its grid, its marks clipped to the plot, the frame, the
ticks and their labels, the axis labels, the title, the legend and the texts."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.report.marks import escape, num
from ftaudit.report.scale import Scale, Ticks, linear_ticks, log_ticks

if TYPE_CHECKING:
    from ftaudit.report.svg import Panel

WIDTH = 990  # px of a figure
LEFT, RIGHT = 82, 14  # px beside each panel's plot: tick labels and the y label; a margin
TITLE_H, GAP, TICKS_H, XLABEL_H = 20, 10, 20, 16  # px above, between and below the plots
FONT = "DejaVu Sans, Verdana, Arial, sans-serif"
TICK_PX, LABEL_PX, TITLE_PX, LEGEND_PX = 10, 11, 12, 10  # font sizes
CHAR = 0.6  # width of a character / the font size (DejaVu Sans, on average)
LINE_PX = 13  # px from one line of an axis label to the next


@dataclass(frozen=True)
class Text:
    """A text at (x, y): data coordinates, or fractions of the plot (``axes``)."""

    x: float
    y: float
    s: str
    size: float = TICK_PX
    color: str = "#000000"
    anchor: str = "start"  # start, middle or end
    axes: bool = False


GRID = 'stroke="#d9d9d9" stroke-width="0.6"'
MINOR_GRID = 'stroke="#ececec" stroke-width="0.5"'


def draw_panel(p: Panel, sx: Scale, sy: Scale, xt: Ticks, labelled: bool, clip: str) -> str:
    """The panel's SVG on the scales sx, sy (the plot spans sx.p0..p1 and sy.p1..p0); the x
    tick labels and the x label only when ``labelled``; ``clip``: the id of its clip path."""
    yt = log_ticks(sy.lo, sy.hi, _most_y(sy)) if sy.log else linear_ticks(sy.lo, sy.hi, _most_y(sy))
    x0, x1, top, bottom = sx.p0, sx.p1, sy.p1, sy.p0
    out = [
        f'<clipPath id="{clip}"><rect x="{num(x0)}" y="{num(top)}" width="{num(x1 - x0)}" '
        f'height="{num(bottom - top)}"/></clipPath>'
    ]
    if p.grid:
        out += _grid(sx, sy, xt, yt)
    out.append(f'<g clip-path="url(#{clip})">')
    out += [m.svg(sx, sy) for m in p.marks]
    out.append("</g>")
    out.append(
        f'<rect x="{num(x0)}" y="{num(top)}" width="{num(x1 - x0)}" '
        f'height="{num(bottom - top)}" fill="none" stroke="#000000" stroke-width="0.8"/>'
    )
    out += _y_axis(p, sy, yt, x0)
    out += _x_axis(p, sx, xt, bottom, labelled)
    if p.title:
        at = f'x="{num(x0)}"' if p.title_left else f'x="{num((x0 + x1) / 2)}" text-anchor="middle"'
        out.append(f'<text {at} y="{num(top - 6)}" font-size="{TITLE_PX}">{escape(p.title)}</text>')
    out += [_text(t, sx, sy) for t in p.texts]
    if p.legend_at:
        out.append(_legend(p, sx, sy))
    return "".join(out)


def _most_y(sy: Scale) -> int:
    return max(2, int((sy.p0 - sy.p1) // 28))


def _inside(v: np.ndarray, s: Scale) -> np.ndarray:
    lo, hi = sorted((s.p0, s.p1))
    px = s.px(v)
    return np.asarray(px[np.isfinite(px) & (px >= lo - 0.05) & (px <= hi + 0.05)])


def _grid(sx: Scale, sy: Scale, xt: Ticks, yt: Ticks) -> list[str]:
    out = []
    for xv, yv, attr in ((xt.minor, yt.minor, MINOR_GRID), (xt.major, yt.major, GRID)):
        d = "".join(f"M{num(x)} {num(sy.p0)}V{num(sy.p1)}" for x in _inside(xv, sx))
        d += "".join(f"M{num(sx.p0)} {num(y)}H{num(sx.p1)}" for y in _inside(yv, sy))
        if d:
            out.append(f'<path d="{d}" fill="none" {attr}/>')
    return out


def _y_axis(p: Panel, sy: Scale, yt: Ticks, x0: float) -> list[str]:
    """Ticks, tick labels and the label of the y axis left of x0."""
    ys = sy.px(yt.major)
    keep = np.isfinite(ys) & (ys >= sy.p1 - 0.05) & (ys <= sy.p0 + 0.05)
    d = "".join(f"M{num(x0)} {num(y)}h-4" for y in ys[keep])
    d += "".join(f"M{num(x0)} {num(y)}h-2" for y in _inside(yt.minor, sy))
    out = [f'<path d="{d}" stroke="#000000" stroke-width="0.8"/>'] if d else []
    shown = [s for s, k in zip(yt.labels, keep, strict=True) if k]
    out += [
        f'<text x="{num(x0 - 6)}" y="{num(y + 3.5)}" text-anchor="end">{escape(s)}</text>'
        for s, y in zip(shown, ys[keep], strict=True)
        if s
    ]
    if p.ylabel:
        lines = p.ylabel.split("\n")
        widest = max((len(s) for s in shown), default=1) * CHAR * TICK_PX
        right = max(x0 - LEFT + 4 + LINE_PX * len(lines), x0 - 10 - widest)
        mid = (sy.p0 + sy.p1) / 2
        for i, line in enumerate(lines):
            x = right - LINE_PX * (len(lines) - 1 - i) - 2
            out.append(
                f'<text x="{num(x)}" y="{num(mid)}" font-size="{LABEL_PX}" '
                f'text-anchor="middle" transform="rotate(-90 {num(x)} {num(mid)})">'
                f"{escape(line)}</text>"
            )
    return out


def _x_axis(p: Panel, sx: Scale, xt: Ticks, bottom: float, labelled: bool) -> list[str]:
    """Ticks, tick labels (when ``labelled``) and the label of the x axis under ``bottom``."""
    xs = sx.px(xt.major)
    keep = np.isfinite(xs) & (xs >= sx.p0 - 0.05) & (xs <= sx.p1 + 0.05)
    d = "".join(f"M{num(x)} {num(bottom)}v4" for x in xs[keep])
    d += "".join(f"M{num(x)} {num(bottom)}v2" for x in _inside(xt.minor, sx))
    out = [f'<path d="{d}" stroke="#000000" stroke-width="0.8"/>'] if d else []
    if not labelled:
        return out
    shown = [s for s, k in zip(xt.labels, keep, strict=True) if k]
    for s, x in zip(shown, xs[keep], strict=True):
        if not s:
            continue
        if p.rotation:
            y = bottom + 12
            out.append(
                f'<text x="{num(x)}" y="{num(y)}" text-anchor="end" '
                f'transform="rotate({-p.rotation:g} {num(x)} {num(y)})">{escape(s)}</text>'
            )
        else:
            out.append(
                f'<text x="{num(x)}" y="{num(bottom + 15)}" text-anchor="middle">{escape(s)}</text>'
            )
    if p.xlabel:
        drop = TICKS_H + 12.0
        if p.rotation:
            longest = max((len(s) for s in shown), default=0) * CHAR * TICK_PX
            drop = 16 + longest * math.sin(math.radians(p.rotation)) + 10
        out.append(
            f'<text x="{num((sx.p0 + sx.p1) / 2)}" y="{num(bottom + drop)}" '
            f'font-size="{LABEL_PX}" text-anchor="middle">{escape(p.xlabel)}</text>'
        )
    return out


def _text(t: Text, sx: Scale, sy: Scale) -> str:
    if t.axes:
        x, y = sx.p0 + t.x * (sx.p1 - sx.p0), sy.p0 + t.y * (sy.p1 - sy.p0)
    else:
        x, y = float(sx.px(t.x)), float(sy.px(t.y))
    if not (np.isfinite(x) and np.isfinite(y)):
        return ""
    return (
        f'<text x="{num(x)}" y="{num(y)}" font-size="{num(t.size)}" fill="{t.color}" '
        f'text-anchor="{t.anchor}">{escape(t.s)}</text>'
    )


def _legend(p: Panel, sx: Scale, sy: Scale) -> str:
    """The labelled marks in a box at the panel's ``legend_at`` corner, ``legend_ncol``
    entries a row (fewer when the row would be wider than the plot)."""
    entries = [m for m in p.marks if m.label]
    if not entries:
        return ""
    widths = [20 + 5 + len(m.label) * CHAR * LEGEND_PX + 10 for m in entries]
    ncol = max(1, min(p.legend_ncol, len(entries)))
    while ncol > 1 and _columns(widths, ncol).sum() + 8 > sx.p1 - sx.p0 - 12:
        ncol -= 1
    cols = _columns(widths, ncol)
    rows = math.ceil(len(entries) / ncol)
    w, h = float(cols.sum()) + 8, rows * 13 + 6
    left = sx.p0 + 6 if "left" in p.legend_at else sx.p1 - 6 - w
    top = sy.p0 - 6 - h if "lower" in p.legend_at else sy.p1 + 6
    out = [
        f'<rect x="{num(left)}" y="{num(top)}" width="{num(w)}" height="{num(h)}" '
        'fill="#ffffff" fill-opacity="0.85" stroke="#cccccc" stroke-width="0.8"/>'
    ]
    offsets = np.concatenate([[0.0], np.cumsum(cols)[:-1]])
    for i, m in enumerate(entries):
        x = left + 4 + float(offsets[i % ncol])
        y = top + 3 + 13 * (i // ncol) + 6.5
        out.append(m.swatch(x, y))
        out.append(
            f'<text x="{num(x + 25)}" y="{num(y + 3.5)}" font-size="{LEGEND_PX}">'
            f"{escape(m.label)}</text>"
        )
    return "".join(out)


def _columns(widths: list[float], ncol: int) -> np.ndarray:
    """The width of each of ``ncol`` legend columns (entries filled a row at a time)."""
    w = np.zeros(ncol)
    for i, x in enumerate(widths):
        w[i % ncol] = max(w[i % ncol], x)
    return w
