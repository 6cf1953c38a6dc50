"""Kernel of the kinematics: the Jacobians of many points on a chain, one pass per sample."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit
from ftaudit.kernels.dynamics import R_AXIS, RX, RY, RZ


@njit
def _joint_placement(
    t: int, u: np.ndarray, Rp: np.ndarray, pp: np.ndarray, qi: float, R: np.ndarray, p: np.ndarray
) -> None:
    """``liMi = placement * joint transform`` of one joint of kind t, unit axis u, at qi: into
    R (3, 3) and p (3,) (the same products as ``rnea_chain``)."""
    shift0 = shift1 = shift2 = 0.0
    if t <= R_AXIS:
        cq, sq = np.cos(qi), np.sin(qi)
        if t == RX:
            for r in range(3):
                R[r, 0] = Rp[r, 0]
                R[r, 1] = Rp[r, 1] * cq + Rp[r, 2] * sq
                R[r, 2] = Rp[r, 2] * cq - Rp[r, 1] * sq
        elif t == RY:
            for r in range(3):
                R[r, 0] = Rp[r, 0] * cq - Rp[r, 2] * sq
                R[r, 1] = Rp[r, 1]
                R[r, 2] = Rp[r, 0] * sq + Rp[r, 2] * cq
        elif t == RZ:
            for r in range(3):
                R[r, 0] = Rp[r, 0] * cq + Rp[r, 1] * sq
                R[r, 1] = Rp[r, 1] * cq - Rp[r, 0] * sq
                R[r, 2] = Rp[r, 2]
        else:  # Rodrigues: I + sin q [u]x + (1 - cos q) [u]x^2
            w = 1.0 - cq
            u0, u1, u2 = u[0], u[1], u[2]
            j00, j11, j22 = cq + w * u0 * u0, cq + w * u1 * u1, cq + w * u2 * u2
            j01, j10 = w * u0 * u1 - sq * u2, w * u0 * u1 + sq * u2
            j02, j20 = w * u0 * u2 + sq * u1, w * u0 * u2 - sq * u1
            j12, j21 = w * u1 * u2 - sq * u0, w * u1 * u2 + sq * u0
            for r in range(3):
                a, b, c = Rp[r, 0], Rp[r, 1], Rp[r, 2]
                R[r, 0] = a * j00 + b * j10 + c * j20
                R[r, 1] = a * j01 + b * j11 + c * j21
                R[r, 2] = a * j02 + b * j12 + c * j22
    else:
        shift0, shift1, shift2 = u[0] * qi, u[1] * qi, u[2] * qi
        for r in range(3):
            for c in range(3):
                R[r, c] = Rp[r, c]
    for r in range(3):
        p[r] = pp[r] + Rp[r, 0] * shift0 + Rp[r, 1] * shift1 + Rp[r, 2] * shift2


@njit
def point_jacobians(
    parent: np.ndarray,
    kind: np.ndarray,
    axis: np.ndarray,
    col: np.ndarray,
    Rp: np.ndarray,
    pp: np.ndarray,
    q: np.ndarray,
    joint: np.ndarray,
    local: np.ndarray,
    J: np.ndarray,
    p: np.ndarray,
) -> None:
    """Jacobians of L points at every sample of q (N, dof): into J (N, L, 6, dof) and p (N, L, 3).

    The chain as ``rnea_chain`` takes it (joint i: ``parent[i] < i``, kind, unit axis, q
    column, placement ``(Rp, pp)`` in its parent's frame). Point l is ``local[l]`` in the frame
    of chain joint ``joint[l]`` (-1: the fixed base). Forward kinematics gives each joint's
    ``oMi = oMi[parent] liMi`` (R_i, o_i in F_0) and axis ``z_i = R_i u_i``; at the point's
    position ``x = R_j local + o_j`` a supporting revolute joint's column is
    ``[z_i x (x - o_i); z_i]`` (for the point's own joint ``R_j (u_j x local)``, exactly zero
    for a point on its axis) and a prismatic one's ``[z_i; 0]`` (LOCAL_WORLD_ALIGNED, as
    ``dynamics.point_jacobians``); the other columns are zero.
    """
    nj = parent.size
    R = np.empty((nj, 3, 3))
    o = np.empty((nj, 3))
    z = np.empty((nj, 3))
    Rl = np.empty((3, 3))
    pl = np.empty(3)
    for k in range(q.shape[0]):
        for i in range(nj):
            _joint_placement(kind[i], axis[i], Rp[i], pp[i], q[k, col[i]], Rl, pl)
            j = parent[i]
            if j < 0:
                R[i] = Rl
                o[i] = pl
            else:
                for r in range(3):
                    a0, a1, a2 = R[j, r, 0], R[j, r, 1], R[j, r, 2]
                    o[i, r] = o[j, r] + a0 * pl[0] + a1 * pl[1] + a2 * pl[2]
                    for c in range(3):
                        R[i, r, c] = a0 * Rl[0, c] + a1 * Rl[1, c] + a2 * Rl[2, c]
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            for r in range(3):
                z[i, r] = R[i, r, 0] * u0 + R[i, r, 1] * u1 + R[i, r, 2] * u2
        for pt in range(joint.size):
            J[k, pt] = 0.0
            i = joint[pt]
            if i < 0:
                p[k, pt] = local[pt]
                continue
            v0, v1, v2 = local[pt, 0], local[pt, 1], local[pt, 2]
            x0 = o[i, 0] + R[i, 0, 0] * v0 + R[i, 0, 1] * v1 + R[i, 0, 2] * v2
            x1 = o[i, 1] + R[i, 1, 0] * v0 + R[i, 1, 1] * v1 + R[i, 1, 2] * v2
            x2 = o[i, 2] + R[i, 2, 0] * v0 + R[i, 2, 1] * v1 + R[i, 2, 2] * v2
            p[k, pt, 0], p[k, pt, 1], p[k, pt, 2] = x0, x1, x2
            own = True
            while i >= 0:
                c = col[i]
                z0, z1, z2 = z[i, 0], z[i, 1], z[i, 2]
                if kind[i] <= R_AXIS and own:  # R_i (u_i x local): 0 for a point on the axis
                    u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
                    w0, w1, w2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
                    for r in range(3):
                        J[k, pt, r, c] = R[i, r, 0] * w0 + R[i, r, 1] * w1 + R[i, r, 2] * w2
                    J[k, pt, 3, c], J[k, pt, 4, c], J[k, pt, 5, c] = z0, z1, z2
                elif kind[i] <= R_AXIS:
                    d0, d1, d2 = x0 - o[i, 0], x1 - o[i, 1], x2 - o[i, 2]
                    J[k, pt, 0, c] = z1 * d2 - z2 * d1
                    J[k, pt, 1, c] = z2 * d0 - z0 * d2
                    J[k, pt, 2, c] = z0 * d1 - z1 * d0
                    J[k, pt, 3, c], J[k, pt, 4, c], J[k, pt, 5, c] = z0, z1, z2
                else:
                    J[k, pt, 0, c], J[k, pt, 1, c], J[k, pt, 2, c] = z0, z1, z2
                own = False
                i = parent[i]
