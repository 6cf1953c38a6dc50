"""The momentum residuals: the joint and base residuals integrated over time, without accelerations.

Joints (the generalized-momentum residual): with ``p = M(q) v`` the Euler-Lagrange equation
reads ``dp/dt = tau + C(q, v)^T v - g(q) + tau_F`` (tau_F the external torque ``J^T F``), and
``M a + C v + g = dp/dt - (C^T v - g)`` because ``dM/dt = C + C^T``. So the joint residual
``dtau = tau_meas - (M a + C v + g)``, integrates to

    R_j(t) = int_t0^t (tau_meas + dM/dt v - n(q, v)) ds - (p(t) - p(t0))

with ``n(q, v) = C v + g`` (the RNEA at zero acceleration) and ``C^T v = dM/dt v - C v``: no
acceleration enters, and the derivative of ``R_j`` is ``dtau`` exactly.

Base (the integral form of the momentum balance): the robot's total spatial momentum ``h``
about the sensor origin in the sensor frame changes by the wrenches on it, the mount's, gravity's
and the environment's; the model's robot-on-mount wrench is ``W_comp = W_g - dh/dt`` (``W_g`` the
moving bodies' weight as a wrench about the sensor origin), so the base residual integrates
to ``R_b(t) = int_t0^t (W_meas - W_g) ds + (h(t) - h(t0))``. With ftaudit's sign conventions
(``ftaudit.dynamics``) ``dR_j/dt = -J^T F`` and ``dR_b/dt = +[f; mu + O_e x f]``.

The integrals hold each sample over its period (left Riemann sums): a digital controller's
torque is held between its updates, and so is every force of a time-stepping engine; the
trapezoid rule would add ``dt / 2`` times the integrand's rate of change, which a controller's
recovery after an impact makes a transient of tenths of N m after the release.

The fast path evaluates the model terms with the compiled RNEA (``kernels.rnea_chain``):
``p`` and ``-h`` are the torques and the robot-on-mount wrench of the RNEA at zero velocity and
"acceleration" v without gravity (the bodies' spatial accelerations are then their velocities),
``n`` and ``W_g`` the RNEA at zero acceleration and at rest, and ``dM/dt v`` the central
difference of ``M(q) v`` along the motion, ``(p(q + eps v, v) - p(q - eps v, v)) / (2 eps)``.
``reference=True`` takes pinocchio's algorithms sample by sample (``crba``,
``computeCoriolisMatrix``, ``computeGeneralizedGravity``, ``computeCentroidalMomentum``,
``centerOfMass``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ftaudit import kernels
from ftaudit.dynamics import _chain, _to_sensor_reference
from ftaudit.errors import ModelError
from ftaudit.model import RobotModel
from ftaudit.residuals import Residuals

EPS_S = 1e-5  # s: the step along the motion of the central difference of M(q) v


@dataclass(frozen=True)
class MomentumTerms:
    """The model's momentum terms at each sample (N samples, n joints).

    p: (N, n) generalized momentum M(q) v (N m s); rate: (N, n) ``C^T v - g`` (N m), what the
    joint torques add to dp/dt besides tau; h: (N, 6) the moving bodies' total spatial momentum
    ``[linear; angular]`` about the sensor origin in the sensor frame (N s, N m s); weight:
    (N, 6) their weight as a wrench about the sensor origin in the sensor frame (N, N m).
    """

    p: np.ndarray
    rate: np.ndarray
    h: np.ndarray
    weight: np.ndarray


def momentum_terms(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, reference: bool = False
) -> MomentumTerms:
    """p, C^T v - g, h and the weight wrench of every sample (q, v: (N, n) rad, rad/s)."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    if q.shape != v.shape or q.ndim != 2 or q.shape[1] != robot.dof:
        raise ModelError(
            f"momentum terms need q and v of shape (N, {robot.dof}); found {q.shape}, {v.shape}"
        )
    chain = None if reference else _chain(robot.pin_model)
    if chain is None:
        return _terms_reference(robot, q, v)
    N, n = q.shape
    zero = np.zeros((N, n))
    g0 = np.zeros(3)

    def rnea(
        qq: np.ndarray, vv: np.ndarray, aa: np.ndarray, gravity: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        tau, w0 = np.empty((N, n)), np.empty((N, 6))
        c = chain
        kernels.rnea_chain(
            c.parent, c.kind, c.axis, c.col, c.Rp, c.pp, c.mass, c.com, c.Ic, gravity,
            qq, vv, aa, 0, N, tau, w0,
        )  # fmt: skip
        return tau, w0

    p, minus_h = rnea(q, zero, v, g0)  # M v, and -h in F_0 about its origin
    nle, _ = rnea(q, v, zero, chain.gravity)  # C v + g
    _, weight0 = rnea(q, zero, zero, chain.gravity)  # W_g in F_0
    ahead, _ = rnea(q + EPS_S * v, zero, v, g0)
    behind, _ = rnea(q - EPS_S * v, zero, v, g0)
    rate = (ahead - behind) / (2 * EPS_S) - nle  # dM/dt v - C v - g = C^T v - g
    T = robot.sensor_pose
    return MomentumTerms(
        p=p, rate=rate, h=-_to_sensor_reference(minus_h, T), weight=_to_sensor_reference(weight0, T)
    )


def _terms_reference(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> MomentumTerms:
    """:func:`momentum_terms` with pinocchio's algorithms, one sample at a time."""
    m = robot.pin_model
    d = m.createData()
    N, n = q.shape
    p, rate = np.empty((N, n)), np.empty((N, n))
    h0, w0 = np.empty((N, 6)), np.empty((N, 6))
    g = np.asarray(m.gravity.linear)
    for k in range(N):
        M = np.triu(pin.crba(m, d, q[k]))
        M = M + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(m, d, q[k], v[k])
        p[k] = M @ v[k]
        rate[k] = C.T @ v[k] - pin.computeGeneralizedGravity(m, d, q[k])
        pin.computeCentroidalMomentum(m, d, q[k], v[k])  # about the centre of mass, F_0 axes
        c = np.array(d.com[0])
        lin, ang = np.array(d.hg.linear), np.array(d.hg.angular)
        h0[k] = np.r_[lin, ang + np.cross(c, lin)]
        pin.centerOfMass(m, d, q[k])
        mass = float(d.mass[0])
        w0[k] = np.r_[mass * g, np.cross(np.array(d.com[0]), mass * g)]
    T = robot.sensor_pose
    return MomentumTerms(
        p=p, rate=rate, h=_to_sensor_reference(h0, T), weight=_to_sensor_reference(w0, T)
    )


def _held(x: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative integral (N, m) of x (N, m) on a grid of step dt, each sample held over its
    period (the left Riemann sum), 0 at the start."""
    out = np.zeros(x.shape)
    np.cumsum(x[:-1] * dt, axis=0, out=out[1:])
    return out


def joint_residual(tau_meas: np.ndarray, terms: MomentumTerms, dt: float) -> np.ndarray:
    """R_j (N, n) N m s: the joint residual integrated from the first sample, by momentum."""
    out: np.ndarray = _held(tau_meas + terms.rate, dt) - (terms.p - terms.p[0])
    return out


def base_residual(wrench_meas: np.ndarray, terms: MomentumTerms, dt: float) -> np.ndarray:
    """R_b (N, 6) N s, N m s: the base residual integrated from the first sample."""
    out: np.ndarray = _held(wrench_meas - terms.weight, dt) + (terms.h - terms.h[0])
    return out


def window_residuals(
    robot: RobotModel,
    q: np.ndarray,
    v: np.ndarray | None,
    res: Residuals,
    dt: float,
    reference: bool = False,
) -> Callable[[int, int], np.ndarray | None]:
    """``integrated(lo, hi)``: the momentum residuals of samples lo..hi, joints then base
    channels side by side ((hi - lo + 1, m)), from the grid's q, v (M, n) and the layouts'
    measured torques and wrench (NaN where a reading is), None when the log has neither.
    Without logged velocities (``v`` None) v is the central difference of q, not the smoothed
    derivative (whose window would blur the change of momentum at an impact)."""

    def integrated(lo: int, hi: int) -> np.ndarray | None:
        sl = slice(lo, hi + 1)
        if v is None:
            a, b = max(lo - 1, 0), min(hi + 2, q.shape[0])
            vw = np.gradient(q[a:b], dt, axis=0)[lo - a : lo - a + hi + 1 - lo]
        else:
            vw = v[sl]
        terms = momentum_terms(robot, q[sl], vw, reference)
        parts = []
        if res.joints is not None:
            parts.append(joint_residual(res.joints.meas[sl], terms, dt))
        if res.base is not None:
            parts.append(base_residual(res.base.meas[sl], terms, dt))
        if not parts:
            return None
        return np.hstack(parts)

    return integrated
