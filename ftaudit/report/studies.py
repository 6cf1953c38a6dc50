"""The report's figures of the studies: joint-side observability and the minimum detectable
force over the log, the noise study (Allan deviation, PSD), the detectability sweep, and the
identification's held-out checks; each an SVG data URL (``svg``), every string from a log or a
config through ``text.figure_text``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ftaudit.detectability import Detectability, NoiseSweep
from ftaudit.noise import LayoutNoise
from ftaudit.observability import Observability
from ftaudit.report.decimate import Times
from ftaudit.report.svg import Figure
from ftaudit.text import figure_text

if TYPE_CHECKING:
    from ftaudit.identify import ChannelCheck, HeldOut


ISO_LEVELS = ((65.0, "face 65 N"), (140.0, "hand 140 N"), (220.0, "thigh 220 N"))  # ISO/TS 15066


def observability_figure(t_s: Times, obs: Observability, threshold_m: float) -> str:
    """Smallest singular value of the joint-side map per contact point over the log."""
    fig = Figure(1, 1, height=220, ylog=True)
    ax = fig[0, 0]
    ts = t_s[obs.idx]
    for j, link in enumerate(obs.links):
        ax.line(ts, np.maximum(obs.sigma_min[:, j], 1e-6), j, 1.1, label=figure_text(link))
    ax.hline(threshold_m, "k", 1.0, "--", label=f"blind below {threshold_m} m")
    ax.ylabel, ax.xlabel = "sigma_min(J_v^T) [m]", "time [s]"
    ax.title = "Joint-side observability of a force at each link (middle) and the EE"
    ax.legend("lower right", ncol=3)
    return fig.data_url()


def detectability_figure(t_s: Times, det: Detectability) -> str:
    """Minimum detectable EE force (worst direction) per layout with ISO/TS 15066 levels."""
    fig = Figure(1, 1, height=220, ylog=True)
    ax = fig[0, 0]
    ts = t_s[det.idx]
    for i, (layout, mdf) in enumerate(det.mdf.items()):
        ax.line(ts, np.where(np.isfinite(mdf), mdf, np.nan), i, 1.25, label=layout)
    for limit, name in ISO_LEVELS:
        ax.hline(limit, "0.5", 1.0, ":")
        ax.text(ts[0] if ts.size else 0.0, limit * 1.05, name, size=9, color="#4d4d4d")
    ax.ylabel, ax.xlabel = "min. detectable force [N]", "time [s]"
    ax.title = (
        f"Minimum detectable EE force, worst direction (P_D {det.detection_probability:g}, "
        f"contact of {det.window_s:g} s)"
    )
    ax.legend()
    return fig.data_url()


def allan_figure(study: LayoutNoise, title: str) -> str:
    """Overlapping Allan deviation and Welch PSD per channel on the longest static segment."""
    fig = Figure(1, 2, height=220, sharex=False, xlog=True, ylog=True)
    ax, axp = fig[0, 0], fig[0, 1]
    for k, c in enumerate(study.channels):
        ax.line(study.taus, study.adev[:, k], k, 1.1, label=f"{figure_text(c.channel)} [{c.unit}]")
        if study.psd_f.size > 1:
            axp.line(study.psd_f[1:], study.psd[1:, k], k, 0.75)
    ax.xlabel, ax.ylabel = "tau [s]", "Allan deviation [channel unit]"
    ax.title = f"{title}: overlapping Allan deviation (static segment)"
    ax.legend(ncol=2)
    axp.xlabel, axp.ylabel = "frequency [Hz]", "PSD [unit^2/Hz]"
    axp.title = "Welch power spectral density (same segment)"
    ax.grid = axp.grid = True
    return fig.data_url()


def sweep_figure(sweeps: dict[str, NoiseSweep]) -> str:
    """p95 minimum detectable EE force against the sensor-noise and model-error factors."""
    fig = Figure(1, 1, height=230, xlog=True, ylog=True)
    ax = fig[0, 0]
    colors = {"joints": "tab:blue", "base": "tab:orange"}
    target = None
    for layout, sw in sweeps.items():
        k = np.asarray(sw.factors, dtype=np.float64)
        c = colors.get(layout, "k")
        ax.line(k, sw.sensor_p95, c, 1.5, label=f"{layout}: sensor noise x factor")
        if np.any(sw.sigma_model > 0):
            ax.line(k, sw.model_p95, c, 1.25, "--", label=f"{layout}: model error x factor")
        if sw.required_factor is not None and 1e-3 < sw.required_factor < 1e3:
            ax.points([sw.required_factor], [sw.target_N], c, 7.0)
        target = sw.target_N
    if target is not None:
        ax.hline(target, "0.4", 1.1, ":", label=f"target {target:g} N (p95)")
    ax.vline(1.0, "0.7", 1.0)
    ax.xlabel = "factor on today's noise (1 = as measured)"
    ax.ylabel = "p95 min. detectable EE force [N]"
    ax.title = "Detectability versus noise (worst direction at the EE, p95 over the motion)"
    ax.legend("upper left")
    ax.grid = True
    return fig.data_url()


def fit_check_figure(checks: tuple[ChannelCheck, ...]) -> str:
    """Held-out residual RMS per channel before and after identification, in units of the
    channel's noise (log scale)."""
    names = [figure_text(c.channel) for c in checks]
    before = np.array([c.before / c.noise for c in checks])
    after = np.array([c.after / c.noise for c in checks])
    x = np.arange(len(checks), dtype=np.float64)
    longest = max((len(s) for s in names), default=0)
    fig = Figure(1, 1, height=200, ylog=True, bottom=int(min(longest, 30) * 3.2) + 24)
    ax = fig[0, 0]
    ax.bars(x - 0.2, before, 0.4, "tab:gray", label="before (given model)")
    ax.bars(x + 0.2, after, 0.4, "tab:blue", label="after (identified model)")
    ax.hline(1.0, "k", 1.0, label="sensor noise σ")
    ax.categories, ax.rotation = (x, names), 30.0
    ax.ylabel = "held-out RMS / σ"
    ax.title = "Model fit on held-out samples (cross-validation folds)"
    ax.legend()
    return fig.data_url()


def heldout_figure(held: HeldOut, groups: list[tuple[str, int]], channels: list[str]) -> str:
    """The held-out residuals (units of each channel's noise) over time, before and after
    identification, one column per sensor layout (groups: title and channel count)."""
    fig = Figure(2, len(groups), height=170)
    start = 0
    for j, (title, m) in enumerate(groups):
        for row, (label, e) in enumerate((("before", held.before), ("after", held.after))):
            ax = fig[row, j]
            for c in range(start, start + m):  # dots, no lines: logs and folds need no split
                ax.points(held.t_s, e[:, c], (c - start) % 10, 2.0, "dot", opacity=0.6,
                          label=figure_text(channels[c]))  # fmt: skip
            ax.hline(0.0, "k", 0.6)
            ax.ylabel = f"{label}: residual / σ"
            if row == 0:
                ax.title = f"{title}: held-out residuals"
                ax.legend("upper left", ncol=4)
        fig[1, j].xlabel = "time in log [s]"
        start += m
    return fig.data_url()
