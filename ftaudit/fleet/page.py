"""The fleet page (fleet.html): health trends per cell and sensor with their flags, and the ISO/TS
15066 verdict per cell.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ftaudit import __version__
from ftaudit.fleet.flags import (
    CHANGE_ALPHA,
    MIN_OUTLIER_SERIES,
    MIN_SEGMENT,
    OUTLIER_ALPHA,
    ROBUST_Z,
    FlagKind,
)
from ftaudit.fleet.table import LAYOUTS, Fleet, Metric, RowStatus, cell_verdicts, write_table
from ftaudit.outputs import OutputSet
from ftaudit.report.page import environment
from ftaudit.report.svg import Figure
from ftaudit.text import figure_text

TITLES = {"joints": "joint torque sensors", "base": "base F/T sensor"}


PANEL_TITLES = {"noise_std": "noise σ (static)", "bias": "bias (end of log)"}


def trend_figure(cell: str, layout: str, frame: pd.DataFrame, fl: Fleet) -> str:
    """Health trends of one cell's layout over its logs: noise σ and bias per channel (one
    panel per unit), the minimum detectable force (p95, median) against the ISO limit; flagged
    logs circled, change points as dashed lines."""
    ms = [
        m
        for m in fl.metrics
        if m.layout == layout and m.column in frame and frame[m.column].notna().any()
    ]
    panels: list[tuple[str, str, list[Metric]]] = []
    for kind in ("noise_std", "bias"):
        for unit in sorted({m.unit for m in ms if m.kind == kind}):
            sel = [m for m in ms if m.kind == kind and m.unit == unit]
            if kind == "noise_std" and not np.isfinite(frame[[m.column for m in sel]]).any(
                axis=None
            ):
                sel = [m for m in ms if m.kind == "sigma" and m.unit == unit]
                panels.append(("noise σ (filter, long-run)", unit, sel))
                continue
            panels.append((PANEL_TITLES[kind], unit, sel))
    panels.append(("min. detectable EE force", "N", [m for m in ms if m.kind == "mdf_p95_N"]))
    x = frame["t_start"].dt.tz_convert(None).to_numpy().astype("datetime64[ns]")
    x = x.astype(np.int64) * 1e-9  # s since 1970, UTC
    flagged = {(f.sha256, f.metric): f for f in fl.flags if f.cell == cell}
    fig = Figure(len(panels), 1, height=120, dates=True, bottom=90,
                 title=f"cell {figure_text(str(cell))}: {TITLES[layout]}")  # fmt: skip
    for ax, (title, unit, sel) in zip((row[0] for row in fig.panels), panels, strict=True):
        for i, m in enumerate(sel):
            y = frame[m.column].to_numpy(dtype=float)
            label = figure_text(m.channel) if m.channel else "p95"
            ax.line(x, y, i, 1.25, label=label)
            ax.points(x, y, i, 4.0)
            for j, sha in enumerate(frame["sha256"]):
                f = flagged.get((sha, m.column))
                if f is None:
                    continue
                if f.kind is FlagKind.CHANGE:
                    ax.vline(x[j], i, 1.25, "--")
                ax.points(x[j : j + 1], y[j : j + 1], "#cc0000", 11.0, hollow=True, width=1.9)
        if title.startswith("min."):
            med = frame[f"{layout}_mdf_median_N"].to_numpy(dtype=float)
            ax.line(x, med, len(sel), 1.25, ":", label="median")
            ax.points(x, med, len(sel), 4.0, "s")
            limit = frame["iso_limit_N"].min()
            if np.isfinite(limit):
                ax.hline(limit, "#cc0000", 1.25, label=f"ISO/TS 15066 {limit:g} N")
            ax.ylog = True  # a force well below the limit, and the limit, both readable
        ax.ylabel, ax.title, ax.title_left, ax.grid = f"[{unit}]", title, True, True
        ax.rotation = 30.0
        ax.legend("upper left", ncol=7)
    fig.panels[-1][0].xlabel = "log start (UTC)"
    return fig.data_url()


def figures(fl: Fleet) -> dict[str, dict[str, str]]:
    """Per cell and layout, the trend figure (SVG data URL)."""
    out: dict[str, dict[str, str]] = {}
    ok = fl.table[fl.table["status"] == "ok"]
    for cell, frame in ok.groupby("cell", sort=True):
        for layout in LAYOUTS:
            if frame.get(f"{layout}_mdf_p95_N") is None:
                continue
            present = frame[np.isfinite(frame[f"{layout}_mdf_p95_N"].to_numpy(dtype=float))]
            if len(present):
                out.setdefault(str(cell), {})[layout] = trend_figure(str(cell), layout, present, fl)
    return out


def _when(ts: Any) -> str:
    return "—" if ts is None or pd.isna(ts) else pd.Timestamp(ts).strftime("%Y-%m-%d %H:%M:%S")


def render_html(fl: Fleet, figs: dict[str, dict[str, str]]) -> str:
    """The fleet report page (self-contained; every string autoescaped)."""
    t = fl.table
    logs = []
    for r in t.to_dict("records"):
        folder = fl.fleet_dir / "logs" / str(r["sha256"])
        r["report"] = (
            f"logs/{r['sha256']}/report.html" if (folder / "report.html").is_file() else None
        )
        r["when"] = _when(r.get("t_start"))
        logs.append(r)
    return (
        environment()
        .get_template("fleet.html.j2")
        .render(
            fleet_dir=str(fl.fleet_dir),
            version=__version__,
            logs=logs,
            cells=cell_verdicts(fl),
            flags=[
                {**f.as_dict(), "when": _when(pd.Timestamp(f.t0_ns, unit="ns"))} for f in fl.flags
            ],
            failures=[r for r in logs if r["status"] != RowStatus.OK.value],
            figs=figs,
            when=_when,
            rule={
                "robust_z": ROBUST_Z,
                "alpha": CHANGE_ALPHA,
                "min_segment": MIN_SEGMENT,
                "min_outlier": MIN_OUTLIER_SERIES,
                "outlier_alpha": OUTLIER_ALPHA,
            },
            finite=lambda v: v is not None and isinstance(v, float | int) and np.isfinite(v),
        )
    )


def write_fleet(outputs: OutputSet, fl: Fleet) -> list[Path]:
    """Write fleet.parquet and fleet.html all or nothing."""
    from ftaudit.outputs import write_text

    html = render_html(fl, figures(fl))
    with outputs:
        outputs.stage("fleet.parquet", lambda p: write_table(p, fl.table))
        outputs.stage("fleet.html", lambda p: write_text(p, html))
        return outputs.commit()
