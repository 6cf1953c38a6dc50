"""Event extents from the momentum residual: onset and release as change points, with their
uncertainty.

The integrated residual ``R`` (``momentum``: no acceleration, so no smoothing window that
leaks an impact's step backwards) is, per channel, a straight line while nothing touches the
robot (a sensor bias integrates to a slope) and bends away from it at the first contact. The
onset is the maximum-likelihood change point of the model

    R_c(t) = a_c + b_c t + d_c (t - tau)_+ + e_c (t - tau)_+^2

over a window around it (a step or a ramp of force after tau), by generalized least squares
with each channel's white noise and random walk (from the contact-free rows before the window's
candidates), so ``-2 ln L(tau)`` is the whitened residual sum of squares. The force's rise
is not known: the narrow pass's likelihood of each onset is its best over linear rises of
RISES_S (a step, and rises up to 8 ms, then a hold), so a contact whose first samples carry
little force leaves its onset uncertain by them. The release is the same model in reversed
time. The uncertainty is half the half-width of the profile-likelihood interval
``-2 ln L(tau) - min <= 4 max(1, chi2_min / dof)`` (two standard errors for a regular
likelihood, widened by the misfit per degree of freedom where the model fits worse than the
noise; half of it, one standard error, also where the likelihood is sharper than the grid),
combined with the grid's own quantisation (``dt / sqrt(12)``). The search runs twice:
a wide one around the contact stretch's edge, then a narrow one around its result with a short
window after the change, over which any smooth onset of force is a ramp.

The contact stretches themselves come from an optimal partition of the residual, less the
filter's bias, into quiet and contact segments (:func:`contact_segments`), and
:func:`contradiction` tells whether the acceleration residual's impulse over an event is at
odds with the momentum residual's (then the event is the acceleration estimate's error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import kernels
from ftaudit.detect.likelihood import profiles
from ftaudit.numerics import chi2_isf

PRE_S = 0.1  # s of contact-free residual before the onset (after the release) in the fit
WIDE_S = (0.06, 0.06)  # s searched before and after a contact stretch's start (wide pass)
WIDE_END_S = (0.15, 0.06)  # and its end: a stretch runs on while the bias is a little off
POST_WIDE_S = 0.03  # s of contact after the last candidate in the wide pass
NARROW_S = 0.01  # s searched either side of the wide pass's change point
POST_NARROW_S = 0.015  # s of contact after the last candidate in the narrow pass
RISES_S = (0.0, 0.001, 0.002, 0.004, 0.008)  # s: force rises the narrow pass allows (0: a step)
LAG = 10  # samples: the longer lag of the noise estimate
SPREAD_LAGS = (30, 100, 300)  # samples: longer lags at which the contradiction measures spread
MIN_NOISE_ROWS = 3 * LAG  # contact-free rows the noise estimate needs


@dataclass(frozen=True)
class ChangePoint:
    """A change point (sample index), its uncertainty (samples, about one standard error) and
    the likelihood ratio of a change against none over its window (``-2 ln`` of it)."""

    index: int
    uncertainty: float
    lr: float


def _noise(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """White and random-walk variances (m,) of R per channel, from contact-free rows D (n, m);
    infinite (no information) when there are too few rows for a lag-LAG difference."""
    if D.shape[0] <= LAG + 1:
        inf = np.full(D.shape[1], np.inf)
        return inf, inf.copy()
    return _variances(np.diff(D, axis=0), D[LAG:] - D[:-LAG])


def _variances(d1: np.ndarray, dl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """White and random-walk variances (m,) from lag-1 and lag-LAG differences of an integrated
    residual: a lag-l difference of ``white + random walk`` has variance ``2 s_w + l s_r`` (the
    bias's slope removed with the mean). A channel that does not change has infinite variances
    (it carries no information)."""
    v1, vl = d1.var(axis=0), dl.var(axis=0)
    s_r = np.clip((vl - v1) / (LAG - 1), 1e-3 * v1 / LAG, None)
    s_w = np.clip((v1 - s_r) / 2, 1e-3 * v1, None)
    dead = ~(v1 > 0)
    s_w[dead], s_r[dead] = np.inf, np.inf
    return s_w, s_r


def _best(R: np.ndarray, cand: np.ndarray, noise_rows: int, rises: tuple[int, ...]) -> ChangePoint:
    """The maximum-likelihood change among candidate rows of R and its interval's half-width,
    over force rises of ``rises`` rows; the noise from the first ``noise_rows`` rows (all of
    them when they are too few)."""
    D = R[:noise_rows] if noise_rows >= MIN_NOISE_ROWS else R
    s_w, s_r = _noise(D)
    live = np.isfinite(s_w)
    if not live.any():
        return ChangePoint(int(cand[0]), float("inf"), 0.0)
    R, s_w, s_r = R[:, live], s_w[live], s_r[live]
    # the force's rise is not known: each onset's likelihood is its best over RISES_S
    profs, none = profiles(R, cand, s_w, s_r, rises)
    prof = profs.min(axis=0)
    j = int(np.argmin(prof))
    # a model that fits worse than the noise (a rise of finite length, a bounce) widens the
    # interval by its excess misfit (quasi-likelihood: chi-square per degree of freedom)
    dof = R.shape[1] * (R.shape[0] - 4)
    # half the half-width of the two-standard-error interval (-2 ln L within 4 of its least):
    # a standard error also where the likelihood is sharper than the grid (the one-error
    # interval would be the change point alone)
    inside = cand[prof - prof[j] <= 4.0 * max(1.0, prof[j] / dof)]
    half = max(int(cand[j]) - int(inside.min()), int(inside.max()) - int(cand[j])) / 2
    return ChangePoint(int(cand[j]), float(half), float(none - prof[j]))


def _search(
    R: np.ndarray, lo: int, hi: int, pre: int, post: int, reverse: bool, rises: tuple[int, ...]
) -> ChangePoint:
    """Change point in rows [lo, hi] of R (a change at row k: k is the first contact sample;
    reversed, the last), with ``pre`` rows of the line before it and ``post`` after."""
    K = R.shape[0]
    if reverse:
        flipped = _search(R[::-1], K - 1 - hi, K - 1 - lo, pre, post, False, rises)
        return ChangePoint(K - 1 - flipped.index, flipped.uncertainty, flipped.lr)
    a = max(0, lo - pre)
    b = min(K, hi + post + 1)
    cand = np.arange(max(lo, a + 2), min(hi, b - 3) + 1) - a
    if cand.size == 0:
        return ChangePoint(min(max(lo, 0), K - 1), float("inf"), 0.0)
    cp = _best(R[a:b], cand, lo - a, tuple(r for r in rises if r < post))
    return ChangePoint(cp.index + a, cp.uncertainty, cp.lr)


def onset(R: np.ndarray, guess: int, dt: float) -> ChangePoint:
    """The first contact sample near row ``guess`` of the integrated residual R (K, m)."""
    pre, wide = round(PRE_S / dt), (round(WIDE_S[0] / dt), round(WIDE_S[1] / dt))
    first = _search(R, guess - wide[0], guess + wide[1], pre, round(POST_WIDE_S / dt), False, (0,))
    n = round(NARROW_S / dt)
    post = round(POST_NARROW_S / dt)
    cp = _search(R, first.index - n, first.index + n, pre, post, False, _rises(dt))
    return _with_grid(cp, first)


def release(R: np.ndarray, guess: int, start: int, dt: float) -> ChangePoint:
    """The last contact sample near row ``guess`` of R, not before row ``start``."""
    pre, wide = round(PRE_S / dt), (round(WIDE_END_S[0] / dt), round(WIDE_END_S[1] / dt))
    lo = max(start + 1, guess - wide[0])
    post_w = min(round(POST_WIDE_S / dt), max(lo - start, 0))
    first = _search(R, lo, max(lo, guess + wide[1]), pre, post_w, True, (0,))
    n = round(NARROW_S / dt)
    lo2 = max(start + 1, first.index - n)
    post_n = min(round(POST_NARROW_S / dt), max(lo2 - start, 0))
    cp = _search(R, lo2, max(lo2, first.index + n), pre, post_n, True, _rises(dt))
    return _with_grid(cp, first)


def _rises(dt: float) -> tuple[int, ...]:
    """RISES_S in rows, each once."""
    return tuple(sorted({round(r / dt) for r in RISES_S}))


def _with_grid(cp: ChangePoint, wide: ChangePoint) -> ChangePoint:
    """The narrow pass's change point with the grid's quantisation in its uncertainty, and the
    wide pass's likelihood ratio (the longer window's evidence)."""
    u = float(np.hypot(cp.uncertainty, 1 / np.sqrt(12)))
    return ChangePoint(cp.index, u, wide.lr)


def _quiet_spans(quiet: np.ndarray, n: int) -> np.ndarray:
    """(L - n,) whether rows k..k + n all lie where ``quiet`` (L,) holds: the lag-n
    differences of the quiet stretches."""
    run = np.zeros(quiet.size + 1, dtype=np.int64)
    np.cumsum(~np.asarray(quiet, dtype=bool), out=run[1:])
    out: np.ndarray = run[n + 1 :] - run[: -n - 1] == 0
    return out


def noise(D: np.ndarray, quiet: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """White and random-walk variances (m,) per channel of an integrated residual D (L, m) from
    its differences over the stretches where ``quiet`` (L,) holds (as :func:`_noise`); None
    when fewer than MIN_NOISE_ROWS lag differences lie in them."""
    ok1, okl = _quiet_spans(quiet, 1), _quiet_spans(quiet, LAG)
    if okl.sum() < MIN_NOISE_ROWS:
        return None
    return _variances(np.diff(D, axis=0)[ok1], (D[LAG:] - D[:-LAG])[okl])


def level(
    D: np.ndarray, quiet: np.ndarray, s_w: np.ndarray, s_r: np.ndarray, block: int, alpha: float
) -> float:
    """The level of :func:`contact_segments` on D (L, m) at the per-test probability
    ``alpha``: chi-square(m) for channels with independent noise, and for correlated ones the
    scaled chi-square ``c chi-square(nu)`` with the mean and variance of ``sum_i l_i
    chi-square(1)``, ``l`` the eigenvalues of the correlation of the normalised increments
    over ``block`` rows where ``quiet`` (L,) holds (``c = sum l^2 / sum l``, ``nu = (sum
    l)^2 / sum l^2``). The white noise of an integrated residual is the velocities' noise
    through the momentum, shared by every channel (the base wrench's six correlate up to 0.99
    over a block): taken as independent, one sample's noise counts once per channel and a
    single block of it passes. The channels are not whitened instead: a covariance from a few
    hundred quiet rows makes its weakest directions look quieter than they are."""
    live = np.isfinite(s_w) & np.isfinite(s_r)
    m = int(live.sum())
    ok = _quiet_spans(quiet, block)
    if m < 2 or ok.sum() <= m:
        return float(chi2_isf(alpha, max(m, 1)))
    z = (D[block:, live] - D[:-block, live])[ok] / np.sqrt(2 * s_w[live] + block * s_r[live])
    lam = np.clip(np.linalg.eigvalsh(np.corrcoef(z.T)), 0.0, None)
    c, nu = float(np.sum(lam**2) / np.sum(lam)), float(np.sum(lam) ** 2 / np.sum(lam**2))
    return c * float(chi2_isf(alpha, nu))


def contact_segments(
    Rd: np.ndarray, s_w: np.ndarray, s_r: np.ndarray, gamma: float, block: int, gap: int
) -> list[tuple[int, int]]:
    """Stretches of rows of the debiased integrated residual Rd (L, m) with contact.

    The residual's increments over blocks of ``block`` rows, normalised by their noise
    (``z = dRd / sqrt(2 s_w + block s_r)``: the white noise of the block's two ends and the
    random walk between), are partitioned into quiet and mean-shift segments as
    ``detect.partition`` does with the innovations (Jackson et al. 2005): a shifted segment of
    n blocks costs ``gamma - GLR``, ``GLR = sum_c (sum z_c)^2 / n`` (at most chi-square(m)
    without contact: the blocks' shared ends make the sum's variance at most n), a quiet one 0,
    so two contacts with a quiet stretch between them stay two. Contact segments closer than
    ``gap`` rows are one. Returns inclusive row ranges (block resolution)."""
    L = Rd.shape[0]
    edges = np.r_[np.arange(0, L - 1, block), L - 1]
    X = np.ascontiguousarray(Rd[edges] / np.sqrt(2 * s_w + block * s_r))
    nb = edges.size - 1
    # the recursion over blocks, compiled: the GLR of blocks j..t is |X_t - X_j|^2 / (t - j)
    _, prev, shift = kernels.partition_costs(X, np.arange(nb + 1, dtype=np.int64), gamma)
    segs: list[list[int]] = []
    t = nb
    while t > 0:
        j = int(prev[t])
        if shift[t]:
            segs.append([int(edges[j]), int(edges[t])])
        t = j
    segs.reverse()
    joined: list[list[int]] = []
    for a, b in segs:
        if joined and a <= joined[-1][1] + gap:
            joined[-1][1] = b
        else:
            joined.append([a, b])
    return [(a, b) for a, b in joined]


def partition_reference(X: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The optimal partition's recursion of :func:`contact_segments` over the normalised block
    ends X (nb + 1, m), plainly: ``F[t] = min_j F[j] + min(0, gamma - |X_t - X_j|^2 / (t -
    j))``, the argmin j and whether it is a shift (``kernels.partition_costs`` is the fast
    form)."""
    nb = X.shape[0] - 1
    F = np.zeros(nb + 1)
    prev = np.zeros(nb + 1, dtype=np.int64)
    shift = np.zeros(nb + 1, dtype=bool)
    for t in range(1, nb + 1):
        d = X[t] - X[:t]
        glr = np.sum(d**2, axis=1) / (t - np.arange(t))
        cost = F[:t] + np.minimum(0.0, gamma - glr)
        j = int(np.argmin(cost))
        F[t], prev[t], shift[t] = cost[j], j, gamma - glr[j] < 0
    return F, prev, shift


