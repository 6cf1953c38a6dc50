"""One block's rows of the joint grid and of the F/T readings on it, from the block's samples
with their margin: the whole-log alignment's numbers for those rows (``ftaudit.align``'s
kernels, on the stamps the survey judged), where the block's samples reach far enough.

Interpolation is a function of the two samples either side of a grid time, and the
acceleration's Savitzky-Golay derivative of the ``w`` rows about a row, so that rows
``lo..hi-1`` made from samples spanning them are exact, and their derivative exact on the
rows ``w // 2`` inside (at the grid's ends, the fits of its first and last window).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import align, kernels, numerics
from ftaudit.config import AlignmentConfig, TimeSource
from ftaudit.records import JointStream, WrenchStream
from ftaudit.streamed.survey import JointSurvey, StreamSurvey


@dataclass(frozen=True)
class BlockRows:
    """Grid rows ``lo..hi-1``: times (int64 ns), q, v, a (rad, rad/s, rad/s^2), tau (N m, or
    None) as (n, dof), and validity (the survey's)."""

    lo: int
    hi: int
    t_ns: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray | None
    valid: np.ndarray


def kept(t: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The usable samples' stamps in time order and their rows: ``align.analyse_stamps``'s
    rule (sorted, a stamp equal to the one before dropped, rows ``bad`` dropped)."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = ts[1:] != ts[:-1]
    keep &= ~bad[order]
    return np.asarray(ts[keep]), np.asarray(order[keep])


def _stamps(log_ns: np.ndarray, header_ns: np.ndarray, source: TimeSource) -> np.ndarray:
    return header_ns if source is TimeSource.HEADER else log_ns


def joint_rows(
    js: JointStream, idx: np.ndarray, sv: JointSurvey, lo: int, hi: int, cfg: AlignmentConfig
) -> BlockRows:
    """Rows lo..hi-1 of the joint grid from the block's samples ``js`` (``align.align_joints``'s
    numbers on the rows the samples span, their derivatives on the rows ``w // 2`` inside)."""
    fin = [np.isfinite(x[:, idx]).all(axis=1) for x in (js.position, js.velocity, js.effort)]
    bad = ~fin[0]
    if sv.has_v:
        bad |= ~fin[1]
    if sv.has_tau:
        bad |= ~fin[2]
    ts, rows = kept(_stamps(js.log_ns, js.header_ns, sv.stream.source), bad)
    t = sv.times(lo, hi)
    period = sv.period_ns

    def interp(values: np.ndarray) -> np.ndarray:
        return align.interp_rows(ts, values, rows, idx, t)

    w, p, dt = sv.accel_window, cfg.accel_polyorder, period * 1e-9
    start, end = lo == 0, hi == sv.rows
    q = interp(js.position)
    if sv.has_v:
        v = interp(js.velocity)
        a = savgol_rows(v, w, p, 1, dt, start, end)
    else:
        v = savgol_rows(q, w, p, 1, dt, start, end)
        a = savgol_rows(q, w, p, 2, dt, start, end)
    tau = interp(js.effort) if sv.has_tau else None
    return BlockRows(lo, hi, t, q, v, a, tau, sv.valid[lo:hi])


def savgol_rows(
    x: np.ndarray, w: int, polyorder: int, deriv: int, dt: float, start: bool, end: bool
) -> np.ndarray:
    """``align``'s Savitzky-Golay derivative of rows of the grid: the interior correlation,
    and at the grid's first (``start``) or last (``end``) rows the fit of its first or last
    window; rows within ``w // 2`` of a block edge that is not the grid's are not the grid's."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    fw = np.ascontiguousarray(numerics.savgol_coeffs(w, polyorder, deriv, dt)[::-1])
    out = np.full_like(x, np.nan)  # the kernel leaves the w // 2 rows at each end
    kernels.correlate_columns(x, fw, kernels.correlation_symmetry(fw), out)
    half, M = w // 2, x.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        if start:
            out[:half] = numerics.savgol_edge(x[:w], polyorder, deriv, dt, 0, half)
        if end:
            out[M - half :] = numerics.savgol_edge(x[M - w :], polyorder, deriv, dt, w - half, w)
    return out


def shift_rows(x: np.ndarray, lo: int, rows: int, lag_s: float, period_s: float) -> None:
    """``velocity_lag.shifted`` on grid rows lo.. of a grid of ``rows`` rows, in place: the
    grid's numbers on the rows whose shifted position and the row after it lie in the block."""
    M = x.shape[0]
    if lag_s == 0.0 or rows < 2:
        return
    pos = np.clip(np.arange(lo, lo + M) + lag_s / period_s, 0, rows - 1)
    i = np.minimum(np.floor(pos).astype(np.int64), rows - 2)
    f = pos - i
    i = np.clip(i - lo, 0, M - 2)  # rows whose neighbours lie outside are not the grid's
    for c in range(x.shape[1]):
        col = x[:, c].copy()
        x[:, c] = (1 - f) * col[i] + f * col[i + 1]


def wrench_at(
    ws: WrenchStream, ft: StreamSurvey, t: np.ndarray, cfg: AlignmentConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The F/T readings interpolated at the (F/T clock) times t and where they are valid
    (``align.resample_wrench``'s numbers where the block's samples span t)."""
    bad = ~np.isfinite(ws.wrench).all(axis=1)
    ts, rows = kept(_stamps(ws.log_ns, ws.header_ns, ft.source), bad)
    period = 1e9 / ft.timing.rate_hz
    valid = align.interval_valid(ts, t, cfg.gap_factor * period)
    out = align.interp_rows(ts, ws.wrench, rows, np.arange(6), t)
    return out, valid
