"""Kernels of detection: masked cumulative sums, the whitened multi-scale GLR alarms, the
partition costs, and the whitening's second differences and rescaled sums."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit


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


NO_WHITENING = np.empty((0, 0, 0, 0))  # whitened_window_alarms without whitening


@njit
def _window_numerators(
    Ca: np.ndarray,
    Cb: np.ndarray,
    k: int,
    lo: np.ndarray,
    Wab: np.ndarray,
    Wb: np.ndarray,
    per: int,
    s: np.ndarray,
    na: np.ndarray,
    nb: np.ndarray,
    nf: np.ndarray,
) -> None:
    """Per window w: the whitened squared window sums of group a (``na``), group b alone
    (``nb``) and both (``nf``), ``|W S|^2`` with S the window sum ending at k (group a then b)
    and W lower triangular: ``Wab[i, w]`` whitens the stacked sums (its leading block whitens
    group a alone), ``Wb[i, w]`` group b alone, i the block of ``per`` samples that holds the
    window's middle sample (the last block beyond them)."""
    ma = Ca.shape[1]
    mb = Cb.shape[1]
    last = Wab.shape[0] - 1
    for w in range(lo.size):
        i = min(((lo[w] + k) // 2) // per, last)
        for c in range(ma):
            s[c] = Ca[k + 1, c] - Ca[lo[w], c]
        for c in range(mb):
            s[ma + c] = Cb[k + 1, c] - Cb[lo[w], c]
        acc_a = 0.0
        acc_f = 0.0
        for r in range(ma + mb):
            y = 0.0
            for c in range(r + 1):
                y += Wab[i, w, r, c] * s[c]
            if r < ma:
                acc_a += y * y
            acc_f += y * y
        acc_b = 0.0
        for r in range(mb):
            y = 0.0
            for c in range(r + 1):
                y += Wb[i, w, r, c] * s[ma + c]
            acc_b += y * y
        na[w] = acc_a
        nb[w] = acc_b
        nf[w] = acc_f


# one function of ~160 lines: kernels split into compiled helpers ran slower (rnea_chain: 1.7-2.8x)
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
    per: int,
) -> int:
    """The GLR of a mean shift over windows of n samples (detect.window_statistic) of several
    detectors, without storing it, for the samples k0..k1-1.

    With whiteners ``Wab`` (B, W, ma + mb, ma + mb) and ``Wb`` (B, W, mb, mb) (lower
    triangular, per block of ``per`` samples and window; whitening.WindowCovariance; B = 1 for
    one covariance over the log) the window sums are whitened first, ``T = |W S|^2 / count``,
    with the whiteners of the block that holds the window's middle sample, so that correlated
    innovations (over time, and between the groups) are tested with their own covariance;
    with ``Wab`` of no blocks, ``T = |S|^2 / count``.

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
            _window_numerators(Ca, Cb, k, lo, Wab, Wb, per, s_buf, na, nb, nf)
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


@njit
def block_second_differences(
    z: np.ndarray, ok: np.ndarray, h: int, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per block of n samples: the sum over its samples k of ``((z_k - 2 z_{k-h} + z_{k-2h}) /
    sqrt(6))^2`` per channel where samples k, k-h and k-2h are ok and finite in every channel,
    and how many such samples (whitening.local_scale's sums, in one pass: one
    :func:`second_difference_sums` over the whole log)."""
    M, m = z.shape
    nb = (M + n - 1) // n
    e = np.zeros((nb, m))
    c = np.zeros(nb)
    second_difference_sums(z, ok, h, n, 2 * h, 0, e, c)
    return e, c


@njit
def second_difference_sums(
    z: np.ndarray,
    ok: np.ndarray,
    h: int,
    n: int,
    k_from: int,
    g0: int,
    e: np.ndarray,
    c: np.ndarray,
) -> None:
    """:func:`block_second_differences`'s sums of the rows k_from.. of z, ok, which are the
    log's samples g0.. (rows before k_from only as the differences' earlier samples), added
    to e (nb, m) and c (nb,) whose row 0 is the log's block (k_from + g0) // n: a log given
    in stretches (each with the 2 h samples before it) sums as the whole log does."""
    M, m = z.shape
    d = np.empty(m)
    s6 = np.sqrt(6.0)
    b0 = (k_from + g0) // n
    for k in range(max(k_from, 2 * h), M):
        if not (ok[k] and ok[k - h] and ok[k - 2 * h]):
            continue
        good = True
        for j in range(m):
            d[j] = (z[k, j] - 2.0 * z[k - h, j] + z[k - 2 * h, j]) / s6
            good = good and np.isfinite(d[j])
        if not good:
            continue
        b = (k + g0) // n - b0
        c[b] += 1.0
        for j in range(m):
            e[b, j] += d[j] * d[j]


@njit
def rescale_cumulative(C: np.ndarray, n: int, rho: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = sum_{i < k} w_i / rho[i // n]`` from the cumulative sums C of w (M + 1, m):
    whitening.rescaled in one pass (``out`` may be C itself): one
    :func:`rescale_cumulative_from` over the whole log."""
    rescale_cumulative_from(C, n, rho, out, 0, np.zeros(C.shape[1]))


@njit
def rescale_cumulative_from(
    C: np.ndarray, n: int, rho: np.ndarray, out: np.ndarray, k_first: int, out0: np.ndarray
) -> None:
    """:func:`rescale_cumulative` of a stretch of a log: C (n_s + 1, m) its cumulative sums
    from the log's sample ``k_first`` on (row 0 the sums before it), ``out0`` the rescaled sums
    before it (out's row 0), rho the log's scales (the block of sample k is
    ``(k_first + r) // n`` for the stretch's row r): stretch after stretch, the whole log's."""
    M, m = C.shape[0] - 1, C.shape[1]
    last = np.empty(m)
    for j in range(m):
        last[j] = C[0, j]
        out[0, j] = out0[j]
    for r in range(M):
        b = (k_first + r) // n
        for j in range(m):
            x = C[r + 1, j]
            out[r + 1, j] = out[r, j] + (x - last[j]) / rho[b, j]
            last[j] = x
