"""Kernels of the dynamics: the RNEA along a chain for every sample, wrenches to the sensor
frame."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit


@njit
def to_sensor(w: np.ndarray, R: np.ndarray, r: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Wrenches w (N, 6) ``[f; m]`` moved into another frame: ``f' = R f``, ``m' = R m + r x f'``
    (the numpy form ``w[:, :3] @ R.T`` and ``np.cross(r, f')``, term by term; the products are
    not handed to a multithreaded BLAS, whose start-up costs more than the work here), into
    ``out`` (N, 6), which may be w itself (each row is read before it is written)."""
    n = w.shape[0]
    for k in range(n):
        w0, w1, w2, w3, w4, w5 = w[k, 0], w[k, 1], w[k, 2], w[k, 3], w[k, 4], w[k, 5]
        f0 = R[0, 0] * w0 + R[0, 1] * w1 + R[0, 2] * w2
        f1 = R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2
        f2 = R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2
        c0 = r[1] * f2 - r[2] * f1
        c1 = r[2] * f0 - r[0] * f2
        c2 = r[0] * f1 - r[1] * f0
        out[k, 0], out[k, 1], out[k, 2] = f0, f1, f2
        out[k, 3] = (R[0, 0] * w3 + R[0, 1] * w4 + R[0, 2] * w5) + c0
        out[k, 4] = (R[1, 0] * w3 + R[1, 1] * w4 + R[1, 2] * w5) + c1
        out[k, 5] = (R[2, 0] * w3 + R[2, 1] * w4 + R[2, 2] * w5) + c2
    return out


# joint kinds of rnea_chain: revolute about x, y, z or a unit axis; prismatic along x, y, z or one
RX, RY, RZ, R_AXIS, PX, PY, PZ, P_AXIS = range(8)


