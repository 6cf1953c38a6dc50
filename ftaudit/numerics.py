"""The few SciPy routines the analysis needs, without importing scipy.stats, scipy.optimize or
scipy.signal.

Those three packages are slow to import (scipy.signal imports scipy.stats, which imports
scipy.optimize), a noticeable share of a short log's analysis; what the analysis uses of them
is small:

- chi-square and noncentral chi-square tails and quantiles: scipy.stats' distributions call the
  same scipy.special functions (``chdtrc``, ``chdtri``, ``gammaincinv``, the boost ``_ncx2_sf``),
  so these give their numbers bit for bit;
- ``brentq``: a port of SciPy's C ``brentq`` (Brent 1973, as in scipy/optimize/Zeros/brentq.c),
  with its default tolerances: the same iterates, the same root;
- ``nnls`` for the two- and three-column fits of the noise study: every support of the
  columns solved by least squares, the best feasible one kept (the problem is convex, so that is
  the optimum; SciPy's active-set iteration reaches the same point, to rounding);
- ``welch``: Welch's averaged periodogram with SciPy's defaults (periodic Hann window, half
  overlap, constant detrend, one-sided density), to rounding;
- Savitzky-Golay coefficients and the polynomial fits of the two ends (``mode="interp"``), with
  SciPy's own formulas and scipy.linalg's least squares: savgol_filter's numbers.

Each is tested against the SciPy function it stands for (tests/test_numerics.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import combinations
from typing import Any

import numpy as np
import scipy.special as sc

try:  # the boost noncentral chi-square tail that scipy.stats.ncx2.sf calls
    from scipy.special._ufuncs import _ncx2_sf
except ImportError:  # pragma: no cover - a SciPy that moved it: the distribution itself
    _ncx2_sf = None

BRENTQ_XTOL = 2e-12  # scipy.optimize.brentq's defaults
BRENTQ_RTOL = 4 * float(np.finfo(float).eps)
BRENTQ_MAXITER = 100


# ------------------------------------------------------------------------------------------
# chi-square


def chi2_sf(x: float | np.ndarray, df: float) -> Any:
    """``scipy.stats.chi2.sf(x, df)``."""
    return sc.chdtrc(df, x)


def chi2_isf(p: float | np.ndarray, df: float) -> Any:
    """``scipy.stats.chi2.isf(p, df)``: the level a chi-square(df) exceeds with probability p."""
    return sc.chdtri(df, p)


def chi2_ppf(p: float | np.ndarray, df: float) -> Any:
    """``scipy.stats.chi2.ppf(p, df)``: the level a chi-square(df) stays under with probability
    p."""
    return 2 * sc.gammaincinv(df / 2, p)


def ncx2_sf(x: float, df: float, nc: float) -> float:
    """``scipy.stats.ncx2.sf(x, df, nc)``: the tail of the noncentral chi-square."""
    if nc == 0:
        return float(sc.chdtrc(df, x))
    if _ncx2_sf is None:  # pragma: no cover
        from scipy.stats import ncx2

        return float(ncx2.sf(x, df, nc))
    return float(_ncx2_sf(x, df, nc))


# ------------------------------------------------------------------------------------------
# a root


def brentq(
    f: Callable[[float], float],
    a: float,
    b: float,
    xtol: float = BRENTQ_XTOL,
    rtol: float = BRENTQ_RTOL,
    maxiter: int = BRENTQ_MAXITER,
) -> float:
    """The root of ``f`` in [a, b] (f(a), f(b) of opposite signs) by Brent's method: inverse
    quadratic (or secant) steps while they shrink the bracket fast enough, bisection otherwise;
    converged when the bracket is under ``xtol + rtol |x|``. SciPy's C routine step by step."""
    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = float(f(xpre)), float(f(xcur))
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):  # a good short step
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = float(f(xcur))
    raise RuntimeError(f"brentq: no convergence in {maxiter} iterations")


# ------------------------------------------------------------------------------------------
# non-negative least squares of a few columns


