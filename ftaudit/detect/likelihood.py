"""The change-point likelihood of the integrated residual over a window: generalized least
squares of a line plus, after each candidate tau, the integral of a force (a step, or a linear
rise then a hold) and a quadratic term, under each channel's white noise on a random walk.

The covariance of white noise (variance s_w) on a random walk (step variance s_r, from zero) is
``s_w I + s_r (min(i, j) + 1)``; whitening by its Cholesky factor is the same as taking the
normalised innovations of the scalar Kalman filter of that local-level model (:func:`whiten`,
O(L) per column; :func:`whiten_dense` is the plain Cholesky form). ``-2 ln L`` of each
candidate is then the whitened residual sum of squares, up to a constant (:func:`profiles`;
:func:`_profile` is the plain form, one rise at a time).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def whiten(X: np.ndarray, s_w: np.ndarray, s_r: np.ndarray) -> np.ndarray:
    """``G_c^-1 X_c`` per channel c for X (m, L, k), G_c the Cholesky factor of the covariance
    ``s_w I + s_r (min(i, j) + 1)`` (white noise of variance s_w on a random walk of step
    variance s_r, starting from zero), in O(m L k): the normalised innovations of the scalar
    Kalman filter of that local-level model, which factor the covariance as ``L D L^T`` with L
    unit lower-triangular (so ``G = L D^1/2``). :func:`whiten_dense` is the plain form."""
    m, L, k = X.shape
    out = np.empty_like(X)
    xhat = np.zeros((m, k))
    P = s_r.astype(np.float64)  # the state's predicted variance, P(0|-1) = s_r
    for t in range(L):
        F = P + s_w  # the innovation's variance
        e = X[:, t, :] - xhat
        out[:, t, :] = e / np.sqrt(F)[:, None]
        xhat = xhat + (P / F)[:, None] * e  # K = P / F
        P = P * s_w / F + s_r  # P(t|t) = P (1 - K), then the step's variance
    return out


def whiten_dense(X: np.ndarray, s_w: np.ndarray, s_r: np.ndarray) -> np.ndarray:
    """:func:`whiten` by the covariance's Cholesky factor, (m, L, L) dense: O(m L^3)."""
    L = X.shape[1]
    i = np.arange(L)
    rw = np.minimum.outer(i, i) + 1.0
    cov = s_w[:, None, None] * np.eye(L) + s_r[:, None, None] * rw  # (m, L, L)
    return np.asarray(np.linalg.solve(np.linalg.cholesky(cov), X))


def _profile(
    R: np.ndarray,
    cand: np.ndarray,
    s_w: np.ndarray,
    s_r: np.ndarray,
    rise: int = 0,
    whitened: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] = whiten_dense,
) -> tuple[np.ndarray, float]:
    """``-2 ln L`` (up to a constant) of a change at each candidate row of R (L, m) and that of
    no change, by generalized least squares: per channel the covariance
    ``s_w I + s_r (min(i, j) + 1)`` (white noise and a random walk), whitened (``whitened``);
    the model's line is projected out and each candidate's two columns explain what they can
    of the rest: the integral of a force that rises linearly over ``rise`` rows from tau and
    then holds (``(t - tau)_+`` for a step, ``rise`` 0), and ``(t - tau)_+^2``. The plain form
    of :func:`profiles`, one rise at a time."""
    L, m = R.shape
    t = np.arange(L) / L
    u, q = _ramps(t, cand, rise)
    cols = np.hstack([np.ones((L, 1)), t[:, None], u, q])  # (L, 2 + 2n)
    rhs = np.concatenate([R.T[:, :, None], np.broadcast_to(cols, (m, L, cols.shape[1]))], axis=2)
    w = whitened(rhs, s_w, s_r)  # (m, L, 1 + 2 + 2n)
    # project the line out of the data and of the candidates' columns
    Q, _ = np.linalg.qr(w[:, :, 1:3])
    rest = w[:, :, [0, *range(3, w.shape[2])]]
    rest = rest - Q @ (np.swapaxes(Q, 1, 2) @ rest)
    r, n = rest[:, :, 0], cand.size
    U1, U2 = rest[:, :, 1 : 1 + n], rest[:, :, 1 + n :]
    return _explained(U1, r, *_second(U2, r))


