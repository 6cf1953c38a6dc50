"""Compiled array kernels (numba) for the stages' fast paths; numba is imported here only.

Each kernel does one pass over samples with no temporaries of the log's length, and each has a
plain reference in its stage (numpy or SciPy) that the tests compare it with. Where the reference
is a numpy or SciPy routine whose arithmetic is known, the kernel repeats it operation for
operation, in the same order, so that the results are identical, not merely close:

- :func:`interp_span` is ``np.interp`` per column (numpy's slope form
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


_COMPILED: list[Any] = []  # every kernel made by njit, in the stages' modules imported so far


def njit(func: _F) -> _F:
    """``numba.njit(cache=True, nogil=True)`` with the signature kept for mypy (numba ships no
    stubs)."""
    kernel = numba.njit(cache=True, nogil=True)(func)
    _COMPILED.append(kernel)
    return cast(_F, kernel)


def cache_is_cold() -> bool:
    """Whether no kernel has a compiled copy on disk for its current source, so that the first
    analysis compiles them all (about half a minute): numba's cache index of each kernel, read
    as numba reads it (missing, of another numba or of an older source: not usable). False
    when the cache cannot be inspected (a numba whose cache internals differ)."""
    try:
        return not any(k._cache._cache_file._load_index() for k in _COMPILED)
    except Exception:  # numba's private cache API: when it differs, say nothing
        return False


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
def column_moments(
    r: np.ndarray, m: np.ndarray, valid: np.ndarray, all_valid: bool
) -> tuple[int, np.ndarray]:
    """Fit moments of the residual r and measured m (M, k) and the prediction ``p = m - r``
    (made element by element, as ``m - r`` makes it) over the rows where ``valid``, per column,
    each sum accumulated row by row (as numpy reduces axis 0 of a C array):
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
                s_p[c] += m[i, c] - r[i, c]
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
                dp = (m[i, c] - r[i, c]) - mp[c]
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
def masked_cumsum(z: np.ndarray, ok: np.ndarray, c0: int, c1: int) -> np.ndarray:
    """``C`` (M + 1, c1 - c0) of columns c0..c1-1 of z: ``C[0] = 0``,
    ``C[k + 1] = C[k] + (z[k] if ok[k] else 0)``, in np.cumsum's order (``C[1]`` is the first
    term itself)."""
    M = z.shape[0]
    m = c1 - c0
    C = np.empty((M + 1, m))
    for c in range(m):
        C[0, c] = 0.0
    for k in range(M):
        for c in range(m):
            v = z[k, c0 + c] if ok[k] else 0.0
            C[k + 1, c] = v if k == 0 else C[k, c] + v
    return C


ALLAN_CAP = 1 << 18  # block ends per block length of the filter's noise estimate, at most


