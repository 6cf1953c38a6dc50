"""Kernel of the detectability: the smallest eigenvalue of many 3 x 3 information matrices and
the worst-direction force it gives, the minimum over the detector's windows."""

from __future__ import annotations

import math

import numpy as np

from ftaudit.kernels._jit import njit

NEWTON_STEPS = 8  # from 0 the smallest root of a separated spectrum is exact to rounding in ~5
SINGULAR = 1e-12  # lambda_min <= SINGULAR lambda_max: a blind direction (detectability's rule)


@njit
def _rotation(app: float, aqq: float, apq: float) -> tuple[float, float, float]:
    """The Jacobi rotation that zeroes apq of a symmetric pair (Rutishauser's form): t = tan,
    c = cos, s = sin of its angle (compiled into the caller)."""
    d = aqq - app
    t = 2.0 * apq / (abs(d) + math.sqrt(d * d + 4.0 * apq * apq))
    t = t if d >= 0.0 else -t
    c = 1.0 / math.sqrt(t * t + 1.0)
    return t, c, t * c


@njit
def _jacobi(A: np.ndarray, k: int) -> tuple[float, float]:
    """Smallest and largest eigenvalue of the symmetric matrix in column k of A (6, P) (upper
    entries 00 01 02 11 12 22) by cyclic Jacobi rotations (Rutishauser's form): backward stable,
    for the matrices the Newton step cannot settle (near-singular, a repeated smallest
    eigenvalue)."""
    a00, a01, a02, a11, a12, a22 = A[0, k], A[1, k], A[2, k], A[3, k], A[4, k], A[5, k]
    for _ in range(50):
        if a01 != 0.0:  # rotate (0, 1) away; a02, a12 mix
            t, c, s = _rotation(a00, a11, a01)
            a00, a11, a01 = a00 - t * a01, a11 + t * a01, 0.0
            a02, a12 = c * a02 - s * a12, s * a02 + c * a12
        if a02 != 0.0:
            t, c, s = _rotation(a00, a22, a02)
            a00, a22, a02 = a00 - t * a02, a22 + t * a02, 0.0
            a01, a12 = c * a01 - s * a12, s * a01 + c * a12
        if a12 != 0.0:
            t, c, s = _rotation(a11, a22, a12)
            a11, a22, a12 = a11 - t * a12, a22 + t * a12, 0.0
            a01, a02 = c * a01 - s * a02, s * a01 + c * a02
        scale = abs(a00) + abs(a11) + abs(a22)
        if abs(a01) + abs(a02) + abs(a12) <= 1e-18 * scale:
            break
    return min(a00, min(a11, a22)), max(a00, max(a11, a22))


@njit
def smallest_eigenvalues(
    A: np.ndarray, count: int, lo: np.ndarray, hi: np.ndarray, work: np.ndarray
) -> None:
    """Smallest eigenvalue ``lo`` of the first ``count`` symmetric 3 x 3 matrices in A (6, P)
    (upper entries 00 01 02 11 12 22 in rows); ``hi`` their largest where a matrix is
    near-singular, else 0 (the singular test needs no more). work: (6, P) scratch.

    The smallest root of the characteristic polynomial ``c0 - c1 x + c2 x^2 - x^3`` by Newton
    steps from 0 (convex and decreasing up to it for a positive definite matrix: the steps rise
    to it), then the Rayleigh quotient of its eigenvector (the largest cross product of two
    rows of ``A - x 1``): an error of x is squared there, and the quotient's own rounding is
    eps lambda_max, as LAPACK's is. The loops run over the matrices so that they vectorise.
    A matrix that is not positive definite to rounding, whose Newton steps do not settle or
    whose two smallest eigenvalues are too close for the eigenvector takes :func:`_jacobi`.
    """
    P = count
    c0, c1, c2, x, dx = work[0], work[1], work[2], work[3], work[4]
    for k in range(P):
        a00, a01, a02, a11, a12, a22 = A[0, k], A[1, k], A[2, k], A[3, k], A[4, k], A[5, k]
        m = a11 * a22 - a12 * a12
        c2[k] = a00 + a11 + a22
        c1[k] = (a00 * a11 - a01 * a01) + (a00 * a22 - a02 * a02) + m
        c0[k] = a00 * m - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
        x[k] = 0.0
    for _ in range(NEWTON_STEPS):
        for k in range(P):
            xk = x[k]
            f = c0[k] - xk * (c1[k] - xk * (c2[k] - xk))
            slope = xk * (2.0 * c2[k] - 3.0 * xk) - c1[k]
            d = f / slope if slope < 0.0 else 0.0  # (not positive definite: left to Jacobi)
            x[k] = xk - d
            dx[k] = d
    for k in range(P):
        xk = x[k]
        a00, a01, a02, a11, a12, a22 = A[0, k], A[1, k], A[2, k], A[3, k], A[4, k], A[5, k]
        b00, b11, b22 = a00 - xk, a11 - xk, a22 - xk
        # cross products of the rows of A - x 1: each is its null vector times a factor
        u0, u1, u2 = a01 * a12 - a02 * b11, a02 * a01 - b00 * a12, b00 * b11 - a01 * a01
        v0, v1, v2 = a01 * b22 - a02 * a12, a02 * a02 - b00 * b22, b00 * a12 - a01 * a02
        w0, w1, w2 = b11 * b22 - a12 * a12, a12 * a02 - a01 * b22, a01 * a12 - b11 * a02
        nu, nv, nw = (
            u0 * u0 + u1 * u1 + u2 * u2,
            v0 * v0 + v1 * v1 + v2 * v2,
            w0 * w0 + w1 * w1 + w2 * w2,
        )
        if nv > nu:
            u0, u1, u2, nu = v0, v1, v2, nv
        if nw > nu:
            u0, u1, u2, nu = w0, w1, w2, nw
        Au0 = a00 * u0 + a01 * u1 + a02 * u2
        Au1 = a01 * u0 + a11 * u1 + a12 * u2
        Au2 = a02 * u0 + a12 * u1 + a22 * u2
        if not (xk > 0.0 and nu > 0.0 and c0[k] > 0.0):
            lo[k], hi[k] = _jacobi(A, k)
            continue
        rq = (u0 * Au0 + u1 * Au1 + u2 * Au2) / nu
        # the middle eigenvalue, the smaller of the other two roots: y^2 - (c2 - x) y + c0 / x
        s = c2[k] - xk
        r = math.sqrt(max(s * s - 4.0 * c0[k] / xk, 0.0))
        mid = 2.0 * (c0[k] / xk) / (s + r) if s + r > 0.0 else 0.0
        settled = abs(dx[k]) <= 1e-9 * xk and abs(rq - xk) <= 1e-8 * xk
        separated = mid - xk >= 1e-3 * mid
        if settled and separated and rq > SINGULAR * c2[k]:
            lo[k], hi[k] = rq, 0.0  # lambda_max <= c2: not singular
        else:
            lo[k], hi[k] = _jacobi(A, k)