def _ramps(t: np.ndarray, cand: np.ndarray, rise: int) -> tuple[np.ndarray, np.ndarray]:
    """The candidates' columns (L, n) each: the integral of a force rising linearly over
    ``rise`` rows then held (``(t - tau)_+`` for a step), and ``(t - tau)_+^2``."""
    u = np.maximum(t[:, None] - t[cand][None, :], 0.0)
    q = u * u
    if rise > 0:
        h = rise / t.size
        u = np.where(u < h, q / (2 * h), u - h / 2)
    return u, q


def _second(
    U2: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """What the quadratic columns U2 (m, L, n) and the data r (m, L) contribute: U2 itself,
    g22 and b2 (m, n), and the data's own squares ``none`` (m,)."""
    g22 = np.einsum("mln,mln->mn", U2, U2)
    b2 = np.einsum("mln,ml->mn", U2, r)
    none = np.einsum("ml,ml->m", r, r)
    return U2, g22, b2, none


def _explained(
    U1: np.ndarray, r: np.ndarray, U2: np.ndarray, g22: np.ndarray, b2: np.ndarray,
    none: np.ndarray,
) -> tuple[np.ndarray, float]:  # fmt: skip
    """``-2 ln L`` of each candidate (n,) and of no change, from the whitened, line-free ramp
    columns U1 and quadratic columns U2 (m, L, n) and data r (m, L): what each candidate's two
    columns explain of the data, per channel, summed."""
    g11 = np.einsum("mln,mln->mn", U1, U1)
    g12 = np.einsum("mln,mln->mn", U1, U2)
    b1 = np.einsum("mln,ml->mn", U1, r)
    det = g11 * g22 - g12**2
    with np.errstate(invalid="ignore", divide="ignore"):
        two = (g22 * b1**2 - 2 * g12 * b1 * b2 + g11 * b2**2) / det
        one = np.where(g11 > 0, b1**2 / g11, 0.0)
    explained = np.where(det > 1e-12 * np.maximum(g11 * g22, 1e-300), two, one)
    return np.sum(none[:, None] - explained, axis=0), float(none.sum())


def profiles(
    R: np.ndarray, cand: np.ndarray, s_w: np.ndarray, s_r: np.ndarray, rises: tuple[int, ...]
) -> tuple[np.ndarray, float]:
    """:func:`_profile` of every rise in ``rises`` (len(rises), n), and that of no change: the
    data, the line and the quadratic columns (which no rise changes) whitened and made
    line-free once, only each rise's ramp columns per rise (:func:`whiten`)."""
    L, m = R.shape
    t = np.arange(L) / L
    u0, q = _ramps(t, cand, 0)
    cols = np.hstack([np.ones((L, 1)), t[:, None], q])
    rhs = np.concatenate([R.T[:, :, None], np.broadcast_to(cols, (m, L, cols.shape[1]))], axis=2)
    w = whiten(rhs, s_w, s_r)  # (m, L, 1 + 2 + n)
    Q, _ = np.linalg.qr(w[:, :, 1:3])
    Qt = np.swapaxes(Q, 1, 2)
    rest = w[:, :, [0, *range(3, w.shape[2])]]
    rest = rest - Q @ (Qt @ rest)
    r = rest[:, :, 0]
    second = _second(rest[:, :, 1:], r)
    out = []
    none = 0.0
    for rise in rises:
        u = u0 if rise == 0 else _ramps(t, cand, rise)[0]
        U1 = whiten(np.broadcast_to(u, (m, L, u.shape[1])), s_w, s_r)
        U1 = U1 - Q @ (Qt @ U1)
        prof, none = _explained(U1, r, *second)
        out.append(prof)
    return np.array(out), none
