"""The report's figures of time series: the motion, the model fit, the filters' external
effect and bias, the detection statistic with the NIS, and the robot's own estimate; long series
decimated to one min/max bucket per pixel across the plot (``decimate``), every string from a
log or a config through ``text.figure_text``, each figure an SVG data URL (``svg``)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ftaudit import kernels
from ftaudit.detect import LayoutFilter
from ftaudit.report.decimate import Times, decimate_columns, decimate_minmax, row_slices
from ftaudit.report.svg import Figure, Panel, plot_width
from ftaudit.residuals import Layout
from ftaudit.text import figure_text
from ftaudit.vendor_estimate import VendorComparison

NIS_CHUNK = 1 << 18  # samples of filter outputs recomputed at a time for the NIS series


MAX_SHADED_EVENTS = 300


@dataclass(frozen=True)
class FitSeries:
    """A layout's measured, expected and residual series decimated for :func:`draw_fit`:
    tt (2 buckets,) s and meas, pred, res (2 buckets, m) in the channels' units."""

    tt: np.ndarray
    meas: np.ndarray
    pred: np.ndarray
    res: np.ndarray
    channels: tuple[str, ...]
    units: tuple[str, ...]


def fit_series(t_s: Times, layout: Layout) -> FitSeries:
    """The decimated series of a layout's fit figure (its samples outside ``valid`` as NaN),
    a bucket per pixel across its half-width plots."""
    meas, pred, res = (
        decimate_columns(t_s, rows, layout.valid, buckets=plot_width(2))
        for rows in (row_slices(layout.meas), layout.pred_rows, row_slices(layout.res))
    )
    return FitSeries(meas[0], meas[1], pred[1], res[1], layout.channels, layout.units)


def draw_fit(s: FitSeries, title: str) -> str:
    """Measured against expected, and the residual, per channel."""
    m = len(s.channels)
    fig = Figure(m, 2, height=96)
    for k, (ch, unit) in enumerate(zip(s.channels, s.units, strict=True)):
        ax, axr = fig[k, 0], fig[k, 1]
        ax.line(s.tt, s.meas[:, k], "tab:blue", 0.9, label="measured")
        ax.line(s.tt, s.pred[:, k], "tab:orange", 0.9, label="expected (model)")
        axr.line(s.tt, s.res[:, k], "tab:red", 0.9)
        ax.ylabel = f"{figure_text(ch)}\n[{unit}]"
        axr.ylabel = f"residual [{unit}]"
        if k == 0:
            ax.legend()
            ax.title = f"{title}: measured vs expected"
            axr.title = f"{title}: residual"
    fig[m - 1, 0].xlabel = fig[m - 1, 1].xlabel = "time [s]"
    return fig.data_url()


def draw_motion(tt: np.ndarray, yy: np.ndarray, names: tuple[str, ...]) -> str:
    """Joint positions (decimated: tt (2 buckets,) s, yy (2 buckets, dof) rad)."""
    fig = Figure(1, 1, height=200)
    ax = fig[0, 0]
    for k, name in enumerate(names):
        ax.line(tt, yy[:, k], k, 1.0, label=figure_text(name))
    ax.xlabel, ax.ylabel, ax.title = "time [s]", "q [rad]", "Joint positions"
    ax.legend(ncol=min(len(names), 7))
    return fig.data_url()


def _shade(ax: Panel, spans: list[tuple[float, float]]) -> None:
    ax.vspans(spans[:MAX_SHADED_EVENTS])


def external_figure(
    tt: np.ndarray, e: np.ndarray, f: LayoutFilter, spans: list[tuple[float, float]], title: str
) -> str:
    """The filtered external effect per channel (decimated: tt, e (2 buckets, m)), events
    shaded."""
    m = len(f.layout.channels)
    fig = Figure(m, 1, height=78)
    for k, (ch, unit) in enumerate(zip(f.layout.channels, f.layout.units, strict=True)):
        ax = fig[k, 0]
        ax.line(tt, e[:, k], "tab:purple", 1.0)
        _shade(ax, spans)
        ax.ylabel = f"{figure_text(ch)}\n[{unit}]"
    fig[0, 0].title = f"{title}: filtered external effect (events shaded)"
    fig[m - 1, 0].xlabel = "time [s]"
    return fig.data_url()


