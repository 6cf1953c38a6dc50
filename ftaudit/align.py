"""Alignment: one uniform time grid for all streams, stamp health, clock offset, accelerations.

The grid is the joint stream's clock: uniform at its nominal period (median of positive stamp
differences, whole ns), from its first to its last stamp. Streams are linearly interpolated onto it;
a grid sample is *valid* only when every stream it draws from has real samples around it (no gap
longer than ``gap_factor`` nominal periods, no NaN). Invalid samples stay in the arrays (masked),
so nothing is dropped without being counted.

Accelerations are estimated with a centred Savitzky-Golay derivative: a
least-squares polynomial of order p over a window of w samples, differentiated at its centre.
A causal filter of the same window would lag by (w-1)/2 samples; evaluating the fit at the
window's centre (offline, zero phase) compensates that lag exactly, so the estimate has no delay
and only the amplitude response of the filter (flat to well above the motion band for p >= 3) and
the noise of the input enter the residual. With velocities logged, a = d/dt v (one derivative);
with positions only, v and a are the first and second derivatives of q.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from statistics import NormalDist
from typing import NamedTuple

import numpy as np

from ftaudit import antialias, dynamics, kernels, numerics
from ftaudit.config import AlignmentConfig, TimeSource
from ftaudit.errors import AnalysisError, ConfigError
from ftaudit.records import Finding, JointStream, Severity, WrenchStream


@dataclass(frozen=True)
class Gap:
    """A stretch without samples in one stream: start relative to the grid's t0 (s), length (s)."""

    topic: str
    start_s: float
    duration_s: float


@dataclass(frozen=True)
class StreamTiming:
    """Health of one stream's stamps.

    rate_hz: nominal rate from the median positive stamp difference. duplicates: samples whose stamp
    equals the previous one (the first is kept; later ones are counted, not used). out_of_order:
    stamps earlier than their predecessor (re-sorted). jumps: steps of header-minus-log time larger
    than 10 nominal periods (a clock that jumped, not a recorder gap). header_minus_log_s: median of
    header stamp minus log time (s).
    """

    topic: str
    count: int
    time_source: TimeSource
    rate_hz: float
    duplicates: int
    out_of_order: int
    jumps: int
    nan_samples: int
    gaps: tuple[Gap, ...]
    header_minus_log_s: float


@dataclass(frozen=True)
class JointGrid:
    """Joint stream on the common grid, in model joint order.

    t_ns: (M,) int64 grid times (joint clock). q (rad), v (rad/s), a (rad/s^2), tau (N m; None when
    the log has no efforts): (M, dof). valid: (M,) bool. v_estimated: True when v came from q.
    v and a are None once the analysis no longer needs them (``pipeline.analyze``'s
    ``keep_motion``).
    """

    t_ns: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    a: np.ndarray | None
    tau: np.ndarray | None
    valid: np.ndarray
    v_estimated: bool
    accel_window: int
    timing: StreamTiming
    velocity_lag: ClockOffset | None = None  # behind the efforts (ftaudit.velocity_lag)

    @property
    def period_ns(self) -> int:
        return int(self.t_ns[1] - self.t_ns[0]) if self.t_ns.size > 1 else 0


@dataclass(frozen=True)
class ClockOffset:
    """Offset of the F/T clock relative to the joint clock (s): ft_stamp = joint_time + offset_s.

    estimated_s: least-squares estimate (None when not estimated or not observable); applied_s:
    what was used; method: how it was obtained; stderr_s: standard error of the estimate;
    observable: whether the log's motion made the offset observable (None when not estimated);
    information_z: the least squares' information on the offset in units of what noise alone
    gives it (:func:`estimate_clock_offset`).
    """

    estimated_s: float | None
    applied_s: float
    method: str
    stderr_s: float | None = None
    observable: bool | None = None
    information_z: float | None = None


class OffsetFit(NamedTuple):
    """The clock-offset fit: offset (s), standard error (s; inf when not observable), and the
    information's significance (its z against noise alone) with the z it had to reach."""

    offset_s: float
    stderr_s: float
    information_z: float
    required_z: float

    @property
    def observable(self) -> bool:
        """Whether the information stands above what noise alone gives it."""
        return math.isfinite(self.stderr_s)


@dataclass(frozen=True)
class WrenchGrid:
    """Base wrench on the common grid: (M, 6) N / N m in the sensor frame, and its validity."""

    wrench: np.ndarray
    valid: np.ndarray
    timing: StreamTiming
    offset: ClockOffset


@dataclass(frozen=True)
class _Stamps:
    order: np.ndarray  # indices of the kept samples, in time order
    t_ns: np.ndarray  # their times
    timing: StreamTiming


def analyse_stamps(
    topic: str, log_ns: np.ndarray, header_ns: np.ndarray, source: TimeSource, nan_rows: np.ndarray
) -> tuple[_Stamps, list[Finding]]:
    findings: list[Finding] = []
    use_header = source is TimeSource.HEADER
    if use_header and (header_ns.size == 0 or not np.any(header_ns)):
        findings.append(no_header_finding(topic))
        use_header = False
    t = header_ns if use_header else log_ns
    used = TimeSource.HEADER if use_header else TimeSource.LOG
    n = t.size
    out_of_order = int(np.count_nonzero(np.diff(t) < 0))
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(n, dtype=bool)
    keep[1:] = ts[1:] != ts[:-1]
    duplicates = int(n - np.count_nonzero(keep))
    keep &= ~nan_rows[order]
    order = order[keep]
    ts = ts[keep]
    if ts.size < 2:
        raise AnalysisError(
            f"stream '{topic}' has {ts.size} usable sample(s) after removing duplicates and NaN; "
            "need at least 2"
        )
    dt = np.diff(ts)
    period = float(np.median(dt))
    skew = (header_ns - log_ns)[order]
    jumps = int(np.count_nonzero(np.abs(np.diff(skew)) > 10 * period)) if use_header else 0
    timing = StreamTiming(
        topic=topic,
        count=n,
        time_source=used,
        rate_hz=1e9 / period,
        duplicates=duplicates,
        out_of_order=out_of_order,
        jumps=jumps,
        nan_samples=int(np.count_nonzero(nan_rows)),
        gaps=(),
        header_minus_log_s=float(np.median(header_ns - log_ns)) * 1e-9,
    )
    findings += stamp_findings(timing)
    return _Stamps(order=order, t_ns=ts, timing=timing), findings


