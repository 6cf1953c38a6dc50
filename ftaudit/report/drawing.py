"""The report's figures, drawn: long series decimated to at most ``PLOT_POINTS`` buckets
keeping each bucket's minimum and maximum (spikes survive; the report states the decimation),
every string from a log or a config through ``text.figure_text``, each figure a PNG data URL."""

from __future__ import annotations

import base64
import io
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ftaudit import kernels
from ftaudit.detect import LayoutFilter
from ftaudit.detectability import Detectability, NoiseSweep
from ftaudit.noise import LayoutNoise
from ftaudit.observability import Observability
from ftaudit.residuals import Layout
from ftaudit.text import figure_text
from ftaudit.vendor_estimate import VendorComparison

if TYPE_CHECKING:
    from ftaudit.identify import ChannelCheck, HeldOut


PLOT_POINTS = 2000


# the figures are made at the resolution they are saved at: tight_layout then measures the texts
# at that resolution and the drawing reuses its measurements (matplotlib caches text layouts per
# dpi); made at the default 100 dpi and saved at 90, every text was laid out twice (a fifth of
# the figures' CPU time)
DPI = 90


PLOT_CHUNK = 1 << 17  # samples of a series made at a time for decimation


NIS_CHUNK = 1 << 18  # samples of filter outputs recomputed at a time for the NIS series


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