BLOCK = 256  # poses per block: their pair products and matrices stay in the core's cache


@njit
def _pair_products(
    E: np.ndarray, c: np.ndarray, d: np.ndarray, start: int, count: int, out: np.ndarray
) -> None:
    """``e_c e_d^T + e_d e_c^T`` of the rows of E (P, m, 3) at the poses start..start+count-1:
    out (K, 6, BLOCK), upper entries."""
    for i in range(c.size):
        ci, di = c[i], d[i]
        for b in range(count):
            k = start + b
            x0, x1, x2 = E[k, ci, 0], E[k, ci, 1], E[k, ci, 2]
            y0, y1, y2 = E[k, di, 0], E[k, di, 1], E[k, di, 2]
            out[i, 0, b] = x0 * y0 + y0 * x0
            out[i, 1, b] = x0 * y1 + y0 * x1
            out[i, 2, b] = x0 * y2 + y0 * x2
            out[i, 3, b] = x1 * y1 + y1 * x1
            out[i, 4, b] = x1 * y2 + y1 * x2
            out[i, 5, b] = x2 * y2 + y2 * x2


@njit
def worst_direction_forces(
    E: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    M: np.ndarray,
    coef: np.ndarray,
    lam0: np.ndarray,
    out: np.ndarray,
) -> None:
    """Minimum detectable force of the worst direction for S settings at P poses, the minimum
    over W windows: ``out[s, k] = min_w sqrt(lam0[w] / lambda_min(I))`` (inf where
    ``lambda_min <= SINGULAR lambda_max``) with the information
    ``I = sum_i coef[s, w, i] M[k, w, i] (e_c e_d^T + e_d e_c^T)``, (c, d) = (c[i], d[i]) rows
    of E (P, m, 3) (``information``); M (P, W, K), or (1, W, K) the same at every pose. A pose
    whose E has fewer than three rows that are not zero is singular by structure (inf, as the
    rounding-level eigenvalue the reference finds there): its matrices are not solved.
    """
    P = E.shape[0]
    S, W, K = coef.shape
    per_pose = M.shape[0] > 1
    prod = np.empty((K, 6, BLOCK))
    info = np.empty((6, BLOCK))
    tb = np.empty(BLOCK)
    lo, hi, work = np.empty(BLOCK), np.empty(BLOCK), np.empty((6, BLOCK))
    blind = np.empty(BLOCK, dtype=np.bool_)
    for start in range(0, P, BLOCK):
        count = min(BLOCK, P - start)
        _pair_products(E, c, d, start, count, prod)
        for b in range(count):
            rows = 0
            for r in range(E.shape[1]):
                if (
                    E[start + b, r, 0] != 0.0
                    or E[start + b, r, 1] != 0.0
                    or E[start + b, r, 2] != 0.0
                ):
                    rows += 1
            blind[b] = rows < 3
        for s in range(S):
            for b in range(count):
                out[s, start + b] = np.inf
            for w in range(W):
                info[:, :count] = 0.0
                for i in range(K):
                    if per_pose:
                        for b in range(count):
                            tb[b] = coef[s, w, i] * M[start + b, w, i]
                        for j in range(6):
                            for b in range(count):
                                info[j, b] += tb[b] * prod[i, j, b]
                    else:
                        t = coef[s, w, i] * M[0, w, i]
                        for j in range(6):
                            for b in range(count):
                                info[j, b] += t * prod[i, j, b]
                for b in range(count):
                    if blind[b]:  # the identity in its place: solved at once, then not taken
                        info[0, b], info[3, b], info[5, b] = 1.0, 1.0, 1.0
                        info[1, b], info[2, b], info[4, b] = 0.0, 0.0, 0.0
                smallest_eigenvalues(info, count, lo, hi, work)
                for b in range(count):
                    ev = lo[b]
                    if blind[b]:
                        continue
                    if ev > SINGULAR * hi[b]:  # hi = 0: settled by the Newton step, not singular
                        f = math.sqrt(lam0[w] / max(ev, 1e-300))
                        if f < out[s, start + b]:
                            out[s, start + b] = f
