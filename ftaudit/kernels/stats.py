"""Column statistics that several stages share: moments, medians, minima and maxima per bucket,
column copies and differences, bands, runs of a channel."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit


@njit
def column_moments(
    r: np.ndarray, m: np.ndarray, valid: np.ndarray, all_valid: bool
) -> tuple[int, np.ndarray]:
    """Fit moments of the residual r and measured m (M, k) and the prediction ``p = m - r``
    (made element by element, as ``m - r`` makes it) over the rows where ``valid``, per column,
    each sum accumulated row by row (as numpy reduces axis 0 of a C array):
    returns (n, out) with out (9, k) = mean r, mean p, mean m, then, about those means,
    mean (r - mean r)^2, mean (p - mean p)^2, mean (p - mean p)(r - mean r),
    mean (m - mean m)^2, max |r - mean r|, and 0. Its two passes are :func:`moment_sums` and
    :func:`centred_sums`, which a log given in blocks accumulates block after block."""
    k = r.shape[1]
    out = np.zeros((9, k))
    sums = np.zeros((3, k))
    n = moment_sums(r, m, valid, all_valid, sums)
    if n == 0:
        return 0, out
    means = sums / n
    acc = np.zeros((5, k))
    centred_sums(r, m, valid, all_valid, means, acc)
    out[0:3] = means
    out[3:7] = acc[0:4] / n
    out[7] = acc[4]
    return n, out


@njit
def moment_sums(
    r: np.ndarray, m: np.ndarray, valid: np.ndarray, all_valid: bool, sums: np.ndarray
) -> int:
    """Add to ``sums`` (3, k) the sums of r, p = m - r and m over the rows where ``valid``
    (row by row); the rows' count."""
    M, k = r.shape
    n = 0
    for i in range(M):
        if all_valid or valid[i]:
            n += 1
            for c in range(k):
                sums[0, c] += r[i, c]
                sums[1, c] += m[i, c] - r[i, c]
                sums[2, c] += m[i, c]
    return n


