"""The least squares that identification shares: normal equations of the weighted rows with
the sensor offsets projected out, the whitened system, the linear and the physically consistent
estimate (a log-det barrier method over positive definite pseudo-inertias)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaudit import dynamics
from ftaudit.errors import AnalysisError
from ftaudit.identify.samples import Rows

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis

TRIM_SIGMA = 5.0


IDENTIFIABLE_TOL = 1e-6


# typical magnitudes of the parameters (kg, kg m, kg m^2) for column scaling
PAYLOAD_SCALE = np.array([1.0, 0.05, 0.05, 0.05, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class NormalEquations:
    """Normal equations of the payload after the offsets are projected out (each log and
    channel centred): ``|A_c pi - b_c|^2 = pi^T G pi - 2 g^T pi + bb``; n rows."""

    G: np.ndarray
    g: np.ndarray
    bb: float
    n: int
    mean_Y: np.ndarray  # (L, C, P) per log and channel
    mean_r: np.ndarray  # (L, C)


def normal_equations(rows: Rows, keep: np.ndarray) -> NormalEquations:
    C, P = rows.r.shape[1], rows.Y.shape[2]
    mean_Y = np.zeros((rows.n_logs, C, P))
    mean_r = np.zeros((rows.n_logs, C))
    G = np.zeros((P, P))
    g = np.zeros(P)
    bb = 0.0
    for i in range(rows.n_logs):
        sel = keep & (rows.log == i)
        if not sel.any():
            continue
        Y, r = rows.Y[sel], rows.r[sel]
        mean_Y[i], mean_r[i] = Y.mean(axis=0), r.mean(axis=0)
        Yc, rc = Y - mean_Y[i], r - mean_r[i]
        G += np.einsum("kcp,kcq->pq", Yc, Yc)
        g += np.einsum("kcp,kc->p", Yc, rc)
        bb += float(np.sum(rc**2))
    return NormalEquations(G, g, bb, int(keep.sum()) * C, mean_Y, mean_r)


def normal_cost(ne: NormalEquations, pi: np.ndarray) -> float:
    return float(pi @ ne.G @ pi - 2 * ne.g @ pi + ne.bb)


def whitened_system(ne: NormalEquations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, y with ``|M pi - y|^2 = cost(pi) - const`` on the identifiable subspace, and the
    singular values of the column-scaled system (for the condition number)."""
    Gs = ne.G * np.outer(PAYLOAD_SCALE, PAYLOAD_SCALE)
    s, V = np.linalg.eigh(Gs)
    s = np.clip(s, 0.0, None)
    ok = s > IDENTIFIABLE_TOL**2 * s.max() if s.max() > 0 else np.zeros(10, dtype=bool)
    M = (np.sqrt(s[ok])[:, None] * V[:, ok].T) / PAYLOAD_SCALE  # acts on pi (unscaled)
    y = (V[:, ok].T @ (ne.g * PAYLOAD_SCALE)) / np.sqrt(s[ok])
    return M, y, np.sqrt(s[::-1])


def _linear(ne: NormalEquations) -> np.ndarray:
    M, y, _ = whitened_system(ne)
    pi, *_ = np.linalg.lstsq(M * PAYLOAD_SCALE, y, rcond=None)
    return np.asarray(pi * PAYLOAD_SCALE)


def _consistent_fit(ne: NormalEquations, pi_lin: np.ndarray) -> np.ndarray:
    """The least-squares payload among physically consistent bodies (the convex problem of
    consistent_minimum), with a weak pull toward a nearby consistent body for the directions
    the data leave free: the linear mass and COM with a small solid sphere's inertia."""
    m0 = max(float(pi_lin[0]), 0.05)
    c0 = np.clip(pi_lin[1:4] / m0, -1.0, 1.0)
    start = dynamics.dynamic_parameters(m0, c0, np.eye(3) * 0.4 * m0 * 0.05**2) / PAYLOAD_SCALE
    H = 2.0 * ne.G * np.outer(PAYLOAD_SCALE, PAYLOAD_SCALE) + REGULARISATION**2 * np.eye(10)
    g = 2.0 * ne.g * PAYLOAD_SCALE + REGULARISATION**2 * start
    return np.asarray(PAYLOAD_SCALE * consistent_minimum(H, g, start, PAYLOAD_SCALE))


def fit_rows(rows: Rows, keep: np.ndarray) -> tuple[np.ndarray, str, NormalEquations]:
    """pi (10,), the method, and the normal equations of the samples ``keep``."""
    ne = normal_equations(rows, keep)
    pi = _linear(ne)
    if dynamics.physically_consistent(pi):
        return pi, "weighted linear least squares", ne
    return _consistent_fit(ne, pi), CONSISTENT_METHOD, ne


def shared_layouts(
    analyses: Sequence[Analysis], layouts: tuple[str, ...] | None
) -> tuple[str, ...]:
    """The layouts to identify from: those given, else those every log has."""
    if not analyses:
        raise AnalysisError("identify: no log given")
    if layouts is None:
        layouts = tuple(
            n
            for n in ("joints", "base")
            if all(getattr(x.residuals, n) is not None for x in analyses)
        )
    if not layouts:
        raise AnalysisError("identify: the logs share no sensor layout")
    return layouts