def nnls(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """``scipy.optimize.nnls(A, b)`` for a few columns: argmin ||A x - b|| over x >= 0 and the
    residual norm. The optimum is the least-squares solution on its own support, so every
    support is solved and the best one whose solution is non-negative kept (2^n - 1 small
    solves; meant for n <= 8: a noise model's few terms, an arm's joints)."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    n = A.shape[1]
    if n > 8:
        raise ValueError(f"nnls here is for a few columns, not {n}")
    best, best_r = np.zeros(n), float(np.linalg.norm(b))
    for k in range(1, n + 1):
        for cols in combinations(range(n), k):
            sub = A[:, cols]
            x_s = np.linalg.lstsq(sub, b, rcond=None)[0]
            if np.any(x_s < 0):
                continue
            r = float(np.linalg.norm(sub @ x_s - b))
            if r < best_r:
                best = np.zeros(n)
                best[list(cols)] = x_s
                best_r = r
    return best, best_r


# ------------------------------------------------------------------------------------------
# power spectral density


def hann_periodic(n: int) -> np.ndarray:
    """``scipy.signal.get_window("hann", n)``: the DFT-even Hann window, by SciPy's formula
    (the symmetric window of n + 1 points, its last dropped)."""
    if n == 1:
        return np.ones(1)
    fac = np.linspace(-np.pi, np.pi, n + 1)
    w = np.zeros(n + 1)
    for k, a in enumerate((0.5, 0.5)):
        w += a * np.cos(k * fac)
    return w[:-1]


def welch(y: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.welch(y, fs=fs, nperseg=nperseg, axis=0)`` for real (N, m) columns:
    segments of nperseg samples every nperseg - nperseg // 2, each less its mean and times the
    periodic Hann window, their one-sided periodograms scaled to a density
    (unit^2/Hz: 1 / (fs sum w^2), doubled but at 0 and Nyquist) and averaged. Returns the
    frequencies (Hz) and the density (nfreq, m). One run of :class:`Welch`."""
    y = np.asarray(y, dtype=float)
    acc = Welch(y.shape[0], y.shape[1], fs, nperseg)
    acc.add(y)
    return acc.result()


class Welch:
    """:func:`welch` of N rows (m columns) given in blocks, in order (``add``): each segment's
    periodogram is made once its rows are in, from a copy of the same rows, and added in the
    segments' order, so that the blocks give the whole's density. Holds a segment's rows."""

    def __init__(self, N: int, m: int, fs: float, nperseg: int) -> None:
        self.nperseg = min(int(nperseg), N)
        self.hop = self.nperseg - self.nperseg // 2
        self.count = (N - self.nperseg // 2) // self.hop if self.nperseg > 0 else 0
        self.win = hann_periodic(self.nperseg)
        self.scale = 1.0 / (fs * float((self.win * self.win).sum()))
        self.freqs = np.fft.rfftfreq(self.nperseg, 1.0 / fs)
        self.total = np.zeros((self.freqs.size, m))
        self.pending = np.zeros((0, m))  # rows from the next segment's start
        self.done = 0

    def add(self, rows: np.ndarray) -> None:
        """The next rows (r, m)."""
        if self.done >= self.count:
            return
        rows = np.asarray(rows, dtype=float)
        pending = np.concatenate([self.pending, rows]) if self.pending.size else rows
        at = 0
        while self.done < self.count and pending.shape[0] - at >= self.nperseg:
            seg = pending[at : at + self.nperseg]
            X = np.fft.rfft((seg - seg.mean(axis=0)) * self.win[:, None], axis=0)
            self.total += (X.real**2 + X.imag**2) * self.scale
            self.done += 1
            at += self.hop
        self.pending = np.array(pending[at:]) if self.done < self.count else pending[:0]

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """The frequencies (Hz) and the density (nfreq, m)."""
        psd = self.total / max(self.count, 1)
        psd[1 : -1 if self.nperseg % 2 == 0 else None] *= 2
        return self.freqs, psd


# ------------------------------------------------------------------------------------------
# Savitzky-Golay


def savgol_coeffs(w: int, polyorder: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """``scipy.signal.savgol_coeffs(w, polyorder, deriv, delta)`` (odd w, use="conv"): the
    least-squares solution of A c = y, A the Vandermonde matrix of the window's offsets
    (reversed for a convolution), y the deriv-th unit vector times deriv! / delta^deriv."""
    from scipy.linalg import lstsq

    if polyorder >= w:
        raise ValueError("polyorder must be less than the window length")
    if deriv > polyorder:
        return np.zeros(w)
    pos = w // 2 - 0.5 if w % 2 == 0 else w // 2
    x = np.arange(-pos, w - pos, dtype=np.float64)[::-1]
    A = x ** np.arange(polyorder + 1, dtype=np.float64).reshape(-1, 1)
    y = np.zeros(polyorder + 1)
    y[deriv] = math.factorial(deriv) / (delta**deriv)
    rcond = float(np.finfo(np.float64).eps) * max(A.shape)
    return np.asarray(lstsq(A, y, cond=rcond)[0])


def savgol_twin(w: int, polyorder: int, deriv: int, delta: float) -> np.ndarray:
    """The smoothing that a Savitzky-Golay derivative applies to the derivative it estimates:
    the symmetric kernel K (w,) of unit sum with ``savgol(x, deriv) = K * x^(deriv)`` (a
    convolution) for any x whose deriv-th derivative is piecewise linear between samples.
    The derivative filter's coefficients summed deriv times (each sum a trapezoidal integral:
    the average of two neighbouring partial sums), times delta each time. Smoothing a signal
    with K puts it at the bandwidth of the estimated derivative: ``K * (M(q) a) = M(q)
    savgol(v, 1)`` up to the change of M over the window, where the estimate itself lags a
    jump of the jerk."""
    k = savgol_coeffs(w, polyorder, deriv, delta)
    for _ in range(deriv):
        c = np.concatenate([[0.0], np.cumsum(k) * delta])
        k = 0.5 * (c[1:] + c[:-1])
    k = 0.5 * (k + k[::-1])  # symmetric to rounding: the filter's symmetry, exactly
    return np.asarray(k / k.sum())


def _polyfit(y: np.ndarray, deg: int) -> np.ndarray:
    """SciPy's polyfit (numpy's, 2-D y) on the abscissae 0..len(y)-1: coefficients (deg + 1,
    m), highest power first."""
    from scipy.linalg import lstsq

    x = np.arange(0, y.shape[0], dtype=y.dtype)
    powers = np.flip(np.arange(deg + 1, dtype=x.dtype))
    lhs = x[:, None] ** powers[None, :]
    scale = np.sqrt(np.sum(lhs * lhs, axis=0))
    lhs /= scale
    rcond = x.shape[0] * float(np.finfo(x.dtype).eps)
    c = lstsq(lhs, y, cond=rcond)[0]
    return np.asarray((c.T / scale).T)


def _polyder(p: np.ndarray, m: int) -> np.ndarray:
    """SciPy's derivative of the polynomials in the columns of p (highest power first)."""
    if m == 0:
        return p
    n = p.shape[0]
    if n <= m:
        return np.zeros_like(p[:1, ...])
    dp = np.array(p[:-m, ...], copy=True)
    for k in range(m):
        dp *= np.arange(n - k - 1, m - k - 1, -1, dtype=p.dtype).reshape(
            (n - m,) + (1,) * (p.ndim - 1)
        )
    return dp


def savgol_edge(
    x: np.ndarray, polyorder: int, deriv: int, delta: float, first: int, stop: int
) -> np.ndarray:
    """savgol_filter's ``mode="interp"`` at one end: the polynomial of ``polyorder`` fitted to
    the window ``x`` (w, m), its deriv-th derivative evaluated at the window's samples
    first..stop-1, divided by delta^deriv."""
    p = _polyder(_polyfit(np.asarray(x, dtype=np.float64), polyorder), deriv)
    i = np.arange(first, stop, dtype=p.dtype).reshape(-1, 1)
    values = np.zeros_like(i)
    for j in range(p.shape[0]):
        values = values * i + p[j, ...]
    return np.asarray(values / (delta**deriv))
