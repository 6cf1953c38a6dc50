"""The momentum residuals: the compiled terms equal pinocchio's algorithms, and the residuals
equal the acceleration residuals (joints, base) integrated, on ftaudit's own model and on the
independent engine."""

from __future__ import annotations

import numpy as np
import pytest

from ftaudit import dynamics, model, momentum
from ftaudit.detect import extents, likelihood
from ftaudit.numerics import chi2_isf
from tests.engine import record

ROBOTS = ("panda", "lwa4d", "ur5")
NOISE_FREE = record.NOISE_FREE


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


def _integrated(rng: np.random.Generator, force: np.ndarray, m: int = 3) -> np.ndarray:
    """An integrated residual: white (1e-4) + random walk (1e-4 per sample) + the held
    integral of ``force`` (L,) times 1e-3 (a 1 kHz grid) on every channel."""
    L = force.size
    R = rng.normal(0, 1e-4, (L, m)) + np.cumsum(rng.normal(0, 1e-4, (L, m)), axis=0)
    R[1:] += np.cumsum(force[:-1] * 1e-3)[:, None] * np.array([1.0, -0.5, 0.2])[:m]
    return R


@pytest.mark.parametrize("size", [0.5, 5.0])
def test_onset_and_release_of_a_step_in_the_integrated_residual(size: float) -> None:
    """A step of external torque from sample 600 to 899: the change points land on it, within
    a few of their own uncertainties, and a weaker step is timed less sharply."""
    rng = np.random.default_rng(11)
    force = np.zeros(1500)
    force[600:900] = size
    R = _integrated(rng, force)
    on = extents.onset(R, 590, 1e-3)
    off = extents.release(R, 905, on.index, 1e-3)
    assert abs(on.index - 600) <= max(1, 3 * on.uncertainty), on
    assert abs(off.index - 899) <= max(1, 3 * off.uncertainty), off
    assert 0.25 < on.uncertainty < 20 and on.lr > 100
    if size < 1:
        assert on.uncertainty > 0.5  # a 0.5 N m step in this noise: not to the sample


@pytest.mark.parametrize("L", [1, 2, 7, 250])
def test_whitening_by_innovations_equals_the_cholesky_factor(L: int) -> None:
    """The local-level model's Kalman innovations whiten as the dense Cholesky factor of its
    covariance does, for channels from white-dominated to random-walk-dominated."""
    rng = np.random.default_rng(L)
    X = rng.normal(size=(4, L, 9))
    s_w = np.array([1.0, 1e-2, 3e-5, 2.0])
    s_r = np.array([1e-6, 1e-2, 1.0, 2.0])
    fast, dense = likelihood.whiten(X, s_w, s_r), likelihood.whiten_dense(X, s_w, s_r)
    assert np.allclose(fast, dense, rtol=1e-10, atol=1e-10 * np.abs(dense).max())
    # and whitened noise of that covariance is white: its sample covariance near the identity
    i = np.arange(60)
    cov = s_w[1] * np.eye(60) + s_r[1] * (np.minimum.outer(i, i) + 1.0)
    y = rng.multivariate_normal(np.zeros(60), cov, size=4000).T[None]  # (1, 60, 4000)
    white = likelihood.whiten(y, s_w[1:2], s_r[1:2])[0]
    assert np.abs(white @ white.T / 4000 - np.eye(60)).max() < 0.12


