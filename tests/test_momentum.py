"""The momentum residuals: the compiled terms equal pinocchio's algorithms, and the residuals
equal the acceleration residuals (7)/(8) integrated, on ftaudit's own model and on the
independent engine."""

from __future__ import annotations

import numpy as np
import pytest

from ftaudit import dynamics, model, momentum
from tests.engine import record

ROBOTS = ("panda", "lwa4d", "ur5")
NOISE_FREE = dict(
    joint_noise=record.Noise(),
    force_noise=record.Noise(),
    moment_noise=record.Noise(),
    q_quantum=0.0,
    v_noise=0.0,
    latency_s=0.0,
)


def _robot(name: str) -> model.RobotModel:
    return model.load_robot(model.RobotSpec(name=name))


@pytest.mark.parametrize("name", ROBOTS)
def test_compiled_terms_equal_pinocchio(name: str) -> None:
    rob = _robot(name)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.0, 2.0, (40, rob.dof))
    v = rng.uniform(-2.0, 2.0, (40, rob.dof))
    fast = momentum.momentum_terms(rob, q, v)
    ref = momentum.momentum_terms(rob, q, v, reference=True)
    for k in ("p", "rate", "h", "weight"):
        a, b = getattr(fast, k), getattr(ref, k)
        assert np.abs(a - b).max() < 1e-9 * max(1.0, np.abs(b).max()), k
    assert np.abs(fast.rate).max() > 1.0 and np.abs(fast.h).max() > 0.1  # not all zero


def _analytic(rob: model.RobotModel, dt: float, T: float = 1.0) -> tuple[np.ndarray, ...]:
    """q, v, a of sinusoids on every joint, sampled at dt."""
    t = np.arange(0.0, T + dt / 2, dt)[:, None]
    n = rob.dof
    w = 2 * np.pi * np.linspace(0.4, 1.3, n)
    A = np.linspace(0.8, 0.3, n)
    q = 0.2 + A * np.sin(w * t)
    return t[:, 0], q, A * w * np.cos(w * t), -A * w**2 * np.sin(w * t)


@pytest.mark.parametrize("name", ROBOTS)
def test_momentum_residual_is_the_acceleration_residual_integrated(name: str) -> None:
    """On ftaudit's own model with an injected external effect x(t) (joints) and y(t) (base):
    R_j = int x dt and R_b = int y dt. The held (left Riemann) sum of an integrand X is
    ``int X - dt / 2 (X(t) - X(0)) + O(dt^2)``: R plus that term must match to second order."""
    rob = _robot(name)
    errors = []
    for dt in (2e-3, 1e-3):
        t, q, v, a = _analytic(rob, dt)
        e = dynamics.expected_wrenches(rob, q, v, a)
        gx, gy = np.linspace(1.0, 3.0, rob.dof), np.array([4.0, -2.0, 3.0, 0.5, -0.3, 0.2])
        tau, wrench = e.tau + np.sin(7 * t)[:, None] * gx, e.base + np.cos(5 * t)[:, None] * gy
        terms = momentum.momentum_terms(rob, q, v)
        X, Y = tau + terms.rate, wrench - terms.weight
        Rj = momentum.joint_residual(tau, terms, dt) + dt / 2 * (X - X[0])
        Rb = momentum.base_residual(wrench, terms, dt) + dt / 2 * (Y - Y[0])
        Ix = (1 - np.cos(7 * t))[:, None] / 7 * gx
        Iy = np.sin(5 * t)[:, None] / 5 * gy
        errors.append((np.abs(Rj - Ix).max(), np.abs(Rb - Iy).max()))
    (ej2, eb2), (ej1, eb1) = errors
    assert ej1 < 1e-3 and eb1 < 1e-3  # N m s, N s: against impulses of about 0.4-1.2
    assert ej1 < 0.35 * ej2 and eb1 < 0.35 * eb2, errors  # second order: halving dt quarters it


@pytest.mark.parametrize("name", ("panda", "ur5"))
def test_momentum_residual_on_the_engine(name: str) -> None:
    """On the engine (semi-implicit Euler, its own accelerations) with a push: R equals the
    integral of the residuals made with the engine's accelerations to the engine's first-order
    step error, which halves with the step; the push's impulse is in it."""
    rob = _robot(name)
    link = model.link_frames(rob)[4]
    push = record.Push(link, 0.4, 0.2, (0.0, 25.0, 10.0), (0.0, 0.0, 0.05))
    errors = []
    for rate in (1000.0, 2000.0):
        sc = record.Scenario(
            robot=name, duration_s=0.8, seed=1, pushes=(push,), joint_rate_hz=rate,
            ft_rate_hz=rate, **NOISE_FREE,
        )  # fmt: skip
        run = record.simulate(sc)
        dt = 1.0 / rate
        e = dynamics.expected_wrenches(rob, run.q, run.v, run.qacc)
        terms = momentum.momentum_terms(rob, run.q, run.v)
        Rj = momentum.joint_residual(run.tau, terms, dt)
        Rb = momentum.base_residual(run.wrench, terms, dt)
        tare = (run.wrench - e.base)[0]
        rj, rb = run.tau - e.tau, run.wrench - e.base - tare
        Ij = np.vstack([0 * rj[:1], np.cumsum(rj[:-1] * dt, axis=0)])
        Ib = np.vstack([0 * rb[:1], np.cumsum(rb[:-1] * dt, axis=0)])
        t = np.arange(Rb.shape[0])[:, None] * dt
        errors.append((np.abs(Rj - Ij).max(), np.abs(Rb - tare * t - Ib).max()))
        # the signs: the push's impulse reaches the base as +f and the joints as -J^T f at
        # the pushed point (the push's profile held over each step, as the engine applies it)
        shape = np.array([record._push_wrench(push, x) for x in t[:, 0]])
        f = np.array(push.force) * shape[:, None]
        np.testing.assert_allclose((Rb - tare * t)[-1, :3], f[:-1].sum(axis=0) * dt, atol=0.02)
        J, _ = dynamics.point_jacobians(rob, run.q, link, np.array(push.point))
        jt = -np.einsum("kij,ki->kj", J[:, :3, :], f)
        impulse = np.sum(jt[:-1] * dt, axis=0)
        np.testing.assert_allclose(Rj[-1], impulse, atol=0.01 * np.abs(impulse).max())
    (ej1, eb1), (ej2, eb2) = errors
    assert ej1 < 0.01 * np.abs(Ij).max() and eb1 < 0.005 * 25.0 * 0.2
    assert ej2 < 0.7 * ej1 and eb2 < 0.7 * eb1, errors
