"""Kernels of the filter's noise estimate: Allan increments of block means, rows of finite
values."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit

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
    out; returns how many (detect.filter_noise's Allan rows, without arrays of them)."""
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
    ns: np.ndarray,
    out: np.ndarray,
    caps: np.ndarray,
) -> np.ndarray:
    """:func:`allan_increments` of :func:`masked_cumsum` ``(z, ok, c0, c1)`` for every block
    length ``ns[i]`` and every column c of the group, in one pass over z and without the sums
    (the same numbers: each running sum is made as masked_cumsum makes it, the valid counts as
    ``np.cumsum(ok)``, and only their last 2 max(ns) + 1 values are kept). Block length i,
    column c goes to ``out[off_i + c * caps[i]:]`` with ``off_i = (c1 - c0) * sum(caps[:i])``
    (caps[i]: at least the block ends of n = ns[i]); returns the count per block length (the
    same for every column: the valid counts are shared). One :func:`allan_stream` over the
    whole z."""
    ring, cvring, ends, steps, offs, counts = allan_state(ns, c1 - c0, z.shape[0], caps)
    allan_stream(z, ok, 0, z.shape[0], c0, c1, ns, out, caps, ring, cvring, ends, steps, offs,
                 counts)  # fmt: skip
    return counts


@njit
def allan_state(
    ns: np.ndarray, g: int, M: int, caps: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The state of :func:`allan_stream` before a log's first sample (M samples, g columns):
    ring of sums, ring of valid counts, next block end, step and output offset per length,
    and the counts so far."""
    nn = ns.size
    span = 1
    for i in range(nn):
        span = max(span, 2 * ns[i] + 1)
    L = 1
    while L < span:
        L *= 2
    ring = np.zeros((L, g))  # C[k] at row k & (L - 1)
    cvring = np.zeros(L)  # cv[k] likewise
    ends = ns.copy()  # the next block end j of each length: n, n + step, ...
    steps = np.empty(nn, dtype=np.int64)
    offs = np.empty(nn, dtype=np.int64)
    total = 0
    for i in range(nn):
        steps[i] = allan_step(ns[i], M)
        offs[i] = total
        total += g * caps[i]
    return ring, cvring, ends, steps, offs, np.zeros(nn, dtype=np.int64)


@njit
def allan_stream(
    z: np.ndarray,
    ok: np.ndarray,
    k_first: int,
    M: int,
    c0: int,
    c1: int,
    ns: np.ndarray,
    out: np.ndarray,
    caps: np.ndarray,
    ring: np.ndarray,
    cvring: np.ndarray,
    ends: np.ndarray,
    steps: np.ndarray,
    offs: np.ndarray,
    counts: np.ndarray,
) -> None:
    """:func:`allan_group_increments` over rows of a log of M samples: z, ok are its samples
    k_first.., the state (:func:`allan_state`) carried from the rows before and updated in
    place, so that a log given in stretches gives the whole log's increments."""
    g = c1 - c0
    nn = ns.size
    wrap = ring.shape[0] - 1
    for r in range(z.shape[0]):
        k = k_first + r
        row = (k + 1) & wrap
        prev = k & wrap
        good = ok[r]
        for c in range(g):
            v = z[r, c0 + c] if good else 0.0
            ring[row, c] = v if k == 0 else ring[prev, c] + v
        cvring[row] = cvring[prev] + (1.0 if good else 0.0)
        kk = k + 1  # C[kk] is known: the block ends j = kk - n are due
        for i in range(nn):
            n = ns[i]
            j = ends[i]
            if j + n != kk:
                continue
            ends[i] = j + steps[i]
            rj, ra = j & wrap, (j - n) & wrap
            cnt_a = cvring[rj] - cvring[ra]
            cnt_b = cvring[row] - cvring[rj]
            if cnt_a >= 0.9 * n and cnt_b >= 0.9 * n:
                for c in range(g):
                    a = (ring[row, c] - ring[rj, c]) / cnt_b
                    out[offs[i] + c * caps[i] + counts[i]] = a - (ring[rj, c] - ring[ra, c]) / cnt_a
                counts[i] += 1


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


@njit
def overlapping_allan_sums(
    z: np.ndarray, k0: int, ns: np.ndarray, ring: np.ndarray, acc: np.ndarray
) -> None:
    """The overlapping Allan variance's sums of a contiguous stretch given in rows: z (r, m) its
    rows k0.. (the stretch's mean already removed), ``ring`` (L, m) its cumulative sums C (C[k]
    at row k & (L - 1), C[0] = 0 at row 0 before the first rows; L a power of 2 above
    2 max(ns)), carried from the rows before; adds to acc (T, m), for each length n of ns,
    ``d^2`` of every difference of consecutive means of n samples that ends in these rows,
    ``d = (C[k] - C[k - n]) / n - (C[k - n] - C[k - 2n]) / n``, in the stretch's order."""
    wrap = ring.shape[0] - 1
    m = z.shape[1]
    for r in range(z.shape[0]):
        k = k0 + r + 1
        cur, prev = k & wrap, (k - 1) & wrap
        for c in range(m):
            ring[cur, c] = ring[prev, c] + z[r, c]
        for t in range(ns.size):
            n = ns[t]
            if k < 2 * n:
                continue
            a, b = (k - n) & wrap, (k - 2 * n) & wrap
            for c in range(m):
                d = (ring[cur, c] - ring[a, c]) / n - (ring[a, c] - ring[b, c]) / n
                acc[t, c] += d * d
