"""Kernel of the observability: the smallest singular value of many n x 3 maps and its right
singular vector."""

from __future__ import annotations

import math

import numpy as np

from ftaudit.kernels._jit import njit

SWEEPS = 30  # one-sided Jacobi on three columns settles in 4-6 sweeps
EPS = 2.220446049250313e-16
# |a_i . a_j| <= EPS |a_i| |a_j|: orthogonal; |a_j| <= EPS |a_i|: a_j is rounding, nothing to turn


@njit
def smallest_singular(A: np.ndarray, sigma: np.ndarray, v: np.ndarray) -> None:
    """For each map A[k] (n, 3): its smallest singular value ``sigma[k]`` and the right
    singular vector ``v[k]`` (3,) (unit, sign arbitrary) by one-sided Jacobi (Hestenes):
    rotate column pairs until they are orthogonal, ``A V = U diag(sigma)``; the singular values
    are the columns' norms, as accurate as LAPACK's (to about eps sigma_max; exactly 0 for a
    map with fewer than three rows that are not zero, as LAPACK gives it), and V the
    accumulated rotations."""
    N, n = A.shape[0], A.shape[1]
    a = np.empty((n, 3))
    V = np.empty((3, 3))
    for k in range(N):
        for r in range(n):
            for c in range(3):
                a[r, c] = A[k, r, c]
        for r in range(3):
            for c in range(3):
                V[r, c] = 1.0 if r == c else 0.0
        for _ in range(SWEEPS):
            rotated = False
            for i, j in ((0, 1), (0, 2), (1, 2)):
                alpha = beta = gamma = 0.0
                for r in range(n):
                    alpha += a[r, i] * a[r, i]
                    beta += a[r, j] * a[r, j]
                    gamma += a[r, i] * a[r, j]
                if abs(gamma) <= EPS * math.sqrt(alpha * beta) or gamma == 0.0:
                    continue
                if min(alpha, beta) <= EPS * EPS * max(alpha, beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = 1.0 / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                t = t if zeta >= 0.0 else -t
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for r in range(n):
                    x, y = a[r, i], a[r, j]
                    a[r, i], a[r, j] = cs * x - sn * y, sn * x + cs * y
                for r in range(3):
                    x, y = V[r, i], V[r, j]
                    V[r, i], V[r, j] = cs * x - sn * y, sn * x + cs * y
            if not rotated:
                break
        best, small = 0, np.inf
        for c in range(3):
            norm = 0.0
            for r in range(n):
                norm += a[r, c] * a[r, c]
            if norm < small:
                best, small = c, norm
        rows = 0  # fewer than three rows that are not zero: rank-deficient by structure
        for r in range(n):
            if A[k, r, 0] != 0.0 or A[k, r, 1] != 0.0 or A[k, r, 2] != 0.0:
                rows += 1
        sigma[k] = math.sqrt(small) if rows >= 3 else 0.0
        for r in range(3):
            v[k, r] = V[r, best]