@njit
def centred_sums(
    r: np.ndarray,
    m: np.ndarray,
    valid: np.ndarray,
    all_valid: bool,
    means: np.ndarray,
    acc: np.ndarray,
) -> None:
    """Add to ``acc`` (5, k) the sums of (r - mean r)^2, (p - mean p)^2, (p - mean p)(r - mean
    r), (m - mean m)^2 over the rows where ``valid`` (row by row), and raise ``acc[4]`` to the
    largest |r - mean r| (NaN once one is); ``means`` (3, k) of r, p, m."""
    M, k = r.shape
    for i in range(M):
        if all_valid or valid[i]:
            for c in range(k):
                dr = r[i, c] - means[0, c]
                dp = (m[i, c] - r[i, c]) - means[1, c]
                dm = m[i, c] - means[2, c]
                acc[0, c] += dr * dr
                acc[1, c] += dp * dp
                acc[2, c] += dp * dr
                acc[3, c] += dm * dm
                a = abs(dr)
                if a > acc[4, c] or np.isnan(a):
                    acc[4, c] = a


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
def bucket_minmax(
    y: np.ndarray, valid: np.ndarray, edges: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> None:
    """``np.minimum.reduceat`` / ``np.maximum.reduceat`` over axis 0 of y (n, m) with the
    invalid rows as NaN, for the buckets edges[i]..edges[i + 1] - 1 (edges (B + 1,), rising,
    edges[B] = n), into lo, hi (B, m): numpy's NaN-propagating fold in its order
    (``a if a <= b or a is NaN else b``), without the masked copy."""
    m = y.shape[1]
    for i in range(edges.size - 1):
        for k in range(edges[i], edges[i + 1]):
            for c in range(m):
                v = y[k, c] if valid[k] else np.nan
                if k == edges[i]:
                    lo[i, c] = v
                    hi[i, c] = v
                else:
                    a = lo[i, c]
                    lo[i, c] = a if (a <= v or np.isnan(a)) else v
                    a = hi[i, c]
                    hi[i, c] = a if (a >= v or np.isnan(a)) else v


@njit
def columns(x: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = x.T``: the columns of x (n, m) as the rows of out (m, n), each contiguous (a
    table's columns; numpy's transposed copy of a narrow array took seven times as long)."""
    n, m = x.shape
    for k in range(n):
        for c in range(m):
            out[c, k] = x[k, c]


@njit
def difference_columns(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = (x - y).T`` for x, y (n, m), element by element as ``x - y`` makes it."""
    n, m = x.shape
    for k in range(n):
        for c in range(m):
            out[c, k] = x[k, c] - y[k, c]


@njit
def filter_bands(
    e: np.ndarray,
    b: np.ndarray,
    var_b: np.ndarray,
    nu: np.ndarray,
    S: np.ndarray,
    valid: np.ndarray,
    e_out: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    nis: np.ndarray,
) -> None:
    """What the report plots of a filter's outputs (n, m), in one pass: ``e_out`` = e, NaN where
    not ``valid``; ``lo``, ``hi`` = b -/+ 2 sqrt(max(var_b, 0)); and, when ``nis`` has n
    entries, the NIS ``sum_c nu^2 / S`` per sample (numpy's ``np.sum(nu ** 2 / S, axis=1)``,
    in its order)."""
    n, m = e.shape
    with_nis = nis.size == n
    for k in range(n):
        acc = 0.0
        for c in range(m):
            e_out[k, c] = e[k, c] if valid[k] else np.nan
            two_sd = 2 * np.sqrt(max(var_b[k, c], 0.0))
            lo[k, c] = b[k, c] - two_sd
            hi[k, c] = b[k, c] + two_sd
            if with_nis:
                acc += nu[k, c] * nu[k, c] / S[k, c]
        if with_nis:
            nis[k] = acc


@njit
def channel_runs(x: np.ndarray, keep: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Per column of x (M, m) over the rows where ``keep`` and the value is finite, one pass
    (the sensor-sanity checks, :mod:`ftaudit.sanity`): a (m, 9) float64 array of the count,
    the longest run of one value in consecutive such rows (its length and value), max and its
    count, min and its count, the count with ``|x| >= limits[c]`` (NaN limit: none) and the
    first such value. Runs, extremes and counts as the stage's numpy reference finds them.
    One :func:`channel_runs_step` over the whole log."""
    out, prev, run, first_at = channel_runs_state(x.shape[1])
    channel_runs_step(x, keep, limits, out, prev, run, first_at)
    for c in range(x.shape[1]):
        out[c, 8] = first_at[c]
    return out


@njit
def channel_runs_state(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`channel_runs_step`'s state before a log's first row (m columns)."""
    out = np.zeros((m, 9))
    for c in range(m):
        out[c, 2] = np.nan
        out[c, 3] = -np.inf
        out[c, 5] = np.inf
    return out, np.empty(m), np.zeros(m, dtype=np.int64), np.full(m, np.nan)


@njit
def channel_runs_step(
    x: np.ndarray,
    keep: np.ndarray,
    limits: np.ndarray,
    out: np.ndarray,
    prev: np.ndarray,
    run: np.ndarray,
    first_at: np.ndarray,
) -> None:
    """:func:`channel_runs`' pass over rows of a log, its state carried (updated in place) from
    the rows before: a log given in stretches runs as the whole log does (``out[:, 8]`` is
    ``first_at`` once every stretch was given)."""
    M, m = x.shape
    for i in range(M):
        if not keep[i]:
            run[:] = 0  # an excluded sample ends every run
            continue
        for c in range(m):
            v = x[i, c]
            if not np.isfinite(v):
                run[c] = 0
                continue
            n = out[c, 0]
            if run[c] > 0 and v == prev[c]:
                run[c] += 1
            else:
                run[c] = 1
                prev[c] = v
            if run[c] > out[c, 1]:  # the first longest run, as argmax takes it
                out[c, 1] = run[c]
                out[c, 2] = prev[c]
            if v > out[c, 3]:
                out[c, 3] = v
                out[c, 4] = 1
            elif v == out[c, 3]:
                out[c, 4] += 1
            if v < out[c, 5]:
                out[c, 5] = v
                out[c, 6] = 1
            elif v == out[c, 5]:
                out[c, 6] += 1
            if abs(v) >= limits[c]:
                out[c, 7] += 1
                if out[c, 7] == 1:
                    first_at[c] = v
            out[c, 0] = n + 1