def lag_variance(
    D: np.ndarray, quiet: np.ndarray, lag: int, s_w: np.ndarray, s_r: np.ndarray
) -> np.ndarray:
    """The variance (m,) of ``D[k + lag] - D[k]``: the white noise and random walk ``2 s_w +
    lag s_r``, or, where the stretches where ``quiet`` holds have MIN_NOISE_ROWS differences at
    a longer lag n of SPREAD_LAGS (up to ``lag``), the largest of their variance, its part
    beyond the white noise grown in proportion to ``lag / n``. An error correlated over tenths
    of a second (the acceleration estimate's, through the velocities' noise and the motion's
    jerk) spreads faster than the random walk seen at lag LAG; the proportional growth past
    the longest lag measured is a random walk's, faster than the error's own once it has
    decorrelated."""
    var = 2 * s_w + lag * s_r
    for n in SPREAD_LAGS:
        if n > lag or n >= D.shape[0]:
            break
        ok = _quiet_spans(quiet, n)
        if ok.sum() < MIN_NOISE_ROWS:
            continue
        spread = (D[n:] - D[:-n])[ok].var(axis=0) - 2 * s_w
        var = np.maximum(var, 2 * s_w + spread * (lag / n))
    return np.asarray(var)


def contradiction(D: np.ndarray, a: int, b: int, quiet: np.ndarray) -> tuple[float, int]:
    """How far the acceleration residual's impulse over rows a..b departs from the momentum
    residual's: with D (L, m) their integrals' difference (the sensors' readings cancel; what
    is left is the acceleration estimate's error and the velocities' noise), ``sum_c d_c^2 /
    var_c``, ``d = D[b] - D[a]``, its variance at the lag ``b - a`` from D where ``quiet``
    holds (:func:`lag_variance`; chi-square(m) when the two agree; 0 when the noise cannot be
    told); and m."""
    found = noise(D, quiet)
    if found is None:
        return 0.0, int(D.shape[1])
    s_w, s_r = found
    d = D[b] - D[a]
    return float(np.sum(d**2 / lag_variance(D, quiet, b - a, s_w, s_r))), int(d.size)
