"""Event extents from the momentum residual: onset and release as change points, with their
uncertainty.

The integrated residual ``R`` (``momentum``: no acceleration, so no smoothing window that
leaks an impact's step backwards) is, per channel, a straight line while nothing touches the
robot (a sensor bias integrates to a slope) and bends away from it at the first contact. The
onset is the maximum-likelihood change point of the model

    R_c(t) = a_c + b_c t + d_c (t - tau)_+ + e_c (t - tau)_+^2

over a window around it (a step or a ramp of force after tau), each channel with its own
unknown noise variance, so ``-2 ln L(tau) = L sum_c ln RSS_c(tau)`` (L samples). The release is
the same model in reversed time. The uncertainty is the half-width of the profile-likelihood
interval ``-2 ln L(tau) - min <= 1`` (one standard error for a regular likelihood), combined
with the grid's own quantisation (``dt / sqrt(12)``). The search runs twice: a wide one around
the detector's extent, then a narrow one around its result with a short window after the
change, over which any smooth onset of force is a ramp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PRE_S = 0.1  # s of contact-free residual before the onset (after the release) in the fit
WIDE_S = (0.06, 0.06)  # s searched before and after the detector's start (wide pass)
WIDE_END_S = (0.2, 0.06)  # s searched before and after the detector's end (wide pass)
POST_WIDE_S = 0.03  # s of contact after the last candidate in the wide pass
NARROW_S = 0.01  # s searched either side of the wide pass's change point
POST_NARROW_S = 0.015  # s of contact after the last candidate in the narrow pass


@dataclass(frozen=True)
class ChangePoint:
    """A change point (sample index), its uncertainty (samples, about one standard error) and
    the likelihood ratio of a change against none over its window (``-2 ln`` of it)."""

    index: int
    uncertainty: float
    lr: float


def _profile(R: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, float]:
    """``-2 ln L`` of a change at each candidate (indices into R's rows: the change's first
    sample), and that of no change (a line over the whole window). R: (L, m)."""
    L = R.shape[0]
    t = np.arange(L, dtype=float) / L
    Rc = R - R.mean(axis=0)
    scale = np.maximum(np.abs(Rc).max(axis=0), 1e-300)
    Rn = Rc / scale
    out = np.empty(cand.size)
    base = np.column_stack([np.ones(L), t])

    def nll(X: np.ndarray) -> float:
        coef = np.linalg.lstsq(X, Rn, rcond=None)[0]
        rss = np.sum((Rn - X @ coef) ** 2, axis=0)
        return float(L * np.sum(np.log(np.maximum(rss, 1e-300))))

    for i, k in enumerate(cand):
        u = np.maximum(t - t[k], 0.0)
        out[i] = nll(np.column_stack([base, u, u * u]))
    return out, nll(base)


def _best(R: np.ndarray, cand: np.ndarray) -> ChangePoint:
    """The maximum-likelihood change among candidate rows of R and its interval's half-width."""
    prof, none = _profile(R, cand)
    j = int(np.argmin(prof))
    inside = cand[prof - prof[j] <= 1.0]
    half = max(int(cand[j]) - int(inside.min()), int(inside.max()) - int(cand[j]))
    return ChangePoint(int(cand[j]), float(half), float(none - prof[j]))


def _search(R: np.ndarray, lo: int, hi: int, pre: int, post: int, reverse: bool) -> ChangePoint:
    """Change point in rows [lo, hi] of R (a change at row k: k is the first contact sample;
    reversed, the last), with ``pre`` rows of the line before it and ``post`` after."""
    K = R.shape[0]
    if reverse:
        flipped = _search(R[::-1], K - 1 - hi, K - 1 - lo, pre, post, False)
        return ChangePoint(K - 1 - flipped.index, flipped.uncertainty, flipped.lr)
    a = max(0, lo - pre)
    b = min(K, hi + post + 1)
    cand = np.arange(max(lo, a + 2), min(hi, b - 3) + 1) - a
    if cand.size == 0:
        return ChangePoint(min(max(lo, 0), K - 1), float("inf"), 0.0)
    cp = _best(R[a:b], cand)
    return ChangePoint(cp.index + a, cp.uncertainty, cp.lr)


def onset(R: np.ndarray, guess: int, dt: float) -> ChangePoint:
    """The first contact sample near row ``guess`` of the integrated residual R (K, m)."""
    pre, wide = round(PRE_S / dt), (round(WIDE_S[0] / dt), round(WIDE_S[1] / dt))
    first = _search(R, guess - wide[0], guess + wide[1], pre, round(POST_WIDE_S / dt), False)
    n = round(NARROW_S / dt)
    cp = _search(R, first.index - n, first.index + n, pre, round(POST_NARROW_S / dt), False)
    return _with_grid(cp, first)


def release(R: np.ndarray, guess: int, start: int, dt: float) -> ChangePoint:
    """The last contact sample near row ``guess`` of R, not before row ``start``."""
    pre, wide = round(PRE_S / dt), (round(WIDE_END_S[0] / dt), round(WIDE_END_S[1] / dt))
    lo = max(start + 1, guess - wide[0])
    post_w = min(round(POST_WIDE_S / dt), max(lo - start, 0))
    first = _search(R, lo, max(lo, guess + wide[1]), pre, post_w, True)
    n = round(NARROW_S / dt)
    lo2 = max(start + 1, first.index - n)
    post_n = min(round(POST_NARROW_S / dt), max(lo2 - start, 0))
    cp = _search(R, lo2, max(lo2, first.index + n), pre, post_n, True)
    return _with_grid(cp, first)


def _with_grid(cp: ChangePoint, wide: ChangePoint) -> ChangePoint:
    """The narrow pass's change point with the grid's quantisation in its uncertainty, and the
    wide pass's likelihood ratio (the longer window's evidence)."""
    u = float(np.hypot(cp.uncertainty, 1 / np.sqrt(12)))
    return ChangePoint(cp.index, u, wide.lr)
