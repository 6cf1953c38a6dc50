"""Kernels of the alignment stage: interpolation onto the grid, the stamps' validity, the
lag products of the clock-offset search and the correlation of the derivative filters."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit


@njit
def interp_span(
    ts: np.ndarray,
    values: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    t: np.ndarray,
    out: np.ndarray,
    i0: int,
    i1: int,
) -> None:
    """``np.interp`` of the columns ``cols`` of ``values[rows]`` (knots ``ts``, int64 ns, sorted,
    distinct) at the sorted times ``t[i0:i1]`` (int64 ns), into rows i0..i1-1 of ``out``
    (M, len(cols)) float64, so that two threads can make the two halves of the times.

    As align's reference: abscissae ``float64(ts - ts[0])`` and ``float64(t - ts[0])``; numpy's
    arithmetic for each point (value at a knot; ``slope * (x - x_j) + y_j`` between knots, the
    other knot's form where that is NaN; the first or last value outside). The knot before
    t[i0] is found by bisection, the rest by a walk along the knots."""
    n = ts.size
    k = cols.size
    t0 = ts[0]
    j = -1
    if i0 < i1:
        # the last knot at or before t[i0] (-1 when there is none), as the walk would find it
        x = np.float64(t[i0] - t0)
        a, b = 0, n  # ts[:a] are at or before x, ts[b:] after it
        while a < b:
            mid = (a + b) // 2
            if np.float64(ts[mid] - t0) <= x:
                a = mid + 1
            else:
                b = mid
        j = a - 1
    for i in range(i0, i1):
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


@njit
def interval_valid(ts: np.ndarray, t: np.ndarray, max_dt: float) -> np.ndarray:
    """align.interval_valid in one merge walk: True where the sorted time t lies inside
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
    inv = 1.0 / sc  # a product per term instead of a division (the same to an ulp or two)
    z = np.empty(m)
    # samples outer, lags inner: a sample's rows at consecutive lags are consecutive in memory
    for k in range(n):
        r = rows[k]
        for i in range(L):
            j = r + lags[i]
            s2 = 0.0
            for c in range(m):
                v = (meas[j, c] - pred[k, c]) * inv[c]
                z[c] = v
                b[i, c] += v
                s2 += v * v
            ss[i] += s2
            for q in range(p):
                acc = 0.0
                for c in range(m):
                    acc += At[k, c, q] * z[c]
                b[i, m + q] += acc
    return b, ss


def correlation_symmetry(fw: np.ndarray) -> int:
    """scipy.ndimage's test of a correlation filter: 1 symmetric, -1 antisymmetric, 0 neither
    (within DBL_EPSILON, as ndimage tests it)."""
    eps = float(np.finfo(np.float64).eps)
    size = fw.size
    if size % 2 == 0:
        return 0
    s1 = size // 2
    if all(abs(fw[s1 + i] - fw[s1 - i]) <= eps for i in range(1, s1 + 1)):
        return 1
    if all(abs(fw[s1 + i] + fw[s1 - i]) <= eps for i in range(1, s1 + 1)):
        return -1
    return 0


@njit
def correlate_columns(x: np.ndarray, fw: np.ndarray, symmetric: int, out: np.ndarray) -> None:
    """Interior of ``scipy.ndimage.correlate1d(x, fw, axis=0)`` (origin 0, odd length): writes
    ``out[k]`` for every k whose window lies inside x, in ndimage's order of operations
    (``symmetric`` from :func:`correlation_symmetry`); the rows within ``len(fw) // 2`` of the
    ends are left as they are."""
    M, m = x.shape
    size = fw.size
    s1 = size // 2
    s2 = size - s1 - 1
    for c in range(m):
        for k in range(s1, M - s2):
            if symmetric > 0:
                acc = x[k, c] * fw[s1]
                for jj in range(-s1, 0):
                    acc += (x[k + jj, c] + x[k - jj, c]) * fw[s1 + jj]
            elif symmetric < 0:
                acc = x[k, c] * fw[s1]
                for jj in range(-s1, 0):
                    acc += (x[k + jj, c] - x[k - jj, c]) * fw[s1 + jj]
            else:
                acc = x[k + s2, c] * fw[s1 + s2]
                for jj in range(-s1, s2):
                    acc += x[k + jj, c] * fw[s1 + jj]
            out[k, c] = acc
