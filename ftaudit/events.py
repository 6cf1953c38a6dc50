"""Collision events: noise from the log, detection on the filter's innovations, event attributes,
and the filter's consistency.

Noise (per channel, from the residual itself; the cell file may override it):

- measurement noise ``sigma^2 = n AVAR(n)`` at n = 10 ms of samples: the robust overlapping Allan
  variance of block means (below) times the block length. For white noise it equals the sample
  variance; for noise correlated over a few samples (a sensor's internal low-pass filter, or the
  interpolation that compensates a sub-sample F/T clock offset) it is the long-run variance,
  which is what the detector's window sums see (first differences would underestimate it);
- bias random walk ``q_b``: from the overlapping Allan variance of block means over T = 0.5 ..
  30 s (blocks needing four per log), taken robustly (``AVAR = (1.4826 MAD(diff of means))^2 / 2``
  over contact-free samples): a random walk of intensity q gives ``AVAR(T) = q T / 3`` and white
  noise ``sigma^2 / n``, so ``q_b(T) = 3 (AVAR(T) - sigma^2 / n) / T``; the largest over T is kept
  (drift that the bias does not track makes long windows alarm, and slow model error is better
  tracked as bias than claimed as contact), floored at ``(1e-3 sigma)^2 / s``;
- drift-rate random walk ``q_d = q_b / drift_time_s^2``; external effect during events: the
  random-walk intensity that gives the e-estimate a time constant ``ext_time_constant_s``.

Detection runs offline, in passes (until at most 1 % of the event samples change): filter with
the current event mask (bias frozen inside),
test the quiet innovation ``nu_q = z - b_pred`` (normalised by its variance ``S_q``) with a
multi-scale GLR for a mean shift on the window sums ``S`` of ``nu_q / sqrt(S_q)`` over the
window of w samples ending at k (divided by the noise's local scale), ``T_w(k) = |W_n S|^2 / n``
with n the window's valid samples and ``W_n`` the whitener of the window sums' covariance
measured on the contact-free innovations (``ftaudit.whitening``; the identity for white unit
innovations, when ``T_w = sum_c S_c^2 / n``), chi-square with m degrees of freedom under no
contact. Every sample, every window and every
detector (joints, base, and both fused) is one test; the per-test false-alarm probability is the
budget divided by their number per hour (a union bound: the false-alarm rate stays below
``false_alarms_per_hour`` whatever the overlap of the windows). An event starts where the
maximum-likelihood change point before the first alarm lies and ends at the change point after
the statistic falls back below its ``release_probability`` quantile (hysteresis). The new mask
is filtered again until it no longer changes.

The reported extents are then timed on the momentum residual, which needs no accelerations
(:func:`finalise_extents`; ``ftaudit.momentum``, ``ftaudit.extents``).
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Protocol, TypeVar

import numpy as np

from ftaudit import dynamics, extents, kalman, kernels, model, sanity, whitening
from ftaudit.config import AlignmentConfig, DetectionConfig, FilterConfig, LayoutNoiseConfig
from ftaudit.numerics import brentq, chi2_isf, chi2_ppf, chi2_sf, ncx2_sf
from ftaudit.records import Finding, Severity
from ftaudit.residuals import Layout, Residuals
from ftaudit.whitening import WindowCovariance

BLOCKS_S = (0.5, 1.0, 2.0, 5.0, 10.0, 30.0)
NOISE_BLOCK_S = 0.01  # block length of the long-run noise estimate and of the NIS check
COV_MIN_LAGS = 100  # contact-free samples, in lags, that the window covariance needs
ALLAN_GROUP = 4  # channels whose Allan increments are made in one read of the residuals
DETECT_SPLIT = 100_000  # samples from which detection runs in two halves on two threads
CONVERGED_FRACTION = 0.01  # detection passes stop when at most 1 % of the event samples change
STATIC_LOAD_SAMPLES = 2000  # samples of the persistent-load fit
STATIC_LOAD_ALPHA = 1e-6  # false-alarm probability of declaring a persistent load
STATIC_LOAD_MIN_VARIATION = 0.01  # share of a direction's effect that changes with the pose
STATIC_LOAD_MAX_WEIGHTS = 1.0  # a plausible persistent load force is at most the arm's weight
G0 = 9.80665  # m/s^2
MIN_QUIET_BLOCKS = 100  # 1 s of contact-free data at least for the consistency verdict
SIGNIFICANT_Z = 5.0  # a channel responds to an event when its mean innovation is this many sigma
CONSISTENCY_TOLERANCE = 0.1  # |mean NIS / m - 1| accepted beyond the chi-square bounds
CONSISTENCY_CHUNK = 1 << 18  # samples of filter outputs recomputed at a time for the NIS check


@dataclass(frozen=True)
class Noise:
    """The noise model of one layout, per channel: sigma (unit), bias_rw (unit/sqrt s),
    drift_rw (unit/s/sqrt s), and where each came from ("log" or "cell file")."""

    sigma: np.ndarray
    bias_rw: np.ndarray
    drift_rw: np.ndarray
    source: dict[str, str]


def _mad_sigma(x: np.ndarray, reference: bool = False) -> float:
    """1.4826 times the median absolute deviation of the finite values (NaN when none); the
    medians by ``kernels.median`` (np.median's values; ``reference``: np.median)."""
    finite = np.isfinite(x)
    if not finite.all():
        x = x[finite]
    if x.size == 0:
        return float("nan")
    if reference:
        return float(1.4826 * np.median(np.abs(x - np.median(x))))
    return float(1.4826 * kernels.median(x, kernels.median(x)))


def _allan_rows(cv: np.ndarray, n: int, M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The block ends k (every ``kernels.allan_step``-th sample) of the overlapping Allan
    variance of block means of n samples with both blocks at least 90 % valid, and the two
    blocks' valid counts; None when there are too few."""
    if n < 1 or M < 4 * n:
        return None
    step = kernels.allan_step(n, M)
    k = np.arange(n, M - n + 1, step)
    # cv[k] - cv[k - n] and cv[k + n] - cv[k], as strided slices rather than gathers
    here = cv[n : M - n + 1 : step]
    cnt_a, cnt_b = here - cv[: M - 2 * n + 1 : step], cv[2 * n :: step] - here
    full = (cnt_a >= 0.9 * n) & (cnt_b >= 0.9 * n)
    if full.sum() < 8:
        return None
    if not full.all():
        k, cnt_a, cnt_b = k[full], cnt_a[full], cnt_b[full]
    return k, cnt_a, cnt_b


def _rows_count(cv: np.ndarray, n: int, M: int) -> int:
    rows = _allan_rows(cv, n, M)
    return 0 if rows is None else int(rows[0].size)


def _allan_reference(C: np.ndarray, cv: np.ndarray, n: int, M: int) -> np.ndarray | None:
    """Robust overlapping Allan variance of block means of n samples, per channel, from the
    masked cumulative sums C (M + 1, m) and valid counts cv, with numpy."""
    rows = _allan_rows(cv, n, M)
    if rows is None:
        return None
    k, cnt_a, cnt_b = rows
    cnt_a, cnt_b = cnt_a[:, None], cnt_b[:, None]
    inc = (C[k + n] - C[k]) / cnt_b - (C[k] - C[k - n]) / cnt_a
    sigma = np.array([_mad_sigma(inc[:, c], True) for c in range(C.shape[1])])
    return np.asarray(sigma**2 / 2, dtype=float)


def _allan_variances(
    z: np.ndarray, ok: np.ndarray, cv: np.ndarray, ns: list[int], reference: bool = False
) -> dict[int, np.ndarray | None]:
    """:func:`_allan_reference` for each block length in ``ns``: the reference makes the sums of
    every channel at once; the fast path makes the increments of every block length for
    ALLAN_GROUP channels at a time in one compiled read of the residuals, keeping only the sums
    of the last two blocks (``kernels.allan_group_increments``: an hour's sums of a layout are
    0.2 GB, its 10 ms increments 29 MB per channel), the same numbers: each channel's sums are
    its own. Four channels at a time: an hour's noise estimate of a layout took 0.75 s with the
    sums made two channels at a time, 0.6 s so."""
    M, m = z.shape
    if reference:
        zero = np.where(ok[:, None], z, 0.0)
        C = np.zeros((M + 1, m))
        np.cumsum(zero, axis=0, out=C[1:])
        return {n: _allan_reference(C, cv, n, M) for n in ns}
    # one buffer for a group's increments of every block length, reused for every group
    lengths = [n for n in dict.fromkeys(ns) if n >= 1 and M >= 4 * n]
    caps = np.array([(M - 2 * n) // kernels.allan_step(n, M) + 1 for n in lengths], dtype=np.int64)
    group = min(ALLAN_GROUP, m)
    out = np.empty(group * int(caps.sum()))
    sig: dict[int, list[float]] = {n: [] for n in lengths}
    enough = dict.fromkeys(lengths, True)
    for c0 in range(0, m, group) if lengths else ():
        c1 = min(c0 + group, m)
        counts = kernels.allan_group_increments(
            z, ok, c0, c1, cv, np.array(lengths, dtype=np.int64), out, caps
        )
        off = 0
        for i, n in enumerate(lengths):
            for c in range(c1 - c0) if enough[n] else ():
                count = int(counts[i])
                enough[n] = count >= 8  # the same for every channel (the counts are shared)
                if enough[n]:
                    start = off + c * int(caps[i])
                    sig[n].append(_mad_sigma(out[start : start + count]))
            off += (c1 - c0) * int(caps[i])
    return {n: np.array(sig[n]) ** 2 / 2 if enough.get(n) else None for n in ns}


def estimate_noise(
    z: np.ndarray, valid: np.ndarray, dt: float, reference: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement-noise sigma (long-run) and bias random-walk intensity sqrt(q_b) per channel
    (``reference``: the sums and medians with numpy)."""
    M, m = z.shape
    if not reference:
        z = np.ascontiguousarray(z, dtype=np.float64)
    ok = valid & (np.isfinite(z).all(axis=1) if reference else kernels.finite_rows(z))
    cv = np.zeros(M + 1)
    np.cumsum(ok, out=cv[1:])
    n0 = max(2, round(NOISE_BLOCK_S / dt))
    if reference:
        count = _rows_count(cv, n0, M)
    else:
        count = kernels.allan_count(cv, n0) if M >= 4 * n0 else 0
    if count < 8:
        n0 = 1  # too short for 10 ms blocks: sample to sample
    blocks = [round(block_s / dt) for block_s in BLOCKS_S]
    avar = _allan_variances(z, ok, cv, list(dict.fromkeys([n0, *blocks])), reference)
    avar0 = avar[n0]
    sigma = np.full(m, 1e-9) if avar0 is None else np.sqrt(n0 * avar0)
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1e-9)
    q_b = (1e-3 * sigma) ** 2
    for block_s, n in zip(BLOCKS_S, blocks, strict=True):
        a = avar[n]
        if a is None or n < 2:
            continue
        est = 3 * (a - sigma**2 / n) / block_s
        q_b = np.fmax(q_b, np.where(np.isfinite(est), est, 0.0))
    return sigma, np.sqrt(q_b)


def _override(est: np.ndarray, given: tuple[float, ...] | None, what: str) -> np.ndarray:
    if given is None:
        return est
    if len(given) == 1:
        return np.full(est.shape, given[0])
    if len(given) != est.size:
        from ftaudit.errors import ConfigError

        raise ConfigError(f"[filter] {what} has {len(given)} values; the layout has {est.size}")
    return np.asarray(given, dtype=float)


def noise_model(
    z: np.ndarray,
    valid: np.ndarray,
    dt: float,
    given: LayoutNoiseConfig,
    fcfg: FilterConfig,
    reference: bool = False,
) -> Noise:
    """The layout's noise: estimated from the log, each part overridable by the cell file."""
    sigma, bias_rw = estimate_noise(z, valid, dt, reference)
    sigma = _override(sigma, given.noise_std, "noise_std")
    bias_rw = _override(bias_rw, given.bias_rw, "bias_rw")
    drift_rw = _override(bias_rw / fcfg.drift_time_s, given.drift_rw, "drift_rw")
    src = {
        k: ("cell file" if getattr(given, k) is not None else "log")
        for k in ("noise_std", "bias_rw", "drift_rw")
    }
    return Noise(sigma=sigma, bias_rw=bias_rw, drift_rw=drift_rw, source=src)


def filter_params(
    z: np.ndarray, valid: np.ndarray, dt: float, noise: Noise, fcfg: FilterConfig
) -> kalman.FilterParams:
    """Kalman parameters from the noise model; b0 is the median of the first valid second."""
    R = noise.sigma**2
    q_b = noise.bias_rw**2
    q_d = noise.drift_rw**2
    # e-filter during events: steady-state gain K = dt / tau for a random walk seen in white
    # noise of variance R needs q_e dt / R = K^2 / (1 - K).
    K = min(dt / fcfg.ext_time_constant_s, 0.99)
    q_e = R * K**2 / (1 - K) / dt
    rows = np.flatnonzero(valid)
    first = z[rows[: max(1, round(1.0 / dt))]]
    b0 = np.median(first, axis=0) if first.size else np.zeros(z.shape[1])
    n0 = max(first.shape[0], 1)
    p0_b = np.pi / 2 * R / n0 + q_b * 1.0
    p0_d = (3 * noise.sigma / fcfg.drift_time_s) ** 2 + q_d * 1.0
    sub = z[rows[:: max(1, rows.size // 20000)]]  # a rough scale is all p0_e needs
    spread = np.array([_mad_sigma(sub[:, c]) for c in range(z.shape[1])])
    p0_e = (10 * np.fmax(spread, noise.sigma)) ** 2
    return kalman.FilterParams(
        R=R, q_b=q_b, q_d=q_d, q_e=q_e, p0_b=p0_b, p0_d=p0_d, p0_e=p0_e, b0=b0
    )


# ------------------------------------------------------------------------------------------
# detection


@dataclass(frozen=True)
class Thresholds:
    """Per detector: degrees of freedom and, per window, the alarm and release levels of T_w."""

    windows: tuple[int, ...]  # samples
    alpha: float  # per-test false-alarm probability
    dof: dict[str, int]
    on: dict[str, np.ndarray]
    off: dict[str, np.ndarray]


def thresholds(
    dof: dict[str, int], rate_hz: float, windows_s: tuple[float, ...], cfg: DetectionConfig
) -> Thresholds:
    """Alarm levels from the false-alarm budget (union bound over samples, windows, detectors)."""
    windows = tuple(sorted({max(1, round(w * rate_hz)) for w in windows_s}))
    tests_per_hour = 3600.0 * rate_hz * len(windows) * len(dof)
    alpha = cfg.false_alarms_per_hour / tests_per_hour
    on = {d: np.full(len(windows), chi2_isf(alpha, m)) for d, m in dof.items()}
    off = {d: np.full(len(windows), chi2_ppf(cfg.release_probability, m)) for d, m in dof.items()}
    return Thresholds(windows=windows, alpha=alpha, dof=dict(dof), on=on, off=off)


def normalised_innovations(run: kalman.FilterRun, valid: np.ndarray) -> np.ndarray:
    """nu_q / sqrt(S_q), 0 where the sample is not valid (the plain reference of the sums that
    ``kalman.track_filter(..., cumulative=True)`` accumulates)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = run.nu_q / np.sqrt(run.S_q)
    return np.where(valid[:, None] & np.isfinite(w), w, 0.0)


def cumulative(w: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative sums (M+1, m) of the normalised innovations and (M+1,) of the valid count."""
    C = np.zeros((w.shape[0] + 1, w.shape[1]))
    np.cumsum(w, axis=0, out=C[1:])
    return C, valid_count(valid)


def valid_count(valid: np.ndarray) -> np.ndarray:
    """Cumulative count (M+1,) float64 of the valid samples."""
    cv = np.zeros(valid.shape[0] + 1)
    np.cumsum(valid, out=cv[1:])
    return cv


@dataclass(frozen=True)
class Cumulative:
    """One detector's cumulative sums of normalised innovations, (M+1, m) as indexed, kept as its
    layouts' own (M+1, m_i) arrays side by side (the fused detector's are the joint and base
    sums, not a copy of them); cv (M+1,): the cumulative count of its valid samples."""

    parts: tuple[np.ndarray, ...]
    cv: np.ndarray

    def __getitem__(self, idx: Any) -> np.ndarray:
        if len(self.parts) == 1:
            return np.asarray(self.parts[0][idx])
        return np.concatenate([p[idx] for p in self.parts], axis=-1)


def window_statistic(
    C: np.ndarray, cv: np.ndarray, n: int, whiten: np.ndarray | None = None
) -> np.ndarray:
    """GLR of a mean shift over the window of n samples ending at each k: chi-square(m) under H0.

    ``T(k) = |W S(k)|^2 / n_valid``, S the window sum of the normalised innovations (from the
    cumulative sums) and W the window's whitener (:class:`WindowCovariance`; the identity for
    white innovations); 0 where fewer than half the window is valid.
    """
    M = C.shape[0] - 1
    s = np.empty((M, C.shape[1]))
    cnt = np.empty(M)
    head = min(n - 1, M)
    s[:head] = C[1 : head + 1] - C[0]
    cnt[:head] = cv[1 : head + 1] - cv[0]
    if M >= n:
        np.subtract(C[n:], C[:-n], out=s[n - 1 :])
        np.subtract(cv[n:], cv[:-n], out=cnt[n - 1 :])
    if whiten is not None:
        s = s @ whiten.T
    with np.errstate(invalid="ignore", divide="ignore"):
        T = np.einsum("ij,ij->i", s, s) / cnt
    return np.where(cnt >= max(1, n // 2), T, 0.0)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges of the True runs of a boolean array."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


Sums = np.ndarray | Cumulative


def _change_start(C: Sums, lo: int, k: int) -> int:
    """Maximum-likelihood start tau in [lo, k] of a mean shift lasting to k (GLR on cumsums)."""
    tau = np.arange(lo, k + 1)
    s = C[k + 1] - C[tau]
    L = np.sum(s**2, axis=1) / (k + 1 - tau)
    return int(tau[np.argmax(L)])


def _change_end(C: Sums, start: int, lo: int, hi: int) -> int:
    """Maximum-likelihood end tau in [lo, hi] of a mean shift that began at start."""
    tau = np.arange(max(lo, start), hi + 1)
    s = C[tau + 1] - C[start]
    L = np.sum(s**2, axis=1) / (tau + 1 - start)
    return int(tau[np.argmax(L)])


@dataclass(frozen=True)
class Detection:
    """One detector's finding: sample range [start, end], the peak statistic and its window."""

    detector: str
    start: int
    end: int
    peak_T: float
    window: int


def _group_whiteners(
    cov: WindowCovariance | None, names: list[str], use: np.ndarray, ma: int, mb: int
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's whiteners: of both groups stacked (the detector that uses both, else the
    one that uses group a) and of group b alone; none without a covariance."""
    if cov is None:
        return kernels.NO_WHITENING, kernels.NO_WHITENING
    W = len(cov.windows)
    both = [n for n, u in zip(names, use, strict=True) if u[0] and u[1]]
    only_a = [n for n, u in zip(names, use, strict=True) if u[0] and not u[1]]
    only_b = [n for n, u in zip(names, use, strict=True) if u[1] and not u[0]]
    lead = both or only_a
    Wab = cov.whiten[lead[0]] if lead else np.zeros((W, ma + mb, ma + mb))
    Wb = cov.whiten[only_b[0]] if only_b else np.zeros((W, mb, mb))
    if both and only_a:
        assert np.array_equal(cov.whiten[only_a[0]], Wab[:, :ma, :ma])
    return np.ascontiguousarray(Wab), np.ascontiguousarray(Wb)


def detect(
    C: dict[str, Cumulative], th: Thresholds, cov: WindowCovariance | None = None
) -> tuple[list[Detection], dict[str, np.ndarray]]:
    """Events seen by each detector (from its cumulative sums), and its largest statistic over
    windows per sample (relative to the alarm level).

    One compiled pass over the samples for every detector and window
    (``kernels.whitened_window_alarms``, the samples in two halves on two threads): the
    detectors share
    their layouts' sums (the fused detector adds the joint and base terms), and the statistic
    is never stored, only its maximum and the runs above the release level that hold an alarm.
    With ``cov``, every window sum is tested with its own covariance (its whiteners).
    :func:`detect_reference` is the plain numpy form of one detector.
    """
    names = list(C)
    groups: list[np.ndarray] = []
    for name in names:
        for part in C[name].parts:
            if not any(part is g for g in groups):
                groups.append(part)
    if not names:
        return [], {}
    if len(groups) > 2:
        raise ValueError("the detectors combine more than two layouts")
    M = C[names[0]].cv.shape[0] - 1
    Ca = groups[0]
    Cb = groups[1] if len(groups) > 1 else np.empty((M + 1, 0))
    use = np.array([[any(p is g for p in C[n].parts) for g in (Ca, Cb)] for n in names])
    base = C[names[0]].cv.base
    if (
        isinstance(base, np.ndarray)
        and base.shape == (len(names), M + 1)
        and all(C[n].cv.ctypes.data == base[i].ctypes.data for i, n in enumerate(names))
    ):
        cvs = base  # the counts are rows of one array already (analyse_events makes them so)
    else:
        cvs = np.stack([C[n].cv for n in names])
    on = np.array([th.on[n] for n in names], dtype=float)
    off = np.array([th.off[n] for n in names], dtype=float)
    windows = np.array(th.windows, dtype=np.int64)
    Wab, Wb = _group_whiteners(cov, names, use, Ca.shape[1], Cb.shape[1])

    t_max = np.empty((len(names), M))

    def scan(k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        cap = 4096
        while True:
            alarms, peaks = np.empty((cap, 5), dtype=np.int64), np.empty(cap)
            count = kernels.whitened_window_alarms(
                Ca, Cb, cvs, use, windows, on, off, t_max, alarms, peaks, k0, k1, Wab, Wb
            )
            if count <= cap:
                return alarms[:count], peaks[:count]
            cap = count  # the maxima come out the same when run again

    # the samples in two halves on two threads (the kernel releases the GIL; a run open where
    # the halves meet is the first half's), each writing its own part of the maxima
    parts = [(0, M)] if M < DETECT_SPLIT else [(0, M // 2), (M // 2, M)]
    with ThreadPoolExecutor(len(parts)) as pool:
        found_parts = list(pool.map(lambda r: scan(*r), parts))
    alarms = np.concatenate([p[0] for p in found_parts])
    peaks = np.concatenate([p[1] for p in found_parts])
    order = np.lexsort((alarms[:, 2], alarms[:, 1], alarms[:, 0]))
    found: list[Detection] = []
    for i in order:
        d, w, k1, k2, first = (int(x) for x in alarms[i])
        n = th.windows[w]
        start = _change_start(C[names[d]], max(0, k1 - n + 1), first)
        end = _change_end(C[names[d]], start, max(start, k2 - n + 1), k2)
        found.append(Detection(names[d], start, end, float(peaks[i]), n))
    return found, {name: t_max[d] for d, name in enumerate(names)}


def detect_reference(
    name: str, C: np.ndarray, cv: np.ndarray, th: Thresholds, cov: WindowCovariance | None = None
) -> tuple[list[Detection], np.ndarray]:
    """:func:`detect` written plainly: the window statistic of every sample, then each run above
    the release level in a Python loop."""
    M = C.shape[0] - 1
    found: list[Detection] = []
    t_max = np.zeros(M)
    for i, n in enumerate(th.windows):
        T = window_statistic(C, cv, n, None if cov is None else cov.whiten[name][i])
        np.maximum(t_max, T / th.on[name][i], out=t_max)
        on = T > th.on[name][i]
        if not on.any():
            continue
        for k1, k2 in runs(T > th.off[name][i]):
            alarms = np.flatnonzero(on[k1 : k2 + 1])
            if alarms.size == 0:
                continue
            first = k1 + int(alarms[0])
            start = _change_start(C, max(0, k1 - n + 1), first)
            end = _change_end(C, start, max(start, k2 - n + 1), k2)
            found.append(Detection(name, start, end, float(T[k1 : k2 + 1].max()), n))
    return found, t_max


def partition(
    C: Sums, lo: int, hi: int, beta: float, reference: bool = False
) -> list[tuple[int, int]]:
    """Optimal partition of [lo, hi] into quiet and mean-shift segments.

    Dynamic programming (Jackson et al. 2005, "optimal partitioning") on the cumulative
    normalised innovations: a quiet segment costs 0, a shifted one ``beta - GLR`` (the GLR of its
    mean shift, chi-square(m) under no contact), so a shift is declared only where its GLR beats
    the alarm level ``beta``, and two contacts with a quiet stretch between them stay two. It runs
    on blocks (at most 2000 per region); the boundaries are then refined to the sample by the
    maximum-likelihood change points around each block edge. Returns the shifted segments.
    The recursion runs compiled (``kernels.partition_costs``); ``reference=True`` runs it with
    numpy, one block at a time.
    """
    n = hi - lo + 1
    bs = max(1, -(-n // 2000))
    edges = np.r_[np.arange(lo, hi + 1, bs), hi + 1]
    Cb = np.ascontiguousarray(C[edges])
    nb = edges.size - 1
    if reference:
        F = np.zeros(nb + 1)
        prev = np.zeros(nb + 1, dtype=np.int64)
        shift = np.zeros(nb + 1, dtype=bool)
        for t in range(1, nb + 1):
            d = Cb[t] - Cb[:t]
            L = np.sum(d**2, axis=1) / (edges[t] - edges[:t])
            cost = F[:t] + np.minimum(0.0, beta - L)
            j = int(np.argmin(cost))
            F[t], prev[t], shift[t] = cost[j], j, beta - L[j] < 0
    else:
        F, prev, shift = kernels.partition_costs(Cb, edges.astype(np.int64), float(beta))
    segs: list[tuple[int, int]] = []
    t = nb
    while t > 0:
        j = int(prev[t])
        if shift[t]:
            segs.append((int(edges[j]), int(edges[t]) - 1))
        t = j
    segs.reverse()
    out = []
    for s0, e0 in segs:
        s1 = _change_start(C, max(lo, s0 - bs), min(e0, s0 + bs)) if bs > 1 else s0
        e1 = _change_end(C, s1, max(s1, e0 - bs), min(hi, e0 + bs)) if bs > 1 else e0
        out.append((s1, e1))
    return out


def group_events(
    detections: list[Detection],
    C: dict[str, Cumulative] | dict[str, np.ndarray],
    th: Thresholds,
    gap: int,
    keep: Callable[[int, int], bool] | None = None,
    reference: bool = False,
) -> list[tuple[int, int, list[Detection]]]:
    """Events from detections: overlapping detections (any window, any detector) form a region;
    within it, the optimal partition of the cumulative normalised innovations of the region's
    most significant detector gives the segments (so a long window that saw two contacts does
    not join them, and short windows that fire on noise inside a weak contact do not split it);
    segments closer than ``gap`` are one event (a ramp is several mean-shift segments back to
    back).
    Every detection whose centre lies in an event is attributed to it. ``keep(s, e)``, when
    given, decides whether a segment stands before segments are joined."""
    regions: list[list[Detection]] = []
    for d in sorted(detections, key=lambda d: d.start):
        if regions and d.start <= max(x.end for x in regions[-1]) + gap:
            regions[-1].append(d)
        else:
            regions.append([d])
    out: list[tuple[int, int, list[Detection]]] = []
    for region in regions:

        def significance(d: Detection) -> float:
            return d.peak_T / float(th.on[d.detector][th.windows.index(d.window)])

        lead = max(region, key=significance)
        lo = min(d.start for d in region)
        hi = max(d.end for d in region)
        gamma = float(th.on[lead.detector][0])
        segs = partition(C[lead.detector], lo, hi, gamma, reference)
        segs = segs or [(lead.start, lead.end)]
        if keep is not None:
            segs = [(s, e) for s, e in segs if keep(s, e)]
        # a contact whose force varies is several mean-shift segments back to back: one event
        joined: list[list[int]] = []
        for s, e in segs:
            if joined and s <= joined[-1][1] + gap:
                joined[-1][1] = e
            else:
                joined.append([s, e])
        for s, e in joined:
            members = [x for x in region if s - gap <= (x.start + x.end) // 2 <= e + gap]
            out.append((s, e, members or [lead]))
    return out


class Timing(enum.Enum):
    """How an event's extent was timed."""

    MOMENTUM = "momentum"  # change points of the momentum residual (no accelerations)
    INNOVATIONS = "innovations"  # the detector's change points of the filter's innovations


@dataclass(frozen=True)
class Extent:
    """An event's reported sample range [start, end], the onset's and release's uncertainty
    (samples, about one standard error; None with the detector's change points) and how they
    were timed."""

    start: int
    end: int
    start_uncertainty: float | None = None
    end_uncertainty: float | None = None
    timing: Timing = Timing.INNOVATIONS


Integrated = Callable[[int, int], "np.ndarray | None"]
"""``integrated(lo, hi)``: the momentum residual (hi - lo + 1, m) of samples lo..hi, every
layout's channels side by side (``momentum.window_residuals``), or None where it cannot be made."""

TIMING_PAD_S = 0.35  # s of momentum residual either side of a detector's extent
TIMING_SEARCH_S = 0.03  # s around a detector's event searched for contact on the momentum
TIMING_BLOCK_S = 0.005  # s: blocks of the partition of the momentum residual
TIMING_BLOCKS = 2000  # at most this many blocks per event (longer events: longer blocks)


def finalise_extents(
    groups: list[tuple[int, int, list[Detection]]],
    integrated: Integrated | None,
    filters: dict[str, LayoutFilter],
    th: Thresholds,
    mask: np.ndarray,
    gap: int,
    dt: float,
) -> list[tuple[Extent, list[Detection]]]:
    """The events as reported, timed on the momentum residual where it can be made.

    Within each detector's event (and TIMING_SEARCH_S around it) the momentum residual, less
    its bias (its slope outside the events), is partitioned into quiet and contact stretches
    at the detectors' own per-test false-alarm probability (``extents.contact_segments``).
    Each stretch is an event; its onset and release are the change points near its ends
    (``extents.onset``, ``extents.release``). The smoothing window of the accelerations makes
    the detector's change points early at the onset and late at the release, and a large
    impact's acceleration transient after the release kept the detector's event open.

    An event in which the momentum residual sees no contact stands with the detector's
    extent, unless the impulse of the acceleration residual over it contradicts the momentum
    residual's (``extents.contradiction`` above the same level): then the event is the
    acceleration estimate's error, not a contact, and is left out. Events whose extents
    overlap are then one event (their union). The momentum residual's noise comes from the
    samples outside ``mask`` (the events with their margin). Without ``integrated`` the
    detector's extents stand.
    """
    timed: list[tuple[Extent, list[Detection]]] = []
    for s, e, group in groups:
        timed += _timed_group(s, e, group, integrated, filters, th, mask, gap, dt)
    timed.sort(key=lambda x: x[0].start)
    out: list[tuple[Extent, list[Detection]]] = []
    for ext, group in timed:
        if out and ext.start <= out[-1][0].end:
            prev, members = out[-1]
            last = ext if ext.end > prev.end else prev
            timing = Timing.MOMENTUM if Timing.MOMENTUM in (prev.timing, ext.timing) else None
            merged = replace(
                prev,
                end=last.end,
                end_uncertainty=last.end_uncertainty,
                timing=timing or Timing.INNOVATIONS,
            )
            new = [d for d in group if all(d is not x for x in members)]
            out[-1] = (merged, members + new)
        else:
            out.append((ext, group))
    return out


def _timing_window(
    s: int,
    e: int,
    integrated: Integrated,
    filters: dict[str, LayoutFilter],
    mask: np.ndarray,
    dt: float,
) -> tuple[int, np.ndarray, np.ndarray] | None:
    """The first row lo, the momentum residual less its bias ``Rd`` and the acceleration
    residual's held integral less its bias ``Ia`` (rows lo.., the channels finite in both),
    around samples s..e; None where the momentum residual cannot be made or no sample around
    the event is outside ``mask``."""
    M = mask.size
    pad = round(TIMING_PAD_S / dt)
    lo, hi = max(0, s - pad), min(M - 1, e + pad)
    R = integrated(lo, hi)
    if R is None:
        return None
    res = np.hstack([f.layout.res[lo : hi + 1] for f in filters.values()])
    if R.shape != res.shape:
        return None
    Ia = np.zeros(res.shape)
    np.cumsum(res[:-1] * dt, axis=0, out=Ia[1:])
    ok = np.isfinite(R).all(axis=0) & np.isfinite(Ia).all(axis=0)
    quiet = ~mask[lo : hi + 1]
    if not ok.any() or quiet.sum() < extents.MIN_NOISE_ROWS:
        return None
    rows = s - lo, e - lo
    return lo, _debiased(R[:, ok], quiet, *rows), _debiased(Ia[:, ok], quiet, *rows)


def _debiased(R: np.ndarray, quiet: np.ndarray, start: int, end: int) -> np.ndarray:
    """R (L, m) less the line of its bias: the slope of R over the ``quiet`` rows before row
    ``start`` where there are MIN_NOISE_ROWS of them (a contact that outlasts the detector's
    event is not quiet after it, and its ramp would pull the slope and hide its own onset);
    otherwise over all the quiet rows, with their own level after row ``end`` (the event's
    impulse between) where quiet rows lie there."""
    t = np.arange(R.shape[0], dtype=float)
    before = quiet & (t < start)
    if before.sum() >= extents.MIN_NOISE_ROWS:
        quiet = before
    cols = [np.ones_like(t), t]
    after = t > end
    if (quiet & after).any() and (quiet & ~after).any():
        cols.append(after.astype(float))
    X = np.column_stack(cols)
    coef = np.linalg.lstsq(X[quiet], R[quiet], rcond=None)[0]
    out: np.ndarray = R - np.outer(t, coef[1])
    return out


def _timed_group(
    s: int,
    e: int,
    group: list[Detection],
    integrated: Integrated | None,
    filters: dict[str, LayoutFilter],
    th: Thresholds,
    mask: np.ndarray,
    gap: int,
    dt: float,
) -> list[tuple[Extent, list[Detection]]]:
    """One detector's event as the events the momentum residual sees in it (see
    :func:`finalise_extents`)."""
    win = _timing_window(s, e, integrated, filters, mask, dt) if integrated is not None else None
    if win is None:
        return [(Extent(s, e), group)]
    lo, Rd, Ia = win
    L, m = Rd.shape
    search = round(TIMING_SEARCH_S / dt)
    pre = max(0, s - lo - search)
    a0, b0 = pre, min(L - 1, e - lo + search)
    found = extents.noise(Rd, ~mask[lo : lo + L])
    if found is None or b0 - a0 < 2:
        return [(Extent(s, e), group)]
    s_w, s_r = found
    level = float(chi2_isf(th.alpha, m))
    # at most TIMING_BLOCKS blocks: the partition's cost grows with their square
    block = max(1, round(TIMING_BLOCK_S / dt), -(-(b0 - a0 + 1) // TIMING_BLOCKS))
    segs = extents.contact_segments(Rd[a0 : b0 + 1], s_w, s_r, level, block, gap)
    if not segs:
        chi, dof = extents.contradiction(Rd - Ia, s - lo, e - lo, ~mask[lo : lo + L])
        if chi > float(chi2_isf(th.alpha, dof)):
            return []
        return [(Extent(s, e), group)]
    out = []
    for sa, sb in segs:
        on = extents.onset(Rd, sa + a0, dt)
        off = extents.release(Rd, sb + a0, on.index, dt)
        start, end = on.index + lo, max(off.index, on.index) + lo
        members = [x for x in group if start - gap <= (x.start + x.end) // 2 <= end + gap]
        ext = Extent(start, end, on.uncertainty, off.uncertainty, Timing.MOMENTUM)
        out.append((ext, members or group))
    return out


class QuietInnovations(Protocol):
    """Where a test of frozen segments gets the filter's quiet innovations nu_q and S_q."""

    @property
    def samples(self) -> int: ...

    def get(self, start: int, stop: int) -> dict[str, np.ndarray]: ...


@dataclass(frozen=True)
class _FullRun:
    """Quiet innovations as slices of a full FilterRun (the reference path)."""

    run: kalman.FilterRun

    @property
    def samples(self) -> int:
        return int(self.run.nu_q.shape[0])

    def get(self, start: int, stop: int) -> dict[str, np.ndarray]:
        return {"nu_q": self.run.nu_q[start:stop], "S_q": self.run.S_q[start:stop]}


def shift_statistic(run: QuietInnovations, R: np.ndarray, first: int, sel: np.ndarray) -> float:
    """GLR of a constant shift of the quiet innovations on the samples ``first + i`` where
    ``sel[i]`` that allows for the bias error common to all of them:
    ``sum_c (sum_k nu_c)^2 / (n R_c + n^2 P_c)``, P_c the predicted bias variance at ``first``.
    Within an event the bias is frozen, so its error at the freeze is the same in every sample;
    the window statistic of :func:`detect` (white innovations) would take a long frozen
    stretch's bias error for a contact. chi-square(m) without a contact. ``run``: a window on
    the filter's nu_q and S_q."""
    stop = min(first + sel.size, run.samples)
    out = run.get(first, stop)
    nu = out["nu_q"][sel[: stop - first]]
    nu = nu[np.isfinite(nu).all(axis=1)]
    n = nu.shape[0]
    if n == 0:
        return 0.0
    total = nu.sum(axis=0)
    P = np.maximum(out["S_q"][0] - R, 0.0)
    return float(np.sum(total**2 / (n * R + n**2 * P)))


def confirmed(
    first: int,
    sel: np.ndarray,
    runs: Mapping[str, QuietInnovations],
    params: dict[str, kalman.FilterParams],
    th: Thresholds,
) -> bool:
    """A frozen segment stands when its shift statistic (:func:`shift_statistic`) beats the
    alarm level of a layout, or of both together."""
    stats = {name: shift_statistic(r, params[name].R, first, sel) for name, r in runs.items()}
    if any(v > th.on[name][0] for name, v in stats.items()):
        return True
    return "fused" in th.on and sum(stats.values()) > th.on["fused"][0]


def _frozen_segment_stands(
    frozen: np.ndarray,
    runs: Mapping[str, QuietInnovations],
    params: dict[str, kalman.FilterParams],
    th: Thresholds,
    s: int,
    e: int,
) -> bool:
    """Segments mostly outside the run's frozen span stand; the others must be confirmed."""
    inside = frozen[s : e + 1]
    if inside.mean() < 0.5:
        return True
    first = s + int(np.argmax(inside))
    return confirmed(first, inside[first - s :], runs, params, th)


def event_mask(spans: list[tuple[int, int, list[Detection]]], M: int, margin: int) -> np.ndarray:
    """Samples inside an event, widened by ``margin`` (the bias stays frozen there)."""
    mask = np.zeros(M, dtype=bool)
    for s, e, _ in spans:
        mask[max(0, s - margin) : min(M, e + margin + 1)] = True
    return mask


# ------------------------------------------------------------------------------------------
# a persistent external load: separable from the bias only by pose change


@dataclass(frozen=True)
class StaticLoad:
    """A persistent external wrench at the EE origin fitted jointly with the sensor biases.

    wrench: (6,) [f; mu] BY the environment ON the robot, F_0 axes, N and N m (an unmodelled
    payload's weight, a cable), its identifiable part; cov: (6, 6) its covariance; chi2:
    ``wrench^T info wrench`` (chi-square with as many dof as identifiable directions if there is
    no load); significant: chi2 above the level at STATIC_LOAD_ALPHA; samples: contact-free
    samples used. variation: (6,) ascending, per direction of the wrench, the share of its effect
    on the residuals that changes with the pose (the rest a constant bias absorbs): 0 at one
    pose; a direction is identifiable from STATIC_LOAD_MIN_VARIATION. weight_N: the arm's own
    weight, the bound of a plausible load force (STATIC_LOAD_MAX_WEIGHTS of it).
    """

    wrench: np.ndarray
    cov: np.ndarray
    chi2: float
    threshold: float
    significant: bool
    samples: int
    variation: np.ndarray
    weight_N: float

    @property
    def identifiable(self) -> bool:
        """True when the poses visited separate some direction of the wrench from the biases."""
        return bool(np.any(self.variation >= STATIC_LOAD_MIN_VARIATION))

    @property
    def plausible(self) -> bool:
        """True when the fitted force is at most STATIC_LOAD_MAX_WEIGHTS of the arm's weight."""
        return bool(np.linalg.norm(self.wrench[:3]) <= STATIC_LOAD_MAX_WEIGHTS * self.weight_N)

    @property
    def reported(self) -> bool:
        """An identifiable, plausible and significant load: the one the analysis reports."""
        return self.identifiable and self.plausible and self.significant


def _unit_load_effects(
    robot: model.RobotModel, q: np.ndarray, names: list[str]
) -> dict[str, np.ndarray]:
    """Residual per unit EE wrench component: {layout: (n, m, 6)} (docs/method.md §3.4 with unit F):
    ``-J^T`` for the joint torques, the transport into the sensor frame for the base."""
    J, p = dynamics.point_jacobians(robot, q, robot.ee_frame, np.zeros(3))
    effects = {
        "joints": -np.transpose(J, (0, 2, 1)),
        "base": dynamics.wrench_transport(p, robot.sensor_pose),
    }
    return {name: effects[name] for name in names}


def _load_regressor(
    layouts: dict[str, Layout], robot: model.RobotModel, q: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The stacked regressor X (n, nb, nb + 6) of one bias per channel and the EE wrench, and
    the residuals z (n, nb), at the samples idx of every layout."""
    names = list(layouts)
    effects = _unit_load_effects(robot, q[idx], names)
    n = idx.size
    nb = sum(len(layouts[k].channels) for k in names)
    blocks_X, blocks_z = [], []
    col = 0
    for name in names:
        m = len(layouts[name].channels)
        bias_cols = np.zeros((n, m, nb))
        bias_cols[:, np.arange(m), col + np.arange(m)] = 1.0
        blocks_X.append(np.concatenate([bias_cols, effects[name]], axis=2))
        blocks_z.append(layouts[name].res[idx])
        col += m
    return np.concatenate(blocks_X, axis=1), np.concatenate(blocks_z, axis=1)


def _trimmed_fit(X: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Trimmed weighted least squares of z on X: (theta, channel weights, rows used), or None
    when fewer than 50 rows stay. Contacts the mask missed are sparse outliers, a persistent
    load is everywhere; weights from each channel's robust post-fit scatter (MAD), rows whose
    weighted residual exceeds the 99.9 % chi-square level left out, four rounds."""
    n, nb = z.shape
    w = np.ones(nb)
    use = np.ones(n, dtype=bool)
    limit = chi2_ppf(0.999, nb)
    for _ in range(4):
        Xw = (X[use] * w[None, :, None]).reshape(int(use.sum()) * nb, -1)
        theta, *_ = np.linalg.lstsq(Xw, (z[use] * w).ravel(), rcond=None)
        r = z - np.einsum("knp,p->kn", X, theta)
        w = 1.0 / np.maximum([_mad_sigma(r[use, c]) for c in range(nb)], 1e-12)
        use = np.sum((r * w) ** 2, axis=1) < limit
        if use.sum() < 50:
            return None
    Xw = (X[use] * w[None, :, None]).reshape(int(use.sum()) * nb, -1)
    theta, *_ = np.linalg.lstsq(Xw, (z[use] * w).ravel(), rcond=None)
    return theta, w, use


def static_load(
    layouts: dict[str, Layout], robot: model.RobotModel, q: np.ndarray, quiet: np.ndarray
) -> StaticLoad | None:
    """Fit ``z_c(t) = b_c + (A(q_t) F)_c`` over contact-free samples, all layouts at once.

    A bias does not change with the pose; the residual of a persistent EE wrench F does
    (``A = -J_ee^T`` for the joint torques, the transport into the sensor frame for the base),
    so pose changes make both observable, and only they. Trimmed weighted
    least squares (:func:`_trimmed_fit`) on at most STATIC_LOAD_SAMPLES evenly spaced samples;
    the covariance is widened by the lag-1 autocorrelation rho of the post-fit residual
    (``n / n_eff = (1 + rho) / (1 - rho)``), since drift and model error make neighbouring
    samples alike. The information about F with the biases profiled out (the Schur complement
    S of the weighted normal matrix) against the information without them (G_FF) gives, by the
    generalised eigenproblem ``S u = lambda G_FF u``, the share lambda of each direction's effect
    that changes with the pose: 0 at a single pose, where a wrench and the biases are one.
    Only directions with lambda >= STATIC_LOAD_MIN_VARIATION are estimated and tested.
    """
    ok = quiet.copy()
    for lay in layouts.values():
        ok &= lay.valid & np.isfinite(lay.res).all(axis=1)
    idx = np.flatnonzero(ok)
    if idx.size < 50:
        return None
    idx = idx[np.unique(np.linspace(0, idx.size - 1, STATIC_LOAD_SAMPLES).astype(int))]
    X, z = _load_regressor(layouts, robot, q, idx)
    fitted = _trimmed_fit(X, z)
    if fitted is None:
        return None
    theta, w, use = fitted
    n, nb = int(use.sum()), z.shape[1]
    Xw = (X[use] * w[None, :, None]).reshape(n * nb, -1)
    r = (z[use] - np.einsum("knp,p->kn", X[use], theta)) * w
    rho = float(np.clip(np.mean(r[1:] * r[:-1]) / max(np.mean(r**2), 1e-300), 0.0, 0.99))
    G = Xw.T @ Xw
    Gbb, GbF, GFF = G[:nb, :nb], G[:nb, nb:], G[nb:, nb:]
    S = GFF - GbF.T @ np.linalg.solve(Gbb, GbF)
    # whiten by G_FF = L L^T: M = L^-1 S L^-T has the shares lambda as eigenvalues
    g, U = np.linalg.eigh((GFF + GFF.T) / 2)
    keep = g > 1e-12 * max(float(g.max()), 1e-300)
    Linv = (U[:, keep] / np.sqrt(g[keep])).T  # (k, 6): L^-1 on the range of G_FF
    lam, W = np.linalg.eigh(Linv @ ((S + S.T) / 2) @ Linv.T)
    variation = np.zeros(6)
    variation[6 - lam.size :] = np.clip(lam, 0.0, 1.0)
    ident = lam >= STATIC_LOAD_MIN_VARIATION
    B = Linv.T @ W[:, ident]  # (6, dof): directions in F; B^T S B = diag(lam)
    widen = (1 - rho) / (1 + rho)
    Lt = (U[:, keep] * np.sqrt(g[keep])).T  # L^T on the range: Lt @ B = W[:, ident]
    c = W[:, ident].T @ (Lt @ theta[-6:])  # F's coordinates along B, each with information lam
    F = B @ c  # the identifiable part of the wrench
    info_c = lam[ident] * widen
    stat = float(np.sum(info_c * c**2))
    dof = int(ident.sum())
    gamma = float(chi2_isf(STATIC_LOAD_ALPHA, dof)) if dof else float("inf")
    covF = (B / np.maximum(info_c, 1e-300)) @ B.T
    weight = float(sum(i.mass for i in robot.pin_model.inertias[1:])) * G0
    return StaticLoad(F, covF, stat, gamma, stat > gamma, n, variation, weight)


# ------------------------------------------------------------------------------------------
# the whole stage


@dataclass(frozen=True)
class LayoutFilter:
    """Filter results of one layout on the grid (channel units): the run as a
    ``kalman.FilterTrack``, whose ``outputs`` give any of the filter's (M, m) arrays."""

    name: str
    layout: Layout
    noise: Noise
    params: kalman.FilterParams
    run: kalman.FilterTrack


@dataclass(frozen=True)
class Consistency:
    """NIS of one layout's contact-free samples against its chi-square bounds."""

    samples: int  # 10 ms blocks of contact-free data
    dof: int
    nis_mean: float
    bounds: tuple[float, float]  # 99 % two-sided bounds of the mean NIS for this many blocks
    exceed_fraction: float  # share of blocks with NIS above the 99 % quantile (expect 0.01)
    consistent: bool
    basis: str  # which blocks: "contact-free", or all of them when too few are


@dataclass(frozen=True)
class Event:
    """One collision event (times in s from the grid start; forces N; see summary.json)."""

    start: int
    end: int
    t_start_s: float
    t_end_s: float
    layouts: tuple[str, ...]
    detectors: tuple[str, ...]
    peak_force_N: float | None
    peak_force_by_layout: dict[str, float]
    peak_residual: dict[str, dict[str, Any]]
    link_hint: str | None
    link_hint_detail: dict[str, Any]
    peak_T_ratio: float  # largest statistic / alarm level
    false_alarm_probability: float  # of an event this strong anywhere in this log, if no contact
    start_uncertainty_s: float | None = None  # of the onset, about one standard error
    end_uncertainty_s: float | None = None  # of the release
    timing: Timing = Timing.INNOVATIONS


@dataclass(frozen=True)
class EventAnalysis:
    """Filters, events, thresholds, per-sample detection statistic and consistency."""

    filters: dict[str, LayoutFilter]
    events: tuple[Event, ...]
    mask: np.ndarray  # (M,) bool, event samples including the freeze margin
    thresholds: Thresholds
    statistic: dict[str, np.ndarray]  # per detector (M,): max over windows of T_w / alarm level
    consistency: dict[str, Consistency]
    passes: int
    static_load: StaticLoad | None = None
    window_cov: WindowCovariance | None = None  # the window sums' covariance the detector used
    # per layout: (block length n, (ceil(M / n), m) rho), the noise's local scale it divided by
    scale: dict[str, tuple[int, np.ndarray]] | None = None


_T = TypeVar("_T")


def per_layout(job: Callable[[str, Layout], _T], layouts: dict[str, Layout]) -> dict[str, _T]:
    """``job(name, layout)`` for every layout, on one thread per layout (at most two)."""
    if len(layouts) < 2:
        return {name: job(name, lay) for name, lay in layouts.items()}
    with ThreadPoolExecutor(min(2, len(layouts))) as pool:
        futures = {name: pool.submit(job, name, lay) for name, lay in layouts.items()}
        return {name: f.result() for name, f in futures.items()}


def _layout_pass(
    name: str,
    lay: Layout,
    *,
    mask: np.ndarray,
    dt: float,
    fcfg: FilterConfig,
    reference: bool,
) -> tuple[Noise, kalman.FilterParams]:
    """One detection pass's first work on one layout: its noise and filter parameters from the
    samples outside ``mask``."""
    noise = noise_model(lay.res, lay.valid & ~mask, dt, getattr(fcfg, name), fcfg, reference)
    return noise, filter_params(lay.res, lay.valid & ~mask, dt, noise, fcfg)


def _track(
    name: str,
    lay: Layout,
    *,
    mask: np.ndarray,
    dt: float,
    params: dict[str, kalman.FilterParams],
    cumulative: bool,
    nis: bool,
) -> kalman.FilterTrack:
    """The layout's filter run as a track; with ``nis``, the block sums its NIS check needs."""
    block = max(1, round(NOISE_BLOCK_S / dt)) if nis else 0
    return kalman.track_filter(
        lay.res, mask, lay.valid, dt, params[name], cumulative=cumulative, block=block
    )


def detector_channels(dof: dict[str, int]) -> dict[str, slice]:
    """Each detector's channels among the layouts' stacked innovations (the layouts in order;
    the fused detector all of them)."""
    out: dict[str, slice] = {}
    col = 0
    for name, m in dof.items():
        out[name] = slice(0, col) if name == "fused" else slice(col, col + m)
        col += 0 if name == "fused" else m
    return out


def _covariance_measurable(quiet: np.ndarray, lag: int) -> bool:
    """Enough contact-free samples for the window covariance (COV_MIN_LAGS lags' worth and
    half of the log); else a pass keeps the previous pass's (the first: white)."""
    n = int(np.count_nonzero(quiet))
    return n >= COV_MIN_LAGS * max(lag, 1) and n >= quiet.size / 2


def innovation_covariance(
    parts: list[np.ndarray],
    ok: np.ndarray,
    lag: int,
    dof: dict[str, int],
    th: Thresholds,
    reference: bool = False,
) -> WindowCovariance:
    """The covariance of every detector's window sums (``ftaudit.whitening``) from the layouts'
    cumulative sums of normalised quiet innovations ``parts``, over the samples ``ok``."""
    gamma, blocks, dropped = whitening.autocovariance(parts, ok, lag, reference)
    return whitening.window_covariances(
        gamma, lag, th.windows, detector_channels(dof), blocks, dropped
    )


def _detect_reference(
    runs: dict[str, kalman.FilterRun],
    layouts: dict[str, Layout],
    dof: dict[str, int],
    th: Thresholds,
    quiet: np.ndarray,
    lag: int,
    previous: WindowCovariance,
    scales: dict[str, tuple[int, np.ndarray]],
    measure: bool,
) -> tuple[list[Detection], dict[str, np.ndarray], dict[str, np.ndarray], WindowCovariance]:
    """A pass's detection written plainly: normalised innovations from the full filter outputs
    divided by their local scale, their cumulative sums per detector (the fused one on a
    stacked copy), their window covariance from the samples ``quiet`` (plain lag sums),
    detect_reference."""
    w = {name: normalised_innovations(runs[name], lay.valid) for name, lay in layouts.items()}
    for name, (n, rho) in scales.items():
        w[name] = w[name] / whitening.expand(rho, n, w[name].shape[0])
    v = {name: lay.valid for name, lay in layouts.items()}
    if "fused" in dof:
        w["fused"] = np.hstack([w["joints"], w["base"]])
        v["fused"] = v["joints"] & v["base"]
    found: list[Detection] = []
    stat: dict[str, np.ndarray] = {}
    C: dict[str, np.ndarray] = {}
    for name in dof:
        C[name], _ = cumulative(w[name], v[name])
    cov = previous
    if measure and _covariance_measurable(quiet, lag):
        cov = innovation_covariance([C[name] for name in layouts], quiet, lag, dof, th, True)
    for name in dof:
        d, stat[name] = detect_reference(name, C[name], valid_count(v[name]), th, cov)
        found += d
    return found, stat, C, cov


def _without_ends(lay: Layout, half: int) -> Layout:
    """The layout with its first and last ``half`` samples not valid: there the acceleration's
    centred fit is evaluated off its centre, an extrapolation with several times its noise."""
    if half <= 0 or lay.valid.size <= 2 * half:
        return lay
    valid = lay.valid.copy()
    valid[:half] = False
    valid[-half:] = False
    return replace(lay, valid=valid)


def silenced(layouts: Mapping[str, Layout], dof: Mapping[str, int]) -> set[str]:
    """The detectors whose events are not contacts: a dead layout's and the fused one with it
    (``ftaudit.sanity`` reports the sensor as constant and withholds its verdicts)."""
    dead = {name for name, lay in layouts.items() if sanity.dead(lay)}
    return dead | ({"fused"} if dead and "fused" in dof else set())


def _cum(run: kalman.FilterTrack) -> np.ndarray:
    assert run.cum is not None
    return run.cum


def analyse_events(
    res: Residuals,
    robot: model.RobotModel,
    q: np.ndarray,
    dt: float,
    fcfg: FilterConfig,
    dcfg: DetectionConfig,
    reference: bool = False,
    integrated: Integrated | None = None,
    lag: int | None = None,
) -> tuple[EventAnalysis, list[Finding]]:
    """Filter both layouts, detect events in passes, time them (on the momentum residual
    ``integrated`` when given: :func:`finalise_extents`) and describe each event.

    ``lag`` (samples): beyond it the innovations are taken as white (the acceleration
    estimate's window; default the default window at this rate). The innovations are divided
    by the noise's local scale (``whitening.local_scale``). The first pass tests the window sums
    as white (an upper bound of the whitened statistic: the window covariance's eigenvalues are
    at least 1), and every later pass with their covariance measured outside the previous
    pass's events, so that no contact enters it.
    A dead layout (every channel holding one value) has no events, and the fused detector
    none with it (:func:`silenced`).

    The fast path keeps compact filter runs (``kalman.track_filter``: cumulative sums and
    checkpoints, outputs recomputed where needed), runs the layouts on two threads and the
    detectors in one compiled pass; ``reference=True`` takes every plain path instead (full
    filter outputs, numpy noise estimate, detect_reference, the numpy partition and NIS check),
    for the tests that compare the two."""
    M = res.t_ns.size
    if lag is None:
        lag = max(1, round(AlignmentConfig().accel_window_s / dt))
    layouts = {name: _without_ends(lay, lag // 2) for name, lay in res.layouts().items()}
    dof = {name: len(lay.channels) for name, lay in layouts.items()}
    if len(layouts) > 1:
        dof["fused"] = sum(dof.values())
    th = thresholds(dof, 1.0 / dt, dcfg.windows_s, dcfg)
    mute = silenced(layouts, dof)
    margin = round(dcfg.margin_s / dt)
    quiet_all = np.ones(M, dtype=bool)
    for lay in layouts.values():
        quiet_all &= lay.valid
    cov = whitening.white(dof, th.windows)
    # the noise's local scale along the motion (its acceleration share follows the pose)
    scales = {
        name: whitening.local_scale(lay.res, lay.valid, lag, dt, reference)
        for name, lay in layouts.items()
    }
    mask = np.zeros(M, dtype=bool)
    passes = 0
    converged = False
    runs: dict[str, kalman.FilterTrack] = {}
    # the valid counts of the detectors as rows of one array, which detect() uses as it is
    # (the same in every pass; int32: half the memory of float64, the same statistic). Each
    # pass's sums and maxima are made anew: kept from the previous pass (no page faults), they
    # were held beside the noise estimate's buffers, and an hour's peak grew by 0.25 GB
    cvs = np.zeros((0, M + 1), dtype=np.int32)
    if not reference:
        valid = [lay.valid for lay in layouts.values()]
        if "fused" in dof:
            valid.append(layouts["joints"].valid & layouts["base"].valid)
        cvs = np.zeros((len(valid), M + 1), dtype=np.int32 if M < 2**31 else np.int64)
        for row, v in zip(cvs, valid, strict=True):
            np.cumsum(v, out=row[1:])
        del valid
    for attempt in range(1, dcfg.passes + 1):
        passes = attempt
        runs = {}
        stat: dict[str, np.ndarray] = {}
        # noise from the contact-free samples found so far (all samples in the first pass);
        # the layouts are independent: one thread each (the compiled kernels release the GIL)
        job = functools.partial(_layout_pass, mask=mask, dt=dt, fcfg=fcfg, reference=reference)
        done = per_layout(job, layouts)
        noise = {name: x[0] for name, x in done.items()}
        params = {name: x[1] for name, x in done.items()}
        del done
        C: dict[str, Cumulative] | dict[str, np.ndarray]
        quiet: dict[str, QuietInnovations]
        if reference:
            full = {
                name: kalman.run_filter(lay.res, mask, lay.valid, dt, params[name])
                for name, lay in layouts.items()
            }
            found, stat, C, cov = _detect_reference(
                full, layouts, dof, th, quiet_all & ~mask, lag, cov, scales, attempt > 1
            )
            quiet = {name: _FullRun(r) for name, r in full.items()}
            del full
        else:
            # no NIS block sums: only the reported run's are checked (an hour: 73 MiB, 0.08 s)
            track = functools.partial(
                _track, mask=mask, dt=dt, params=params, cumulative=True, nis=False
            )
            runs = per_layout(track, layouts)
            # the pass's sums are its own: divided by the local scale where they are
            sums = {
                name: whitening.rescaled(_cum(runs[name]), *scales[name], in_place=True)
                for name in layouts
            }
            C = {name: Cumulative((sums[name],), cvs[i]) for i, name in enumerate(layouts)}
            if "fused" in dof:
                C["fused"] = Cumulative((C["joints"].parts[0], C["base"].parts[0]), cvs[-1])
            if attempt > 1 and _covariance_measurable(quiet_all & ~mask, lag):
                parts = [sums[name] for name in layouts]
                cov = innovation_covariance(parts, quiet_all & ~mask, lag, dof, th)
            del sums
            found, stat = detect(C, th, cov)
            quiet = {name: kalman.OutputWindow(r, ("nu_q", "S_q")) for name, r in runs.items()}
        # a segment mostly inside the span the run had frozen is tested against the bias error
        # its samples share (a stretch masked only because the previous pass's bias absorbed
        # and released a contact would otherwise sustain itself); segments seen with the bias
        # tracking stand on the window statistic
        found = [d for d in found if d.detector not in mute]
        keep = functools.partial(_frozen_segment_stands, mask, quiet, params, th)
        groups = group_events(found, C, th, margin, keep, reference)
        del C, quiet, keep
        new_mask = event_mask(groups, M, margin)
        changed = int(np.count_nonzero(new_mask != mask))
        mask = new_mask
        converged = changed <= CONVERGED_FRACTION * max(int(mask.sum()), 1)
        if converged:
            break
    del cvs
    # the reported filter must be the one run with the reported mask, with its NIS block sums
    # (the passes' runs have none; with an unchanged mask, the same run again)
    runs = {}
    track = functools.partial(_track, mask=mask, dt=dt, params=params, cumulative=False, nis=True)
    runs = per_layout(track, layouts)
    filters = {
        name: LayoutFilter(name, lay, noise[name], params[name], replace(runs[name], cum=None))
        for name, lay in layouts.items()
    }
    del runs
    t0 = res.t_ns[0] if M else 0
    timed = finalise_extents(groups, integrated, filters, th, mask, margin, dt)
    events = tuple(_describe(x, g, filters, robot, q, res.t_ns, t0, th, M) for x, g in timed)
    consistency = {name: _consistency(f, mask, th, dt, reference) for name, f in filters.items()}
    # a persistent EE load, told from the biases by pose change over the contact-free samples;
    # reported, not subtracted (a slowly building contact is not constant, and drift is not a
    # load: removing a fitted constant load from the whole log would hide or invent events)
    load = static_load(layouts, robot, q, ~mask)
    findings = _findings(consistency, events, passes, converged)
    return (
        EventAnalysis(
            filters=filters,
            events=events,
            mask=mask,
            thresholds=th,
            statistic=stat,
            consistency=consistency,
            passes=passes,
            static_load=load,
            window_cov=cov,
            scale=scales,
        ),
        findings + _load_findings(load),
    )


def _load_findings(load: StaticLoad | None) -> list[Finding]:
    """The persistent load when it is reported; else why the log cannot tell one."""
    if load is None:
        return [
            Finding(
                "filter.static_load_unidentifiable",
                Severity.INFO,
                "a persistent EE load is not identifiable from this log: fewer than 50 "
                "contact-free samples fit one load and one bias per channel",
            )
        ]
    f = load.wrench[:3]
    if not load.identifiable:
        return [
            Finding(
                "filter.static_load_unidentifiable",
                Severity.INFO,
                "a persistent EE load is not identifiable from this log: the poses visited change "
                f"its effect on the residuals by at most {100 * float(load.variation.max()):.2g} "
                f"% (at one pose a load and the sensor biases are one); record motion through "
                "several poses to tell an unmodelled payload",
            )
        ]
    if not load.plausible and load.significant:
        return [
            Finding(
                "filter.static_load_implausible",
                Severity.INFO,
                f"a persistent EE load is not identifiable from this log: the fit gives |f| "
                f"{np.linalg.norm(f):.3g} N, more than {STATIC_LOAD_MAX_WEIGHTS:g} x the arm's "
                f"own weight ({load.weight_N:.0f} N; an arm's rated payload is below it): model "
                "error or sensor drift rather than a load",
            )
        ]
    if not load.reported:
        return []
    sd = np.sqrt(np.diag(load.cov)[:3])
    return [
        Finding(
            "filter.static_load",
            Severity.WARNING,
            f"a persistent external load acts at the EE: force [{f[0]:.2f}, {f[1]:.2f}, "
            f"{f[2]:.2f}] N (+- [{sd[0]:.2f}, {sd[1]:.2f}, {sd[2]:.2f}]), |f| "
            f"{np.linalg.norm(f):.2f} N, seen through pose changes (chi2 {load.chi2:.0f} > "
            f"{load.threshold:.0f}); an unmodelled payload? the filter's bias then carries its "
            "pose-dependent part as drift; add it to [robot.payload] and analyse again",
        )
    ]


def _block_nis(run: kalman.FilterTrack, ok: np.ndarray, n: int) -> np.ndarray:
    """NIS of the blocks of n samples (from the start; a last partial block left out) whose
    samples are all ``ok`` with finite ``nu / sqrt(S)``: ``sum_c (sum_block w_c / sqrt(n))^2``.
    The filter's nu and S are recomputed CONSISTENCY_CHUNK samples (whole blocks) at a time."""
    nb = run.samples // n
    chunk = n * max(1, CONSISTENCY_CHUNK // n)
    parts = [np.zeros(0)]
    for a in range(0, nb * n, chunk):
        b = min(a + chunk, nb * n)
        out = run.outputs(("nu", "S"), a, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = out["nu"] / np.sqrt(out["S"])
        good = ok[a:b] & np.isfinite(w).all(axis=1)
        k = (b - a) // n
        wb = np.where(good[:, None], w, 0.0).reshape(k, n, -1).sum(axis=1)
        full = good.reshape(k, n).all(axis=1)
        parts.append(np.sum((wb / np.sqrt(n)) ** 2, axis=1)[full])
    return np.concatenate(parts)


def _block_nis_reference(run: kalman.FilterRun, ok: np.ndarray, n: int) -> np.ndarray:
    """:func:`_block_nis` on the full outputs of a filter run."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = run.nu / np.sqrt(run.S)
    good = ok & np.isfinite(w).all(axis=1)
    nb = w.shape[0] // n
    wb = np.where(good[:, None], w, 0.0)[: nb * n].reshape(nb, n, -1).sum(axis=1)
    full = good[: nb * n].reshape(nb, n).all(axis=1)
    return np.asarray(np.sum((wb / np.sqrt(n)) ** 2, axis=1)[full])


def _consistency(
    f: LayoutFilter, mask: np.ndarray, th: Thresholds, dt: float, reference: bool = False
) -> Consistency:
    """NIS on contact-free data against its chi-square bounds.

    The normalised innovations ``nu / sqrt(S)`` are summed over blocks of NOISE_BLOCK_S (10 ms)
    and divided by sqrt(block length): for a consistent filter each block's NIS,
    ``sum_c (block sum)^2 / n``, is chi-square(m), whether the noise is white or correlated over
    a few samples (as the noise model assumes); blocks touching an event or an invalid sample
    are left out.
    """
    n = max(1, round(NOISE_BLOCK_S / dt))
    m = f.layout.res.shape[1]
    r = f.run
    full = kalman.run_filter(r.z, r.event, r.valid, r.dt, r.params) if reference else None
    # the block sums the filter run made as it ran, when its event mask is the reported one
    made = r.block == n and r.blocks is not None and r.block_full is not None
    made = made and (r.event is mask or np.array_equal(r.event, mask))

    def block_nis(contact_free: bool) -> np.ndarray:
        ok = f.layout.valid & ~mask if contact_free else f.layout.valid
        if full is not None:
            return _block_nis_reference(full, ok, n)
        if made and r.blocks is not None and r.block_full is not None:
            row = 0 if contact_free else 1
            return np.asarray(np.sum((r.blocks[row] / np.sqrt(n)) ** 2, axis=1)[r.block_full[row]])
        return _block_nis(r, ok, n)

    nis = block_nis(True)
    basis = "contact-free"
    if nis.size < MIN_QUIET_BLOCKS:
        # events cover (nearly) the whole log: judge on every valid block instead, which is
        # itself a sign that the noise model is wrong
        nis = block_nis(False)
        basis = "all (too little contact-free data)"
    n = nis.size
    if n == 0:
        nan = float("nan")
        return Consistency(0, m, nan, (nan, nan), nan, False, "no valid data")
    lo, hi = chi2_ppf(np.array([0.005, 0.995]), n * m) / n
    mean = float(nis.mean())
    ok = bool(lo <= mean <= hi or abs(mean / m - 1) <= CONSISTENCY_TOLERANCE)
    ok = ok and basis == "contact-free"
    exceed = float(np.mean(nis > chi2_ppf(0.99, m)))
    return Consistency(n, m, mean, (float(lo), float(hi)), exceed, ok, basis)


def _findings(
    consistency: dict[str, Consistency],
    events: tuple[Event, ...],
    passes: int,
    converged: bool,
) -> list[Finding]:
    out = []
    for name, c in consistency.items():
        if not c.consistent:
            out.append(
                Finding(
                    f"filter.{name}.inconsistent",
                    Severity.WARNING,
                    f"{name} filter is inconsistent: mean NIS {c.nis_mean:.3g} on "
                    f"{c.samples} 10 ms blocks ({c.basis}), expected {c.dof} (99 % bounds "
                    f"{c.bounds[0]:.3g}..{c.bounds[1]:.3g}); the residual is not white noise "
                    "around a slow bias: model error or wrong noise; events may be false or "
                    "missed; set [filter] noise in the cell file or fix the model",
                )
            )
    if not converged:
        out.append(
            Finding(
                "events.not_converged",
                Severity.INFO,
                f"event extents still changed by more than "
                f"{100 * CONVERGED_FRACTION:g} % after {passes} detection passes",
            )
        )
    if events:
        out.append(
            Finding(
                "events.found",
                Severity.WARNING,
                f"{len(events)} collision event(s); largest estimated force "
                f"{max((e.peak_force_N or 0.0) for e in events):.1f} N",
            )
        )
    return out


def _responding(seg: dict[str, np.ndarray]) -> np.ndarray:
    """z-score of each channel's mean quiet innovation over the event (``seg``: the filter's
    outputs over it)."""
    nu = seg["nu_q"]
    S = seg["S_q"]
    ok = np.isfinite(nu) & np.isfinite(S)
    num = np.where(ok, nu, 0.0).sum(axis=0)
    den = np.sqrt(np.where(ok, S, 0.0).sum(axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.abs(num) / den, 0.0)


def _peak_residual(f: LayoutFilter, seg: dict[str, np.ndarray]) -> dict[str, Any]:
    nu = np.abs(np.nan_to_num(seg["nu_q"]))
    k, c = np.unravel_index(int(np.argmax(nu)), nu.shape)
    return {
        "channel": f.layout.channels[c],
        "value": float(seg["nu_q"][k, c]),
        "unit": f.layout.units[c],
    }


def significant_lstsq(A: np.ndarray, b: np.ndarray, z: float = 3.0) -> np.ndarray:
    """Least squares keeping only the singular directions the data determine.

    ``A x = b`` with b normalised to unit noise: with ``A = U S V^T`` the coefficient along
    ``v_i`` is ``(u_i . b) / s_i`` and its noise is ``1 / s_i``; a direction whose projection
    ``|u_i . b|`` is below z is noise (near a singular pose, a direction the joints hardly see)
    and is left out (minimum-norm estimate), instead of being amplified by ``1 / s_i``.
    """
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    c = U.T @ b
    keep = (np.abs(c) > z) & (S > 0)
    return np.asarray(Vt[keep].T @ (c[keep] / S[keep]))


def _joint_force(
    f: LayoutFilter,
    robot: model.RobotModel,
    q: np.ndarray,
    s: int,
    e: int,
    z: np.ndarray,
    ext_seg: np.ndarray,
) -> tuple[float | None, str | None]:
    """Peak contact force (N) from the joint torques, and the link it most likely acts on.

    Candidate contact points are the origins of the links from the most distal responding joint
    (z-score above SIGNIFICANT_Z) out to the EE. For each, the force that best explains the
    external torques ``tau_ext = -J_v^T f`` (least squares, i.e. the pseudo-inverse) leaves a
    misfit over all joints, normalised by each joint's noise; the candidate with the smallest
    misfit over the event wins (a force through a joint's axis leaves that joint silent, so the
    most distal responding joint alone can point to the wrong link).
    """
    resp = np.flatnonzero(z > SIGNIFICANT_Z)
    if resp.size == 0:
        return None, None
    links = [*model.link_frames(robot)[int(resp.max()) :], robot.ee_frame]
    idx = np.unique(np.linspace(s, e, min(e - s + 1, 100)).astype(int))
    ext = ext_seg[idx - s]
    sigma = f.noise.sigma
    best: tuple[float, float, str] | None = None
    for link in dict.fromkeys(links):
        J, _ = dynamics.point_jacobians(robot, q[idx], link, np.zeros(3))
        Jt = np.transpose(J[:, :3, :], (0, 2, 1))  # (n, dof, 3)
        misfit = 0.0
        peak = 0.0
        for i in range(idx.size):
            A = Jt[i] / sigma[:, None]
            b = -ext[i] / sigma
            force = significant_lstsq(A, b)
            misfit += float(np.sum((A @ force - b) ** 2))
            peak = max(peak, float(np.linalg.norm(force)))
        if best is None or misfit < best[0]:
            best = (misfit, peak, link)
    assert best is not None
    return best[1], best[2]


def _base_line(
    ext: np.ndarray, robot: model.RobotModel, q: np.ndarray, s: int
) -> tuple[float, dict[str, Any]]:
    """Peak force (N) and the line of action of the estimated base wrench ``ext`` (the filter's
    external effect over the event, which starts at sample s), in F_0."""
    norms = np.linalg.norm(ext[:, :3], axis=1)
    k = int(np.argmax(norms))
    fb, mub = ext[k, :3], ext[k, 3:]
    T = robot.sensor_pose
    R, r = T[:3, :3], T[:3, 3]
    f0 = R.T @ fb
    mu0 = R.T @ (mub - np.cross(r, fb))  # moment about the F_0 origin
    info: dict[str, Any] = {"force_N": f0.tolist()}
    nf = float(np.linalg.norm(f0))
    if nf > 0:
        p0 = np.cross(f0, mu0) / nf**2  # point of the line closest to the F_0 origin
        u = f0 / nf
        info.update(point_m=p0.tolist(), direction=u.tolist(), free_moment_Nm=float(mu0 @ u))
        links = model.link_frames(robot)
        dist = []
        for link in links:
            p = dynamics.frame_positions(robot, q[s + k : s + k + 1], link)[0]
            d = p - p0
            dist.append(float(np.linalg.norm(d - (d @ u) * u)))
        j = int(np.argmin(dist))
        info.update(nearest_link=links[j], distance_m=dist[j])
    return float(norms[k]), info


def _describe(
    extent: Extent,
    group: list[Detection],
    filters: dict[str, LayoutFilter],
    robot: model.RobotModel,
    q: np.ndarray,
    t_ns: np.ndarray,
    t0: int,
    th: Thresholds,
    M: int,
) -> Event:
    s, e = extent.start, extent.end
    detectors = tuple(sorted({d.detector for d in group}))
    layouts = tuple(x for x in ("joints", "base") if x in detectors) or ("fused",)
    by_layout: dict[str, float] = {}
    residual: dict[str, dict[str, Any]] = {}
    detail: dict[str, Any] = {}
    hint = None
    seg = {name: f.run.outputs(("e", "nu_q", "S_q"), s, e + 1) for name, f in filters.items()}
    if "joints" in filters:
        fj = filters["joints"]
        z = _responding(seg["joints"])
        force, link = _joint_force(fj, robot, q, s, e, z, seg["joints"]["e"])
        residual["joints"] = _peak_residual(fj, seg["joints"])
        if force is not None:
            by_layout["joints"] = force
            detail["joints"] = {"contact_link": link}
            hint = link
    if "base" in filters:
        fb = filters["base"]
        force_b, info = _base_line(seg["base"]["e"], robot, q, s)
        by_layout["base"] = force_b
        residual["base"] = _peak_residual(fb, seg["base"])
        detail["base"] = info
        if hint is None:
            hint = info.get("nearest_link")
    peak = by_layout.get("base", by_layout.get("joints"))
    ratio = max(d.peak_T / th.on[d.detector][th.windows.index(d.window)] for d in group)
    best = max(group, key=lambda d: d.peak_T / th.on[d.detector][th.windows.index(d.window)])
    tests = M * len(th.windows) * len(th.dof)
    p = float(min(1.0, chi2_sf(best.peak_T, th.dof[best.detector]) * tests))
    # a momentum change point is the first (last) sample with contact: the contact began
    # (ended) within the period before (after) it, reported at that period's middle
    half = 0.5 * (_seconds(1.0, t_ns) or 0.0) if extent.timing is Timing.MOMENTUM else 0.0
    return Event(
        start=s,
        end=e,
        t_start_s=float(t_ns[s] - t0) * 1e-9 - half,
        t_end_s=float(t_ns[e] - t0) * 1e-9 + half,
        layouts=layouts,
        detectors=detectors,
        peak_force_N=peak,
        peak_force_by_layout=by_layout,
        peak_residual=residual,
        link_hint=hint,
        link_hint_detail=detail,
        peak_T_ratio=float(ratio),
        false_alarm_probability=p,
        start_uncertainty_s=_seconds(extent.start_uncertainty, t_ns),
        end_uncertainty_s=_seconds(extent.end_uncertainty, t_ns),
        timing=extent.timing,
    )


def _seconds(samples: float | None, t_ns: np.ndarray) -> float | None:
    """A number of samples of the grid in s (None stays None)."""
    if samples is None or t_ns.size < 2:
        return None
    return float(samples) * float(t_ns[1] - t_ns[0]) * 1e-9


# ------------------------------------------------------------------------------------------
# the smallest force a detector sees


@functools.lru_cache(maxsize=256)
def noncentrality(gamma: float, m: int, p_detect: float) -> float:
    """lambda0: the noncentrality at which P(chi2_m(lambda) > gamma) = p_detect (cached: the
    same few thresholds are asked for at every pose and noise level)."""

    def f(lam: float) -> float:
        return ncx2_sf(gamma, m, lam) - p_detect

    hi = 1.0
    while f(hi) < 0:
        hi *= 2
    return brentq(f, 0.0 if f(1e-12) < 0 else 1e-12, hi)


def bias_time_constant(R: np.ndarray, q_b: np.ndarray, dt: float) -> np.ndarray:
    """Time constant (s) with which the steady-state bias filter absorbs a step, per channel.

    For a random walk of intensity q_b seen in white noise of variance R the steady-state gain
    is ``K = (-q dt + sqrt(q^2 dt^2 + 4 q dt R)) / (2 R)`` (scalar Riccati fixed point); a step
    decays from the innovation as ``(1 - K)^k``, i.e. with ``tau = -dt / ln(1 - K)``.
    """
    qd = q_b * dt
    K = (-qd + np.sqrt(qd**2 + 4 * qd * R)) / (2 * R)
    with np.errstate(divide="ignore"):
        return np.where(K > 0, -dt / np.log1p(-K), np.inf)


def window_terms(
    windows: tuple[int, ...],
    gamma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    m: int,
    p_detect: float,
    duration_s: float,
) -> Iterator[tuple[int, np.ndarray, float]]:
    """For each window (n samples) not longer than the contact: n, the bias absorption factor
    per channel ``a_c = tau_c / T (1 - exp(-T / tau_c))`` (T = n dt; 1 without absorption), and
    lambda0, the noncentrality that reaches p_detect at that window's alarm level."""
    for i, n in enumerate(windows):
        T = n * dt
        if T > duration_s + 1e-12:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(np.isfinite(tau_b), tau_b / T * -np.expm1(-T / tau_b), 1.0)
        yield n, a, noncentrality(float(gamma[i]), m, p_detect)


def force_detectability(
    H_dir: np.ndarray,
    sigma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    windows: tuple[int, ...],
    gamma: np.ndarray,
    p_detect: float,
    duration_s: float,
    whiten: np.ndarray | None = None,
) -> np.ndarray:
    """Smallest constant force (N) in a given direction that a detector sees with p_detect.

    H_dir: (N, m) residual per newton (``H u``); sigma: (m,) white noise, or (N, m) per sample
    (the noise's local scale); tau_b: (m,) bias time constant (s). A step of force F lasting at
    least the window leaves in the quiet innovation ``F (H u)_c exp(-t / tau_c)`` (the bias
    filter absorbs it), whose window mean over n samples is attenuated by
    ``a_c = tau_c / T (1 - exp(-T / tau_c))``, T = n dt. The GLR's noncentrality is
    ``n F^2 sum_c (a_c (H u)_c / sigma_c)^2``; detection needs ``lambda0(gamma_w, m, P_D)``.
    The result is the minimum over the windows not longer than the contact. (N,) N, inf where
    the direction is unseen. With ``whiten`` (W, m, m), the whiteners W_n of the window sums'
    covariance that the detector tests with (:class:`WindowCovariance`), the noncentrality is
    ``n F^2 |W_n (a H u / sigma)|^2`` (correlated innovations; the identity gives the above).
    """
    best = np.full(H_dir.shape[0], np.inf)
    m = sigma.shape[-1]
    for n, a, lam0 in window_terms(windows, gamma, tau_b, dt, m, p_detect, duration_s):
        mu = a * H_dir / sigma
        if whiten is not None:
            mu = mu @ whiten[windows.index(n)].T
        g = n * np.sum(mu**2, axis=1)
        with np.errstate(divide="ignore"):
            f = np.where(g > 0, np.sqrt(lam0 / np.maximum(g, 1e-300)), np.inf)
        best = np.minimum(best, f)
    return best