def offsets_by_layout(
    a: Analysis, layouts: tuple[str, ...], off: np.ndarray, w: np.ndarray
) -> dict[str, np.ndarray]:
    """The first log's offsets (weighted units, layouts stacked) per layout, channel units."""
    offsets: dict[str, np.ndarray] = {}
    start = 0
    for name in layouts:
        m = len(getattr(a.residuals, name).channels)
        offsets[name] = off[start : start + m] / w[start : start + m]
        start += m
    return offsets


def fitted_offsets(ne: NormalEquations, pi: np.ndarray) -> np.ndarray:
    """(L, C) offsets, weighted units: the mean residual the payload does not explain."""
    return np.asarray(ne.mean_r - ne.mean_Y @ pi)


REGULARISATION = 1e-2


CONSISTENT_METHOD = "least squares under physical consistency (log-det barrier, Newton)"


NEWTON_STEPS = 100  # at most, per barrier weight


BARRIER_GAP = 1e-6  # duality gap at the end of the barrier method (cost units: chi^2 / 2)


_LENGTH = np.diag([10.0, 10.0, 10.0, 1.0])  # pseudo-inertias in 0.1 m units (entries ~ mass)


_INTERIOR = 1e-13  # smallest / largest eigenvalue of a pseudo-inertia inside the barrier


def _newton_step(
    x: np.ndarray, t: float, H: np.ndarray, g: np.ndarray, P: np.ndarray, Bx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton step, gradient and data gradient of ``t (0.5 x^T H x - g^T x) - log det P(x)``;
    LinAlgError when P or the Hessian is singular to rounding."""
    W = np.einsum("kab,kjbc->kjac", np.linalg.inv(P), Bx)  # P^-1 B_j
    gq = H @ x - g
    grad = t * gq - np.einsum("kjaa->kj", W).ravel()
    hess = t * H
    for k in range(P.shape[0]):
        hess[10 * k : 10 * k + 10, 10 * k : 10 * k + 10] += np.einsum("iab,jba->ij", W[k], W[k])
    dx = -np.linalg.solve(hess, grad)
    if not np.all(np.isfinite(dx)):
        raise np.linalg.LinAlgError("Newton step not finite")
    return dx, grad, gq


def consistent_minimum(H: np.ndarray, g: np.ndarray, x0: np.ndarray, S: np.ndarray) -> np.ndarray:
    """argmin 0.5 x^T H x - g^T x over bodies with positive definite pseudo-inertias, x the
    dynamic parameters (10 per body) divided by S: the constraint is convex (linear matrix
    inequalities; Wensing et al. 2017), so a log-det barrier method reaches the one minimum
    (Boyd & Vandenberghe, ch. 11) from any consistent start; a body the data push onto the
    boundary stays inside it by the barrier's margin (at BARRIER_GAP)."""
    n_b = x0.size // 10
    basis = np.einsum("ab,jbc,cd->jad", _LENGTH, dynamics.PSEUDO_INERTIA_BASIS, _LENGTH)
    Bx = basis[None, :, :, :] * S.reshape(n_b, 10)[:, :, None, None]  # (n_b, 10, 4, 4)
    x = np.array(x0, dtype=float)
    for k in range(n_b):  # a degenerate or inconsistent start body moved inside: P + d 1
        P = np.einsum("j,jab->ab", x[10 * k : 10 * k + 10], Bx[k])
        ev = np.linalg.eigvalsh(P)
        if ev.min() <= 1e-9 * max(ev.max(), 1e-12):
            shift = np.linalg.lstsq(Bx[k].reshape(10, 16).T, np.eye(4).ravel(), rcond=None)[0]
            x[10 * k : 10 * k + 10] += (max(-ev.min(), 0.0) + 1e-6 * max(ev.max(), 1.0)) * shift

    def pseudo(x: np.ndarray) -> np.ndarray:
        return np.asarray(np.einsum("kj,kjab->kab", x.reshape(n_b, 10), Bx))

    def barrier(x: np.ndarray) -> float:
        P = pseudo(x)
        if not np.all(np.isfinite(P)):
            return np.inf
        ev = np.linalg.eigvalsh(P)
        if np.any(ev[:, 0] <= _INTERIOR * np.abs(ev[:, -1])):
            return np.inf  # outside, or singular to rounding (no finite Newton step there)
        return float(-np.log(ev).sum())

    t = 1.0
    degree = 4.0 * n_b
    while True:
        for _ in range(NEWTON_STEPS):  # Newton on t q(x) + barrier(x)
            try:
                dx, grad, gq = _newton_step(x, t, H, g, pseudo(x), Bx)
            except np.linalg.LinAlgError:
                return x  # the last point inside: consistent, the best one reached
            decrement = float(-grad @ dx)
            if decrement <= 1e-10:
                break
            b0, lin, quad = barrier(x), float(gq @ dx), float(dx @ H @ dx)
            step = 1.0  # backtracking (Armijo); the quadratic's change exact, not a difference
            while step >= 1e-12:
                change = t * (step * lin + 0.5 * step**2 * quad) + barrier(x + step * dx) - b0
                if change <= -0.25 * step * decrement:
                    break
                step *= 0.5
            if step < 1e-12:
                break  # no decrease left at this precision
            x = x + step * dx
        if degree / t <= BARRIER_GAP:
            return x
        t *= 10.0