@njit
def allan_step(n: int, M: int) -> int:
    """The step between the block ends of the Allan increments of block length n over M
    samples: every max(1, n // 20)-th, and at most ALLAN_CAP of them. Increments a sample
    apart share all but one of their 2 n samples and add almost nothing to the robust spread
    an hour's millions of them give; the cap bounds the median's work on long logs (an hour
    of 10 ms blocks: every 14th block end, 257 000 increments instead of 3.6 million) and
    leaves logs under ALLAN_CAP samples (4.4 min at 1 kHz) as they were."""
    return max(1, n // 20, -(-(M - 2 * n + 1) // ALLAN_CAP))


@njit
def allan_count(cv: np.ndarray, n: int) -> int:
    """How many block ends :func:`allan_increments` takes for block length n (cv: (M + 1,))."""
    M = cv.shape[0] - 1
    i = 0
    for j in range(n, M - n + 1, allan_step(n, M)):
        i += (cv[j] - cv[j - n] >= 0.9 * n) and (cv[j + n] - cv[j] >= 0.9 * n)
    return i


@njit
def allan_increments(C: np.ndarray, cv: np.ndarray, n: int, c: int, out: np.ndarray) -> int:
    """The differences of consecutive block means of n samples of column c of the masked sums
    C (M + 1, m), ``(C[k + n] - C[k]) / cnt_b - (C[k] - C[k - n]) / cnt_a`` at every
    :func:`allan_step`-th block end k in n..M - n where both blocks' valid counts (from cv,
    ``cv[k] - cv[k - n]`` and ``cv[k + n] - cv[k]``) are at least 0.9 n, written to the start of
    out; returns how many (detect.noise_model's Allan rows, without arrays of them)."""
    M = C.shape[0] - 1
    step = allan_step(n, M)
    i = 0
    for j in range(n, M - n + 1, step):
        cnt_a = cv[j] - cv[j - n]
        cnt_b = cv[j + n] - cv[j]
        if cnt_a >= 0.9 * n and cnt_b >= 0.9 * n:
            a = (C[j + n, c] - C[j, c]) / cnt_b
            out[i] = a - (C[j, c] - C[j - n, c]) / cnt_a
            i += 1
    return i


@njit
def allan_group_increments(
    z: np.ndarray,
    ok: np.ndarray,
    c0: int,
    c1: int,
    cv: np.ndarray,
    ns: np.ndarray,
    out: np.ndarray,
    caps: np.ndarray,
) -> np.ndarray:
    """:func:`allan_increments` of :func:`masked_cumsum` ``(z, ok, c0, c1)`` for every block
    length ``ns[i]`` and every column c of the group, in one pass over z and without the sums
    (the same numbers: each running sum is made as masked_cumsum makes it, and only its last
    2 max(ns) + 1 values are kept). Block length i, column c goes to
    ``out[off_i + c * caps[i]:]`` with ``off_i = (c1 - c0) * sum(caps[:i])`` (caps[i]: at
    least the block ends of n = ns[i]); returns the count per block length (the same for
    every column: the valid counts are shared)."""
    M = z.shape[0]
    g = c1 - c0
    nn = ns.size
    span = 1
    for i in range(nn):
        span = max(span, 2 * ns[i] + 1)
    L = 1
    while L < span:
        L *= 2
    wrap = L - 1
    ring = np.zeros((L, g))  # C[k] at row k & wrap
    counts = np.zeros(nn, dtype=np.int64)
    ends = ns.copy()  # the next block end j of each length: n, n + step, ...
    steps = np.empty(nn, dtype=np.int64)
    offs = np.empty(nn, dtype=np.int64)
    total = 0
    for i in range(nn):
        steps[i] = allan_step(ns[i], M)
        offs[i] = total
        total += g * caps[i]
    for k in range(M):
        row = (k + 1) & wrap
        prev = k & wrap
        for c in range(g):
            v = z[k, c0 + c] if ok[k] else 0.0
            ring[row, c] = v if k == 0 else ring[prev, c] + v
        kk = k + 1  # C[kk] is known: the block ends j = kk - n are due
        for i in range(nn):
            n = ns[i]
            j = ends[i]
            if j + n != kk:
                continue
            ends[i] = j + steps[i]
            cnt_a = cv[j] - cv[j - n]
            cnt_b = cv[kk] - cv[j]
            if cnt_a >= 0.9 * n and cnt_b >= 0.9 * n:
                rj, ra = j & wrap, (j - n) & wrap
                for c in range(g):
                    a = (ring[row, c] - ring[rj, c]) / cnt_b
                    out[offs[i] + c * caps[i] + counts[i]] = a - (ring[rj, c] - ring[ra, c]) / cnt_a
                counts[i] += 1
    return counts


@njit
def finite_rows(z: np.ndarray) -> np.ndarray:
    """``np.isfinite(z).all(axis=1)`` of a 2-D float64 array in one pass (numpy makes the
    (n, m) mask and then folds its short rows: 0.07-0.14 s for an hour of 7 channels)."""
    n, m = z.shape
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        ok = True
        for c in range(m):
            ok = ok and np.isfinite(z[k, c])
        out[k] = ok
    return out


def warm_up() -> None:
    """Initialise numba and load one kernel from its cache: the first compiled call of a
    process costs about 0.27 s on the benchmark machine (numba sets up its compiler), the
    others a few ms. The pipeline calls this on the read stage's spare thread."""
    stamps = np.zeros(2, dtype=np.int64)
    interval_valid(stamps, stamps, 1.0)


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


NO_WHITENING = np.empty((0, 0, 0))  # whitened_window_alarms without whitening


@njit
def _window_numerators(
    Ca: np.ndarray,
    Cb: np.ndarray,
    k: int,
    lo: np.ndarray,
    Wab: np.ndarray,
    Wb: np.ndarray,
    s: np.ndarray,
    na: np.ndarray,
    nb: np.ndarray,
    nf: np.ndarray,
) -> None:
    """Per window w: the whitened squared window sums of group a (``na``), group b alone
    (``nb``) and both (``nf``), ``|W S|^2`` with S the window sum ending at k (group a then b)
    and W lower triangular: ``Wab[w]`` whitens the stacked sums (its leading block whitens group
    a alone), ``Wb[w]`` group b alone."""
    ma = Ca.shape[1]
    mb = Cb.shape[1]
    for w in range(lo.size):
        for c in range(ma):
            s[c] = Ca[k + 1, c] - Ca[lo[w], c]
        for c in range(mb):
            s[ma + c] = Cb[k + 1, c] - Cb[lo[w], c]
        acc_a = 0.0
        acc_f = 0.0
        for r in range(ma + mb):
            y = 0.0
            for c in range(r + 1):
                y += Wab[w, r, c] * s[c]
            if r < ma:
                acc_a += y * y
            acc_f += y * y
        acc_b = 0.0
        for r in range(mb):
            y = 0.0
            for c in range(r + 1):
                y += Wb[w, r, c] * s[ma + c]
            acc_b += y * y
        na[w] = acc_a
        nb[w] = acc_b
        nf[w] = acc_f


@njit
def whitened_window_alarms(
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
    k0: int,
    k1: int,
    Wab: np.ndarray,
    Wb: np.ndarray,
) -> int:
    """The GLR of a mean shift over windows of n samples (detect.window_statistic) of several
    detectors, without storing it, for the samples k0..k1-1.

    With whiteners ``Wab`` (W, ma + mb, ma + mb) and ``Wb`` (W, mb, mb) (lower triangular, per
    window; whitening.WindowCovariance) the window sums are whitened first, ``T = |W S|^2 /
    count``, so that correlated innovations (over time, and between the groups) are tested with
    their own covariance; with ``Wab`` of no windows, ``T = |S|^2 / count``.

    Ca (M + 1, ma), Cb (M + 1, mb): cumulative sums of two channel groups (Cb may have no
    columns); detector d sums the groups ``use[d]`` (D, 2) bool over its valid counts
    ``cvs[d]`` (D, M + 1): ``T = sum_c (C[k + 1, c] - C[k + 1 - n, c])^2 / count`` (0 where
    fewer than half the window is valid). ``on``, ``off`` (D, W): alarm and release levels per
    detector and window. Writes ``t_max[:, k0:k1]`` (D, M): ``max(0, max_w T / on)``, and the
    runs of ``T > off`` that hold an alarm (``T > on``) and begin in k0..k1-1 into ``runs``
    (R, 5) int64 [detector, window, first sample, last sample, first alarm] and ``peaks`` (R,)
    float64 peak T, as many as fit, in the order they end; returns how many there are (call
    again with larger buffers when that is more than R: the maxima come out the same). A run
    open at k1 is followed to its end; one open at k0 is the previous samples' (so that parts
    of the samples on two threads find together what one pass over all of them finds).

    One pass over the samples with the windows inside it: the sums at k + 1 are read once for
    every window, and those at k + 1 - n are a window back, still in the cache (a pass per
    window would read the sums from memory once per window).
    """
    M = Ca.shape[0] - 1
    ma = Ca.shape[1]
    mb = Cb.shape[1]
    D = cvs.shape[0]
    W = windows.size
    cap = peaks.size
    count = 0
    # per detector and window: the open run above the release level (first sample, first
    # alarm, peak), and whether the samples are still in a run open before k0
    start = np.full((D, W), -1, dtype=np.int64)
    first = np.empty((D, W), dtype=np.int64)
    peak = np.empty((D, W))
    before = np.zeros((D, W), dtype=np.bool_)
    open_runs = np.zeros(D, dtype=np.int64)
    open_before = np.zeros(D, dtype=np.int64)
    best = np.zeros(D)
    inv_on = 1.0 / on
    # a window's T / on above quiet[d] may be above its release level (off / on, lowered by a
    # part in a million for the rounding of T * (1 / on))
    quiet = np.empty(D)
    for d in range(D):
        quiet[d] = np.min(off[d] * inv_on[d]) * (1.0 - 1e-6)
    need = np.empty(W)
    for w in range(W):
        need[w] = max(1, windows[w] // 2)
    Tw = np.empty(W)
    lo = np.zeros(W, dtype=np.int64)
    na = np.empty(W)
    nb = np.empty(W)
    nf = np.empty(W)
    whiten = Wab.shape[0] > 0
    s_buf = np.empty(ma + mb)
    for k in range(max(k0 - 1, 0), M + 1):
        probe = k < k0  # the sample before k0: which runs are open there
        tail = k >= k1  # past k1: only the runs still open
        if tail and open_runs.sum() == 0:
            break
        na[:] = 0.0
        nb[:] = 0.0
        if k < M and whiten:
            for w in range(W):
                lo[w] = k + 1 - windows[w] if k >= windows[w] - 1 else 0
            _window_numerators(Ca, Cb, k, lo, Wab, Wb, s_buf, na, nb, nf)
        elif k < M:
            # the two groups' numerators sum_c (C[k + 1, c] - C[k + 1 - n, c])^2 of every
            # window, channel by channel (each window's sum in channel order; the windows'
            # sums side by side, not one long chain of dependent additions)
            for w in range(W):
                lo[w] = k + 1 - windows[w] if k >= windows[w] - 1 else 0
            for c in range(ma):
                x = Ca[k + 1, c]
                for w in range(W):
                    s = x - Ca[lo[w], c]
                    na[w] += s * s
            for c in range(mb):
                x = Cb[k + 1, c]
                for w in range(W):
                    s = x - Cb[lo[w], c]
                    nb[w] += s * s
        for d in range(D):
            # the statistic of every window, and their largest relative to the alarm level
            # (branch-free: a third of the time of the same with if statements)
            ua, ub = use[d, 0], use[d, 1]
            top = 0.0
            for w in range(W):
                T = 0.0
                if k < M:
                    cnt = cvs[d, k + 1] - cvs[d, lo[w]]
                    if whiten:
                        num = nf[w] if ua and ub else (na[w] if ua else nb[w])
                    else:
                        num = (na[w] if ua else 0.0) + (nb[w] if ub else 0.0)
                    T = num / cnt if cnt >= need[w] else 0.0
                    top = max(top, T * inv_on[d, w])
                Tw[w] = T
            best[d] = top
            if probe:
                for w in range(W):
                    before[d, w] = Tw[w] > off[d, w]
                    open_before[d] += before[d, w]
                continue
            if open_runs[d] == 0 and open_before[d] == 0 and best[d] <= quiet[d]:
                continue  # no window above its release level, no run open: the common case
            for w in range(W):
                T = Tw[w]
                if k < M and T > off[d, w]:
                    if before[d, w]:
                        continue  # the previous samples' run
                    if start[d, w] < 0:
                        if tail:
                            continue  # a run beginning at k1 or later is the next part's
                        start[d, w], first[d, w], peak[d, w] = k, -1, T
                        open_runs[d] += 1
                    elif T > peak[d, w]:
                        peak[d, w] = T
                    if first[d, w] < 0 and T > on[d, w]:
                        first[d, w] = k
                else:
                    if before[d, w]:
                        before[d, w] = False
                        open_before[d] -= 1
                    if start[d, w] >= 0:
                        if first[d, w] >= 0:
                            if count < cap:
                                runs[count, 0] = d
                                runs[count, 1] = w
                                runs[count, 2] = start[d, w]
                                runs[count, 3] = k - 1
                                runs[count, 4] = first[d, w]
                                peaks[count] = peak[d, w]
                            count += 1
                        start[d, w] = -1
                        open_runs[d] -= 1
        if k0 <= k < k1:
            for d in range(D):
                t_max[d, k] = best[d]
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
def to_sensor(w: np.ndarray, R: np.ndarray, r: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Wrenches w (N, 6) ``[f; m]`` moved into another frame: ``f' = R f``, ``m' = R m + r x f'``
    (the numpy form ``w[:, :3] @ R.T`` and ``np.cross(r, f')``, term by term; the products are
    not handed to a multithreaded BLAS, whose start-up costs more than the work here), into
    ``out`` (N, 6), which may be w itself (each row is read before it is written)."""
    n = w.shape[0]
    for k in range(n):
        w0, w1, w2, w3, w4, w5 = w[k, 0], w[k, 1], w[k, 2], w[k, 3], w[k, 4], w[k, 5]
        f0 = R[0, 0] * w0 + R[0, 1] * w1 + R[0, 2] * w2
        f1 = R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2
        f2 = R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2
        c0 = r[1] * f2 - r[2] * f1
        c1 = r[2] * f0 - r[0] * f2
        c2 = r[0] * f1 - r[1] * f0
        out[k, 0], out[k, 1], out[k, 2] = f0, f1, f2
        out[k, 3] = (R[0, 0] * w3 + R[0, 1] * w4 + R[0, 2] * w5) + c0
        out[k, 4] = (R[1, 0] * w3 + R[1, 1] * w4 + R[1, 2] * w5) + c1
        out[k, 5] = (R[2, 0] * w3 + R[2, 1] * w4 + R[2, 2] * w5) + c2
    return out


@njit
def partition_costs(
    Cb: np.ndarray, edges: np.ndarray, beta: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The optimal-partitioning recursion of detect.partition over blocks: ``F[t] = min_j F[j] +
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


# joint kinds of rnea_chain: revolute about x, y, z or a unit axis; prismatic along x, y, z or one
RX, RY, RZ, R_AXIS, PX, PY, PZ, P_AXIS = range(8)


@njit
def rnea_chain(
    parent: np.ndarray,
    kind: np.ndarray,
    axis: np.ndarray,
    col: np.ndarray,
    Rp: np.ndarray,
    pp: np.ndarray,
    mass: np.ndarray,
    com: np.ndarray,
    Ic: np.ndarray,
    gravity: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    start: int,
    stop: int,
    tau: np.ndarray,
    wrench0: np.ndarray,
) -> None:
    """Recursive Newton-Euler of a fixed-base tree of one-dof joints, samples start..stop-1, in
    pinocchio's conventions (spatial vectors ``[linear; angular]`` in each joint's frame, the
    root accelerating at ``-gravity``; Featherstone, Rigid Body Dynamics Algorithms, table 5.1).

    Joint i (in topological order, ``parent[i] < i``, -1 for the root): placement ``(Rp, pp)``
    in its parent's frame, ``kind`` and unit ``axis`` (joint frame), q/v/a column ``col[i]``,
    body mass, centre of mass ``com`` and rotational inertia about it ``Ic`` (joint frame).
    Writes ``tau[k, col[i]]`` and ``wrench0[k]``: minus the sum of the root's children's
    forces moved to the root frame, the wrench the robot exerts on its mount (F_0, about its
    origin), as dynamics._rnea_loop takes it from pinocchio's data.f.
    """
    nj = parent.size
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    vel = np.empty((nj, 6))
    acc = np.empty((nj, 6))
    frc = np.empty((nj, 6))
    Rj = np.empty((3, 3))
    for k in range(start, stop):
        for i in range(nj):
            qi = q[k, col[i]]
            qd = v[k, col[i]]
            qdd = a[k, col[i]]
            t = kind[i]
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            # liMi = placement * joint transform; an axis-aligned rotation mixes two columns
            shift0 = shift1 = shift2 = 0.0
            if t <= R_AXIS:
                cq, sq = np.cos(qi), np.sin(qi)
                if t == RX:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0]
                        R[i, r, 1] = Rp[i, r, 1] * cq + Rp[i, r, 2] * sq
                        R[i, r, 2] = Rp[i, r, 2] * cq - Rp[i, r, 1] * sq
                elif t == RY:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0] * cq - Rp[i, r, 2] * sq
                        R[i, r, 1] = Rp[i, r, 1]
                        R[i, r, 2] = Rp[i, r, 0] * sq + Rp[i, r, 2] * cq
                elif t == RZ:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0] * cq + Rp[i, r, 1] * sq
                        R[i, r, 1] = Rp[i, r, 1] * cq - Rp[i, r, 0] * sq
                        R[i, r, 2] = Rp[i, r, 2]
                else:  # Rodrigues: I + sin q [u]x + (1 - cos q) [u]x^2
                    w = 1.0 - cq
                    Rj[0, 0] = cq + w * u0 * u0
                    Rj[1, 1] = cq + w * u1 * u1
                    Rj[2, 2] = cq + w * u2 * u2
                    Rj[0, 1] = w * u0 * u1 - sq * u2
                    Rj[1, 0] = w * u0 * u1 + sq * u2
                    Rj[0, 2] = w * u0 * u2 + sq * u1
                    Rj[2, 0] = w * u0 * u2 - sq * u1
                    Rj[1, 2] = w * u1 * u2 - sq * u0
                    Rj[2, 1] = w * u1 * u2 + sq * u0
                    for r in range(3):
                        for c in range(3):
                            R[i, r, c] = (
                                Rp[i, r, 0] * Rj[0, c]
                                + Rp[i, r, 1] * Rj[1, c]
                                + Rp[i, r, 2] * Rj[2, c]
                            )
            else:
                shift0, shift1, shift2 = u0 * qi, u1 * qi, u2 * qi
                for r in range(3):
                    for c in range(3):
                        R[i, r, c] = Rp[i, r, c]
            for r in range(3):
                p[i, r] = (
                    pp[i, r] + Rp[i, r, 0] * shift0 + Rp[i, r, 1] * shift1 + Rp[i, r, 2] * shift2
                )
            # parent's velocity and acceleration (the root: at rest, accelerating at -g)
            j = parent[i]
            if j < 0:
                lv0 = lv1 = lv2 = lw0 = lw1 = lw2 = 0.0
                la0, la1, la2 = -gravity[0], -gravity[1], -gravity[2]
                law0 = law1 = law2 = 0.0
            else:
                lv0, lv1, lv2 = vel[j, 0], vel[j, 1], vel[j, 2]
                lw0, lw1, lw2 = vel[j, 3], vel[j, 4], vel[j, 5]
                la0, la1, la2 = acc[j, 0], acc[j, 1], acc[j, 2]
                law0, law1, law2 = acc[j, 3], acc[j, 4], acc[j, 5]
            p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
            # actInv: w' = R^T w, v' = R^T (v - p x w)
            x0 = lv0 - (p1 * lw2 - p2 * lw1)
            x1 = lv1 - (p2 * lw0 - p0 * lw2)
            x2 = lv2 - (p0 * lw1 - p1 * lw0)
            y0 = la0 - (p1 * law2 - p2 * law1)
            y1 = la1 - (p2 * law0 - p0 * law2)
            y2 = la2 - (p0 * law1 - p1 * law0)
            for r in range(3):
                vel[i, r] = R[i, 0, r] * x0 + R[i, 1, r] * x1 + R[i, 2, r] * x2
                vel[i, 3 + r] = R[i, 0, r] * lw0 + R[i, 1, r] * lw1 + R[i, 2, r] * lw2
                acc[i, r] = R[i, 0, r] * y0 + R[i, 1, r] * y1 + R[i, 2, r] * y2
                acc[i, 3 + r] = R[i, 0, r] * law0 + R[i, 1, r] * law1 + R[i, 2, r] * law2
            # joint motion S qd (and S qdd), and the bias v_i x (S qd)
            if t <= R_AXIS:
                s0, s1, s2 = 0.0, 0.0, 0.0
                s3, s4, s5 = u0, u1, u2
            else:
                s0, s1, s2 = u0, u1, u2
                s3, s4, s5 = 0.0, 0.0, 0.0
            vl0, vl1, vl2 = vel[i, 0], vel[i, 1], vel[i, 2]
            vw0, vw1, vw2 = vel[i, 3], vel[i, 4], vel[i, 5]
            # cross with the joint motion m2 = (s_lin qd, s_ang qd), before it is added
            m0, m1, m2 = s0 * qd, s1 * qd, s2 * qd
            n0, n1, n2 = s3 * qd, s4 * qd, s5 * qd
            vl0, vl1, vl2 = vl0 + m0, vl1 + m1, vl2 + m2
            vw0, vw1, vw2 = vw0 + n0, vw1 + n1, vw2 + n2
            vel[i, 0], vel[i, 1], vel[i, 2] = vl0, vl1, vl2
            vel[i, 3], vel[i, 4], vel[i, 5] = vw0, vw1, vw2
            # v_i x m2 = [w x m2_lin + v x m2_ang; w x m2_ang]
            acc[i, 0] += s0 * qdd + (vw1 * m2 - vw2 * m1) + (vl1 * n2 - vl2 * n1)
            acc[i, 1] += s1 * qdd + (vw2 * m0 - vw0 * m2) + (vl2 * n0 - vl0 * n2)
            acc[i, 2] += s2 * qdd + (vw0 * m1 - vw1 * m0) + (vl0 * n1 - vl1 * n0)
            acc[i, 3] += s3 * qdd + (vw1 * n2 - vw2 * n1)
            acc[i, 4] += s4 * qdd + (vw2 * n0 - vw0 * n2)
            acc[i, 5] += s5 * qdd + (vw0 * n1 - vw1 * n0)
            # f = I a + v x* (I v); I m = [mass (lin - c x ang); Ic ang + c x f_lin]
            ms = mass[i]
            c0, c1, c2 = com[i, 0], com[i, 1], com[i, 2]
            h0 = ms * (vl0 - (c1 * vw2 - c2 * vw1))
            h1 = ms * (vl1 - (c2 * vw0 - c0 * vw2))
            h2 = ms * (vl2 - (c0 * vw1 - c1 * vw0))
            g0 = Ic[i, 0, 0] * vw0 + Ic[i, 0, 1] * vw1 + Ic[i, 0, 2] * vw2 + (c1 * h2 - c2 * h1)
            g1 = Ic[i, 1, 0] * vw0 + Ic[i, 1, 1] * vw1 + Ic[i, 1, 2] * vw2 + (c2 * h0 - c0 * h2)
            g2 = Ic[i, 2, 0] * vw0 + Ic[i, 2, 1] * vw1 + Ic[i, 2, 2] * vw2 + (c0 * h1 - c1 * h0)
            al0, al1, al2 = acc[i, 0], acc[i, 1], acc[i, 2]
            aw0, aw1, aw2 = acc[i, 3], acc[i, 4], acc[i, 5]
            f0 = ms * (al0 - (c1 * aw2 - c2 * aw1))
            f1 = ms * (al1 - (c2 * aw0 - c0 * aw2))
            f2 = ms * (al2 - (c0 * aw1 - c1 * aw0))
            e0 = Ic[i, 0, 0] * aw0 + Ic[i, 0, 1] * aw1 + Ic[i, 0, 2] * aw2 + (c1 * f2 - c2 * f1)
            e1 = Ic[i, 1, 0] * aw0 + Ic[i, 1, 1] * aw1 + Ic[i, 1, 2] * aw2 + (c2 * f0 - c0 * f2)
            e2 = Ic[i, 2, 0] * aw0 + Ic[i, 2, 1] * aw1 + Ic[i, 2, 2] * aw2 + (c0 * f1 - c1 * f0)
            # v x* h = [w x h_lin; w x h_ang + v x h_lin]
            frc[i, 0] = f0 + (vw1 * h2 - vw2 * h1)
            frc[i, 1] = f1 + (vw2 * h0 - vw0 * h2)
            frc[i, 2] = f2 + (vw0 * h1 - vw1 * h0)
            frc[i, 3] = e0 + (vw1 * g2 - vw2 * g1) + (vl1 * h2 - vl2 * h1)
            frc[i, 4] = e1 + (vw2 * g0 - vw0 * g2) + (vl2 * h0 - vl0 * h2)
            frc[i, 5] = e2 + (vw0 * g1 - vw1 * g0) + (vl0 * h1 - vl1 * h0)
        for r in range(6):
            wrench0[k, r] = 0.0
        for i in range(nj - 1, -1, -1):
            t = kind[i]
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            if t <= R_AXIS:
                tau[k, col[i]] = u0 * frc[i, 3] + u1 * frc[i, 4] + u2 * frc[i, 5]
            else:
                tau[k, col[i]] = u0 * frc[i, 0] + u1 * frc[i, 1] + u2 * frc[i, 2]
            # act: f' = R f, n' = R n + p x f'
            fl0 = R[i, 0, 0] * frc[i, 0] + R[i, 0, 1] * frc[i, 1] + R[i, 0, 2] * frc[i, 2]
            fl1 = R[i, 1, 0] * frc[i, 0] + R[i, 1, 1] * frc[i, 1] + R[i, 1, 2] * frc[i, 2]
            fl2 = R[i, 2, 0] * frc[i, 0] + R[i, 2, 1] * frc[i, 1] + R[i, 2, 2] * frc[i, 2]
            p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
            fa0 = R[i, 0, 0] * frc[i, 3] + R[i, 0, 1] * frc[i, 4] + R[i, 0, 2] * frc[i, 5]
            fa1 = R[i, 1, 0] * frc[i, 3] + R[i, 1, 1] * frc[i, 4] + R[i, 1, 2] * frc[i, 5]
            fa2 = R[i, 2, 0] * frc[i, 3] + R[i, 2, 1] * frc[i, 4] + R[i, 2, 2] * frc[i, 5]
            fa0 += p1 * fl2 - p2 * fl1
            fa1 += p2 * fl0 - p0 * fl2
            fa2 += p0 * fl1 - p1 * fl0
            j = parent[i]
            if j < 0:
                wrench0[k, 0] -= fl0
                wrench0[k, 1] -= fl1
                wrench0[k, 2] -= fl2
                wrench0[k, 3] -= fa0
                wrench0[k, 4] -= fa1
                wrench0[k, 5] -= fa2
            else:
                frc[j, 0] += fl0
                frc[j, 1] += fl1
                frc[j, 2] += fl2
                frc[j, 3] += fa0
                frc[j, 4] += fa1
                frc[j, 5] += fa2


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


@njit
def channel_runs(x: np.ndarray, keep: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Per column of x (M, m) over the rows where ``keep`` and the value is finite, one pass
    (the sensor-sanity checks, :mod:`ftaudit.sanity`): a (m, 9) float64 array of the count,
    the longest run of one value in consecutive such rows (its length and value), max and its
    count, min and its count, the count with ``|x| >= limits[c]`` (NaN limit: none) and the
    first such value. Runs, extremes and counts as the stage's numpy reference finds them."""
    M, m = x.shape
    out = np.zeros((m, 9))
    prev = np.empty(m)
    run = np.zeros(m, dtype=np.int64)
    first_at = np.full(m, np.nan)
    for c in range(m):
        out[c, 2] = np.nan
        out[c, 3] = -np.inf
        out[c, 5] = np.inf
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
    for c in range(m):
        out[c, 8] = first_at[c]
    return out


@njit
def block_second_differences(
    z: np.ndarray, ok: np.ndarray, h: int, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per block of n samples: the sum over its samples k of ``((z_k - 2 z_{k-h} + z_{k-2h}) /
    sqrt(6))^2`` per channel where samples k, k-h and k-2h are ok and finite in every channel,
    and how many such samples (whitening.local_scale's sums, in one pass)."""
    M, m = z.shape
    nb = (M + n - 1) // n
    e = np.zeros((nb, m))
    c = np.zeros(nb)
    d = np.empty(m)
    s6 = np.sqrt(6.0)
    for k in range(2 * h, M):
        if not (ok[k] and ok[k - h] and ok[k - 2 * h]):
            continue
        good = True
        for j in range(m):
            d[j] = (z[k, j] - 2.0 * z[k - h, j] + z[k - 2 * h, j]) / s6
            good = good and np.isfinite(d[j])
        if not good:
            continue
        b = k // n
        c[b] += 1.0
        for j in range(m):
            e[b, j] += d[j] * d[j]
    return e, c


@njit
def rescale_cumulative(C: np.ndarray, n: int, rho: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = sum_{i < k} w_i / rho[i // n]`` from the cumulative sums C of w (M + 1, m):
    whitening.rescaled in one pass (``out`` may be C itself)."""
    M, m = C.shape[0] - 1, C.shape[1]
    last = np.empty(m)
    for j in range(m):
        last[j] = C[0, j]
        out[0, j] = 0.0
    for k in range(M):
        b = k // n
        for j in range(m):
            x = C[k + 1, j]
            out[k + 1, j] = out[k, j] + (x - last[j]) / rho[b, j]
            last[j] = x