def bias_figure(
    tt: np.ndarray, lo: np.ndarray, hi: np.ndarray, b: np.ndarray, f: LayoutFilter, title: str
) -> str:
    """Bias estimate with its 2-sigma band per channel (decimated: tt, and lo, hi, b (2 buckets,
    m): b - 2 sd, b + 2 sd and b)."""
    m = len(f.layout.channels)
    fig = Figure(m, 1, height=70)
    for k, (ch, unit) in enumerate(zip(f.layout.channels, f.layout.units, strict=True)):
        ax = fig[k, 0]
        ax.band(tt, lo[:, k], hi[:, k], "tab:green", 0.2)
        ax.line(tt, b[:, k], "tab:green", 1.0)
        ax.ylabel = f"{figure_text(ch)}\n[{unit}]"
    fig[0, 0].title = f"{title}: estimated bias (with drift), 2-sigma band"
    fig[m - 1, 0].xlabel = "time [s]"
    return fig.data_url()


def filter_figures(
    t_s: Times,
    f: LayoutFilter,
    spans: list[tuple[float, float]],
    title: str,
    mask: np.ndarray | None = None,
) -> tuple[dict[str, str], tuple[np.ndarray, int, int] | None]:
    """The external-effect and bias figures of one layout's filter, and with the event ``mask``
    its :func:`nis_series` too, from one recomputation of its outputs (a slice at a time)."""
    dt = float(f.run.dt)
    n = max(1, round(1.0 / dt))
    nis = np.empty(f.run.samples) if mask is not None else None
    valid = np.ascontiguousarray(f.layout.valid, dtype=bool)
    names = ("e", "b", "var_b", "nu", "S") if nis is not None else ("e", "b", "var_b")

    def rows(a: int, b: int) -> list[np.ndarray]:
        out = f.run.outputs(names, a, b)
        # the external effect is NaN where the layout is not valid; the bias band everywhere
        e, lo, hi = (np.empty_like(out["e"]) for _ in range(3))
        nu, S = (out["nu"], out["S"]) if nis is not None else (out["e"], out["e"])
        kernels.filter_bands(
            out["e"], out["b"], out["var_b"], nu, S, valid[a:b], e, lo, hi,
            nis[a:b] if nis is not None else np.empty(0),
        )  # fmt: skip
        return [e, lo, hi, out["b"]]

    m = len(f.layout.channels)
    tt, yy = decimate_columns(t_s, rows, buckets=plot_width())
    e, lo, hi, b = (yy[:, i * m : (i + 1) * m] for i in range(4))
    figures = {
        f"ext_{f.name}": external_figure(tt, e, f, spans, title),
        f"bias_{f.name}": bias_figure(tt, lo, hi, b, f, title),
    }
    if nis is None or mask is None:
        return figures, None
    step = n * max(1, NIS_CHUNK // n)  # whole seconds at a time: each second's mean is its own
    means = [_second_means(nis[a : a + step], mask[a : a + step], n)
             for a in range(0, (nis.size // n) * n, step)]  # fmt: skip
    return figures, (np.concatenate(means) if means else np.array([]), n, m)


def _second_means(nis: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    """Means of the per-sample NIS over blocks of n samples, contact-free and finite ones only
    (NaN where there are none)."""
    nb = nis.size // n
    x = np.where(mask[: nb * n] | ~np.isfinite(nis[: nb * n]), np.nan, nis[: nb * n])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmean(x.reshape(-1, n), axis=1))


def _column_rows(s: np.ndarray) -> Callable[[int, int], np.ndarray]:
    """``rows(a, b)`` of a series (M,) (an array, or rows read as they are sliced) as (b - a, 1)."""
    return lambda a, b: np.asarray(s[a:b])[:, None]


def detection_figure(
    t_s: Times,
    statistic: dict[str, np.ndarray],
    nis: dict[str, tuple[np.ndarray, int, int]],
    spans: list[tuple[float, float]],
) -> str:
    """Detection statistic (largest T_w / alarm level; alarm at 1) and 1 s means of block NIS."""
    fig = Figure(2, 1, height=150)
    ax, ax2 = fig[0, 0], fig[1, 0]
    ax.ylog = True
    for i, (name, s) in enumerate(statistic.items()):
        tt, yy = decimate_columns(t_s, _column_rows(s), buckets=fig.plot_width)
        yy = np.maximum(yy, 1e-3)  # max(min, c) = min(max(x, c)): the same points, clipped
        ax.line(tt, yy[:, 0], i, 0.9, label=figure_text(name))
    ax.hline(1.0, "k", 1.0, "--", label="alarm level")
    _shade(ax, spans)
    ax.ylabel = "max_w T_w / alarm"
    ax.legend()
    ax.title = "Detection statistic (multi-scale GLR on innovations)"
    shown = {name: x for name, x in nis.items() if x[0].size}  # a log under 1 s has no mean
    if not shown:
        ax2.text(0.5, 0.5, "no 1 s NIS means: the log is shorter than 1 s", axes=True,
                 anchor="middle")  # fmt: skip
    for i, (name, (means, n, dof)) in enumerate(shown.items()):
        # each second's mean held over its samples (a step per second, not a point per sample)
        edges = np.minimum(np.arange(means.size + 1) * n, t_s.size - 1)
        ax2.line(t_s[edges], np.append(means, means[-1:]), i, 1.0, step=True,
                 label=f"{figure_text(name)} (expected {dof})")  # fmt: skip
        ax2.hline(dof, i, 0.75, ":")
    _shade(ax2, spans)
    ax2.ylabel = "NIS, 1 s mean\n(contact-free)"
    ax2.xlabel = "time [s]"
    if shown:
        ax2.legend()
    return fig.data_url()


def nis_series(f: LayoutFilter, mask: np.ndarray, dt: float) -> tuple[np.ndarray, int, int]:
    """1 s means of the per-sample NIS over contact-free samples (NaN where there are none),
    the samples per mean and the layout's channels (the NIS's expected value); the filter's nu
    and S are recomputed a few seconds at a time. The plain form: the report makes the series
    beside the filter figures (:func:`filter_figures`), from their recomputation."""
    m = len(f.layout.channels)
    n = max(1, round(1.0 / dt))
    nb = f.run.samples // n
    if nb == 0:
        return np.array([]), n, m
    chunk = n * max(1, NIS_CHUNK // n)
    means = []
    for a in range(0, nb * n, chunk):
        b = min(a + chunk, nb * n)
        out = f.run.outputs(("nu", "S"), a, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            nis = np.sum(out["nu"] ** 2 / out["S"], axis=1)
        means.append(_second_means(nis, mask[a:b], n))
    return np.concatenate(means), n, m


def vendor_figure(c: VendorComparison, spans: list[tuple[float, float]]) -> str:
    """Both external torque estimates of the joint with the largest RMS difference over time
    (decimated), ftaudit's events shaded, the robot's threshold on that joint dashed."""
    assert c.worst is not None
    ch = c.channels[c.worst]
    fig = Figure(1, 1, height=220)
    ax = fig[0, 0]
    for y, label, color in ((c.robot, f"robot ({c.vendor}) tau_ext_hat", "tab:orange"),
                            (c.ftaudit, "ftaudit e", "tab:purple")):  # fmt: skip
        tt, yy = decimate_minmax(c.t_s, y, buckets=fig.plot_width)
        ax.line(tt, yy, color, 1.0, label=figure_text(label))
    thr = c.thresholds[c.worst]
    if np.isfinite(thr):
        for sign in (1, -1):
            ax.hline(sign * thr, "0.4", 1.0, "--")
    _shade(ax, spans)
    ax.ylabel = f"{figure_text(ch)} [N m]"
    ax.xlabel = "time [s]"
    ax.title = (
        f"External torque on {figure_text(ch)}: ftaudit against the robot's own estimate "
        "(ftaudit's events shaded, the robot's threshold dashed)"
    )
    ax.legend()
    return fig.data_url()
