"""The smallest force a detector sees: the noncentrality a detection probability needs, the
filter's bias time constant and the window terms of a sustained force, and the minimum
detectable force of a layout (docs/method.md)."""

from __future__ import annotations

import functools
from collections.abc import Iterator

import numpy as np

from ftaudit.numerics import brentq, ncx2_sf


@functools.lru_cache(maxsize=256)
def noncentrality(gamma: float, m: int, p_detect: float) -> float:
    """lambda0: the noncentrality at which P(chi2_m(lambda) > gamma) = p_detect (cached: the
    same few thresholds are asked for at every pose and noise level)."""

    def f(lam: float) -> float:
        return ncx2_sf(gamma, m, lam) - p_detect

    hi = 1.0
    while f(hi) < 0:
        hi *= 2
    return brentq(f, 0.0 if f(1e-12) < 0 else 1e-12, hi)


def bias_time_constant(R: np.ndarray, q_b: np.ndarray, dt: float) -> np.ndarray:
    """Time constant (s) with which the steady-state bias filter absorbs a step, per channel.

    For a random walk of intensity q_b seen in white noise of variance R the steady-state gain
    is ``K = (-q dt + sqrt(q^2 dt^2 + 4 q dt R)) / (2 R)`` (scalar Riccati fixed point); a step
    decays from the innovation as ``(1 - K)^k``, i.e. with ``tau = -dt / ln(1 - K)``.
    """
    qd = q_b * dt
    K = (-qd + np.sqrt(qd**2 + 4 * qd * R)) / (2 * R)
    with np.errstate(divide="ignore"):
        return np.where(K > 0, -dt / np.log1p(-K), np.inf)


def window_terms(
    windows: tuple[int, ...],
    gamma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    m: int,
    p_detect: float,
    duration_s: float,
) -> Iterator[tuple[int, np.ndarray, float]]:
    """For each window (n samples) not longer than the contact: n, the bias absorption factor
    per channel ``a_c = tau_c / T (1 - exp(-T / tau_c))`` (T = n dt; 1 without absorption), and
    lambda0, the noncentrality that reaches p_detect at that window's alarm level."""
    for i, n in enumerate(windows):
        T = n * dt
        if T > duration_s + 1e-12:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(np.isfinite(tau_b), tau_b / T * -np.expm1(-T / tau_b), 1.0)
        yield n, a, noncentrality(float(gamma[i]), m, p_detect)


def force_detectability(
    H_dir: np.ndarray,
    sigma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    windows: tuple[int, ...],
    gamma: np.ndarray,
    p_detect: float,
    duration_s: float,
    whiten: np.ndarray | None = None,
) -> np.ndarray:
    """Smallest constant force (N) in a given direction that a detector sees with p_detect.

    H_dir: (N, m) residual per newton (``H u``); sigma: (m,) white noise, or (N, m) per sample
    (the noise's local scale); tau_b: (m,) bias time constant (s). A step of force F lasting at
    least the window leaves in the quiet innovation ``F (H u)_c exp(-t / tau_c)`` (the bias
    filter absorbs it), whose window mean over n samples is attenuated by
    ``a_c = tau_c / T (1 - exp(-T / tau_c))``, T = n dt. The GLR's noncentrality is
    ``n F^2 sum_c (a_c (H u)_c / sigma_c)^2``; detection needs ``lambda0(gamma_w, m, P_D)``.
    The result is the minimum over the windows not longer than the contact. (N,) N, inf where
    the direction is unseen. With ``whiten`` (W, m, m), the whiteners W_n of the window sums'
    covariance that the detector tests with (:class:`WindowCovariance`), the noncentrality is
    ``n F^2 |W_n (a H u / sigma)|^2`` (correlated innovations; the identity gives the above).
    """
    best = np.full(H_dir.shape[0], np.inf)
    m = sigma.shape[-1]
    for n, a, lam0 in window_terms(windows, gamma, tau_b, dt, m, p_detect, duration_s):
        mu = a * H_dir / sigma
        if whiten is not None:
            mu = mu @ whiten[windows.index(n)].T
        g = n * np.sum(mu**2, axis=1)
        with np.errstate(divide="ignore"):
            f = np.where(g > 0, np.sqrt(lam0 / np.maximum(g, 1e-300)), np.inf)
        best = np.minimum(best, f)
    return best
