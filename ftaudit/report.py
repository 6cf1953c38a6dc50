"""The HTML report: one self-contained file (inline CSS, figures as embedded PNG), every string
from a log or a config escaped by jinja2's autoescaping.

Long series are decimated for plotting to at most ``PLOT_POINTS`` buckets, keeping each bucket's
minimum and maximum so that spikes survive; the report states the decimation.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from jinja2 import Environment, PackageLoader, select_autoescape

from ftaudit.export import atomic_write, write_text
from ftaudit.residuals import Layout

PLOT_POINTS = 2000


def decimate_minmax(
    t: np.ndarray, y: np.ndarray, buckets: int = PLOT_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the min and max of each of ``buckets`` equal slices (2 points per slice)."""
    n = t.size
    if n <= 2 * buckets:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    tm = t[edges[:-1]]
    tt = np.repeat(tm, 2)
    yy = np.column_stack([lo, hi]).ravel()
    return tt, yy


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _masked(y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return np.where(valid, y, np.nan)


def fit_figure(t_s: np.ndarray, layout: Layout, title: str) -> str:
    """Measured against expected, and the residual, per channel."""
    m = len(layout.channels)
    fig, axes = plt.subplots(m, 2, figsize=(11, 1.6 * m + 0.6), squeeze=False, sharex=True)
    for k, (ch, unit) in enumerate(zip(layout.channels, layout.units, strict=True)):
        ax, axr = axes[k]
        for series, label, color in (
            (layout.meas[:, k], "measured", "tab:blue"),
            (layout.pred[:, k], "expected (model)", "tab:orange"),
        ):
            tt, yy = decimate_minmax(t_s, _masked(series, layout.valid))
            ax.plot(tt, yy, lw=0.7, color=color, label=label)
        tt, yy = decimate_minmax(t_s, _masked(layout.res[:, k], layout.valid))
        axr.plot(tt, yy, lw=0.7, color="tab:red")
        ax.set_ylabel(f"{ch}\n[{unit}]", fontsize=8)
        axr.set_ylabel(f"residual [{unit}]", fontsize=8)
        if k == 0:
            ax.legend(fontsize=7, loc="upper right")
            ax.set_title(f"{title}: measured vs expected", fontsize=9)
            axr.set_title(f"{title}: residual (eq. 7/8)", fontsize=9)
    axes[-1][0].set_xlabel("time [s]")
    axes[-1][1].set_xlabel("time [s]")
    fig.tight_layout()
    return _png(fig)


def motion_figure(t_s: np.ndarray, q: np.ndarray, names: tuple[str, ...]) -> str:
    """Joint positions over the log."""
    fig, ax = plt.subplots(figsize=(11, 3))
    for k, name in enumerate(names):
        tt, yy = decimate_minmax(t_s, q[:, k])
        ax.plot(tt, yy, lw=0.8, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("q [rad]")
    ax.legend(fontsize=7, ncol=min(len(names), 7), loc="upper right")
    ax.set_title("Joint positions", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def _env() -> Environment:
    return Environment(
        loader=PackageLoader("ftaudit", "templates"),
        autoescape=select_autoescape(["html", "j2"], default=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )


def render_html(summary: dict[str, Any], figures: dict[str, str]) -> str:
    """The report page from the summary and the embedded figures."""
    return (
        _env()
        .get_template("report.html.j2")
        .render(s=summary, fig=figures, plot_points=PLOT_POINTS)
    )


def write_report(path: Path, summary: dict[str, Any], figures: dict[str, str]) -> None:
    """Write report.html atomically."""
    html = render_html(summary, figures)
    atomic_write(path, lambda p: write_text(p, html))