def decimate_columns(
    t: np.ndarray,
    rows: Callable[[int, int], np.ndarray | list[np.ndarray]],
    valid: np.ndarray | None = None,
    buckets: int = PLOT_POINTS,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decimate_minmax` of every column of a long (n, m) series that ``rows(a, b)``
    makes a slice at a time (rows a..b-1, whole buckets of about PLOT_CHUNK samples; a view
    costs nothing; or a list of such slices, whose columns follow each other), with the samples
    where ``valid`` is False as NaN: the same points (``kernels.bucket_minmax``), without a
    masked copy or the series of the whole log in memory. Returns tt (2 buckets,) and
    yy (2 buckets, m), or t and the (masked) series when short."""
    n = t.size
    ok = np.ones(n, dtype=bool) if valid is None else np.ascontiguousarray(valid, dtype=bool)

    def parts(a: int, b: int) -> list[np.ndarray]:
        y = rows(a, b)
        return [np.asarray(p, dtype=np.float64) for p in (y if isinstance(y, list) else [y])]

    if n <= 2 * buckets:
        return t, _masked(np.hstack(parts(0, n)), ok)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    step = max(1, buckets * PLOT_CHUNK // n)
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    for i in range(0, buckets, step):
        j = min(i + step, buckets)
        a, b = int(edges[i]), int(edges[j])
        ys = parts(a, b)
        m = sum(y.shape[1] for y in ys)
        lo.append(np.empty((j - i, m)))
        hi.append(np.empty((j - i, m)))
        c = 0
        for y in ys:
            w = y.shape[1]
            kernels.bucket_minmax(y, ok[a:b], edges[i : j + 1] - a, lo[-1][:, c : c + w],
                                  hi[-1][:, c : c + w])  # fmt: skip
            c += w
    tt = np.repeat(t[edges[:-1]], 2)
    yy = np.stack([np.concatenate(lo), np.concatenate(hi)], axis=1).reshape(2 * buckets, -1)
    return tt, yy


def row_slices(x: np.ndarray) -> Callable[[int, int], np.ndarray]:
    """``rows(a, b)`` of an array in memory: its rows a..b-1 as a view."""
    return lambda a, b: x[a:b]


def png(fig: Any, dpi: int = DPI, tight: bool = False) -> str:
    """The figure as a PNG data URL (its layout already made by tight_layout: a second layout
    pass for bbox_inches='tight' would cost a third of the rendering; ``tight`` makes it)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **({"bbox_inches": "tight"} if tight else {}))
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _masked(y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return np.where(valid if y.ndim == 1 else valid[:, None], y, np.nan)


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


def fit_series(t_s: np.ndarray, layout: Layout) -> FitSeries:
    """The decimated series of a layout's fit figure (its samples outside ``valid`` as NaN)."""
    meas, pred, res = (
        decimate_columns(t_s, rows, layout.valid)
        for rows in (row_slices(layout.meas), layout.pred_rows, row_slices(layout.res))
    )
    return FitSeries(meas[0], meas[1], pred[1], res[1], layout.channels, layout.units)


def draw_fit(s: FitSeries, title: str) -> str:
    """Measured against expected, and the residual, per channel."""
    m = len(s.channels)
    fig, axes = plt.subplots(m, 2, dpi=DPI, figsize=(11, 1.6 * m + 0.6), squeeze=False, sharex=True)
    for k, (ch, unit) in enumerate(zip(s.channels, s.units, strict=True)):
        ax, axr = axes[k]
        ax.plot(s.tt, s.meas[:, k], lw=0.7, color="tab:blue", label="measured")
        ax.plot(s.tt, s.pred[:, k], lw=0.7, color="tab:orange", label="expected (model)")
        axr.plot(s.tt, s.res[:, k], lw=0.7, color="tab:red")
        ax.set_ylabel(f"{figure_text(ch)}\n[{unit}]", fontsize=8)
        axr.set_ylabel(f"residual [{unit}]", fontsize=8)
        if k == 0:
            ax.legend(fontsize=7, loc="upper right")
            ax.set_title(f"{title}: measured vs expected", fontsize=9)
            axr.set_title(f"{title}: residual", fontsize=9)
    axes[-1][0].set_xlabel("time [s]")
    axes[-1][1].set_xlabel("time [s]")
    fig.tight_layout()
    return png(fig)


def draw_motion(tt: np.ndarray, yy: np.ndarray, names: tuple[str, ...]) -> str:
    """Joint positions (decimated: tt (2 buckets,) s, yy (2 buckets, dof) rad)."""
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3))
    for k, name in enumerate(names):
        ax.plot(tt, yy[:, k], lw=0.8, label=figure_text(name))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("q [rad]")
    ax.legend(fontsize=7, ncol=min(len(names), 7), loc="upper right")
    ax.set_title("Joint positions", fontsize=9)
    fig.tight_layout()
    return png(fig)


MAX_SHADED_EVENTS = 300


def _shade(ax: Any, spans: list[tuple[float, float]]) -> None:
    for s, e in spans[:MAX_SHADED_EVENTS]:
        ax.axvspan(s, e, color="tab:red", alpha=0.15, lw=0)


def external_figure(
    tt: np.ndarray, e: np.ndarray, f: LayoutFilter, spans: list[tuple[float, float]], title: str
) -> str:
    """The filtered external effect per channel (decimated: tt, e (2 buckets, m)), events
    shaded."""
    m = len(f.layout.channels)
    fig, axes = plt.subplots(
        m, 1, dpi=DPI, figsize=(11, 1.25 * m + 0.6), squeeze=False, sharex=True
    )
    for k, (ch, unit) in enumerate(zip(f.layout.channels, f.layout.units, strict=True)):
        ax = axes[k][0]
        ax.plot(tt, e[:, k], lw=0.8, color="tab:purple")
        _shade(ax, spans)
        ax.set_ylabel(f"{figure_text(ch)}\n[{unit}]", fontsize=8)
    axes[0][0].set_title(f"{title}: filtered external effect (events shaded)", fontsize=9)
    axes[-1][0].set_xlabel("time [s]")
    fig.tight_layout()
    return png(fig)


def bias_figure(
    tt: np.ndarray, lo: np.ndarray, hi: np.ndarray, b: np.ndarray, f: LayoutFilter, title: str
) -> str:
    """Bias estimate with its 2-sigma band per channel (decimated: tt, and lo, hi, b (2 buckets,
    m): b - 2 sd, b + 2 sd and b)."""
    m = len(f.layout.channels)
    fig, axes = plt.subplots(m, 1, dpi=DPI, figsize=(11, 1.1 * m + 0.6), squeeze=False, sharex=True)
    for k, (ch, unit) in enumerate(zip(f.layout.channels, f.layout.units, strict=True)):
        ax = axes[k][0]
        ax.fill_between(tt, lo[:, k], hi[:, k], color="tab:green", alpha=0.2, lw=0)
        ax.plot(tt, b[:, k], lw=0.8, color="tab:green")
        ax.set_ylabel(f"{figure_text(ch)}\n[{unit}]", fontsize=8)
    axes[0][0].set_title(f"{title}: estimated bias (with drift), 2-sigma band", fontsize=9)
    axes[-1][0].set_xlabel("time [s]")
    fig.tight_layout()
    return png(fig)


def filter_figures(
    t_s: np.ndarray,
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
    tt, yy = decimate_columns(t_s, rows)
    e, lo, hi, b = (yy[:, i * m : (i + 1) * m] for i in range(4))
    figures = {
        f"ext_{f.name}": external_figure(tt, e, f, spans, title),
        f"bias_{f.name}": bias_figure(tt, lo, hi, b, f, title),
    }
    if nis is None or mask is None:
        return figures, None
    return figures, (_second_means(nis, mask, n), n, m)


def _second_means(nis: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    """Means of the per-sample NIS over blocks of n samples, contact-free and finite ones only
    (NaN where there are none)."""
    nb = nis.size // n
    x = np.where(mask[: nb * n] | ~np.isfinite(nis[: nb * n]), np.nan, nis[: nb * n])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmean(x.reshape(-1, n), axis=1))


def detection_figure(
    t_s: np.ndarray,
    statistic: dict[str, np.ndarray],
    nis: dict[str, tuple[np.ndarray, int, int]],
    spans: list[tuple[float, float]],
) -> str:
    """Detection statistic (largest T_w / alarm level; alarm at 1) and 1 s means of block NIS."""
    fig, (ax, ax2) = plt.subplots(2, 1, dpi=DPI, figsize=(11, 4.8), sharex=True)
    for name, s in statistic.items():
        tt, yy = decimate_columns(t_s, row_slices(s[:, None]))
        yy = np.maximum(yy, 1e-3)  # max(min, c) = min(max(x, c)): the same points, clipped
        ax.semilogy(tt, yy[:, 0], lw=0.7, label=figure_text(name))
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="alarm level")
    _shade(ax, spans)
    ax.set_ylabel("max_w T_w / alarm", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Detection statistic (multi-scale GLR on innovations)", fontsize=9)
    shown = {name: x for name, x in nis.items() if x[0].size}  # a log under 1 s has no mean
    if not shown:
        ax2.text(0.5, 0.5, "no 1 s NIS means: the log is shorter than 1 s",
                 transform=ax2.transAxes, ha="center", va="center", fontsize=8)  # fmt: skip
    for name, (means, n, dof) in shown.items():
        # each second's mean held over its samples (a step per second, not a point per sample)
        edges = np.minimum(np.arange(means.size + 1) * n, t_s.size - 1)
        line = ax2.step(
            t_s[edges], np.append(means, means[-1:]), where="post", lw=0.8,
            label=f"{figure_text(name)} (expected {dof})",
        )  # fmt: skip
        ax2.axhline(dof, color=line[0].get_color(), lw=0.6, ls=":")
    _shade(ax2, spans)
    ax2.set_ylabel("NIS, 1 s mean\n(contact-free)", fontsize=8)
    ax2.set_xlabel("time [s]")
    if shown:
        ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return png(fig)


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


def observability_figure(t_s: np.ndarray, obs: Observability, threshold_m: float) -> str:
    """Smallest singular value of the joint-side map per contact point over the log."""
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3.4))
    ts = t_s[obs.idx]
    for j, link in enumerate(obs.links):
        ax.semilogy(ts, np.maximum(obs.sigma_min[:, j], 1e-6), lw=0.9, label=figure_text(link))
    ax.axhline(threshold_m, color="k", ls="--", lw=0.8, label=f"blind below {threshold_m} m")
    ax.set_ylabel("sigma_min(J_v^T) [m]")
    ax.set_xlabel("time [s]")
    ax.set_title("Joint-side observability of a force at each link (middle) and the EE", fontsize=9)
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    fig.tight_layout()
    return png(fig)


def detectability_figure(t_s: np.ndarray, det: Detectability) -> str:
    """Minimum detectable EE force (worst direction) per layout with ISO/TS 15066 levels."""
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3.4))
    ts = t_s[det.idx]
    for layout, mdf in det.mdf.items():
        ax.semilogy(ts, np.where(np.isfinite(mdf), mdf, np.nan), lw=1.0, label=layout)
    for limit, name in ((65.0, "face 65 N"), (140.0, "hand 140 N"), (220.0, "thigh 220 N")):
        ax.axhline(limit, color="0.5", ls=":", lw=0.8)
        ax.text(ts[0] if ts.size else 0, limit * 1.05, name, fontsize=7, color="0.3")
    ax.set_ylabel("min. detectable force [N]")
    ax.set_xlabel("time [s]")
    ax.set_title(
        f"Minimum detectable EE force, worst direction (P_D {det.detection_probability:g}, "
        f"contact of {det.window_s:g} s)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return png(fig)


def vendor_figure(c: VendorComparison, spans: list[tuple[float, float]]) -> str:
    """Both external torque estimates of the joint with the largest RMS difference over time
    (decimated), ftaudit's events shaded, the robot's threshold on that joint dashed."""
    assert c.worst is not None
    ch = c.channels[c.worst]
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3.4))
    for y, label, color in ((c.robot, f"robot ({c.vendor}) tau_ext_hat", "tab:orange"),
                            (c.ftaudit, "ftaudit e", "tab:purple")):  # fmt: skip
        tt, yy = decimate_minmax(c.t_s, y)
        ax.plot(tt, yy, lw=0.8, color=color, label=figure_text(label))
    thr = c.thresholds[c.worst]
    if np.isfinite(thr):
        for sign in (1, -1):
            ax.axhline(sign * thr, color="0.4", ls="--", lw=0.8)
    _shade(ax, spans)
    ax.set_ylabel(f"{figure_text(ch)} [N m]")
    ax.set_xlabel("time [s]")
    ax.set_title(
        f"External torque on {figure_text(ch)}: ftaudit against the robot's own estimate "
        "(ftaudit's events shaded, the robot's threshold dashed)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return png(fig)


def allan_figure(study: LayoutNoise, title: str) -> str:
    """Overlapping Allan deviation and Welch PSD per channel on the longest static segment."""
    fig, (ax, axp) = plt.subplots(1, 2, dpi=DPI, figsize=(11, 3.4))
    for k, c in enumerate(study.channels):
        label = f"{figure_text(c.channel)} [{c.unit}]"
        ax.loglog(study.taus, study.adev[:, k], lw=0.9, label=label)
        if study.psd_f.size > 1:
            axp.loglog(study.psd_f[1:], study.psd[1:, k], lw=0.6)
    ax.set_xlabel("tau [s]")
    ax.set_ylabel("Allan deviation [channel unit]")
    ax.set_title(f"{title}: overlapping Allan deviation (static segment)", fontsize=9)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.grid(True, which="both", lw=0.3)
    axp.set_xlabel("frequency [Hz]")
    axp.set_ylabel("PSD [unit^2/Hz]")
    axp.set_title("Welch power spectral density (same segment)", fontsize=9)
    axp.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    return png(fig)


def sweep_figure(sweeps: dict[str, NoiseSweep]) -> str:
    """p95 minimum detectable EE force against the sensor-noise and model-error factors."""
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3.6))
    colors = {"joints": "tab:blue", "base": "tab:orange"}
    target = None
    for layout, sw in sweeps.items():
        k = np.asarray(sw.factors)
        c = colors.get(layout, "k")
        ax.loglog(k, sw.sensor_p95, color=c, lw=1.2, label=f"{layout}: sensor noise x factor")
        if np.any(sw.sigma_model > 0):
            ax.loglog(
                k, sw.model_p95, color=c, ls="--", lw=1.0, label=f"{layout}: model error x factor"
            )
        if sw.required_factor is not None and 1e-3 < sw.required_factor < 1e3:
            ax.plot([sw.required_factor], [sw.target_N], "o", color=c)
        target = sw.target_N
    if target is not None:
        ax.axhline(target, color="0.4", ls=":", lw=0.9, label=f"target {target:g} N (p95)")
    ax.axvline(1.0, color="0.7", lw=0.8)
    ax.set_xlabel("factor on today's noise (1 = as measured)")
    ax.set_ylabel("p95 min. detectable EE force [N]")
    ax.set_title(
        "Detectability versus noise (worst direction at the EE, p95 over the motion)", fontsize=9
    )
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    return png(fig)


def fit_check_figure(checks: tuple[ChannelCheck, ...]) -> str:
    """Held-out residual RMS per channel before and after identification, in units of the
    channel's noise (log scale)."""
    names = [figure_text(c.channel) for c in checks]
    before = np.array([c.before / c.noise for c in checks])
    after = np.array([c.after / c.noise for c in checks])
    x = np.arange(len(checks))
    fig, ax = plt.subplots(dpi=DPI, figsize=(11, 3.4))
    ax.bar(x - 0.2, before, 0.4, color="tab:gray", label="before (given model)")
    ax.bar(x + 0.2, after, 0.4, color="tab:blue", label="after (identified model)")
    ax.axhline(1.0, color="k", lw=0.8, label="sensor noise σ")
    ax.set_yscale("log")
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("held-out RMS / σ")
    ax.set_title("Model fit on held-out samples (cross-validation folds)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return png(fig)


def heldout_figure(held: HeldOut, groups: list[tuple[str, int]], channels: list[str]) -> str:
    """The held-out residuals (units of each channel's noise) over time, before and after
    identification, one column per sensor layout (groups: title and channel count)."""
    fig, axes = plt.subplots(2, len(groups), dpi=DPI, figsize=(11, 5.0), squeeze=False, sharex=True)
    start = 0
    for j, (title, m) in enumerate(groups):
        for row, (label, e) in enumerate((("before", held.before), ("after", held.after))):
            ax = axes[row][j]
            for c in range(start, start + m):  # points, no lines: logs and folds need no split
                ax.plot(held.t_s, e[:, c], ".", ms=1.0, alpha=0.6, color=f"C{(c - start) % 10}",
                        label=figure_text(channels[c]))  # fmt: skip
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{label}: residual / σ", fontsize=8)
            if row == 0:
                ax.set_title(f"{title}: held-out residuals", fontsize=9)
                ax.legend(fontsize=6, markerscale=8, ncol=4, loc="upper left")
        axes[-1][j].set_xlabel("time in log [s]")
        start += m
    fig.tight_layout()
    return png(fig)
