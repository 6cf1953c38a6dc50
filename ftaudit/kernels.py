"""Compiled array kernels (numba) for the stages' fast paths; numba is imported here only.

Each kernel does one pass over samples with no temporaries of the log's length, and each has a
plain reference in its stage (numpy or SciPy) that the tests compare it with. Where the reference
is a numpy or SciPy routine whose arithmetic is known, the kernel repeats it operation for
operation, in the same order, so that the results are identical, not merely close:

- :func:`interp_columns` is ``np.interp`` per column (numpy's slope form
  ``slope * (x - x_j) + y_j``, the exact value at a knot, the edge values outside);
- :func:`column_moments` gives the sums of ``np.mean`` / ``np.std`` over axis 0 of a C array,
  which numpy accumulates row by row.

Kernels are compiled on first use and cached on disk (``cache=True``); they release the GIL
(``nogil=True``), so that the stages can run two of them at once on two threads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

_F = TypeVar("_F", bound=Callable[..., Any])


def njit(func: _F) -> _F:
    """``numba.njit(cache=True, nogil=True)`` with the signature kept for mypy (numba ships no
    stubs)."""
    return cast(_F, numba.njit(cache=True, nogil=True)(func))


@njit
def interp_columns(
    ts: np.ndarray, values: np.ndarray, rows: np.ndarray, cols: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """``np.interp`` of the columns ``cols`` of ``values[rows]`` (knots ``ts``, int64 ns, sorted,
    distinct) at the sorted times ``t`` (int64 ns): (M, len(cols)) float64.

    As align's reference: abscissae ``float64(ts - ts[0])`` and ``float64(t - ts[0])``; numpy's
    arithmetic for each point (value at a knot; ``slope * (x - x_j) + y_j`` between knots, the
    other knot's form where that is NaN; the first or last value outside).
    """
    M = t.size
    n = ts.size
    k = cols.size
    out = np.empty((M, k))
    t0 = ts[0]
    j = -1
    for i in range(M):
        x = np.float64(t[i] - t0)
        while j + 1 < n and np.float64(ts[j + 1] - t0) <= x:
            j += 1
        if j < 0:
            for c in range(k):
                out[i, c] = values[rows[0], cols[c]]
        elif j >= n - 1:
            # at the last knot or beyond it: numpy's right value
            for c in range(k):
                out[i, c] = values[rows[n - 1], cols[c]]
        else:
            xj = np.float64(ts[j] - t0)
            if xj == x:
                for c in range(k):
                    out[i, c] = values[rows[j], cols[c]]
            else:
                xj1 = np.float64(ts[j + 1] - t0)
                for c in range(k):
                    yj = values[rows[j], cols[c]]
                    yj1 = values[rows[j + 1], cols[c]]
                    slope = (yj1 - yj) / (xj1 - xj)
                    y = slope * (x - xj) + yj
                    if np.isnan(y):
                        y = slope * (x - xj1) + yj1
                        if np.isnan(y) and yj == yj1:
                            y = yj
                    out[i, c] = y
    return out


@njit
def column_moments(
    r: np.ndarray, p: np.ndarray, m: np.ndarray, valid: np.ndarray, all_valid: bool
) -> tuple[int, np.ndarray]:
    """Fit moments of three (M, k) arrays over the rows where ``valid``, per column, each sum
    accumulated row by row (as numpy reduces axis 0 of a C array):
    returns (n, out) with out (9, k) = mean r, mean p, mean m, then, about those means,
    mean (r - mean r)^2, mean (p - mean p)^2, mean (p - mean p)(r - mean r),
    mean (m - mean m)^2, max |r - mean r|, and 0."""
    M, k = r.shape
    out = np.zeros((9, k))
    n = 0
    s_r = np.zeros(k)
    s_p = np.zeros(k)
    s_m = np.zeros(k)
    for i in range(M):
        if all_valid or valid[i]:
            n += 1
            for c in range(k):
                s_r[c] += r[i, c]
                s_p[c] += p[i, c]
                s_m[c] += m[i, c]
    if n == 0:
        return 0, out
    mr = s_r / n
    mp = s_p / n
    mm = s_m / n
    rr = np.zeros(k)
    pp = np.zeros(k)
    pr = np.zeros(k)
    mmm = np.zeros(k)
    mx = np.zeros(k)
    for i in range(M):
        if all_valid or valid[i]:
            for c in range(k):
                dr = r[i, c] - mr[c]
                dp = p[i, c] - mp[c]
                dm = m[i, c] - mm[c]
                rr[c] += dr * dr
                pp[c] += dp * dp
                pr[c] += dp * dr
                mmm[c] += dm * dm
                a = abs(dr)
                if a > mx[c] or np.isnan(a):
                    mx[c] = a
    out[0] = mr
    out[1] = mp
    out[2] = mm
    out[3] = rr / n
    out[4] = pp / n
    out[5] = pr / n
    out[6] = mmm / n
    out[7] = mx
    return n, out


@njit
def _between(
    x: np.ndarray, center: float, absdev: bool, lo: float, hi: float, buf: np.ndarray
) -> tuple[int, int]:
    """Count the values below ``lo`` and copy those in [lo, hi] into buf (values are x, or
    |x - center| when absdev; buf longer than x); returns (below, copied)."""
    below = 0
    n = 0
    if absdev:
        for i in range(x.size):
            v = abs(x[i] - center)
            below += v < lo
            buf[n] = v  # branch-free: written always, kept when inside
            n += (v >= lo) & (v <= hi)
    else:
        for i in range(x.size):
            v = x[i]
            below += v < lo
            buf[n] = v
            n += (v >= lo) & (v <= hi)
    return below, n


def median(x: np.ndarray, center: float | None = None) -> float:
    """``np.median`` of a 1-D float64 array without NaN, or with ``center`` the median of
    ``np.abs(x - center)``: the same value, found by selection among the few values between two
    bounds from an evenly spaced subsample (one counting pass), with ``np.median`` itself where
    the bounds miss the middle or the array is small."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    n = x.size
    absdev = center is not None
    c = 0.0 if center is None else float(center)
    if n < 65536:
        return float(np.median(np.abs(x - c) if absdev else x))
    step = n // 16384
    sample = x[::step]
    sample = np.sort(np.abs(sample - c) if absdev else sample)
    ns = sample.size
    half = int(3 * np.sqrt(ns)) + 1
    lo = float(sample[max(ns // 2 - half, 0)])
    hi = float(sample[min(ns // 2 + half, ns - 1)])
    buf = np.empty(n + 1)  # pages are only touched as far as they are written
    below, count = _between(x, c, absdev, lo, hi, buf)
    ranks = (n // 2 - 1, n // 2) if n % 2 == 0 else (n // 2,)
    if any(not below <= r < below + count for r in ranks):
        return float(np.median(np.abs(x - c) if absdev else x))
    part = np.partition(buf[:count], [r - below for r in ranks])
    vals = part[[r - below for r in ranks]]
    return float(np.mean(vals)) if vals.size == 2 else float(vals[0])


@njit
def masked_cumsum(z: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``C`` (M + 1, m): ``C[0] = 0``, ``C[k + 1] = C[k] + (z[k] if ok[k] else 0)``, in
    np.cumsum's order (``C[1]`` is the first term itself)."""
    M, m = z.shape
    C = np.empty((M + 1, m))
    for c in range(m):
        C[0, c] = 0.0
    for k in range(M):
        for c in range(m):
            v = z[k, c] if ok[k] else 0.0
            C[k + 1, c] = v if k == 0 else C[k, c] + v
    return C


@njit
def block_increments(
    C: np.ndarray, k: np.ndarray, n: int, cnt_a: np.ndarray, cnt_b: np.ndarray, c0: int, c1: int
) -> np.ndarray:
    """Differences of consecutive block means of columns c0..c1-1, one row per column:
    ``(C[k + n] - C[k]) / cnt_b - (C[k] - C[k - n]) / cnt_a`` at each k."""
    out = np.empty((c1 - c0, k.size))
    for i in range(k.size):
        j = k[i]
        for c in range(c0, c1):
            a = (C[j + n, c] - C[j, c]) / cnt_b[i]
            out[c - c0, i] = a - (C[j, c] - C[j - n, c]) / cnt_a[i]
    return out


@njit
def interval_valid(ts: np.ndarray, t: np.ndarray, max_dt: float) -> np.ndarray:
    """align._interval_valid in one merge walk: True where the sorted time t lies inside
    [ts[0], ts[-1]] in an interval between knots no longer than max_dt, or on a knot."""
    n = ts.size
    out = np.empty(t.size, dtype=np.bool_)
    j = 0  # np.searchsorted(ts, t, side="right")
    for i in range(t.size):
        while j < n and ts[j] <= t[i]:
            j += 1
        jc = min(max(j, 1), n - 1)
        span = ts[jc] - ts[jc - 1]
        exact = ts[jc - 1] == t[i]  # (the reference clips j before this test too)
        inside = t[i] >= ts[0] and t[i] <= ts[n - 1]
        out[i] = inside and (span <= max_dt or exact)
    return out


@njit
def window_alarms(
    Ca: np.ndarray,
    Cb: np.ndarray,
    cvs: np.ndarray,
    use: np.ndarray,
    windows: np.ndarray,
    on: np.ndarray,
    off: np.ndarray,
    t_max: np.ndarray,
    runs: np.ndarray,
    peaks: np.ndarray,
) -> int:
    """The GLR of a mean shift over windows of n samples (events.window_statistic) of several
    detectors, without storing it.

    Ca (M + 1, ma), Cb (M + 1, mb): cumulative sums of two channel groups (Cb may have no
    columns); detector d sums the groups ``use[d]`` (D, 2) bool over its valid counts
    ``cvs[d]`` (D, M + 1): ``T = sum_c (C[k + 1, c] - C[k + 1 - n, c])^2 / count`` (0 where
    fewer than half the window is valid). ``on``, ``off`` (D, W): alarm and release levels per
    detector and window. Updates ``t_max`` (D, M) to ``max(t_max, T / on)`` over the windows
    and writes the runs of ``T > off`` that hold an alarm (``T > on``) into ``runs`` (R, 5)
    int64 [detector, window, first sample, last sample, first alarm] and ``peaks`` (R,) float64
    peak T, as many as fit; returns how many there are (call again with larger buffers when
    that is more than R: the maxima come out the same).
    """
    M = Ca.shape[0] - 1
    ma = Ca.shape[1]
    mb = Cb.shape[1]
    D = cvs.shape[0]
    cap = peaks.size
    count = 0
    NA = np.empty(M)
    NB = np.empty(M)
    for w in range(windows.size):
        n = windows[w]
        need = max(1, n // 2)
        # the two groups' numerators sum_c (C[k + 1, c] - C[k + 1 - n, c])^2
        for k in range(M):
            lo = k + 1 - n if k >= n - 1 else 0
            na = 0.0
            for c in range(ma):
                s = Ca[k + 1, c] - Ca[lo, c]
                na += s * s
            nb = 0.0
            for c in range(mb):
                s = Cb[k + 1, c] - Cb[lo, c]
                nb += s * s
            NA[k] = na
            NB[k] = nb
        for d in range(D):
            ua, ub = use[d, 0], use[d, 1]
            a_on, a_off = on[d, w], off[d, w]
            cv = cvs[d]
            tm = t_max[d]
            k1 = -1
            first = -1
            peak = 0.0
            for k in range(M + 1):
                T = 0.0
                if k < M:
                    lo = k + 1 - n if k >= n - 1 else 0
                    cnt = cv[k + 1] - cv[lo]
                    if cnt >= need:
                        num = 0.0
                        if ua:
                            num += NA[k]
                        if ub:
                            num += NB[k]
                        T = num / cnt
                    r = T / a_on
                    if r > tm[k]:
                        tm[k] = r
                if k < M and T > a_off:
                    if k1 < 0:
                        k1, first, peak = k, -1, T
                    elif T > peak:
                        peak = T
                    if first < 0 and T > a_on:
                        first = k
                elif k1 >= 0:
                    if first >= 0:
                        if count < cap:
                            runs[count, 0] = d
                            runs[count, 1] = w
                            runs[count, 2] = k1
                            runs[count, 3] = k - 1
                            runs[count, 4] = first
                            peaks[count] = peak
                        count += 1
                    k1 = -1
    return count


@njit
def lag_sums(
    meas: np.ndarray,
    rows: np.ndarray,
    pred: np.ndarray,
    sc: np.ndarray,
    At: np.ndarray,
    lags: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For each lag: the weighted residuals ``z_kc = (meas[rows_k + lag, c] - pred_kc) / sc_c``
    summed, ``[sum_k z_k, sum_k At_k^T z_k]`` (lags, 6 + p) with At (n, 6, p) (p may be 0), and
    ``sum_kc z_kc^2`` (lags,): the normal equations of the clock-offset fit at every lag."""
    n, m = pred.shape
    p = At.shape[2]
    L = lags.size
    b = np.zeros((L, m + p))
    ss = np.zeros(L)
    z = np.empty(m)
    # samples outer, lags inner: a sample's rows at consecutive lags are consecutive in memory
    for k in range(n):
        for i in range(L):
            j = rows[k] + lags[i]
            for c in range(m):
                v = (meas[j, c] - pred[k, c]) / sc[c]
                z[c] = v
                b[i, c] += v
                ss[i] += v * v
            for q in range(p):
                acc = 0.0
                for c in range(m):
                    acc += At[k, c, q] * z[c]
                b[i, m + q] += acc
    return b, ss


@njit
def to_sensor(w: np.ndarray, R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Wrenches w (N, 6) ``[f; m]`` moved into another frame: ``f' = R f``, ``m' = R m + r x f'``
    (the numpy form ``w[:, :3] @ R.T`` and ``np.cross(r, f')``, term by term; the products are
    not handed to a multithreaded BLAS, whose start-up costs more than the work here)."""
    n = w.shape[0]
    out = np.empty((n, 6))
    for k in range(n):
        for i in range(3):
            out[k, i] = R[i, 0] * w[k, 0] + R[i, 1] * w[k, 1] + R[i, 2] * w[k, 2]
        f0, f1, f2 = out[k, 0], out[k, 1], out[k, 2]
        c0 = r[1] * f2 - r[2] * f1
        c1 = r[2] * f0 - r[0] * f2
        c2 = r[0] * f1 - r[1] * f0
        for i in range(3):
            out[k, 3 + i] = R[i, 0] * w[k, 3] + R[i, 1] * w[k, 4] + R[i, 2] * w[k, 5]
        out[k, 3] += c0
        out[k, 4] += c1
        out[k, 5] += c2
    return out


@njit
def partition_costs(
    Cb: np.ndarray, edges: np.ndarray, beta: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The optimal-partitioning recursion of events.partition over blocks: ``F[t] = min_j F[j] +
    min(0, beta - L(j, t))``, ``L(j, t) = |Cb[t] - Cb[j]|^2 / (edges[t] - edges[j])``; returns F,
    the argmin j (the first, as np.argmin) and whether that segment is a shift (L > beta)."""
    nb = edges.size - 1
    m = Cb.shape[1]
    F = np.zeros(nb + 1)
    prev = np.zeros(nb + 1, dtype=np.int64)
    shift = np.zeros(nb + 1, dtype=np.bool_)
    for t in range(1, nb + 1):
        best = np.inf
        bj = 0
        bL = 0.0
        for j in range(t):
            acc = 0.0
            for c in range(m):
                d = Cb[t, c] - Cb[j, c]
                acc += d * d
            L = acc / (edges[t] - edges[j])
            cost = F[j] + min(0.0, beta - L)
            if cost < best:
                best, bj, bL = cost, j, L
        F[t] = best
        prev[t] = bj
        shift[t] = beta - bL < 0
    return F, prev, shift