def no_header_finding(topic: str) -> Finding:
    """The finding of a stream whose header stamps are all zero."""
    return Finding(
        "align.no_header_stamps",
        Severity.WARNING,
        f"{topic}: header stamps are all zero; using log (recorder) time instead",
    )


def stamp_findings(timing: StreamTiming) -> list[Finding]:
    """The findings of a stream's duplicate, out-of-order and NaN samples and clock jumps."""
    out = []
    for count, what in (
        (timing.duplicates, "duplicate stamps (later copies not used)"),
        (timing.out_of_order, "out-of-order stamps (re-sorted)"),
        (timing.jumps, "clock jumps (header time stepped against log time)"),
        (timing.nan_samples, "samples with NaN (not used; interpolated over or masked)"),
    ):
        if count:
            out.append(Finding("align.stamps", Severity.WARNING, f"{timing.topic}: {count} {what}"))
    return out


def stream_gaps(
    topic: str, ts: np.ndarray, period: float, factor: float, t0: int
) -> tuple[Gap, ...]:
    dt = np.diff(ts)
    idx = np.flatnonzero(dt > factor * period)
    return tuple(Gap(topic, (int(ts[i]) - t0) * 1e-9, float(dt[i]) * 1e-9) for i in idx)


def gap_findings(topic: str, gaps: tuple[Gap, ...], factor: float) -> list[Finding]:
    if not gaps:
        return []
    total = sum(g.duration_s for g in gaps)
    return [
        Finding(
            "align.gaps",
            Severity.WARNING,
            f"{topic}: {len(gaps)} gap(s) longer than {factor:g} periods, "
            f"{total:.3f} s in all (masked, not analysed)",
        )
    ]


def interval_valid(
    ts: np.ndarray, grid: np.ndarray, max_dt: float, reference: bool = False
) -> np.ndarray:
    """True where the grid time lies inside [ts[0], ts[-1]] in an interval no longer than max_dt
    (compiled, one merge walk: ``grid`` sorted; ``reference=True``: numpy's searchsorted)."""
    if not reference:
        return np.asarray(kernels.interval_valid(ts, grid, float(max_dt)))
    j = np.searchsorted(ts, grid, side="right")
    inside = (grid >= ts[0]) & (grid <= ts[-1])
    j = np.clip(j, 1, ts.size - 1)
    span = ts[j] - ts[j - 1]
    exact = ts[np.clip(j - 1, 0, ts.size - 1)] == grid
    return np.asarray(inside & ((span <= max_dt) | exact))


