"""Residuals (measured minus expected joint torques and base wrench) and the model-fit statistics.

``dtau = tau_meas - tau_comp`` (7) and ``dW = W_meas - W_comp`` (8), with ``*_comp`` from the model
at zero external wrench. With ftaudit's sign conventions an external wrench F
on the robot gives ``dtau = -J^T F`` and ``dW_base = +[f; mu + O_e x f]`` in the sensor frame.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ftaudit import align, kernels
from ftaudit.align import JointGrid, WrenchGrid
from ftaudit.dynamics import Expected

BASE_CHANNELS = ("base_fx", "base_fy", "base_fz", "base_mx", "base_my", "base_mz")
BASE_UNITS = ("N", "N", "N", "N m", "N m", "N m")


@dataclass(frozen=True)
class Layout:
    """Measured and residual arrays of one sensor layout on the grid.

    channels: channel names; units: per channel; meas, res: (M, m); valid: (M,) bool; raw:
    the residual ``meas - pred`` where ``res`` is the one the detector tests
    (:func:`at_acceleration_bandwidth`; the prediction is then ``meas - raw``).
    The prediction is not kept (an hour of it is 0.36 GB, a sixth of the analysis's memory):
    :meth:`pred_rows` makes rows of it as ``meas - res``, which is the model's prediction to
    within one rounding (the residual ``meas - pred`` was rounded once); :meth:`from_prediction`
    makes a layout from measured and predicted arrays.
    """

    channels: tuple[str, ...]
    units: tuple[str, ...]
    meas: np.ndarray
    res: np.ndarray
    valid: np.ndarray
    raw: np.ndarray | None = None  # the residual as measured, where res is the tested one

    @classmethod
    def from_prediction(
        cls,
        channels: tuple[str, ...],
        units: tuple[str, ...],
        meas: np.ndarray,
        pred: np.ndarray,
        valid: np.ndarray,
        *,
        overwrite: bool = False,
    ) -> Layout:
        """The layout of measured ``meas`` and predicted ``pred`` (M, m): res = meas - pred
        (with ``overwrite``, made in pred's memory: pred is the residual afterwards)."""
        res = np.subtract(meas, pred, out=pred) if overwrite else meas - pred
        return cls(channels, units, meas, res, valid)

    def pred_rows(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows start..stop-1 of the prediction, ``meas - res`` (a new array)."""
        res = self.res if self.raw is None else self.raw
        out: np.ndarray = self.meas[start:stop] - res[start:stop]
        return out

    @property
    def pred(self) -> np.ndarray:
        """The whole prediction, ``meas - res`` (a new array of the log's length)."""
        return self.pred_rows()


@dataclass(frozen=True)
class Residuals:
    """Residuals of both layouts on the common grid ``t_ns`` (M,) int64; absent layouts are None."""

    t_ns: np.ndarray
    joints: Layout | None
    base: Layout | None

    def layouts(self) -> dict[str, Layout]:
        """The layouts present, by name ("joints", "base"), in that order."""
        pairs = (("joints", self.joints), ("base", self.base))
        return {name: lay for name, lay in pairs if lay is not None}


@dataclass(frozen=True)
class ChannelFit:
    """Fit of one layout, per channel, over its valid samples outside ``exclude`` (in the
    analysis, the samples outside events: a contact is not model error) (units of the channel).

    rms: RMS of the residual after removing its mean (the offset is a sensor bias, not model
    error); mean: that mean; max_abs: largest |residual - mean|; meas_std: spread of the measured
    signal; explained: 1 - var(res)/var(meas), the share of the signal the model explains;
    pred_std: spread of the prediction; gain: least-squares slope of the residual on the centred
    prediction (``res ~ gain * pred``: a gain of 0.1 means the sensor reads 10 % more motion-
    induced torque/force than the model predicts, as a wrong mass or inertia would cause);
    corr: the correlation of residual and prediction. Contacts, noise and drift are uncorrelated
    with the prediction and leave the gain near 0; model error is not.
    """

    channels: tuple[str, ...]
    units: tuple[str, ...]
    samples: int
    rms: np.ndarray
    mean: np.ndarray
    max_abs: np.ndarray
    meas_std: np.ndarray
    explained: np.ndarray
    pred_std: np.ndarray
    gain: np.ndarray
    corr: np.ndarray


GAIN_FLOOR = 5.0  # a gain is read only where pred_std > GAIN_FLOOR x the channel's noise sigma


@dataclass(frozen=True)
class ModelFit:
    """One layout's model fit: over the valid samples outside events (``contact_free``, the
    model's fit), over every valid sample (``all_samples``, contacts included), and the sensor
    noise sigma (m,) per channel (the filter's noise model, channel units).

    A gain is the slope of the residual on the prediction; where the prediction hardly moves
    (a distal joint's 3e-17 N m) it is a ratio of two noises, so it is read only where the
    motion-induced spread stands well above the noise (:attr:`gain_readable`).
    """

    contact_free: ChannelFit
    all_samples: ChannelFit
    noise_sigma: np.ndarray

    @property
    def gain_readable(self) -> np.ndarray:
        """(m,) bool: pred_std of the contact-free fit above GAIN_FLOOR x the noise sigma."""
        with np.errstate(invalid="ignore"):
            floor = GAIN_FLOOR * np.nan_to_num(self.noise_sigma, nan=np.inf)
            return np.asarray(self.contact_free.pred_std > floor)


def compute_residuals(
    grid: JointGrid,
    expected: Expected,
    joint_names: tuple[str, ...],
    base: WrenchGrid | None,
    *,
    overwrite: bool = False,
) -> Residuals:
    """Residuals (7) and (8) for the layouts present in the log (with ``overwrite``, made in the
    memory of ``expected``'s arrays, which are the residuals afterwards: an hour's layouts
    are made without 0.36 GB more)."""
    joints = None
    if grid.tau is not None:
        joints = Layout.from_prediction(
            joint_names,
            ("N m",) * len(joint_names),
            grid.tau,
            expected.tau,
            grid.valid,
            overwrite=overwrite,
        )
    base_layout = None
    if base is not None:
        base_layout = Layout.from_prediction(
            BASE_CHANNELS,
            BASE_UNITS,
            base.wrench,
            expected.base,
            grid.valid & base.valid,
            overwrite=overwrite,
        )
    return Residuals(t_ns=grid.t_ns, joints=joints, base=base_layout)


def at_acceleration_bandwidth(
    res: Residuals, grid: JointGrid, polyorder: int, reference: bool = False
) -> Residuals:
    """The residuals the detector tests: each layout's readings at the bandwidth of the
    acceleration estimate (``align.at_acceleration_bandwidth``, the grid's Savitzky-Golay
    window and ``polyorder``) less the expected ones, ``res + (K * meas - meas)``; the layouts
    keep their readings as measured. A base sample is valid where the wrench is valid over the
    whole smoothing window (the joint grid's valid samples are that far from its gaps)."""
    dt = grid.period_ns * 1e-9
    deriv = align.acceleration_deriv(grid)
    half = grid.accel_window // 2
    out: dict[str, Layout | None] = {"joints": None, "base": None}
    layouts = res.layouts()

    def smoothed(lay: Layout) -> np.ndarray:
        return align.at_acceleration_bandwidth(
            lay.meas, grid.accel_window, polyorder, deriv, dt, reference
        )

    # the layouts on two threads (the compiled correlation releases the GIL)
    with ThreadPoolExecutor(max(1, len(layouts))) as pool:
        made = dict(zip(layouts, pool.map(smoothed, layouts.values()), strict=True))
    for name, lay in layouts.items():
        r = made.pop(name)
        np.subtract(r, lay.meas, out=r)
        np.add(r, lay.res, out=r)
        valid = lay.valid if name == "joints" else align.erode(lay.valid, half)
        out[name] = Layout(lay.channels, lay.units, lay.meas, r, valid, raw=lay.res)
    return Residuals(t_ns=res.t_ns, joints=out["joints"], base=out["base"])


def _kept(layout: Layout, exclude: np.ndarray | None) -> np.ndarray:
    """The samples a fit is over: valid and not in ``exclude`` (M,) bool."""
    return layout.valid if exclude is None else layout.valid & ~exclude


def fit_statistics(layout: Layout, exclude: np.ndarray | None = None) -> ChannelFit:
    """Per-channel fit statistics of one layout over its valid samples outside ``exclude``
    (M,) bool: the sums of :func:`fit_statistics_reference` in two compiled passes without
    copies (the same numbers: numpy sums axis 0 row by row, as the kernel does)."""
    valid = np.ascontiguousarray(_kept(layout, exclude), dtype=bool)
    n, mo = kernels.column_moments(
        np.ascontiguousarray(layout.res, dtype=np.float64),
        np.ascontiguousarray(layout.meas, dtype=np.float64),
        valid,
        bool(valid.all()),
    )
    if n == 0:
        nan = np.full(len(layout.channels), np.nan)
        return ChannelFit(layout.channels, layout.units, 0, *([nan] * 8))
    return _fit(layout, n, mean=mo[0], rms=np.sqrt(mo[3]), max_abs=mo[7], meas_std=np.sqrt(mo[6]),
                pred_var=mo[4], cov=mo[5])  # fmt: skip


class FitAccumulator:
    """:func:`fit_statistics` of a layout given block after block, in its two passes: every
    block's rows to :meth:`add` once, :meth:`centre`, every block's rows again, then
    :meth:`result`; each sum is carried from block to block row by row, as the whole log's
    kernel adds them, so the statistics are its own (``exclude`` per block: the rows left
    out)."""

    def __init__(self, channels: tuple[str, ...], units: tuple[str, ...]) -> None:
        self.channels, self.units = channels, units
        k = len(channels)
        self.n = 0
        self.sums = np.zeros((3, k))
        self.means: np.ndarray | None = None
        self.acc = np.zeros((5, k))

    def add(self, layout: Layout, exclude: np.ndarray | None = None) -> None:
        """A block's rows: to the sums in the first pass, about the means in the second."""
        valid = np.ascontiguousarray(_kept(layout, exclude), dtype=bool)
        r = np.ascontiguousarray(layout.res, dtype=np.float64)
        m = np.ascontiguousarray(layout.meas, dtype=np.float64)
        if self.means is None:
            self.n += kernels.moment_sums(r, m, valid, bool(valid.all()), self.sums)
        else:
            kernels.centred_sums(r, m, valid, bool(valid.all()), self.means, self.acc)

    def centre(self) -> None:
        """The first pass is over: the means."""
        self.means = self.sums / max(self.n, 1)

    def moments(self) -> tuple[int, np.ndarray]:
        """``kernels.column_moments``' (n, (9, k) moments) of the rows given."""
        out = np.zeros((9, len(self.channels)))
        n = self.n
        if n == 0 or self.means is None:
            return 0, out
        out[0:3] = self.means
        out[3:7] = self.acc[0:4] / n
        out[7] = self.acc[4]
        return n, out

    def result(self) -> ChannelFit:
        layout = Layout(
            self.channels, self.units, np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0, bool)
        )
        n = self.n
        if n == 0 or self.means is None:
            nan = np.full(len(self.channels), np.nan)
            return ChannelFit(self.channels, self.units, 0, *([nan] * 8))
        mo = self.acc[0:4] / n
        return _fit(layout, n, mean=self.means[0], rms=np.sqrt(mo[0]), max_abs=self.acc[4],
                    meas_std=np.sqrt(mo[3]), pred_var=mo[1], cov=mo[2])  # fmt: skip


def _fit(
    layout: Layout,
    n: int,
    mean: np.ndarray,
    rms: np.ndarray,
    max_abs: np.ndarray,
    meas_std: np.ndarray,
    pred_var: np.ndarray,
    cov: np.ndarray,
) -> ChannelFit:
    with np.errstate(divide="ignore", invalid="ignore"):
        explained = np.where(meas_std > 0, 1.0 - rms**2 / meas_std**2, np.nan)
        gain = np.where(pred_var > 0, cov / pred_var, np.nan)
        corr = np.where((pred_var > 0) & (rms > 0), cov / np.sqrt(pred_var) / rms, np.nan)
    return ChannelFit(
        channels=layout.channels,
        units=layout.units,
        samples=n,
        rms=rms,
        mean=mean,
        max_abs=max_abs,
        meas_std=meas_std,
        explained=explained,
        pred_std=np.sqrt(pred_var),
        gain=gain,
        corr=corr,
    )


def fit_statistics_reference(layout: Layout, exclude: np.ndarray | None = None) -> ChannelFit:
    """:func:`fit_statistics` with numpy on copies of the kept samples."""
    kept = _kept(layout, exclude)
    r = layout.res[kept]
    m = layout.meas[kept]
    if r.shape[0] == 0:
        nan = np.full(len(layout.channels), np.nan)
        return ChannelFit(layout.channels, layout.units, 0, *([nan] * 8))
    mean = r.mean(axis=0)
    centred = r - mean
    rms = np.sqrt(np.mean(centred**2, axis=0))
    meas_std = m.std(axis=0)
    p = layout.pred[kept]
    pc = p - p.mean(axis=0)
    pred_var = np.mean(pc**2, axis=0)
    cov = np.mean(pc * centred, axis=0)
    max_abs = np.abs(centred).max(axis=0)
    return _fit(layout, int(r.shape[0]), mean, rms, max_abs, meas_std, pred_var, cov)


def residual_columns(res: Residuals) -> dict[str, np.ndarray]:
    """Columns of residuals.parquet: t_ns, then <ch>_meas, <ch>_pred, <ch>_res per channel, and
    ``valid_joints`` / ``valid_base`` masks."""
    cols: dict[str, np.ndarray] = {"t_ns": res.t_ns}
    for name, layout in (("joints", res.joints), ("base", res.base)):
        if layout is None:
            continue
        pred = layout.pred
        for k, ch in enumerate(layout.channels):
            cols[f"{ch}_meas"] = layout.meas[:, k]
            cols[f"{ch}_pred"] = pred[:, k]
            cols[f"{ch}_res"] = layout.res[:, k]
        cols[f"valid_{name}"] = layout.valid
    return cols