def test_change_point_profiles_equal_the_plain_one_rise_at_a_time() -> None:
    """The profiles of every rise made with their shared columns whitened once equal the
    plain form's, each rise whitened by the dense Cholesky factor."""
    rng = np.random.default_rng(5)
    L, m = 240, 5
    R = np.cumsum(rng.normal(size=(L, m)), axis=0) * 1e-3 + rng.normal(size=(L, m)) * 1e-3
    R[130:] += np.arange(L - 130)[:, None] * 2e-3
    cand = np.arange(100, 160)
    s_w, s_r = rng.uniform(1e-7, 1e-6, m), rng.uniform(1e-8, 1e-7, m)
    rises = (0, 1, 2, 4, 8)
    profs, none = likelihood.profiles(R, cand, s_w, s_r, rises)
    for k, rise in enumerate(rises):
        plain, plain_none = likelihood._profile(R, cand, s_w, s_r, rise)
        assert np.allclose(profs[k], plain, rtol=1e-9, atol=1e-9 * np.abs(plain).max())
        assert none == pytest.approx(plain_none, rel=1e-12)
    assert abs(int(cand[np.argmin(profs.min(axis=0))]) - 130) <= 2  # the ramp's start


@pytest.mark.parametrize("m", [1, 6, 7])
def test_contact_partition_compiled_equals_the_plain_recursion(m: int) -> None:
    """The compiled recursion of the contact partition takes the same segments as the plain
    one, on noise with two shifts."""
    from ftaudit import kernels

    rng = np.random.default_rng(m)
    z = rng.normal(size=(400, m))
    z[100:140] += 1.5
    z[300:310] -= 3.0
    X = np.vstack([np.zeros((1, m)), np.cumsum(z, axis=0)])
    gamma = float(chi2_isf(1e-6, m))
    F, prev, shift = kernels.partition_costs(X, np.arange(X.shape[0], dtype=np.int64), gamma)
    F0, prev0, shift0 = extents.partition_reference(X, gamma)
    assert np.array_equal(prev, prev0) and np.array_equal(shift, shift0)
    assert np.allclose(F, F0, rtol=1e-12, atol=1e-9) and shift.sum() >= 2


def test_contact_stretches_of_two_contacts_stay_two() -> None:
    rng = np.random.default_rng(12)
    force = np.zeros(3000)
    force[500:700] = 2.0
    force[1800:2100] = 3.0
    R = _integrated(rng, force)
    s_w, s_r = np.full(3, 1e-8), np.full(3, 1e-8)
    segs = extents.contact_segments(R, s_w, s_r, 60.0, 5, 20)
    assert len(segs) == 2, segs
    (a0, b0), (a1, b1) = segs
    assert abs(a0 - 500) <= 10 and abs(b0 - 700) <= 10 and abs(a1 - 1800) <= 10
    assert abs(b1 - 2100) <= 10
    quiet = _integrated(rng, np.zeros(3000))
    assert extents.contact_segments(quiet, s_w, s_r, 60.0, 5, 20) == []


def _shared_white(rng: np.random.Generator, force: np.ndarray) -> np.ndarray:
    """An integrated base wrench as the velocities' noise makes it: six channels whose white
    noise is seven joints' velocity noise (1e-3) seen through the momentum, one direction
    shared by all (lag-1 differences correlated about 0.9), each with its own random walk
    (2e-5 per sample, the sensor's white noise integrated), and the held integral of ``force``
    (L,) times 1e-3 on the first three."""
    L = force.size
    mix = np.outer([1.0, -0.8, 0.6, 0.9, -0.7, 0.5], np.ones(7)) / 2.6
    mix += 0.15 * np.random.default_rng(5).normal(size=(6, 7))
    R = rng.normal(0, 1e-3, (L, 7)) @ mix.T + np.cumsum(rng.normal(0, 2e-5, (L, 6)), axis=0)
    R[1:, :3] += np.cumsum(force[:-1] * 1e-3)[:, None] * np.array([1.0, -0.5, 0.2])
    return R