def _interp(ts: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column; times relative to ts[0] in float64 ns (the plain
    reference of :func:`interp_rows`)."""
    x = (ts - ts[0]).astype(np.float64)
    g = (grid - ts[0]).astype(np.float64)
    out = np.empty((grid.size, values.shape[1]))
    for k in range(values.shape[1]):
        out[:, k] = np.interp(g, x, values[:, k])
    return out


def interp_rows(
    ts: np.ndarray, values: np.ndarray, rows: np.ndarray, cols: np.ndarray, grid: np.ndarray
) -> np.ndarray:
    """``_interp(ts, values[rows][:, cols], grid)`` (the same numbers) in one compiled pass,
    without copying the rows and columns first; ``grid`` sorted. A long grid in two halves on
    two threads (the kernel releases the GIL)."""
    rows, cols = rows.astype(np.int64), np.asarray(cols, dtype=np.int64)
    out = np.empty((grid.size, cols.size))
    M = grid.size
    parts = [(0, M)] if M < INTERP_SPLIT else [(0, M // 2), (M // 2, M)]
    with ThreadPoolExecutor(len(parts)) as pool:
        done = [
            pool.submit(kernels.interp_span, ts, values, rows, cols, grid, out, i0, i1)
            for i0, i1 in parts
        ]
        for f in done:
            f.result()
    return out


INTERP_SPLIT = 200_000  # grid samples from which interpolation runs in two halves


# a grid longer than MAX_GRID_SAMPLES and MAX_GRID_FACTOR times the usable samples is mostly
# gap: broken stamps (or a log that is one long pause), refused rather than analysed
MAX_GRID_SAMPLES = 10**6
MAX_GRID_FACTOR = 100
# the longest Savitzky-Golay window, in samples: 0.1 s at 100 kHz. Four joint states 39 ns,
# 343 ns and 0.15 s apart made a 2.9 MHz grid of 442 k samples and a window of 148 k: 85 s of
# filtering (found by tests/test_fuzz.py), for a log whose stamps are broken
MAX_ACCEL_WINDOW = 10_001


def savgol_window(rate_hz: float, window_s: float, polyorder: int) -> int:
    """Odd window length in samples for a window of about window_s seconds."""
    w = round(window_s * rate_hz)
    w = max(w, polyorder + 2)
    return w if w % 2 else w + 1


def _present(
    raw: dict[str, np.ndarray], idx: np.ndarray
) -> tuple[bool, bool, np.ndarray]:  # fmt: skip
    """Whether the stream carries velocities (every joint some, and over half the values) and
    efforts, and the rows (M,) bool missing a value the grid needs."""
    fin_v = np.isfinite(raw["velocity"])[:, idx]
    fin_e = np.isfinite(raw["effort"])[:, idx]
    has_v = bool(np.all(fin_v.any(axis=0))) and fin_v.mean() > 0.5
    has_tau = bool(fin_e.any())
    bad = ~np.isfinite(raw["position"])[:, idx].all(axis=1)
    if has_v:
        bad |= ~fin_v.all(axis=1)
    if has_tau:
        bad |= ~fin_e.all(axis=1)
    return has_v, has_tau, bad


def grid_times(topic: str, ts: np.ndarray, period_ns: int) -> np.ndarray:
    """The uniform grid (int64 ns) from the first stamp to the last; refused when it would be
    far larger than the stream (broken stamps, a log mostly gap)."""
    m = int((ts[-1] - ts[0]) // period_ns) + 1
    if m > MAX_GRID_FACTOR * ts.size and m > MAX_GRID_SAMPLES:
        raise AnalysisError(
            f"stream '{topic}': {ts.size} usable samples span {(ts[-1] - ts[0]) * 1e-9:.6g}"
            f" s at a median period of {period_ns * 1e-9:.3g} s: a grid of {m:.3g} samples; "
            "the stamps are broken or the log is mostly gap (check the recorder's clock, set "
            "[alignment] time_source, or cut the log)"
        )
    return np.asarray(ts[0] + np.arange(m, dtype=np.int64) * period_ns)


def acceleration_window(topic: str, period_ns: int, m: int, cfg: AlignmentConfig) -> int:
    """The Savitzky-Golay window in samples, refused when it is implausibly long or longer
    than the grid's m samples."""
    w = savgol_window(1e9 / period_ns, cfg.accel_window_s, cfg.accel_polyorder)
    if w > MAX_ACCEL_WINDOW:
        raise AnalysisError(
            f"joint stream '{topic}': the acceleration window of {cfg.accel_window_s} s is {w} "
            f"samples at its median period of {period_ns * 1e-9:.3g} s, more than "
            f"{MAX_ACCEL_WINDOW}: the stamps are broken or the window is too long (check the "
            "recorder's clock, set [alignment] time_source or accel_window_s)"
        )
    if m < w:
        raise AnalysisError(
            f"joint stream '{topic}' has {m} grid samples, fewer than the acceleration "
            f"window of {w} samples ({cfg.accel_window_s} s); record longer or set "
            "[alignment] accel_window_s"
        )
    return w


def align_joints(
    stream: JointStream | list[JointStream],
    idx: np.ndarray,
    cfg: AlignmentConfig,
    reference: bool = False,
) -> tuple[JointGrid, list[Finding]]:
    """Put the joint stream (columns ``idx``, model order) on a uniform grid and estimate a
    (the interpolation compiled, without copies of the stream; ``reference``: np.interp on
    copies of the columns).

    Given as a list of one stream that nothing else holds, the stream is taken out of the list
    and each of its arrays is freed once it is on the grid (an hour's raw columns are 0.6 GB
    beside the grid's 0.8 GB)."""
    if isinstance(stream, list):
        taken = stream.pop()
        topic, log_ns, header_ns = taken.topic, taken.log_ns, taken.header_ns
        raw = {"position": taken.position, "velocity": taken.velocity, "effort": taken.effort}
        del taken
    else:
        topic, log_ns, header_ns = stream.topic, stream.log_ns, stream.header_ns
        raw = {"position": stream.position, "velocity": stream.velocity, "effort": stream.effort}
    has_v, has_tau, bad = _present(raw, idx)
    stamps, findings = analyse_stamps(topic, log_ns, header_ns, cfg.time_source, bad)
    del log_ns, header_ns, bad
    ts = stamps.t_ns
    period_ns = max(1, round(1e9 / stamps.timing.rate_hz))
    grid = grid_times(topic, ts, period_ns)
    m = grid.size
    gaps = stream_gaps(topic, ts, period_ns, cfg.gap_factor, int(grid[0]))
    timing = with_gaps(stamps.timing, gaps)
    findings += gap_findings(topic, gaps, cfg.gap_factor)
    valid = interval_valid(ts, grid, cfg.gap_factor * period_ns, reference)
    o = stamps.order

    def interp(name: str) -> np.ndarray:
        values = raw.pop(name)  # the last reference when the stream was taken
        if reference:
            return _interp(ts, values[:, idx][o], grid)
        return interp_rows(ts, values, o, idx, grid)

    q = interp("position")
    w = acceleration_window(topic, period_ns, m, cfg)
    dt = period_ns * 1e-9
    if has_v:
        v = interp("velocity")
        a = _savgol(v, w, cfg.accel_polyorder, 1, dt, reference)
    else:
        del raw["velocity"]
        findings.append(velocity_finding(topic))
        v = _savgol(q, w, cfg.accel_polyorder, 1, dt, reference)
        a = _savgol(q, w, cfg.accel_polyorder, 2, dt, reference)
    # The derivative window must not straddle a gap: widen the invalid mask by half a window.
    valid = erode(valid, w // 2)
    tau = interp("effort") if has_tau else None
    return (
        JointGrid(
            t_ns=grid,
            q=q,
            v=v,
            a=a,
            tau=tau,
            valid=valid,
            v_estimated=not has_v,
            accel_window=w,
            timing=timing,
        ),
        findings,
    )


def velocity_finding(topic: str) -> Finding:
    """The finding of a joint stream without velocities."""
    return Finding(
        "align.velocity_from_position",
        Severity.INFO,
        f"{topic}: no velocities logged; v and a estimated from positions",
    )


def _savgol(
    x: np.ndarray, w: int, polyorder: int, deriv: int, dt: float, reference: bool = False
) -> np.ndarray:
    """``savgol_filter(x, w, polyorder, deriv=deriv, delta=dt, axis=0, mode="interp")``: the
    interior compiled (its correlation in ndimage's order, the columns split over two threads),
    the ends by savgol_filter's polynomial fits of ``mode="interp"`` on the first and last
    window (``numerics.savgol_edge``, SciPy's formulas): the same numbers, without importing
    scipy.signal (numerics). ``reference``: savgol_filter on the whole array."""
    M, m = x.shape
    if reference or M < 4 * w or w % 2 == 0:
        from scipy.signal import savgol_filter

        with np.errstate(over="ignore", invalid="ignore"):  # absurd readings give inf, not noise
            return np.asarray(
                savgol_filter(x, w, polyorder, deriv=deriv, delta=dt, axis=0, mode="interp")
            )
    x = np.ascontiguousarray(x, dtype=np.float64)
    fw = np.ascontiguousarray(numerics.savgol_coeffs(w, polyorder, deriv, dt)[::-1])
    symmetric = kernels.correlation_symmetry(fw)
    out = np.empty_like(x)
    groups = [g for g in np.array_split(np.arange(m), 2) if g.size]
    with ThreadPoolExecutor(len(groups)) as pool:  # the kernel releases the GIL
        jobs = [
            pool.submit(
                kernels.correlate_columns,
                x[:, g[0] : g[-1] + 1],
                fw,
                symmetric,
                out[:, g[0] : g[-1] + 1],
            )
            for g in groups
        ]
        for job in jobs:
            job.result()
    half = w // 2
    with np.errstate(over="ignore", invalid="ignore"):
        out[:half] = numerics.savgol_edge(x[:w], polyorder, deriv, dt, 0, half)
        out[M - half :] = numerics.savgol_edge(x[M - w :], polyorder, deriv, dt, w - half, w)
    return out


def acceleration_deriv(grid: JointGrid) -> int:
    """The derivative the grid's accelerations are: 1 of the velocities, 2 of the positions
    when the velocities were estimated."""
    return 2 if grid.v_estimated else 1


def acceleration_filter(grid: JointGrid, polyorder: int) -> np.ndarray:
    """The coefficients (w,) of the filter that made the grid's accelerations: the
    Savitzky-Golay derivative (:func:`acceleration_deriv`) of its window."""
    return numerics.savgol_coeffs(
        grid.accel_window, polyorder, acceleration_deriv(grid), grid.period_ns * 1e-9
    )


def at_acceleration_bandwidth(
    x: np.ndarray, w: int, polyorder: int, deriv: int, dt: float, reference: bool = False
) -> np.ndarray:
    """x (M, m) smoothed with the acceleration estimate's own smoothing (``numerics.
    savgol_twin``: the kernel K with ``savgol(v, 1) = K * a``; ``deriv`` 2 when the
    acceleration comes from positions): a measured torque or wrench at the bandwidth of the
    expected one, whose inertial part is made from the estimated acceleration. Without it the
    estimate's lag of every jump of the jerk (the start and end of a point-to-point move) is
    model error of several noise deviations in short windows; with it the two sides agree to
    the change of the inertia over the window. The first and last ``w // 2`` rows are left as
    they are (there the acceleration is an extrapolation, which the detector leaves out); a
    non-finite reading reaches the ``w // 2`` rows either side (the joint grid's valid samples
    are that far from a gap already). Compiled (``kernels.correlate_columns``); ``reference``:
    scipy.ndimage.correlate1d."""
    M = x.shape[0]
    fw = numerics.savgol_twin(w, polyorder, deriv, dt)
    out = np.array(x, dtype=np.float64, copy=True)
    half = w // 2
    if M <= 2 * half:
        return out
    if reference:
        from scipy.ndimage import correlate1d

        with np.errstate(over="ignore", invalid="ignore"):
            out[half : M - half] = correlate1d(x, fw, axis=0, mode="nearest")[half : M - half]
        return out
    src = np.ascontiguousarray(x, dtype=np.float64)
    kernels.correlate_columns(src, fw, kernels.correlation_symmetry(fw), out)
    return out


def erode(valid: np.ndarray, half: int) -> np.ndarray:
    """Mark invalid every sample within ``half`` samples of an invalid one."""
    if half <= 0 or valid.all():
        return valid.copy()
    bad = (~valid).astype(np.int64)
    c = np.concatenate(([0], np.cumsum(bad)))
    n = valid.size
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return np.asarray((c[hi] - c[lo]) == 0)


def with_gaps(t: StreamTiming, gaps: tuple[Gap, ...]) -> StreamTiming:
    return StreamTiming(
        topic=t.topic,
        count=t.count,
        time_source=t.time_source,
        rate_hz=t.rate_hz,
        duplicates=t.duplicates,
        out_of_order=t.out_of_order,
        jumps=t.jumps,
        nan_samples=t.nan_samples,
        gaps=gaps,
        header_minus_log_s=t.header_minus_log_s,
    )


def _wrench_stamps(stream: WrenchStream, cfg: AlignmentConfig) -> tuple[_Stamps, list[Finding]]:
    bad = ~np.isfinite(stream.wrench).all(axis=1)
    source = cfg.time_source if stream.stamped else TimeSource.LOG
    return analyse_stamps(stream.topic, stream.log_ns, stream.header_ns, source, bad)


def _ft_source(
    stream: WrenchStream,
    stamps: _Stamps,
    grid_rate_hz: float,
    cfg: AlignmentConfig,
    reference: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """What the F/T stream is interpolated from: (values, rows) with ``values[rows]`` its
    samples in time order at ``stamps.t_ns``. A stream faster than the grid is low-passed on
    its own samples first (``antialias``: a new array, rows 0..n-1); otherwise the stream's
    own array and the kept rows (no copy)."""
    rate = stamps.timing.rate_hz
    if not antialias.needs_lowpass(rate, grid_rate_hz):
        return stream.wrench, stamps.order
    h = antialias.lowpass_taps(rate, grid_rate_hz, reference)
    raw = stream.wrench[stamps.order]
    max_dt = cfg.gap_factor * 1e9 / rate
    return antialias.lowpass(raw, stamps.t_ns, max_dt, h, reference), np.arange(raw.shape[0])


def _interp_source(
    ts: np.ndarray,
    source: tuple[np.ndarray, np.ndarray],
    target: np.ndarray,
    reference: bool,
) -> np.ndarray:
    values, rows = source
    if reference:
        return _interp(ts, values[rows], target)
    return interp_rows(ts, values, rows, np.arange(values.shape[1]), target)


CONTACT_MARGIN_S = 0.1
LOAD_OFFSET_SAMPLES = 50_000  # samples of the offset search when a persistent load is fitted too


def robust_scale(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column median and robust standard deviation (1.4826 MAD)."""
    med = np.median(r, axis=0)
    return med, 1.4826 * np.median(np.abs(r - med), axis=0)


class _LagFit:
    """Weighted least squares of channel means (and the EE wrench) on the kept samples of
    ``estimate_clock_offset``; the normal matrix does not depend on the lag. At module level
    (not in the function: a class there is cyclic garbage, and its closures kept an hour's
    extended grid, 0.2 GB, alive until a gc run)."""

    def __init__(
        self,
        sc: np.ndarray,
        keep: np.ndarray,
        A: np.ndarray | None,
        meas_ext: np.ndarray,
        rows: np.ndarray,
        pred: np.ndarray,
    ) -> None:
        self.sc, self.keep, self.A = sc, keep, A
        self.meas_ext, self.rows, self.pred = meas_ext, rows, pred
        n = int(keep.sum())
        self.n = n
        self.At = A[keep] / sc[None, :, None] if A is not None else None
        p = 6 + (6 if self.At is not None else 0)
        G = np.zeros((p, p))
        G[:6, :6] = np.eye(6) * n
        if self.At is not None:
            cross = self.At.sum(axis=0)  # (6 channels, 6 wrench components)
            G[:6, 6:] = cross
            G[6:, :6] = cross.T
            G[6:, 6:] = np.einsum("kci,kcj->ij", self.At, self.At)
        self.Ginv = np.linalg.pinv(G)

    def costs(self, lags: np.ndarray) -> np.ndarray:
        """theta_and_cost's cost for every lag, the sums of its normal equations made in
        one compiled pass per lag (``kernels.lag_sums``), the lags split over two threads
        (each lag's sums are its own: the same numbers)."""
        At = self.At if self.At is not None else np.zeros((int(self.keep.sum()), 6, 0))
        args = (
            self.meas_ext,
            self.rows[self.keep].astype(np.int64),
            np.ascontiguousarray(self.pred[self.keep]),
            self.sc,
            np.ascontiguousarray(At),
        )
        halves = [h for h in np.array_split(lags.astype(np.int64), 2) if h.size]
        with ThreadPoolExecutor(max(1, len(halves))) as pool:  # the kernel releases the GIL
            parts = list(pool.map(lambda h: kernels.lag_sums(*args, h), halves))
        b = np.concatenate([part[0] for part in parts])
        ss = np.concatenate([part[1] for part in parts])
        theta = b @ self.Ginv.T
        return np.asarray((ss - np.sum(b * theta, axis=1)) / (self.n * 6))

    def theta_and_cost(self, r: np.ndarray) -> tuple[np.ndarray, float]:
        z = r[self.keep] / self.sc
        rhs = [z.sum(axis=0)]
        if self.At is not None:
            rhs.append(np.einsum("kci,kc->i", self.At, z))
        b = np.concatenate(rhs)
        theta = self.Ginv @ b
        return theta, float((np.sum(z**2) - b @ theta) / (self.n * 6))

    def post(self, r: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Post-fit residual of every selected sample, channel units."""
        fitted = np.broadcast_to(theta[:6] * self.sc, r.shape)
        if self.A is not None:
            fitted = fitted + np.einsum("kci,i->kc", self.A, theta[6:]) * 1.0
        return np.asarray(r - fitted)


def _span_s(t_ns: np.ndarray) -> float:
    return float(t_ns[-1] - t_ns[0]) * 1e-9 if t_ns.size else 0.0


@dataclass(frozen=True)
class OffsetProblem:
    """The clock-offset search's data: ``at`` the positions in ``meas_ext`` of the rows'
    readings at the lag ``-max_lag`` (the grid rows ``sel``, every stride-th valid sample, when
    ``meas_ext`` holds the F/T readings interpolated on the whole grid extended by ``max_lag``
    each side; a block-wise gather keeps only each row's window), the prediction there and its
    slope per period (``dp``), the rows inside the F/T stream at every lag (``core``), the
    payload's transport ``A`` (or None), the lags searched, the stride, the contact margin
    (samples of sel) and the velocities' lag term at the rows (``lag_slope``, the base's
    inertial wrench slope per period, with its standard error in periods; None without one)."""

    at: np.ndarray
    pred: np.ndarray
    dp: np.ndarray
    meas_ext: np.ndarray
    core: np.ndarray
    A: np.ndarray | None
    lags: np.ndarray
    max_lag: int
    stride: int
    margin: int
    lag_slope: tuple[np.ndarray, float] | None

    def residual(self, lag: int) -> np.ndarray:
        return np.asarray(self.meas_ext[self.at + lag + self.max_lag] - self.pred)

    def scales_and_mask(self, r: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        med, sc = robust_scale(r[ok])
        # noise-free channels (simulations) have no spread: a floor relative to the residual
        sc = np.maximum(sc, 1e-9 * (np.abs(r[ok]).max(axis=0) + 1e-9))
        good = ok & np.all(np.abs(r - med) <= 4 * sc, axis=1)
        return sc, erode(good, self.margin) & self.core


def offset_rows(
    joints_valid: np.ndarray, max_samples: int, with_load: bool
) -> tuple[np.ndarray, int]:  # fmt: skip
    """The grid rows of the clock-offset search, every stride-th valid sample (at most
    ``max_samples``; LOAD_OFFSET_SAMPLES when a persistent load is fitted too), and the
    stride."""
    cap = min(max_samples, LOAD_OFFSET_SAMPLES) if with_load else max_samples
    stride = max(1, int(np.count_nonzero(joints_valid)) // cap)
    return np.flatnonzero(joints_valid)[::stride].copy(), stride  # not a view of all of them


def prediction_slope(predicted: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The prediction's slope per period at the grid rows sel (central difference; the ends
    one row in)."""
    k = np.clip(sel, 1, predicted.shape[0] - 2)
    return np.asarray((predicted[k + 1] - predicted[k - 1]) / 2)


def _offset_problem(
    joints: JointGrid,
    predicted: np.ndarray,
    stream: WrenchStream,
    cfg: AlignmentConfig,
    max_samples: int,
    ee_position: Callable[[np.ndarray], np.ndarray] | None,
    sensor_pose: np.ndarray | None,
    reference: bool,
    lag_term: tuple[Callable[[np.ndarray], np.ndarray], float] | None,
) -> OffsetProblem:
    """The search's data; lags are whole grid periods: the F/T readings are interpolated once
    on the grid extended by max_lag each side, and every lag is an index shift."""
    stamps, _ = _wrench_stamps(stream, cfg)
    ts = stamps.t_ns
    period = joints.period_ns
    max_lag = round(cfg.max_clock_offset_s * 1e9 / period)
    with_load = ee_position is not None and sensor_pose is not None
    sel, stride = offset_rows(joints.valid, max_samples, with_load)
    ext = joints.t_ns[0] + np.arange(-max_lag, joints.t_ns.size + max_lag, dtype=np.int64) * period
    source = _ft_source(stream, stamps, 1e9 / period, cfg, reference)
    meas_ext = _interp_source(ts, source, ext, reference)
    del source
    inside_ext = (ext >= ts[0]) & (ext <= ts[-1])
    core = inside_ext[sel] & inside_ext[sel + 2 * max_lag]  # inside the F/T stream at every lag
    check_offset_core(core, max_lag, joints.t_ns.size, _span_s(joints.t_ns), ts.size, _span_s(ts))
    A = None
    if with_load:
        assert ee_position is not None and sensor_pose is not None
        A = dynamics.wrench_transport(ee_position(sel), sensor_pose)
    lag_slope = None if lag_term is None else (lag_term[0](sel), lag_term[1])
    return OffsetProblem(
        sel, predicted[sel], prediction_slope(predicted, sel), meas_ext, core, A,
        *offset_lags(max_lag, period, stride), lag_slope,
    )  # fmt: skip


def offset_lags(max_lag: int, period_ns: int, stride: int) -> tuple[np.ndarray, int, int, int]:
    """The lags searched, max_lag, the stride and the contact margin (samples of the rows)."""
    margin = round(CONTACT_MARGIN_S * 1e9 / (period_ns * stride))
    return np.arange(-max_lag, max_lag + 1), max_lag, stride, margin


def check_offset_core(
    core: np.ndarray, max_lag: int, grid_rows: int, grid_span_s: float, ft_count: int,
    ft_span_s: float,
) -> None:  # fmt: skip
    """AnalysisError when fewer than 10 rows lie inside the F/T stream at every lag."""
    if core.sum() < 10:
        raise AnalysisError(
            f"cannot estimate the F/T clock offset: {int(core.sum())} joint grid samples lie "
            f"inside the F/T stream at every lag within +-{max_lag} samples (joint grid "
            f"{grid_rows} samples, {grid_span_s:.3g} s; F/T stream {ft_count} "
            f"samples, {ft_span_s:.3g} s); need at least 10: record the two streams overlapping "
            "for longer"
        )


def _best_lag(
    pb: OffsetProblem, reference: bool
) -> tuple[_LagFit, int, np.ndarray, np.ndarray]:  # fmt: skip
    """The lag (index into ``pb.lags``) of least cost, searched twice (the mask and scales
    re-estimated at the first search's best lag), with the fit, scales and mask of the last."""
    r0 = pb.residual(0)
    sc, keep = pb.scales_and_mask(r0 - np.median(r0[pb.core], axis=0), pb.core)
    for attempt in range(2):
        if keep.sum() < 10:
            raise AnalysisError(
                "cannot estimate the F/T clock offset: too few contact-free samples"
            )
        fit = _LagFit(sc, keep, pb.A, pb.meas_ext, pb.at + pb.max_lag, pb.pred)
        if reference:
            cost = np.array([fit.theta_and_cost(pb.residual(int(lag)))[1] for lag in pb.lags])
        else:
            cost = fit.costs(pb.lags)
        b = int(np.argmin(cost))
        if attempt == 0:
            rb = pb.residual(int(pb.lags[b]))
            theta, _ = fit.theta_and_cost(rb)
            sc, keep = pb.scales_and_mask(fit.post(rb, theta), pb.core)
    return fit, b, sc, keep


def estimate_clock_offset(
    joints: JointGrid,
    predicted: np.ndarray,
    stream: WrenchStream,
    cfg: AlignmentConfig,
    max_samples: int = 200_000,
    ee_position: Callable[[np.ndarray], np.ndarray] | None = None,
    sensor_pose: np.ndarray | None = None,
    reference: bool = False,
    lag_term: tuple[Callable[[np.ndarray], np.ndarray], float] | None = None,
) -> OffsetFit:
    """Weighted least-squares offset (s) of the F/T clock against the joint clock, its
    standard error, and whether the log makes it observable at all.

    The residual ``r_c(t; d) = W_c(t + d) - W_pred,c(t)`` of each channel c is weighted by its
    robust scale ``s_c`` (1.4826 MAD), the maximum-likelihood weighting for white residuals: a
    channel carries offset information in proportion to ``(dW_pred/dt)^2 / s_c^2``. What is not
    the clock is fitted out at every lag: each channel's mean (the sensor bias) and, when
    ``ee_position`` (sample indices -> (n, 3) EE positions in F_0) and ``sensor_pose`` are
    given, a persistent EE wrench F (an unmodelled payload), whose base reading changes with the
    pose and would otherwise pull the lag. Contacts are not model, so samples beyond 4 s_c of the
    fit in any channel, and CONTACT_MARGIN_S around them, are left out. The cost ``c(d)`` = mean of
    the squared weighted post-fit residual is minimised on whole periods within
    +-max_clock_offset_s, the mask and scales re-estimated at the best lag and the search
    repeated once; a Gauss-Newton step from the best lag refines it (:func:`lag_step`).
    Observability: the information in the least squares, the cross product of the prediction's
    and the reading's slopes (their noises are independent, so it counts motion, not noise),
    must stand ``required_z`` above what noise alone gives it (a one-sided normal test at
    FALSE_CLAIM over the lags searched); a log without motion, whose prediction moves only with
    the acceleration estimate's noise, does not, and its standard error is infinite. Otherwise
    the standard error is the sandwich form on the per-sample scores, the residual's colour in
    batch means. ``lag_term`` (the base's inertial wrench slope per period at grid rows, and the
    standard error in periods of the velocities' lag the prediction was compensated by,
    ``velocity_lag.offset_term``): that lag's error moves the offset too, by the step's
    sensitivity to it, and its variance is added.

    The sums of every lag's normal equations come from one compiled pass (``_LagFit.costs``);
    ``reference=True`` evaluates the lags one by one with numpy (``_LagFit.theta_and_cost``), and
    interpolates with np.interp.
    """
    pb = _offset_problem(
        joints, predicted, stream, cfg, max_samples, ee_position, sensor_pose, reference, lag_term
    )
    return solve_clock_offset(pb, joints.period_ns, joints.accel_window, reference)


def solve_clock_offset(
    pb: OffsetProblem, period_ns: int, accel_window: int, reference: bool = False
) -> OffsetFit:
    """:func:`estimate_clock_offset`'s fit on its data ``pb`` (however it was gathered)."""
    fit, b, sc, keep = _best_lag(pb, reference)
    lags, max_lag = pb.lags, pb.max_lag
    required = NormalDist().inv_cdf(1 - FALSE_CLAIM / lags.size)
    if not 0 < b < lags.size - 1:  # the minimum at the search's edge: no curvature to read
        return OffsetFit(float(lags[b] * period_ns * 1e-9), float("inf"), 0.0, required)
    dp = pb.dp  # the prediction's slope, per period
    row = pb.at + int(lags[b]) + max_lag
    dW = (pb.meas_ext[row + 1] - pb.meas_ext[row - 1]) / 2  # the reading's, at the best lag
    rb = pb.residual(int(lags[b]))
    theta, _ = fit.theta_and_cost(rb)
    block = max(1, round(BLOCK_WINDOWS * accel_window / pb.stride))
    frac, z, se = lag_step(fit.post(rb, theta), dp, dW, sc, keep, block)
    if pb.lag_slope is not None and math.isfinite(se):
        slope, lag_se = pb.lag_slope
        se = math.hypot(se, sensitivity(slope, dp, dW, sc, keep) * lag_se)
    offset = float((lags[b] + frac) * period_ns * 1e-9)
    if not z >= required:
        return OffsetFit(offset, float("inf"), z, required)
    return OffsetFit(offset, se * period_ns * 1e-9, z, required)


def applied_offset(fit: OffsetFit, period_s: float) -> tuple[ClockOffset, Finding | None]:
    """The clock offset to apply from the fit, and the finding when it is not observable: the
    information no more than noise gives it (a log without motion), or a standard error of half
    a sample period or more (interpolating by a guess would only mix samples)."""
    z = fit.information_z
    if fit.observable and fit.stderr_s < 0.5 * period_s:
        method = "least squares against the model"
        return ClockOffset(fit.offset_s, fit.offset_s, method, fit.stderr_s, True, z), None
    if fit.observable:
        why = (
            f"standard error {fit.stderr_s * 1e3:.3g} ms, half a sample period or more, for "
            f"{fit.offset_s * 1e3:+.3f} ms"
        )
    else:
        why = (
            f"the motion's information on it is {z:.2g} x what noise alone gives, below the "
            f"{fit.required_z:.2g} a claim needs (too little motion)"
        )
    offset = ClockOffset(None, 0.0, "not observable; stamps kept", None, False, z)
    finding = Finding(
        "align.clock_offset_unobservable",
        Severity.INFO,
        f"F/T clock offset not observable ({why}); the stamps are kept as they are (0 applied); "
        "set [alignment] clock_offset_s if it is known",
    )
    return offset, finding


FALSE_CLAIM = 1e-3  # chance that a log without motion passes the observability test
BLOCK_WINDOWS = 4  # a batch of the standard error spans this many acceleration windows
MAX_BATCHES = 100
DIFF_LAG = 5  # samples between the information terms differenced to estimate their noise


def sensitivity(
    x: np.ndarray, dp: np.ndarray, dW: np.ndarray, sc: np.ndarray, keep: np.ndarray
) -> float:
    """How far :func:`lag_step`'s step moves per unit of a nuisance that adds ``-x`` to the
    residual (per sample, channel units): ``sum x dp / s^2 / sum dp dW / s^2`` over the kept
    samples, dp centred as there; in the numerator too the reading's slope dW stands for the
    prediction's, whose noise x shares when x comes from the same acceleration estimate."""
    w = 1.0 / sc**2
    dpk = dp[keep] - dp[keep].mean(axis=0)
    dWk = dW[keep] - dW[keep].mean(axis=0)
    H = float(np.sum(dpk * dW[keep] * w))
    return float(np.sum(x[keep] * dWk * w)) / H if H > 0 else 0.0


def lag_step(
    r: np.ndarray,
    dp: np.ndarray,
    dW: np.ndarray,
    sc: np.ndarray,
    keep: np.ndarray,
    block: int,
) -> tuple[float, float, float]:
    """The Gauss-Newton step from the best whole lag (periods), the information's z against
    noise alone, and the step's standard error (periods).

    On the kept samples, with the post-fit residual r, the prediction's slope dp and the
    reading's slope dW (per period), each channel weighted by 1/s_c^2: the score ``g_k =
    sum_c r_kc dp_kc / s_c^2`` and the information ``I_k = sum_c dp_kc dW_kc / s_c^2``. The
    information is the cross product of the two streams' slopes, whose noises are independent,
    so it estimates what the motion gives and not the slopes' own noise (at rest the
    prediction's slope is the acceleration estimate's noise, and ``sum dp^2`` would count it).
    Its noise decorrelates within two samples; its variance is ``n (c0 + 2 c1 + 2 c2)``, the
    ``c_j`` half the autocovariances of ``I_k - I_{k+DIFF_LAG}``, in which the motion's slowly
    varying information cancels. The step is ``-sum g / sum I``; its standard error the sandwich
    ``sqrt(var(sum g')) / sum I`` with ``g' = g + step dp dW / s^2`` the score at the step,
    its variance from batch means of ``block`` samples (the residual's colour: drift, the
    acceleration estimate's noise), scaled by the Student-t quantile of the batches' degrees of
    freedom so that 2 standard errors cover 95.45 %.
    """
    from scipy.special import stdtrit

    w = 1.0 / sc**2
    dpk = dp[keep] - dp[keep].mean(axis=0)  # the channel means are fitted: their slope is not
    g = np.sum(r[keep] * dpk * w, axis=1)
    info = np.sum(dpk * dW[keep] * w, axis=1)
    H = float(info.sum())
    d = info[DIFF_LAG:] - info[:-DIFF_LAG]
    if not H > 0 or d.size < 10:
        return 0.0, 0.0, float("inf")
    c = [float(np.mean(d[j:] * d[: d.size - j])) / 2 for j in range(3)]
    hac = c[0] + 2 * c[1] + 2 * c[2]
    z = H / math.sqrt(info.size * (hac if hac > 0 else c[0]))
    step = -float(g.sum()) / H
    g1 = g + step * info
    batches = max(2, min(MAX_BATCHES, g1.size // block))
    sums = np.array([part.sum() for part in np.array_split(g1, batches)])
    var_g = batches / (batches - 1) * float(np.sum(sums**2))
    t = float(stdtrit(batches - 1, NormalDist().cdf(2.0))) / 2.0
    return step, z, t * math.sqrt(var_g) / H


def resample_wrench(
    stream: WrenchStream,
    joints: JointGrid,
    offset: ClockOffset,
    cfg: AlignmentConfig,
    reference: bool = False,
) -> tuple[WrenchGrid, list[Finding]]:
    """Interpolate the wrench at ``t + offset`` (F/T clock) for every grid time t; a stream
    faster than the grid is low-passed on its own samples first (:func:`_ft_source`), a slower
    or equally fast one interpolated as it is (``reference``: np.interp on a copy, scipy's
    filter design and filter)."""
    stamps, findings = _wrench_stamps(stream, cfg)
    ts = stamps.t_ns
    off_ns = round(offset.applied_s * 1e9)
    target = joints.t_ns + off_ns
    period = 1e9 / stamps.timing.rate_hz
    gaps = stream_gaps(stream.topic, ts, period, cfg.gap_factor, int(joints.t_ns[0]))
    timing = with_gaps(stamps.timing, gaps)
    findings += gap_findings(stream.topic, gaps, cfg.gap_factor)
    valid = interval_valid(ts, target, cfg.gap_factor * period, reference)
    if not valid.any():
        raise AnalysisError(
            f"wrench stream '{stream.topic}' does not overlap the joint stream in time "
            f"(after a clock offset of {offset.applied_s * 1e3:.3f} ms)"
        )
    source = _ft_source(stream, stamps, 1e9 / joints.period_ns, cfg, reference)
    wrench = _interp_source(ts, source, target, reference)
    return WrenchGrid(wrench=wrench, valid=valid, timing=timing, offset=offset), findings


def wrench_samples(
    stream: WrenchStream,
    cfg: AlignmentConfig,
    offset: ClockOffset,
    spans_ns: list[tuple[int, int]],
) -> tuple[np.ndarray, np.ndarray]:
    """The F/T stream's own usable samples (time order; duplicates and NaN rows out) whose
    joint-clock time ``stamp - offset`` lies in one of the inclusive spans (joint clock, ns):
    their joint-clock times (n,) int64 and wrenches (n, 6), as they were read."""
    stamps, _ = _wrench_stamps(stream, cfg)
    t = stamps.t_ns - round(offset.applied_s * 1e9)
    inside = np.zeros(t.size, dtype=bool)
    for t0, t1 in spans_ns:
        i0, i1 = np.searchsorted(t, t0, side="left"), np.searchsorted(t, t1, side="right")
        inside[i0:i1] = True
    return t[inside], np.asarray(stream.wrench[stamps.order[inside]], dtype=np.float64)


def corrected(
    values: np.ndarray,
    sign: tuple[float, ...] | None,
    scale: tuple[float, ...] | None,
    section: str,
    channels: int,
) -> np.ndarray:
    """Measured values (N, channels) times the cell file's sign and scale (each one value or one
    per channel; None: 1), as a new array; the same array when neither is set."""
    if sign is None and scale is None:
        return values
    gain = np.ones(channels)
    for key, given in (("sign", sign), ("scale", scale)):
        if given is None:
            continue
        if len(given) not in (1, channels):
            raise ConfigError(
                f"{section} {key} has {len(given)} values; the layout has {channels} channels; "
                "give one value or one per channel"
            )
        gain = gain * np.asarray(given, dtype=np.float64)
    out: np.ndarray = values * gain
    return out
