"""The covariance of the detector's window sums, measured on the log's contact-free innovations.

The detector (``ftaudit.detect``) sums the normalised quiet innovations ``w_k = nu_q / sqrt(S_q)``
of a layout (or of both, stacked: the joint channels, then the base channels) over windows of n
samples. They are not white: the acceleration that the expected torques and wrench use is a
Savitzky-Golay derivative over L samples, so its noise reaches every channel of both layouts
coloured over about L samples (positive at short lags, negative further out) and correlated
between the channels and between the layouts; interpolating a stream onto the grid adds a
lag. With the auto- and cross-covariance ``Gamma(j) = E[w_k w_{k+j}^T]`` for ``0 <= j <= L``
(``Gamma(-j) = Gamma(j)^T``, zero beyond L), the window sum S of n samples has covariance

    Sigma_n = sum_{|j| < n} (n - |j|) Gamma(j),

and its GLR for a mean shift ``T_n = S^T Sigma_n^-1 S`` is chi-square(m) without contact. Kept as
the per-sample equivalent ``P_n = Sigma_n / n`` (the identity for white unit innovations) and its
whitener ``W_n`` (lower triangular, ``W_n P_n W_n^T = I``), so that ``T_n = |W_n S|^2 / n`` and the
noncentrality of a shift mu per sample is ``n |W_n mu|^2``. The leading block of the stacked
whitener is the joint layout's own (a Cholesky factor's leading block), so one product serves the
joint and the fused detector.

``Gamma`` is estimated from blocks of COV_BLOCK samples spread evenly over the log (at most
COV_SAMPLES samples in all), from the samples outside events only, each block less its mean; a
block whose mean squared
innovation is an outlier among the blocks (COV_TRIM_Z robust deviations above their median: a
contact the event mask does not hold yet) is left out. The lag products are made by FFT;
``reference=True`` makes them as plain sums.

The acceleration noise's share of the residual also follows the pose (it reaches the residual
through the inertia), so before either the innovations are divided by the noise's local scale
along the log (:func:`local_scale`: robust, from second differences, so that a contact's level
or ramp does not count as noise).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ftaudit import kernels, numerics

COV_BLOCK = 8192  # samples per block of the covariance estimate
COV_SAMPLES = 1 << 18  # at most this many samples enter it (an hour at 1 kHz: 4.4 minutes)
COV_TRIM_Z = 5.0  # a block this many robust deviations above the median energy is left out


@dataclass(frozen=True)
class WindowCovariance:
    """Per detector and window (``windows``, samples): P_n = Sigma_n / n (W, m, m) and its
    whitener W_n (W, m, m); ``gamma`` (L + 1, m, m) of the stacked channels, ``lag`` L, and
    ``blocks`` / ``dropped``: the blocks of samples used and those left out as outliers.
    ``local``: per detector the whiteners along the log (B, W, m, m), one per block of
    ``local_block`` samples (:func:`along_the_pose`), which the detector uses where present."""

    lag: int
    windows: tuple[int, ...]
    gamma: np.ndarray
    per_sample: dict[str, np.ndarray]
    whiten: dict[str, np.ndarray]
    blocks: int
    dropped: int
    local: dict[str, np.ndarray] | None = None
    local_block: int = 0


def _blocks(M: int) -> np.ndarray:
    """Start samples of at most COV_SAMPLES // COV_BLOCK blocks spread evenly over M samples."""
    n = max(1, M // COV_BLOCK)
    keep = max(1, COV_SAMPLES // COV_BLOCK)
    idx = np.unique(np.linspace(0, n - 1, min(n, keep)).round().astype(np.int64))
    return idx * COV_BLOCK


def _block_data(parts: Sequence[np.ndarray], ok: np.ndarray, a: int, b: int) -> np.ndarray:
    """The stacked innovations of samples a..b-1 from the cumulative sums, less their mean over
    the block's ok samples, 0 where not ok. Without the mean, a slow contact the mask does not
    hold yet (a ramp the bias follows with a lag: an offset over seconds) would count as
    covariance at every lag; with it, the lag products of white noise change by a part in a
    block's length."""
    x = np.hstack([np.diff(p[a : b + 1], axis=0) for p in parts])
    o = ok[a:b]
    count = int(np.count_nonzero(o))
    if count:
        x = x - np.where(o[:, None], x, 0.0).sum(axis=0) / count
    return np.where(o[:, None], x, 0.0)


def _kept(energy: np.ndarray, count: np.ndarray, size: int) -> np.ndarray:
    """Blocks at least half ok whose mean squared innovation is not an outlier among them."""
    full = count >= size / 2
    if not full.any():
        return count > 0
    e = energy[full]
    med = float(np.median(e))
    mad = 1.4826 * float(np.median(np.abs(e - med)))
    return full & (energy <= med + COV_TRIM_Z * max(mad, 1e-3 * med))


def _lag_sums(x: np.ndarray, o: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """``sum_t x_t x_{t+j}^T`` (L + 1, m, m) and the count of pairs with both samples ok (L + 1,)
    of one block (x zero where not ok), as plain sums."""
    B, m = x.shape
    r = np.zeros((lag + 1, m, m))
    n = np.zeros(lag + 1)
    for j in range(min(lag, B - 1) + 1):
        r[j] = x[: B - j].T @ x[j:]
        n[j] = float(o[: B - j] @ o[j:])
    return r, n


def fast_length(n: int) -> int:
    """The smallest 5-smooth length (2^a 3^b 5^c) of at least n: the FFT's sizes it is fast at,
    about half a power of two's padding."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = p35
            while q < n:
                q *= 2
            best = min(best, q)
            p35 *= 3
        p5 *= 5
    return best


def autocovariance(
    parts: Sequence[np.ndarray], ok: np.ndarray, lag: int, reference: bool = False
) -> tuple[np.ndarray, int, int]:
    """Gamma(j), j = 0..lag, (lag + 1, m, m) of the stacked innovations whose cumulative sums
    are ``parts`` ((M + 1, m_i) each), over the samples where ``ok`` (M,); with the number of
    blocks used and left out. The lag products of the blocks kept: their cross-spectra summed
    and transformed back once (zero-padded past the lag: no wrap-around), or
    (``reference``) plain sums per block."""
    M = ok.size
    m = sum(p.shape[1] for p in parts)
    starts, ends = covariance_blocks(M)
    data = [(_block_data(parts, ok, a, b), ok[a:b]) for a, b in zip(starts, ends, strict=True)]
    return autocovariance_of(data, min(COV_BLOCK, M), m, lag, reference)


def covariance_blocks(M: int) -> tuple[np.ndarray, np.ndarray]:
    """The start and end samples of the covariance estimate's blocks of a log of M samples."""
    starts = _blocks(M)
    ends = np.minimum(starts + COV_BLOCK, M) if M >= COV_BLOCK else np.array([M])
    return starts, ends


def autocovariance_of(
    data: Sequence[tuple[np.ndarray, np.ndarray]], size: int, m: int, lag: int,
    reference: bool = False,
) -> tuple[np.ndarray, int, int]:  # fmt: skip
    """:func:`autocovariance` from its blocks' data: each block's stacked innovations less
    their mean (``_block_data``) and its ok samples; ``size`` the blocks' length."""
    count = np.array([float(o.sum()) for _, o in data])
    energy = np.array([float(np.sum(x**2)) for x, _ in data]) / np.maximum(count * m, 1.0)
    keep = _kept(energy, count, size)
    nfft = fast_length(size + lag + 1)  # zero-padded past the lag: no wrap-around
    r = np.zeros((lag + 1, m, m))
    n = np.zeros(lag + 1)
    spec = np.zeros((nfft // 2 + 1, m, m), dtype=np.complex128)
    pairs = np.zeros(nfft // 2 + 1)
    for (x, ok_b), k in zip(data, keep.tolist(), strict=True):
        if not k:
            continue
        o = ok_b.astype(np.float64)
        if reference:
            rb, nb = _lag_sums(x, o, lag)
            r += rb
            n += nb
            continue
        X = np.fft.rfft(x, nfft, axis=0)
        spec += np.einsum("fi,fj->fij", X.conj(), X)
        pairs += np.abs(np.fft.rfft(o, nfft)) ** 2
    if not reference:
        L = min(lag, size - 1)
        r[: L + 1] = np.fft.irfft(spec, nfft, axis=0)[: L + 1]
        n[: L + 1] = np.round(np.fft.irfft(pairs, nfft)[: L + 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        gamma = np.where(n[:, None, None] > 0, r / n[:, None, None], 0.0)
    return gamma, int(keep.sum()), int(keep.size - keep.sum())


class CovarianceGather:
    """:func:`autocovariance`'s blocks of a log of ``rows`` samples given stretch after
    stretch: each stretch's cumulative sums of every part (rows lo..hi, hi - lo + 1 of them)
    and its ok samples lo..hi-1, of which the rows of the estimate's blocks are kept (at most
    COV_SAMPLES samples whatever the log's length)."""

    def __init__(self, rows: int, widths: Sequence[int]) -> None:
        self.rows = rows
        self.starts, self.ends = covariance_blocks(rows)
        self.cum = [
            [np.full((b - a + 1, w), np.nan) for w in widths]
            for a, b in zip(self.starts, self.ends, strict=True)
        ]
        self.ok = [np.zeros(b - a, dtype=bool) for a, b in zip(self.starts, self.ends, strict=True)]

    def add(self, lo: int, parts: Sequence[np.ndarray], ok: np.ndarray) -> None:
        hi = lo + ok.size
        for i, (a, b) in enumerate(zip(self.starts.tolist(), self.ends.tolist(), strict=True)):
            u, v = max(a, lo), min(b, hi)  # cumulative rows u..v of the block's a..b
            if u > v:
                continue
            for held, part in zip(self.cum[i], parts, strict=True):
                held[u - a : v - a + 1] = part[u - lo : v - lo + 1]
            if v > u:
                self.ok[i][u - a : v - a] = ok[u - lo : v - lo]

    def autocovariance(self, lag: int, reference: bool = False) -> tuple[np.ndarray, int, int]:
        """:func:`autocovariance` of the whole log."""
        m = sum(c.shape[1] for c in self.cum[0]) if self.cum else 0
        sizes = (self.ends - self.starts).tolist()
        data = [
            (_block_data(parts, ok, 0, size), ok)
            for parts, ok, size in zip(self.cum, self.ok, sizes, strict=True)
        ]
        return autocovariance_of(data, min(COV_BLOCK, self.rows), m, lag, reference)


def window_covariance(gamma: np.ndarray, n: int) -> np.ndarray:
    """P_n = Sigma_n / n, ``Sigma_n = n Gamma(0) + sum_{j=1}^{min(L, n-1)} (n - j) (Gamma(j) +
    Gamma(j)^T)`` (m, m)."""
    S = n * gamma[0]
    for j in range(1, min(gamma.shape[0] - 1, n - 1) + 1):
        S = S + (n - j) * (gamma[j] + gamma[j].T)
    return np.asarray((S + S.T) / (2 * n))


def whitener(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The covariance the detector tests with and its lower-triangular whitener W (``W P W^T =
    I``): P with its eigenvalues raised to at least 1, the variance the filter promises for a
    normalised innovation. No direction is taken as quieter than the filter says (a filter
    whose bias follows a smooth signal has innovations far below its S; made unit, any change
    of that signal along the motion would alarm); a larger covariance only lowers T, so the
    false-alarm bound holds (``S^T P'^-1 S <= S^T P^-1 S`` for ``P' >= P``)."""
    P = _floored(P[None])[0]
    return P, np.tril(np.linalg.inv(np.linalg.cholesky(P)))


def _floored(P: np.ndarray) -> np.ndarray:
    """The covariances P (B, m, m) with their eigenvalues raised to at least 1 (symmetric)."""
    P = np.where(np.isfinite(P), P, 0.0)
    lam, V = np.linalg.eigh((P + np.swapaxes(P, 1, 2)) / 2)
    P = np.einsum("bij,bj,bkj->bik", V, np.maximum(lam, 1.0), V)
    return np.asarray((P + np.swapaxes(P, 1, 2)) / 2)


def window_covariances(
    gamma: np.ndarray,
    lag: int,
    windows: tuple[int, ...],
    detectors: dict[str, slice],
    blocks: int = 0,
    dropped: int = 0,
) -> WindowCovariance:
    """P_n and W_n of each detector (its channels of the stacked innovations) and window; a
    detector whose channels lead a larger one's takes the leading block of that one's (the same
    numbers: a Cholesky factor's leading block is its leading block's factor)."""
    per: dict[str, list[np.ndarray]] = {d: [] for d in detectors}
    whi: dict[str, list[np.ndarray]] = {d: [] for d in detectors}
    lead = _leading(detectors)
    for n in windows:
        P = window_covariance(gamma, n)
        made = {d: whitener(P[sl, sl]) for d, sl in detectors.items()}
        for d, sl in detectors.items():
            Pd, Wd = made[d]
            if lead[d]:
                k = (sl.stop or 0) - sl.start
                Pd, Wd = made[lead[d]][0][:k, :k], made[lead[d]][1][:k, :k]
            per[d].append(Pd)
            whi[d].append(Wd)
    return WindowCovariance(
        lag=lag,
        windows=tuple(windows),
        gamma=gamma,
        per_sample={d: np.array(v) for d, v in per.items()},
        whiten={d: np.array(v) for d, v in whi.items()},
        blocks=blocks,
        dropped=dropped,
    )


def _leading(detectors: dict[str, slice]) -> dict[str, str]:
    """Per detector, the larger one whose leading channels are its own ("" for none): its
    whiteners are the leading blocks of that one's."""
    lead = dict.fromkeys(detectors, "")
    for d, sl in detectors.items():
        for e, big in detectors.items():
            if big.start == sl.start == 0 and (big.stop or 0) > (sl.stop or 0):
                lead[d] = e
    return lead


def white(m: dict[str, int], windows: tuple[int, ...]) -> WindowCovariance:
    """The covariance of white unit innovations (every P_n and W_n the identity)."""
    eye = {d: np.broadcast_to(np.eye(k), (len(windows), k, k)).copy() for d, k in m.items()}
    return WindowCovariance(0, tuple(windows), np.zeros((1, 0, 0)), eye, eye, 0, 0)


# ------------------------------------------------------------------------------------------
# the noise's local scale


SCALE_BLOCK_S = 0.1  # the local scale is one number per channel per block of this length
SCALE_SPAN_BLOCKS = 11  # running median over this many blocks (1.1 s)
RESCALE_CHUNK = 1 << 20  # samples rescaled at a time


def local_scale(
    z: np.ndarray, ok: np.ndarray, lag: int, dt: float, reference: bool = False
) -> tuple[int, np.ndarray]:
    """The residual noise's scale along the log relative to its median, per channel and block:
    (block length n, (ceil(M / n), m) rho).

    The acceleration's noise reaches the residual through the inertia of the pose (``M(q)``,
    the base's share of it), so its part of the variance follows the motion. Its local size:
    the mean square of the second differences ``z_k - 2 z_{k-h} + z_{k-2h}`` over h = lag / 2
    samples (the white noise and the acceleration's coloured noise, not a contact's level or
    ramp, nor the slow motion) per block, a running median over SCALE_SPAN_BLOCKS blocks (a
    contact's edges touch one or two), over the samples ``ok``; rho = sqrt(local / median). A
    log shorter than the span: all 1. The block sums compiled (``kernels.
    block_second_differences``); ``reference``: with numpy."""
    M, m = z.shape
    n = max(1, round(SCALE_BLOCK_S / dt))
    nb = -(-M // n)
    h = max(1, lag // 2)
    if M < SCALE_SPAN_BLOCKS * n or M <= 2 * h:
        return n, np.ones((nb, m))
    if reference:
        e, c = _block_sums_reference(z, ok, h, n)
    else:
        e, c = kernels.block_second_differences(np.ascontiguousarray(z, np.float64), ok, h, n)
    return n, _scale_from_sums(e, c, n, m)


def _scale_from_sums(e: np.ndarray, c: np.ndarray, n: int, m: int) -> np.ndarray:
    """:func:`local_scale`'s rho from its block sums e (nb, m) and counts c (nb,)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(c[:, None] >= n / 2, e / np.maximum(c, 1)[:, None], np.nan)
    half = SCALE_SPAN_BLOCKS // 2
    padded = np.concatenate([np.full((half, m), np.nan), e, np.full((half, m), np.nan)])
    win = np.lib.stride_tricks.sliding_window_view(padded, SCALE_SPAN_BLOCKS, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN stretches: rho 1 below
        run = np.nanmedian(win, axis=-1)
        med = np.nanmedian(run, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):  # a channel without noise: rho 1
        rho = np.sqrt(run / med)
    return np.where(np.isfinite(rho) & (rho > 0), rho, 1.0)


class LocalScaleAccumulator:
    """:func:`local_scale` of a log of ``rows`` samples given block after block (each block's
    z (n, m) and ok (n,)): the blocks' sums made with the 2 h samples before each and the sum
    of a block of the scale that began in the block before carried
    (``kernels.second_difference_sums``); the sums of every 0.1-s block are held (8 bytes a
    channel per 0.1 s), the running and overall medians made from them as there."""

    def __init__(self, m: int, rows: int, lag: int, dt: float) -> None:
        self.m, self.rows = m, rows
        self.n = max(1, round(SCALE_BLOCK_S / dt))
        self.h = max(1, lag // 2)
        nb = -(-rows // self.n)
        self.e = np.zeros((nb, m))
        self.c = np.zeros(nb)
        self.k = 0
        self.tail_z = np.zeros((0, m))
        self.tail_ok = np.zeros(0, dtype=bool)

    def add(self, z: np.ndarray, ok: np.ndarray) -> None:
        """The log's next rows."""
        n, h = self.n, self.h
        zz = np.ascontiguousarray(np.concatenate([self.tail_z, z]), dtype=np.float64)
        oo = np.ascontiguousarray(np.concatenate([self.tail_ok, ok]))
        k_from = self.tail_z.shape[0]
        g0 = self.k - k_from
        if z.shape[0]:
            b0, b1 = self.k // n, (self.k + z.shape[0] - 1) // n + 1
            kernels.second_difference_sums(zz, oo, h, n, k_from, g0, self.e[b0:b1], self.c[b0:b1])
        self.k += z.shape[0]
        self.tail_z, self.tail_ok = zz[-2 * h :].copy(), oo[-2 * h :].copy()

    def result(self) -> tuple[int, np.ndarray]:
        """:func:`local_scale`'s (n, rho)."""
        M, m, n = self.rows, self.m, self.n
        if M < SCALE_SPAN_BLOCKS * n or M <= 2 * self.h:
            return n, np.ones((self.e.shape[0], m))
        return n, _scale_from_sums(self.e, self.c, n, m)


def _block_sums_reference(
    z: np.ndarray, ok: np.ndarray, h: int, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """kernels.block_second_differences with numpy."""
    M, m = z.shape
    nb = -(-M // n)
    d = np.zeros((M, m))
    d[2 * h :] = (z[2 * h :] - 2 * z[h:-h] + z[: -2 * h]) / np.sqrt(6.0)
    good = ok.copy()
    good[h:] &= ok[:-h]
    good[2 * h :] &= ok[: -2 * h]
    good[: 2 * h] = False
    good &= np.isfinite(d).all(axis=1)
    d[~good] = 0.0
    pad = nb * n - M
    e = np.concatenate([d**2, np.zeros((pad, m))]).reshape(nb, n, m).sum(axis=1)
    c = np.concatenate([good, np.zeros(pad, bool)]).reshape(nb, n).sum(axis=1)
    return e, c.astype(np.float64)


def rescaled(
    C: np.ndarray, n: int, rho: np.ndarray, reference: bool = False, in_place: bool = False
) -> np.ndarray:
    """Cumulative sums (M + 1, m) of the innovations divided by their block's local scale rho
    ((ceil(M / n), m)), from the cumulative sums C of the innovations (compiled,
    ``kernels.rescale_cumulative``, into C itself with ``in_place``: an hour's sums of a layout
    are 0.2 GB; ``reference``: by blocks with numpy)."""
    if not reference:
        out = C if in_place else np.empty_like(C)
        kernels.rescale_cumulative(C, n, np.ascontiguousarray(rho), out)
        return out
    M = C.shape[0] - 1
    starts = np.arange(0, M, n)
    ends = np.minimum(starts + n, M)
    inc = (C[ends] - C[starts]) / rho
    base = np.zeros((starts.size + 1, C.shape[1]))
    np.cumsum(inc, axis=0, out=base[1:])
    out = np.empty_like(C)
    out[0] = 0.0
    step = RESCALE_CHUNK - RESCALE_CHUNK % n  # whole blocks at a time: bounded temporaries
    for k0 in range(1, M + 1, step):
        k = np.arange(k0, min(k0 + step, M + 1))
        b = (k - 1) // n  # the block of the last sample that C[k] sums
        out[k] = base[b] + (C[k] - C[starts[b]]) / rho[b]
    return out


def expand(rho: np.ndarray, n: int, M: int) -> np.ndarray:
    """The block scales per sample, (M, m)."""
    return np.repeat(rho, n, axis=0)[:M]


# ------------------------------------------------------------------------------------------
# the acceleration noise's covariance along the pose

POSE_BLOCK_S = 0.2  # the inertia is taken once per block of this length
POSE_MIN_CHANGE = 0.01  # a smaller largest change of any P_n along the log: one P_n for all
POSE_CHUNK = 4096  # pose blocks whose changes are made at a time


@dataclass(frozen=True)
class PoseInertia:
    """The inertial directions of the stacked channels at the middle of each block of ``n``
    samples: ``A`` (B, m, nj), the torques and base wrench of a unit acceleration of each joint
    (``M(q)`` and the base's share ``W_a(q)``): the acceleration estimate's noise reaches the
    residuals through them."""

    n: int
    A: np.ndarray
    acf: np.ndarray


def pose_inertia(
    inertial: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]],
    q: np.ndarray,
    dt: float,
    accel_filter: np.ndarray,
) -> PoseInertia:
    """:class:`PoseInertia` of the poses q (M, nj), from ``inertial(q_rows, x)``: the layouts'
    responses ((K, m_i) each, stacked in the layouts' order) to the accelerations x (K, nj);
    ``acf`` (L + 1,): the autocorrelation ``sum_i d_i d_{i+j}`` of the acceleration filter's
    coefficients d (the lag covariance of its output for white unit input), normalised to 1
    at lag 0."""
    M = q.shape[0]
    n = max(1, round(POSE_BLOCK_S / dt))
    return pose_inertia_of(inertial, q[pose_rows(M, dt)], n, accel_filter)


def pose_rows(M: int, dt: float) -> np.ndarray:
    """The rows of :func:`pose_inertia`'s poses in a log of M samples: each block's middle."""
    n = max(1, round(POSE_BLOCK_S / dt))
    return np.minimum(np.arange(0, M, n) + n // 2, M - 1)


def pose_inertia_of(
    inertial: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]],
    q_mid: np.ndarray,
    n: int,
    accel_filter: np.ndarray,
) -> PoseInertia:
    """:func:`pose_inertia` from the poses at its rows (``pose_rows``, (B, nj)), however they
    were gathered."""
    B, nj = q_mid.shape
    rows = np.repeat(np.arange(B), nj)
    x = np.tile(np.eye(nj), (B, 1))
    parts = inertial(q_mid[rows], x)
    A = np.concatenate([p.reshape(B, nj, -1) for p in parts], axis=2).transpose(0, 2, 1)
    d = np.asarray(accel_filter, dtype=np.float64)
    acf = np.array([float(d[: d.size - j] @ d[j:]) for j in range(d.size)])
    return PoseInertia(n, np.ascontiguousarray(A), acf / acf[0])


def _pose_directions(
    pose: PoseInertia, S: np.ndarray, scales: Sequence[tuple[int, np.ndarray]]
) -> np.ndarray:
    """B_b = A_b / (sqrt(S) rho_b) (B, m, nj): the inertial directions in the units of the
    normalised innovations divided by their local scale (rho of the block that holds the pose
    block's middle), S (m,) the innovations' variance per channel."""
    B = pose.A.shape[0]
    mid = np.arange(B) * pose.n + pose.n // 2
    rho = np.hstack([r[np.minimum(mid // n, r.shape[0] - 1)] for n, r in scales])
    return np.asarray(pose.A / (np.sqrt(S)[None, :] * rho)[:, :, None])


def _acceleration_share(
    gamma: np.ndarray, Bd: np.ndarray, weight: np.ndarray, acf: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The lag covariances c_i(j) = v_i acf(j) (L + 1, nj) of each joint's acceleration noise
    (white velocity noise through the acceleration filter) and the pose average <B_i B_i^T>
    (nj, m, m) over the blocks by ``weight``: the variances v_i >= 0 fitted to the measured
    Gamma(j) between channels, ``Gamma_cd(j) = sum_i v_i acf(j) <B_ci B_di>`` for c < d
    (non-negative least squares over every lag; the channels' own noise, on the diagonal, is
    not part of it)."""
    m, nj = Bd.shape[1], Bd.shape[2]
    w = weight / max(float(weight.sum()), 1e-12)
    avg = np.einsum("b,bci,bdi->icd", w, Bd, Bd)
    L = gamma.shape[0] - 1
    shape = np.zeros(L + 1)
    shape[: min(L, acf.size - 1) + 1] = acf[: L + 1]
    iu = np.triu_indices(m, 1)
    if iu[0].size == 0:
        return np.zeros((L + 1, nj)), avg
    X = (shape[:, None, None] * avg[None, :, iu[0], iu[1]]).transpose(0, 2, 1).reshape(-1, nj)
    Y = np.array([((g + g.T) / 2)[iu] for g in gamma]).reshape(-1)
    scale = np.sqrt((X**2).sum(axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    v = numerics.nnls(X / scale, Y)[0] / scale
    return np.asarray(shape[:, None] * v[None, :]), avg


def along_the_pose(
    cov: WindowCovariance,
    pose: PoseInertia,
    S: np.ndarray,
    scales: Sequence[tuple[int, np.ndarray]],
    quiet: np.ndarray,
    detectors: dict[str, slice],
) -> WindowCovariance:
    """``cov`` with whiteners along the log: the acceleration noise's share of P_n follows the
    pose (it reaches the channels through the inertia), so its pose average, which the measured
    covariance holds, is replaced by its value at each block's pose,

        P_n(b) = P_n + sum_i s_i(n) / n (B_i(b) B_i(b)^T - <B_i B_i^T>),

    ``s_i(n) = sum_{|j| < n} (n - |j|) c_i(j)`` from the acceleration noise's lag covariances
    fitted to Gamma (:func:`_acceleration_share`: white velocity noise through the acceleration
    filter), B the inertial directions in the units of the tested sums
    (:func:`_pose_directions`); each P_n(b) then as :func:`whitener` makes it (eigenvalues at
    least 1). The blocks are weighted by their samples in ``quiet``. Unchanged when no P_n
    changes by POSE_MIN_CHANGE anywhere (the acceleration noise is negligible). A detector
    whose channels lead a larger one's has the leading blocks of that one's whiteners (a
    view: the same numbers, as :func:`window_covariances` makes them)."""
    pw = pose_whitening(cov, pose, S, scales, quiet, detectors)
    if pw is None or not pw.changes():
        return cov
    return replace(cov, local=pw.whiteners(0, pw.blocks), local_block=pose.n)


@dataclass(frozen=True)
class PoseWhitening:
    """:func:`along_the_pose`'s whiteners, made for any range of the pose blocks: the
    measured covariance, the inertial directions of every block (``Bd``), the acceleration
    noise's lag covariances ``c`` and pose average ``avg``, and the detectors; each block's
    whiteners depend on its own directions only, so that a range's are the whole log's."""

    cov: WindowCovariance
    Bd: np.ndarray
    c: np.ndarray
    avg: np.ndarray
    detectors: dict[str, slice]

    @property
    def blocks(self) -> int:
        return int(self.Bd.shape[0])

    def change(self, n: int, b0: int, b1: int) -> np.ndarray:
        """P_n(b) - P_n (b1 - b0, m, m) of the blocks b0..b1-1: the window sum's variance
        factor s_i(n) >= 0 (a variance) taken into the directions, B_s B_s^T less its pose
        average."""
        c, L = self.c, self.c.shape[0] - 1
        j = np.arange(1, min(L, n - 1) + 1)
        sn = np.maximum(n * c[0] + 2 * ((n - j)[:, None] * c[j]).sum(axis=0), 0.0) / n
        Bs = self.Bd[b0:b1] * np.sqrt(sn)[None, None, :]
        return np.asarray(Bs @ np.swapaxes(Bs, 1, 2) - np.einsum("i,icd->cd", sn, self.avg)[None])

    def changes(self, chunk: int = POSE_CHUNK) -> bool:
        """Whether any P_n changes by POSE_MIN_CHANGE somewhere along the log (the first window
        that does decides), a chunk of blocks at a time."""
        for n in self.cov.windows:
            for b0 in range(0, self.blocks, chunk):
                b1 = min(b0 + chunk, self.blocks)
                if float(np.abs(self.change(n, b0, b1)).max()) >= POSE_MIN_CHANGE:
                    return True
        return False

    def whiteners(self, b0: int, b1: int) -> dict[str, np.ndarray]:
        """Per detector the whiteners (b1 - b0, W, m, m) of the blocks b0..b1-1 (a detector
        whose channels lead a larger one's: the leading blocks of that one's, a view)."""
        lead = _leading(self.detectors)
        own = {d: sl for d, sl in self.detectors.items() if not lead[d]}
        W = len(self.cov.windows)
        made = {
            d: np.empty((b1 - b0, W, sl.stop - sl.start, sl.stop - sl.start))
            for d, sl in own.items()
        }
        for i, n in enumerate(self.cov.windows):
            P = window_covariance(self.cov.gamma, n)[None] + self.change(n, b0, b1)
            for d, sl in own.items():
                made[d][:, i] = _whiteners(P[:, sl, sl])
        local = {}
        for d, sl in self.detectors.items():
            k = (sl.stop or 0) - sl.start
            local[d] = made[lead[d]][:, :, :k, :k] if lead[d] else made[d]
        return local


def pose_whitening(
    cov: WindowCovariance,
    pose: PoseInertia,
    S: np.ndarray,
    scales: Sequence[tuple[int, np.ndarray]],
    quiet: np.ndarray,
    detectors: dict[str, slice],
) -> PoseWhitening | None:
    """:class:`PoseWhitening` of :func:`along_the_pose`'s arguments (None where the pose's
    channels are not the covariance's, or there are no poses)."""
    if pose.A.shape[1] != cov.gamma.shape[1] or pose.A.shape[0] == 0:
        return None
    Bd = _pose_directions(pose, S, scales)
    nb = Bd.shape[0]
    cnt = np.add.reduceat(quiet.astype(np.float64), np.arange(0, quiet.size, pose.n))[:nb]
    c, avg = _acceleration_share(cov.gamma, Bd, cnt, pose.acf)
    return PoseWhitening(cov, Bd, c, avg, detectors)


def _whiteners(P: np.ndarray) -> np.ndarray:
    """:func:`whitener`'s W of each of the covariances P (B, m, m)."""
    return np.asarray(np.tril(np.linalg.inv(np.linalg.cholesky(_floored(P)))))
