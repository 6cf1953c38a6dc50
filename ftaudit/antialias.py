"""Anti-alias low-pass for a stream sampled faster than the joint grid, before it is resampled.

Point interpolation of a faster F/T stream onto the joint grid folds everything above the grid's
Nyquist frequency (its white noise included) into the grid's band. The stream is therefore
filtered on its own samples first: a Kaiser-windowed sinc (Oppenheim & Schafer, Discrete-Time
Signal Processing, section 7.5.3) with its passband edge at PASS_EDGE and its stopband edge at
STOP_EDGE of the grid rate (the stopband starts at the grid's Nyquist frequency), ATTENUATION_DB
down there. The filter is symmetric and applied centred (zero phase): it delays nothing, so the
clock offset found against the model is applied to the filtered stream as it was to the raw
one. Each run of samples between gaps is filtered on its own, its ends mirrored.
"""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ftaudit import kernels

PASS_EDGE = 0.4  # x grid rate: flat to here (the contacts' and the motion's band)
STOP_EDGE = 0.5  # x grid rate: the grid's Nyquist frequency
ATTENUATION_DB = 60.0
SAME_RATE = 1.01  # rates within 1 % are one nominal rate (clock skew), interpolated as they are


def needs_lowpass(rate_hz: float, grid_rate_hz: float) -> bool:
    """Whether a stream at ``rate_hz`` is faster than the grid and must be low-passed first."""
    return rate_hz > SAME_RATE * grid_rate_hz


def kaiser_parameters(rate_hz: float, grid_rate_hz: float) -> tuple[int, float, float]:
    """(taps, Kaiser beta, cutoff Hz) of the low-pass: Kaiser's length and beta formulas for
    ATTENUATION_DB over the transition PASS_EDGE..STOP_EDGE x grid rate (odd length), the
    cutoff in the transition's middle."""
    A = ATTENUATION_DB
    beta = 0.1102 * (A - 8.7) if A > 50 else 0.5842 * (A - 21) ** 0.4 + 0.07886 * (A - 21)
    width = 2 * math.pi * (STOP_EDGE - PASS_EDGE) * grid_rate_hz / rate_hz  # rad/sample
    taps = math.ceil((A - 7.95) / (2.285 * width)) + 1
    taps += 1 - taps % 2
    return taps, beta, 0.5 * (PASS_EDGE + STOP_EDGE) * grid_rate_hz


def lowpass_taps(rate_hz: float, grid_rate_hz: float, reference: bool = False) -> np.ndarray:
    """The filter's taps, unit gain at 0 Hz: ``h_n = w_n 2 fc/fs sinc(2 fc/fs (n - (N-1)/2))``
    with w the Kaiser window (numpy); ``reference``: ``scipy.signal.firwin``."""
    taps, beta, fc = kaiser_parameters(rate_hz, grid_rate_hz)
    if reference:
        from scipy.signal import firwin

        return np.asarray(firwin(taps, fc, window=("kaiser", beta), fs=rate_hz))
    x = 2 * fc / rate_hz
    h = x * np.sinc(x * (np.arange(taps) - (taps - 1) / 2)) * np.kaiser(taps, beta)
    return np.asarray(h / h.sum())


def lowpass(
    x: np.ndarray, t_ns: np.ndarray, max_dt_ns: float, h: np.ndarray, reference: bool = False
) -> np.ndarray:
    """x (n, m) at times t_ns (n,) filtered with the symmetric taps h, each run between steps
    longer than max_dt_ns on its own with mirrored ends (scipy.ndimage's ``mode="reflect"``);
    a new (n, m) array. Compiled (``kernels.correlate_columns`` on the mirrored run, columns on
    two threads); ``reference``: ``scipy.ndimage.correlate1d``."""
    out = np.empty(x.shape, dtype=np.float64)
    cuts = np.flatnonzero(np.diff(t_ns) > max_dt_ns) + 1
    bounds = np.concatenate(([0], cuts, [t_ns.size]))
    half = h.size // 2
    for i0, i1 in itertools.pairwise(bounds.tolist()):
        seg = np.asarray(x[i0:i1], dtype=np.float64)
        if reference or seg.shape[0] <= half:
            from scipy.ndimage import correlate1d

            out[i0:i1] = correlate1d(seg, h, axis=0, mode="reflect")
            continue
        padded = np.pad(seg, ((half, half), (0, 0)), mode="symmetric")
        symmetric = kernels.correlation_symmetry(h)
        groups = [g for g in np.array_split(np.arange(seg.shape[1]), 2) if g.size]
        cols = [np.ascontiguousarray(padded[:, g]) for g in groups]
        res = [np.empty_like(c) for c in cols]
        with ThreadPoolExecutor(len(groups)) as pool:  # the kernel releases the GIL
            jobs = [
                pool.submit(kernels.correlate_columns, c, h, symmetric, r)
                for c, r in zip(cols, res, strict=True)
            ]
            for job in jobs:
                job.result()
        for g, r in zip(groups, res, strict=True):
            out[i0:i1, g] = r[half : half + seg.shape[0]]
    return out
