"""The lag of a joint stream's velocities behind its efforts, estimated only where observable.

One JointState message carries positions, velocities and efforts under one stamp, but they need
not describe one instant: a velocity differenced from encoder counts, or filtered, lags the
efforts, and in a fixed-step simulation the logged efforts hold over the step that the logged
velocity starts (the acceleration they produce belongs half a step later). The acceleration is
estimated from the velocities, so such a lag d leaves in the joint residual the inertial torque's
change over d, ``tau - tau_pred ~ d M(q) da/dt``: small, but coloured like a contact on fast
motions (at 1 ms and the jerks of point-to-point moves, tens of noise standard deviations in
0.1-s windows), and in the base residual the same through the base's inertia.

The fit is the clock offset's (:func:`ftaudit.align.lag_step`) with the inertial torque's slope
as the regressor ``s = M(q) (a_{k+1} - a_{k-1}) / 2`` (per period): each channel's mean fitted
out, channels weighted by their robust scale, samples beyond ``4 s_c`` (contacts) and
CONTACT_MARGIN_S around them left out. Its information is the cross product of s with the
reading's own inertial slope (the efforts' slope less the prediction's non-inertial slope),
whose noise is the torque sensor's, independent of the velocities': a log without motion gives
none and keeps d = 0. An observable lag is compensated by evaluating the acceleration at
``t + d`` (:func:`shifted`) before the expected torques and base wrench are computed again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from statistics import NormalDist
from typing import NamedTuple

import numpy as np

from ftaudit import align, dynamics
from ftaudit.model import RobotModel

MAX_SAMPLES = 200_000  # samples of the fit (evenly strided over the valid ones)
MAX_LAG_PERIODS = 5.0  # a lag beyond this many periods is outside the linear fit's reach
SIGNIFICANT = 2.0  # a lag within this many standard errors of 0 is not applied


def compensate(
    robot: RobotModel,
    grid: align.JointGrid,
    expected: dynamics.Expected,
    fixed_s: float | None = None,
    reference: bool = False,
    base: align.WrenchGrid | None = None,
) -> tuple[align.JointGrid, dynamics.Expected]:
    """The grid with its velocities' lag (:func:`estimate`, or ``fixed_s`` when the cell file
    fixes it) and the expected torques and base wrench for it: when a lag is applied, the
    grid's acceleration is taken at ``t + lag`` (in place) and the expected wrenches computed
    again (``reference``: with the plain RNEA loop). The lag is estimated from the efforts, or,
    for a joint stream without them, from the base wrench ``base`` (put on the grid with its
    clock offset; :func:`estimate`'s ``beside_offset``)."""
    assert grid.v is not None and grid.a is not None
    assert base is not None or grid.tau is not None
    wrenches = dynamics.expected_wrenches_reference if reference else dynamics.expected_wrenches
    period_s = grid.period_ns * 1e-9
    if fixed_s is not None:
        lag = align.ClockOffset(None, fixed_s, "fixed by configuration")
    else:

        def inertia_times(rows: np.ndarray, x: np.ndarray) -> np.ndarray:
            part = inertial(robot, grid.q[rows], x, reference)
            return part.tau if base is None else part.base

        if base is None:
            assert grid.tau is not None
            lag = estimate(
                grid.tau, expected.tau, grid.a, inertia_times, grid.valid, grid.accel_window,
                period_s,
            )  # fmt: skip
        else:
            lag = estimate(
                base.wrench, expected.base, grid.a, inertia_times, grid.valid & base.valid,
                grid.accel_window, period_s, beside_offset=True,
            )  # fmt: skip
            lag = replace(lag, method=f"{lag.method} (from the base wrench)")
    if lag.applied_s != 0.0:
        del expected
        shifted(grid.a, lag.applied_s, period_s)
        expected = wrenches(robot, grid.q, grid.v, grid.a)
    return replace(grid, velocity_lag=lag), expected


def inertial(
    robot: RobotModel, q: np.ndarray, x: np.ndarray, reference: bool = False
) -> dynamics.Expected:
    """The torques and base wrench that the accelerations x alone make at the poses q (the
    expected wrenches are linear in the acceleration: at zero velocity, less those of zero
    acceleration, which are gravity's)."""
    wrenches = dynamics.expected_wrenches_reference if reference else dynamics.expected_wrenches
    zero = np.zeros_like(x)
    moved, still = wrenches(robot, q, zero, x), wrenches(robot, q, zero, zero)
    return dynamics.Expected(moved.tau - still.tau, moved.base - still.base)


def offset_term(
    robot: RobotModel, grid: align.JointGrid, reference: bool = False
) -> tuple[Callable[[np.ndarray], np.ndarray], float] | None:
    """What the F/T clock offset's standard error needs of the velocities' lag (``align.
    estimate_clock_offset``'s ``lag_term``): the base's inertial wrench slope per period at grid
    rows, ``W_a(q) (a_{k+1} - a_{k-1}) / 2`` (:func:`inertial`), and how far the lag the
    prediction was made with may lie from the truth, in periods: the estimate's standard error
    when it was applied; when it was estimated but kept at 0 (within its noise of 0, or beyond
    the fit's reach), the estimate and its standard error together, ``sqrt(d^2 + se^2)`` (the
    truth lies near the estimate, not at the 0 the velocities were kept at, and a base offset
    fitted against that prediction takes up the difference). None when the log gave no
    estimate."""
    lag = grid.velocity_lag
    if lag is None or lag.estimated_s is None or lag.stderr_s is None:
        return None
    error_s = lag.stderr_s if lag.applied_s != 0.0 else math.hypot(lag.estimated_s, lag.stderr_s)
    assert grid.a is not None
    a = grid.a
    M = a.shape[0]

    def slope(rows: np.ndarray) -> np.ndarray:
        k = np.clip(rows, 1, M - 2)
        return inertial(robot, grid.q[k], (a[k + 1] - a[k - 1]) / 2, reference).base

    return slope, error_s / (grid.period_ns * 1e-9)


def estimate(
    tau: np.ndarray,
    predicted: np.ndarray,
    a: np.ndarray,
    inertia_times: Callable[[np.ndarray, np.ndarray], np.ndarray],
    valid: np.ndarray,
    accel_window: int,
    period_s: float,
    beside_offset: bool = False,
) -> align.ClockOffset:
    """The lag d (s; the efforts at t match the acceleration at ``t + d``) with its standard
    error and the information's z; applied when observable, with a standard error under half a
    period, within MAX_LAG_PERIODS and more than SIGNIFICANT standard errors from 0; otherwise
    0 applied (``observable`` False, or True with the reason in ``method``). tau, predicted:
    (M, dof) efforts and expected torques; a: (M, dof) the acceleration estimate;
    ``inertia_times(rows, x)``: M(q) x at those grid rows.

    ``beside_offset``: tau and predicted are the base wrench, read and expected, whose reading
    was put on the grid with a fitted clock offset. An error of that offset shifts the whole
    wrench, which the inertial part alone resembles; the inertial slope s (and the reading's)
    is then taken less its projection on the whole slope, ``s - kappa dW_pred`` with ``kappa =
    sum s dW / sum dW_pred dW`` (weighted as the fit), so that d is what no offset can take up
    (the two-regressor fit's coefficient of s, Frisch-Waugh-Lovell), and its error is
    uncorrelated with the offset's."""
    M = tau.shape[0]
    if M < 3:
        return align.ClockOffset(None, 0.0, "not observable (too few samples)", None, False)
    sel, stride = fit_rows(valid)
    if sel.size < 10:
        return align.ClockOffset(None, 0.0, "not observable (too few samples)", None, False)
    rows = lag_rows(tau, predicted, a, inertia_times, sel)
    return estimate_from_rows(rows, stride, accel_window, period_s, beside_offset)


def fit_rows(valid: np.ndarray) -> tuple[np.ndarray, int]:
    """The grid rows of the fit (valid with both neighbours valid, evenly strided to at most
    MAX_SAMPLES) and the stride."""
    inner = valid.copy()
    inner[0] = inner[-1] = False
    inner[1:-1] &= valid[:-2] & valid[2:]
    stride = max(1, int(np.count_nonzero(inner)) // MAX_SAMPLES)
    return np.flatnonzero(inner)[::stride], stride


class LagRows(NamedTuple):
    """What the fit needs at its rows: the inertial slope s, the reading's inertial slope, the
    residual r, and the prediction's and the reading's whole slopes dp, dW (per period)."""

    s: np.ndarray
    reading: np.ndarray
    r: np.ndarray
    dp: np.ndarray
    dW: np.ndarray


def lag_rows(
    tau: np.ndarray,
    predicted: np.ndarray,
    a: np.ndarray,
    inertia_times: Callable[[np.ndarray, np.ndarray], np.ndarray],
    sel: np.ndarray,
) -> LagRows:
    """:class:`LagRows` at the grid rows sel (each with both neighbours on the grid)."""
    s = inertia_times(sel, (a[sel + 1] - a[sel - 1]) / 2)
    dp = (predicted[sel + 1] - predicted[sel - 1]) / 2
    dW = (tau[sel + 1] - tau[sel - 1]) / 2
    other = dp - s  # gravity, Coriolis: not shifted
    return LagRows(s, dW - other, tau[sel] - predicted[sel], dp, dW)


def estimate_from_rows(
    rows: LagRows, stride: int, accel_window: int, period_s: float, beside_offset: bool = False
) -> align.ClockOffset:
    """:func:`estimate` on its rows' data (however it was gathered)."""
    required = NormalDist().inv_cdf(1 - align.FALSE_CLAIM)
    s, reading, r = rows.s, rows.reading, rows.r
    margin = round(align.CONTACT_MARGIN_S / (period_s * stride))
    block = max(1, round(align.BLOCK_WINDOWS * accel_window / stride))
    med, sc = align.robust_scale(r)
    sc = np.maximum(sc, 1e-9 * (np.abs(r).max(axis=0) + 1e-9))
    keep = align.erode(np.all(np.abs(r - med) <= 4 * sc, axis=1), margin)
    if keep.sum() < 10:
        return align.ClockOffset(None, 0.0, "not observable (no quiet samples)", None, False)
    if beside_offset:
        s, reading = _beside_offset(s, reading, rows.dp, rows.dW, sc, keep)
    # lag_step fits the reading at t + step against the prediction, whose slope is -s here; the
    # residual is linear in d, so one step is the fit (a second, on r - d s, would subtract
    # d times the noise of s, which s correlates with)
    lag, z, se = align.lag_step(r - r[keep].mean(axis=0), -s, -reading, sc, keep, block)
    if not (np.isfinite(se) and z >= required):
        return align.ClockOffset(None, 0.0, "not observable; velocities kept", None, False, z)
    lag_s, se_s = lag * period_s, se * period_s
    if abs(lag) > MAX_LAG_PERIODS:
        why = f"{lag_s * 1e3:+.3f} ms, beyond the fit's {MAX_LAG_PERIODS:g} periods; not applied"
        return align.ClockOffset(lag_s, 0.0, why, se_s, True, z)
    if se >= 0.5:
        why = f"standard error {se_s * 1e3:.3g} ms, half a period or more; not applied"
        return align.ClockOffset(lag_s, 0.0, why, se_s, True, z)
    if abs(lag) <= SIGNIFICANT * se:
        why = f"within {SIGNIFICANT:g} standard errors of 0; not applied"
        return align.ClockOffset(lag_s, 0.0, why, se_s, True, z)
    return align.ClockOffset(lag_s, lag_s, "least squares against the model", se_s, True, z)


def _beside_offset(
    s: np.ndarray,
    reading: np.ndarray,
    dp: np.ndarray,
    dW: np.ndarray,
    sc: np.ndarray,
    keep: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The inertial slopes s (the prediction's) and reading (the measurement's) less their
    projections on the whole wrench's slopes dp and dW, with one kappa for every channel (a
    clock offset shifts them all): :func:`estimate`'s ``beside_offset``."""
    w = 1.0 / sc**2
    den = float(np.sum(dp[keep] * dW[keep] * w))
    kappa = float(np.sum(s[keep] * dW[keep] * w)) / den if den > 0 else 0.0
    return s - kappa * dp, reading - kappa * dW


def shifted(x: np.ndarray, lag_s: float, period_s: float) -> None:
    """x (M, n) on the grid replaced, in place, by x at ``t + lag_s`` (linear between samples,
    held at the ends). One column at a time (an hour's column is 29 MB)."""
    M = x.shape[0]
    if lag_s == 0.0 or M < 2:
        return
    pos = np.clip(np.arange(M) + lag_s / period_s, 0, M - 1)
    i = np.minimum(np.floor(pos).astype(np.int64), M - 2)
    f = pos - i
    del pos
    for c in range(x.shape[1]):
        col = x[:, c].copy()
        x[:, c] = (1 - f) * col[i] + f * col[i + 1]
