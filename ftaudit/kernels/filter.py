"""The residual filter's kernel: the closed-form bias, drift and external-effect filter of
``ftaudit.kalman`` over a range of samples, with its outputs, cumulative sums, checkpoints and
NIS block sums."""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import njit


# one function of ~150 lines: kernels split into compiled helpers ran slower (rnea_chain: 1.7-2.8x)
@njit
def filter_steps(
    z: np.ndarray,
    event: np.ndarray,
    valid: np.ndarray,
    dt: float,
    R_: np.ndarray,
    q_b: np.ndarray,
    q_d: np.ndarray,
    q_e: np.ndarray,
    p0_e: np.ndarray,
    state: np.ndarray,
    k0: int,
    k1: int,
    out: np.ndarray,
    slots: np.ndarray,
    cum: np.ndarray,
    checkpoints: np.ndarray,
    every: int,
    bn: int,
    blocks: np.ndarray,
    full: np.ndarray,
    k_first: int,
    prev_event: bool,
) -> None:
    """Closed-form 3x3 filter of ``ftaudit.kalman``'s module docstring over samples
    ``k0 <= k < k1``.

    ``state`` (7, m): ``x_e, x_b, x_d, P_ee, P_bb, P_bd, P_dd`` before sample k0 (the initial
    state when k0 = 0), updated in place to the state after sample k1 - 1. Output ``i`` of
    FilterRun's order goes to ``out[slots[i], k - k0]`` when ``slots[i] >= 0``. When ``cum``
    has rows, ``cum[k + 1] = cum[k] + w_k`` with ``w = nu_q / sqrt(S_q)`` (0 where the sample is
    not valid or w is not finite). When ``checkpoints`` has rows, the state before every sample
    k that is a multiple of ``every`` goes to ``checkpoints[k // every]``. When ``blocks`` has
    rows (k0 = 0), the update's normalised innovations ``u = nu / sqrt(S)`` are summed over
    blocks of ``bn`` samples: ``blocks[0, b]`` over the samples that are valid, outside events
    and have u finite in every channel (0 for the others), ``full[0, b]`` whether all of the
    block's samples are; ``blocks[1]``, ``full[1]`` the same with events counted in.
    Samples outer, channels inner, so each output row is written once and contiguously.

    ``k_first``: the log's sample that row 0 of the arrays is (0: the arrays are the log's), so
    that consecutive stretches of the log run as one: the state carried from the stretch before,
    ``prev_event`` the event flag of the sample before row 0, ``cum[0]`` the sums before it, the
    checkpoints of the log's multiples of ``every`` from the first at or after ``k_first``, and
    ``blocks[:, 0]`` the log's block ``k_first // bn`` (its sums so far when it began before).
    """
    m = z.shape[1]
    nan = np.nan
    qbb = q_b * dt + q_d * dt * dt * dt / 3.0
    qbd = q_d * dt * dt / 2.0
    qdd = q_d * dt
    qee = q_e * dt
    xe = state[0]
    xb = state[1]
    xd = state[2]
    pee = state[3]
    pbb = state[4]
    pbd = state[5]
    pdd = state[6]
    s_e, s_b, s_d = slots[0], slots[1], slots[2]
    s_ve, s_vb, s_vd, s_cbd = slots[3], slots[4], slots[5], slots[6]
    s_nq, s_sq, s_nu, s_s = slots[7], slots[8], slots[9], slots[10]
    with_cum = cum.shape[0] > 0
    with_checkpoints = checkpoints.shape[0] > 0
    nb = blocks.shape[1]
    u = np.empty(m)
    c_first = -(-k_first // every)
    b_first = k_first // bn
    for k in range(k0, k1):
        gk = k + k_first
        if with_checkpoints and gk % every == 0:
            checkpoints[gk // every - c_first] = state
        r = k - k0
        ev = event[k]
        before = event[k - 1] if k > 0 else prev_event
        start = ev and (gk == 0 or not before)
        ok = valid[k]
        for c in range(m):
            R = R_[c]
            if gk > 0:
                xb[c] = xb[c] + dt * xd[c]
                pbb[c] = pbb[c] + dt * pbd[c] + dt * (pbd[c] + dt * pdd[c]) + qbb[c]
                pbd[c] = pbd[c] + dt * pdd[c] + qbd[c]
                pdd[c] = pdd[c] + qdd[c]
                if ev:
                    pee[c] = pee[c] + qee[c]
            if not ev:
                xe[c] = 0.0
                pee[c] = 0.0
            elif start:
                xe[c] = 0.0
                pee[c] = p0_e[c]
            zk = z[k, c]
            nu_q = zk - xb[c]
            S_q = pbb[c] + R
            if s_nq >= 0:
                out[s_nq, r, c] = nu_q
            if s_sq >= 0:
                out[s_sq, r, c] = S_q
            if with_cum:
                w = nu_q / np.sqrt(S_q)
                cum[k + 1, c] = cum[k, c] + (w if ok and np.isfinite(w) else 0.0)
            y = nan
            S = nan
            if not ok or not np.isfinite(zk):
                pass
            elif not ev:
                Pbb = pbb[c]
                Pbd = pbd[c]
                y = zk - xb[c]
                S = Pbb + R
                kb = Pbb / S
                kd = Pbd / S
                xb[c] = xb[c] + kb * y
                xd[c] = xd[c] + kd * y
                a = 1.0 - kb
                pbb[c] = a * a * Pbb + kb * kb * R
                pbd[c] = a * (Pbd - kd * Pbb) + kb * kd * R
                pdd[c] = pdd[c] - 2.0 * kd * Pbd + kd * kd * S
            else:
                Rp = R + pbb[c]
                Pee = pee[c]
                y = (zk - xb[c]) - xe[c]
                S = Pee + Rp
                K = Pee / S
                xe[c] = xe[c] + K * y
                a = 1.0 - K
                pee[c] = a * a * Pee + K * K * Rp
            if s_nu >= 0:
                out[s_nu, r, c] = y
            if s_s >= 0:
                out[s_s, r, c] = S
            if s_e >= 0:
                out[s_e, r, c] = xe[c]
            if s_b >= 0:
                out[s_b, r, c] = xb[c]
            if s_d >= 0:
                out[s_d, r, c] = xd[c]
            if s_ve >= 0:
                out[s_ve, r, c] = pee[c]
            if s_vb >= 0:
                out[s_vb, r, c] = pbb[c]
            if s_vd >= 0:
                out[s_vd, r, c] = pdd[c]
            if s_cbd >= 0:
                out[s_cbd, r, c] = pbd[c]
            if nb:
                u[c] = y / np.sqrt(S)
        b = gk // bn - b_first if nb else nb
        if b < nb:
            finite = True
            for c in range(m):
                finite = finite and np.isfinite(u[c])
            good_all = ok and finite
            good_quiet = good_all and not ev
            if gk % bn == 0:
                full[0, b] = True
                full[1, b] = True
                for c in range(m):
                    blocks[0, b, c] = u[c] if good_quiet else 0.0
                    blocks[1, b, c] = u[c] if good_all else 0.0
            else:
                for c in range(m):
                    blocks[0, b, c] += u[c] if good_quiet else 0.0
                    blocks[1, b, c] += u[c] if good_all else 0.0
            full[0, b] = full[0, b] and good_quiet
            full[1, b] = full[1, b] and good_all