def test_shared_white_noise_counts_once() -> None:
    """Six channels sharing the velocities' white noise: at the level for their correlation,
    20 s without contact hold no contact stretch at a per-test probability of 1e-8; at
    chi-square(6)'s, one sample's noise counts up to six times and short stretches appear.
    A 0.5 s contact is still one stretch, to the block."""
    rng = np.random.default_rng(31)
    quiet_rows = np.ones(20000, dtype=bool)
    R = _shared_white(rng, np.zeros(20000))
    s_w, s_r = extents.noise(R, quiet_rows)
    gamma = extents.level(R, quiet_rows, s_w, s_r, 5, 1e-8)
    independent = float(chi2_isf(1e-8, 6))
    assert gamma > 1.5 * independent
    assert extents.contact_segments(R, s_w, s_r, gamma, 5, 20) == []
    assert len(extents.contact_segments(R, s_w, s_r, independent, 5, 20)) >= 2
    # channels with independent noise keep chi-square(m)
    R = rng.normal(0, 1e-3, (20000, 6)) + np.cumsum(rng.normal(0, 2e-5, (20000, 6)), axis=0)
    s_w, s_r = extents.noise(R, quiet_rows)
    assert abs(extents.level(R, quiet_rows, s_w, s_r, 5, 1e-8) / independent - 1) < 0.05
    force = np.zeros(3000)
    force[1000:1500] = 6.0
    R = _shared_white(rng, force)
    quiet_rows = np.ones(3000, dtype=bool)
    quiet_rows[900:1600] = False
    s_w, s_r = extents.noise(R, quiet_rows)
    gamma = extents.level(R, quiet_rows, s_w, s_r, 5, 1e-8)
    assert extents.contact_segments(R, s_w, s_r, gamma, 5, 20) == [(1000, 1500)]


def test_contradiction_measures_the_spread_at_the_events_length() -> None:
    """An error correlated over 0.4 s (the acceleration estimate's): lag-1 and lag-10
    differences barely see it, so over a 500-sample event the white and random-walk model
    under-states its spread several times; measured at the longer lags, a quiet event stays
    near chi-square(m) or below it, and an artefact still stands far above it."""
    rng = np.random.default_rng(14)
    L, m = 6000, 3
    kernel = np.hanning(401) / 4
    slow = np.stack(
        [np.convolve(rng.normal(0, 1e-4, L + 400), kernel, "valid") for _ in range(m)], axis=1
    )
    D = rng.normal(0, 1e-4, (L, m)) + slow
    quiet = np.ones(L, dtype=bool)
    s_w, s_r = extents.noise(D, quiet)
    chis = []
    for a in range(300, L - 800, 700):
        q = quiet.copy()
        q[a : a + 500] = False
        chis.append(extents.contradiction(D, a, a + 500, q)[0])
        model = float(np.sum((D[a + 500] - D[a]) ** 2 / (2 * s_w + 500 * s_r)))
        assert chis[-1] <= model
    assert np.mean(chis) < 2 * m, chis
    plain = [
        float(np.sum((D[a + 500] - D[a]) ** 2 / (2 * s_w + 500 * s_r)))
        for a in range(300, L - 800, 700)
    ]
    assert np.mean(plain) > 3 * np.mean(chis)
    art = D.copy()
    art[2020:] += 40 * np.sqrt(extents.lag_variance(D, quiet, 500, s_w, s_r))
    q = quiet.copy()
    q[2000:2500] = False
    assert extents.contradiction(art, 2000, 2500, q)[0] > 100


def test_contradiction_tells_an_acceleration_artefact() -> None:
    """The difference of the two residuals' integrals: noise alone stays near chi-square(m);
    an impulse the acceleration residual alone carries stands far above it."""
    rng = np.random.default_rng(13)
    D = _integrated(rng, np.zeros(1000))
    quiet = np.ones(1000, dtype=bool)
    quiet[400:600] = False
    chi, m = extents.contradiction(D, 400, 600, quiet)
    assert m == 3 and chi < 20
    art = np.zeros(1000)
    art[450:470] = -5.0  # the acceleration residual's transient, integrated: a step in D
    chi, _ = extents.contradiction(_integrated(rng, -art), 400, 600, quiet)
    assert chi > 100