# one function of ~200 lines: split into helpers (numba-inlined or not) it ran 1.7-2.8x slower
@njit
def rnea_chain(
    parent: np.ndarray,
    kind: np.ndarray,
    axis: np.ndarray,
    col: np.ndarray,
    Rp: np.ndarray,
    pp: np.ndarray,
    mass: np.ndarray,
    com: np.ndarray,
    Ic: np.ndarray,
    gravity: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    start: int,
    stop: int,
    tau: np.ndarray,
    wrench0: np.ndarray,
) -> None:
    """Recursive Newton-Euler of a fixed-base tree of one-dof joints, samples start..stop-1, in
    pinocchio's conventions (spatial vectors ``[linear; angular]`` in each joint's frame, the
    root accelerating at ``-gravity``; Featherstone, Rigid Body Dynamics Algorithms, table 5.1).

    Joint i (in topological order, ``parent[i] < i``, -1 for the root): placement ``(Rp, pp)``
    in its parent's frame, ``kind`` and unit ``axis`` (joint frame), q/v/a column ``col[i]``,
    body mass, centre of mass ``com`` and rotational inertia about it ``Ic`` (joint frame).
    Writes ``tau[k, col[i]]`` and ``wrench0[k]``: minus the sum of the root's children's
    forces moved to the root frame, the wrench the robot exerts on its mount (F_0, about its
    origin), as dynamics._rnea_loop takes it from pinocchio's data.f.
    """
    nj = parent.size
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    vel = np.empty((nj, 6))
    acc = np.empty((nj, 6))
    frc = np.empty((nj, 6))
    Rj = np.empty((3, 3))
    for k in range(start, stop):
        for i in range(nj):
            qi = q[k, col[i]]
            qd = v[k, col[i]]
            qdd = a[k, col[i]]
            t = kind[i]
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            # liMi = placement * joint transform; an axis-aligned rotation mixes two columns
            shift0 = shift1 = shift2 = 0.0
            if t <= R_AXIS:
                cq, sq = np.cos(qi), np.sin(qi)
                if t == RX:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0]
                        R[i, r, 1] = Rp[i, r, 1] * cq + Rp[i, r, 2] * sq
                        R[i, r, 2] = Rp[i, r, 2] * cq - Rp[i, r, 1] * sq
                elif t == RY:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0] * cq - Rp[i, r, 2] * sq
                        R[i, r, 1] = Rp[i, r, 1]
                        R[i, r, 2] = Rp[i, r, 0] * sq + Rp[i, r, 2] * cq
                elif t == RZ:
                    for r in range(3):
                        R[i, r, 0] = Rp[i, r, 0] * cq + Rp[i, r, 1] * sq
                        R[i, r, 1] = Rp[i, r, 1] * cq - Rp[i, r, 0] * sq
                        R[i, r, 2] = Rp[i, r, 2]
                else:  # Rodrigues: I + sin q [u]x + (1 - cos q) [u]x^2
                    w = 1.0 - cq
                    Rj[0, 0] = cq + w * u0 * u0
                    Rj[1, 1] = cq + w * u1 * u1
                    Rj[2, 2] = cq + w * u2 * u2
                    Rj[0, 1] = w * u0 * u1 - sq * u2
                    Rj[1, 0] = w * u0 * u1 + sq * u2
                    Rj[0, 2] = w * u0 * u2 + sq * u1
                    Rj[2, 0] = w * u0 * u2 - sq * u1
                    Rj[1, 2] = w * u1 * u2 - sq * u0
                    Rj[2, 1] = w * u1 * u2 + sq * u0
                    for r in range(3):
                        for c in range(3):
                            R[i, r, c] = (
                                Rp[i, r, 0] * Rj[0, c]
                                + Rp[i, r, 1] * Rj[1, c]
                                + Rp[i, r, 2] * Rj[2, c]
                            )
            else:
                shift0, shift1, shift2 = u0 * qi, u1 * qi, u2 * qi
                for r in range(3):
                    for c in range(3):
                        R[i, r, c] = Rp[i, r, c]
            for r in range(3):
                p[i, r] = (
                    pp[i, r] + Rp[i, r, 0] * shift0 + Rp[i, r, 1] * shift1 + Rp[i, r, 2] * shift2
                )
            # parent's velocity and acceleration (the root: at rest, accelerating at -g)
            j = parent[i]
            if j < 0:
                lv0 = lv1 = lv2 = lw0 = lw1 = lw2 = 0.0
                la0, la1, la2 = -gravity[0], -gravity[1], -gravity[2]
                law0 = law1 = law2 = 0.0
            else:
                lv0, lv1, lv2 = vel[j, 0], vel[j, 1], vel[j, 2]
                lw0, lw1, lw2 = vel[j, 3], vel[j, 4], vel[j, 5]
                la0, la1, la2 = acc[j, 0], acc[j, 1], acc[j, 2]
                law0, law1, law2 = acc[j, 3], acc[j, 4], acc[j, 5]
            p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
            # actInv: w' = R^T w, v' = R^T (v - p x w)
            x0 = lv0 - (p1 * lw2 - p2 * lw1)
            x1 = lv1 - (p2 * lw0 - p0 * lw2)
            x2 = lv2 - (p0 * lw1 - p1 * lw0)
            y0 = la0 - (p1 * law2 - p2 * law1)
            y1 = la1 - (p2 * law0 - p0 * law2)
            y2 = la2 - (p0 * law1 - p1 * law0)
            for r in range(3):
                vel[i, r] = R[i, 0, r] * x0 + R[i, 1, r] * x1 + R[i, 2, r] * x2
                vel[i, 3 + r] = R[i, 0, r] * lw0 + R[i, 1, r] * lw1 + R[i, 2, r] * lw2
                acc[i, r] = R[i, 0, r] * y0 + R[i, 1, r] * y1 + R[i, 2, r] * y2
                acc[i, 3 + r] = R[i, 0, r] * law0 + R[i, 1, r] * law1 + R[i, 2, r] * law2
            # joint motion S qd (and S qdd), and the bias v_i x (S qd)
            if t <= R_AXIS:
                s0, s1, s2 = 0.0, 0.0, 0.0
                s3, s4, s5 = u0, u1, u2
            else:
                s0, s1, s2 = u0, u1, u2
                s3, s4, s5 = 0.0, 0.0, 0.0
            vl0, vl1, vl2 = vel[i, 0], vel[i, 1], vel[i, 2]
            vw0, vw1, vw2 = vel[i, 3], vel[i, 4], vel[i, 5]
            # cross with the joint motion m2 = (s_lin qd, s_ang qd), before it is added
            m0, m1, m2 = s0 * qd, s1 * qd, s2 * qd
            n0, n1, n2 = s3 * qd, s4 * qd, s5 * qd
            vl0, vl1, vl2 = vl0 + m0, vl1 + m1, vl2 + m2
            vw0, vw1, vw2 = vw0 + n0, vw1 + n1, vw2 + n2
            vel[i, 0], vel[i, 1], vel[i, 2] = vl0, vl1, vl2
            vel[i, 3], vel[i, 4], vel[i, 5] = vw0, vw1, vw2
            # v_i x m2 = [w x m2_lin + v x m2_ang; w x m2_ang]
            acc[i, 0] += s0 * qdd + (vw1 * m2 - vw2 * m1) + (vl1 * n2 - vl2 * n1)
            acc[i, 1] += s1 * qdd + (vw2 * m0 - vw0 * m2) + (vl2 * n0 - vl0 * n2)
            acc[i, 2] += s2 * qdd + (vw0 * m1 - vw1 * m0) + (vl0 * n1 - vl1 * n0)
            acc[i, 3] += s3 * qdd + (vw1 * n2 - vw2 * n1)
            acc[i, 4] += s4 * qdd + (vw2 * n0 - vw0 * n2)
            acc[i, 5] += s5 * qdd + (vw0 * n1 - vw1 * n0)
            # f = I a + v x* (I v); I m = [mass (lin - c x ang); Ic ang + c x f_lin]
            ms = mass[i]
            c0, c1, c2 = com[i, 0], com[i, 1], com[i, 2]
            h0 = ms * (vl0 - (c1 * vw2 - c2 * vw1))
            h1 = ms * (vl1 - (c2 * vw0 - c0 * vw2))
            h2 = ms * (vl2 - (c0 * vw1 - c1 * vw0))
            g0 = Ic[i, 0, 0] * vw0 + Ic[i, 0, 1] * vw1 + Ic[i, 0, 2] * vw2 + (c1 * h2 - c2 * h1)
            g1 = Ic[i, 1, 0] * vw0 + Ic[i, 1, 1] * vw1 + Ic[i, 1, 2] * vw2 + (c2 * h0 - c0 * h2)
            g2 = Ic[i, 2, 0] * vw0 + Ic[i, 2, 1] * vw1 + Ic[i, 2, 2] * vw2 + (c0 * h1 - c1 * h0)
            al0, al1, al2 = acc[i, 0], acc[i, 1], acc[i, 2]
            aw0, aw1, aw2 = acc[i, 3], acc[i, 4], acc[i, 5]
            f0 = ms * (al0 - (c1 * aw2 - c2 * aw1))
            f1 = ms * (al1 - (c2 * aw0 - c0 * aw2))
            f2 = ms * (al2 - (c0 * aw1 - c1 * aw0))
            e0 = Ic[i, 0, 0] * aw0 + Ic[i, 0, 1] * aw1 + Ic[i, 0, 2] * aw2 + (c1 * f2 - c2 * f1)
            e1 = Ic[i, 1, 0] * aw0 + Ic[i, 1, 1] * aw1 + Ic[i, 1, 2] * aw2 + (c2 * f0 - c0 * f2)
            e2 = Ic[i, 2, 0] * aw0 + Ic[i, 2, 1] * aw1 + Ic[i, 2, 2] * aw2 + (c0 * f1 - c1 * f0)
            # v x* h = [w x h_lin; w x h_ang + v x h_lin]
            frc[i, 0] = f0 + (vw1 * h2 - vw2 * h1)
            frc[i, 1] = f1 + (vw2 * h0 - vw0 * h2)
            frc[i, 2] = f2 + (vw0 * h1 - vw1 * h0)
            frc[i, 3] = e0 + (vw1 * g2 - vw2 * g1) + (vl1 * h2 - vl2 * h1)
            frc[i, 4] = e1 + (vw2 * g0 - vw0 * g2) + (vl2 * h0 - vl0 * h2)
            frc[i, 5] = e2 + (vw0 * g1 - vw1 * g0) + (vl0 * h1 - vl1 * h0)
        for r in range(6):
            wrench0[k, r] = 0.0
        for i in range(nj - 1, -1, -1):
            t = kind[i]
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            if t <= R_AXIS:
                tau[k, col[i]] = u0 * frc[i, 3] + u1 * frc[i, 4] + u2 * frc[i, 5]
            else:
                tau[k, col[i]] = u0 * frc[i, 0] + u1 * frc[i, 1] + u2 * frc[i, 2]
            # act: f' = R f, n' = R n + p x f'
            fl0 = R[i, 0, 0] * frc[i, 0] + R[i, 0, 1] * frc[i, 1] + R[i, 0, 2] * frc[i, 2]
            fl1 = R[i, 1, 0] * frc[i, 0] + R[i, 1, 1] * frc[i, 1] + R[i, 1, 2] * frc[i, 2]
            fl2 = R[i, 2, 0] * frc[i, 0] + R[i, 2, 1] * frc[i, 1] + R[i, 2, 2] * frc[i, 2]
            p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
            fa0 = R[i, 0, 0] * frc[i, 3] + R[i, 0, 1] * frc[i, 4] + R[i, 0, 2] * frc[i, 5]
            fa1 = R[i, 1, 0] * frc[i, 3] + R[i, 1, 1] * frc[i, 4] + R[i, 1, 2] * frc[i, 5]
            fa2 = R[i, 2, 0] * frc[i, 3] + R[i, 2, 1] * frc[i, 4] + R[i, 2, 2] * frc[i, 5]
            fa0 += p1 * fl2 - p2 * fl1
            fa1 += p2 * fl0 - p0 * fl2
            fa2 += p0 * fl1 - p1 * fl0
            j = parent[i]
            if j < 0:
                wrench0[k, 0] -= fl0
                wrench0[k, 1] -= fl1
                wrench0[k, 2] -= fl2
                wrench0[k, 3] -= fa0
                wrench0[k, 4] -= fa1
                wrench0[k, 5] -= fa2
            else:
                frc[j, 0] += fl0
                frc[j, 1] += fl1
                frc[j, 2] += fl2
                frc[j, 3] += fa0
                frc[j, 4] += fa1
                frc[j, 5] += fa2
