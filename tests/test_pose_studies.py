"""The pose studies' fast paths equal their references, on random configurations of real robot
models and on an analysed log: every point's Jacobians from one kinematics pass (compiled, and
pinocchio once per pose) against ``point_jacobians`` point by point; the compiled smallest
singular values and eigenvalues against LAPACK's; the information of many noise settings
against ``worst_direction_mdf``; the minimum detectable forces and the noise sweep against
``ftaudit.detectability``'s.

Tolerances: the kinematics to 1e-12 of the map's size (what is seen: ~5e-16); singular values
and eigenvalues to 8 eps of the largest, LAPACK's own backward error (seen: up to ~4 eps);
minimum detectable forces to 1e-9 relative plus 16 eps cond(I): they go as 1 / sqrt(lambda_min),
so either path's rounding of eps lambda_max comes out as about eps cond(I) (seen: ~1e-13 at
the EE of the logs' motions, 1e-9 to 1e-8 at random poses conditioned 1e7 to 6e8, where an
80-bit evaluation puts both paths that far from the answer, the fast one mostly nearer; on
the analysed log RTOL_BLIND for the links' worst poses, conditioned ~1e10).
"""

from __future__ import annotations

import numpy as np
import pytest

from ftaudit import detectability, detection_limits, dynamics, information, kernels, model
from ftaudit import observability as obs_
from ftaudit import simulate as sim
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig
from ftaudit.records import LogFormat

from .conftest import noisy_config
from .test_fast_paths import _URDF

EPS = np.finfo(float).eps
RTOL = 1e-9
RTOL_BLIND = 1e-6  # a link's worst pose whose information is conditioned ~1e10


def _robot(name: str) -> model.RobotModel:
    if name == "mixed":  # revolute and prismatic joints about aligned and unaligned axes
        return model.load_robot(model.RobotSpec(urdf_text=_URDF))
    return model.load_robot(model.RobotSpec(name=name))


def _points(robot: model.RobotModel, rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    """Each link's frame at a random point and at its origin, the EE, and the fixed base."""
    out = []
    for frame in model.link_frames(robot):
        out += [(frame, rng.normal(0, 0.05, 3)), (frame, np.zeros(3))]
    return [*out, (robot.ee_frame, np.zeros(3)), (robot.pin_model.frames[0].name, np.ones(3))]


@pytest.mark.parametrize("name", ["lwa4d", "panda", "ur5", "kinova", "mixed"])
def test_jacobians_at_points_equal_point_jacobians(name):
    robot = _robot(name)
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, (400, robot.dof))
    points = _points(robot, rng)
    fast, fast_p = dynamics.jacobians_at_points(robot, q, points)
    once, once_p = dynamics.jacobians_at_points(robot, q, points, compiled=False)
    assert fast.shape == (400, len(points), 6, robot.dof) and fast_p.shape == (400, len(points), 3)
    for i, (frame, point) in enumerate(points):
        J, p = dynamics.point_jacobians(robot, q, frame, point)
        scale = max(1.0, np.abs(J).max())
        for got, got_p in ((fast[:, i], fast_p[:, i]), (once[:, i], once_p[:, i])):
            np.testing.assert_allclose(got, J, rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(got_p, p, rtol=0, atol=1e-12)
            # the joints that do not support the point: zero columns in both
            np.testing.assert_array_equal(
                np.all(got == 0, axis=(0, 1)), np.all(J == 0, axis=(0, 1))
            )


def _maps(rng: np.random.Generator, n: int, rows: int) -> list[np.ndarray]:
    """(n, rows, 3) maps: random, ill-conditioned, rank 2 by geometry, with 2 and 1 rows."""
    A = rng.standard_normal((n, rows, 3))
    ill = A.copy()
    ill[:, :, 2] = ill[:, :, 0] * 0.3 - ill[:, :, 1] * 0.2 + 1e-7 * ill[:, :, 2]
    flat = A.copy()
    flat[:, :, 2] = flat[:, :, 0] - flat[:, :, 1]
    two, one = np.zeros_like(A), np.zeros_like(A)
    two[:, :2], one[:, :1] = A[:, :2], A[:, :1]
    return [A, ill, flat, two, one]


@pytest.mark.parametrize("rows", [7, 6])
def test_smallest_singular_is_lapacks(rows):
    """The compiled one-sided Jacobi against np.linalg.svd: the smallest singular value to 8
    eps of the largest (exactly 0 for fewer than three rows, as LAPACK's), its right singular
    vector to 1e-9 up to sign where it is determined (a gap to the next of 1e-6)."""
    rng = np.random.default_rng(2)
    for A in _maps(rng, 3000, rows):
        _, s, Vt = np.linalg.svd(A, full_matrices=False)
        sigma, v = np.empty(A.shape[0]), np.empty((A.shape[0], 3))
        kernels.smallest_singular(np.ascontiguousarray(A), sigma, v)
        assert np.all(np.abs(sigma - s[:, -1]) <= 8 * EPS * s[:, 0])
        assert np.all(sigma[np.count_nonzero(np.any(A != 0, axis=2), axis=1) < 3] == 0)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
        gap = s[:, 1] - s[:, 2] > 1e-6 * s[:, 0]
        dots = np.abs(np.sum(v * Vt[:, -1, :], axis=1))
        assert np.all(dots[gap] > 1 - 1e-9)


def test_smallest_eigenvalues_are_lapacks():
    """The Newton step with its Rayleigh quotient (and the Jacobi rotations where it cannot
    settle) against np.linalg.eigvalsh: to 8 eps of the largest eigenvalue, for separated,
    ill-conditioned, repeated, rank-deficient and zero matrices, with the same blind ones."""
    rng = np.random.default_rng(3)
    n = 4000
    Q, _ = np.linalg.qr(rng.standard_normal((n, 3, 3)))
    spectra = [
        (rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)),  # separated or not
        (10 ** -rng.uniform(0.5, 1, n), 10 ** -rng.uniform(3, 3.5, n)),  # as the EE's are
        (10 ** -rng.uniform(0, 2, n), 10 ** -rng.uniform(2, 8, n)),
        (np.full(n, 1e-3), np.full(n, 1e-3) * (1 + 1e-9 * rng.random(n))),  # a repeated one
        (rng.uniform(0.1, 1, n), 10 ** -rng.uniform(12, 17, n)),  # blind
        (np.zeros(n), np.zeros(n)),  # rank 1
    ]
    mats = [
        np.einsum("kij,kj,klj->kil", Q, np.stack([np.ones(n), mid, low], 1), Q)
        * 10.0 ** rng.uniform(-4, 4, (n, 1, 1))
        for mid, low in spectra
    ]
    mats.append(np.zeros((5, 3, 3)))
    for A in mats:
        A = 0.5 * (A + np.transpose(A, (0, 2, 1)))
        ref = np.linalg.eigvalsh(A)
        upper = np.ascontiguousarray(A[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]].T)
        lo, hi, work = np.empty(len(A)), np.empty(len(A)), np.empty((6, len(A)))
        kernels.smallest_eigenvalues(upper, len(A), lo, hi, work)
        assert np.all(np.abs(lo - ref[:, 0]) <= 8 * EPS * np.abs(ref[:, 2]))
        # the blind ones (lambda_min <= 1e-12 lambda_max) are the same; hi is only given there
        assert np.all(hi[hi != 0] >= lo[hi != 0])
        blind = ~(lo > kernels.detectability.SINGULAR * hi)
        ref_blind = ~(ref[:, 0] > 1e-12 * ref[:, 2])
        clear = np.abs(ref[:, 0] / np.maximum(ref[:, 2], 1e-300) - 1e-12) > 1e-13
        np.testing.assert_array_equal(blind[clear], ref_blind[clear])


def test_signed_directions_do_not_depend_on_the_sign():
    rng = np.random.default_rng(4)
    u = rng.standard_normal((500, 4, 3))
    s = obs_.signed(u)
    np.testing.assert_array_equal(s, obs_.signed(-u))
    assert np.all(np.max(s, axis=-1) == np.max(np.abs(u), axis=-1))


@pytest.mark.parametrize("name", ["lwa4d", "panda", "ur5", "mixed"])
def test_observability_from_the_maps_equals_the_reference(name):
    """A random walk through singular and ordinary poses: the smallest singular values to
    8 eps of the map, the blind directions where they are determined, the blind intervals."""
    robot = _robot(name)
    rng = np.random.default_rng(5)
    q = np.cumsum(rng.normal(0, 0.01, (4000, robot.dof)), axis=0)
    ref = obs_.observability(robot, q)
    maps = obs_.pose_maps(robot, q)
    fast = obs_.observability(robot, q, maps)
    assert fast.links == ref.links and np.array_equal(fast.idx, ref.idx)
    np.testing.assert_array_equal(fast.points, ref.points)
    norm = np.abs(maps.J[:, :, :3]).max(axis=(2, 3))
    assert np.all(np.abs(fast.sigma_min - ref.sigma_min) <= 8 * EPS * np.maximum(norm, 1) * 3)
    np.testing.assert_allclose(fast.base_sigma_min, ref.base_sigma_min, rtol=1e-14)
    _, s, _ = np.linalg.svd(np.transpose(maps.J[:, :, :3, :], (0, 1, 3, 2)))
    seen = s[..., 1] - s[..., 2] > 1e-6 * s[..., 0]
    np.testing.assert_allclose(fast.blind_dir[seen], ref.blind_dir[seen], atol=1e-9)
    t = np.arange(q.shape[0]) * 1e-3
    a, b = obs_.blind_intervals(fast, t, q), obs_.blind_intervals(ref, t, q)
    assert obs_.structurally_blind(fast) == obs_.structurally_blind(ref)
    assert [(x.link, x.t_start_s, x.t_end_s, x.q) for x in a] == [
        (x.link, x.t_start_s, x.t_end_s, x.q) for x in b
    ]
    for x, y in zip(a, b, strict=True):
        assert x.sigma_min_m == pytest.approx(y.sigma_min_m, rel=RTOL)
        np.testing.assert_allclose(x.direction, y.direction, atol=1e-9)


def _whiteners(rng: np.random.Generator, kind: str, P: int, W: int, m: int) -> np.ndarray | None:
    """None, the log's (W, m, m) or each pose's (P, W, m, m) whiteners: Cholesky factors of
    the inverse of correlated covariances, as detect.WindowCovariance makes them."""
    if kind == "white":
        return None
    shape = (W, m, m) if kind == "log" else (P, W, m, m)
    A = rng.normal(0, 0.4, shape) + np.eye(m)
    return np.asarray(np.linalg.cholesky(np.linalg.inv(A @ np.swapaxes(A, -1, -2))))


def _condition(H: np.ndarray, d: np.ndarray, wh: np.ndarray | None, used: np.ndarray) -> np.ndarray:
    """(P,): the largest condition number over the windows of the information
    ``(W_w D H)^T (W_w D H)``, d (P, W, m) the diagonal of D per pose and window."""
    B = d[:, :, :, None] * H[:, None]  # (P, W, m, 3)
    if wh is not None:
        Wn = wh[used] if wh.ndim == 3 else wh[:, used]
        B = np.einsum("...ij,...jc->...ic", Wn, B)
    s = np.linalg.svd(B, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.asarray(np.max((s[..., 0] / s[..., -1]) ** 2, axis=1))


@pytest.mark.parametrize("whitening", ["white", "log", "pose"])
@pytest.mark.parametrize("name", ["lwa4d", "ur5"])
def test_worst_direction_mdfs_equal_the_reference(name, whitening):
    """Many noise settings at once against worst_direction_mdf setting by setting: joint and
    base maps of the EE and of a middle link, a local noise scale per pose, bias absorption
    (and none: inf time constants), a window longer than the contact left out."""
    robot = _robot(name)
    rng = np.random.default_rng(6)
    maps = obs_.pose_maps(robot, rng.uniform(-3, 3, (600, robot.dof)))
    windows, dt, duration = (5, 20, 100, 500), 1e-3, 0.1
    gamma = np.array([40.0, 45.0, 50.0, 55.0])
    for point in (len(maps.links) // 2, -1):
        for H in (maps.joint_map(point), maps.base_map(point)):
            P, m, _ = H.shape
            rho = rng.uniform(0.5, 2.0, (P, m))
            wh = _whiteners(rng, whitening, P, len(windows), m)
            settings = [rng.uniform(0.01, 0.5, m) for _ in range(5)]
            taus = [rng.uniform(0.05, 2.0, m) for _ in range(4)] + [np.full(m, np.inf)]
            terms = [
                list(detectability.window_terms(windows, gamma, tau, dt, m, 0.99, duration))
                for tau in taus
            ]
            n = np.array([t[0] for t in terms[0]], dtype=float)
            used = np.array([windows.index(t[0]) for t in terms[0]])
            d = np.array(
                [[t[1] / sig for t in ts] for sig, ts in zip(settings, terms, strict=True)]
            )
            lam0 = np.array([t[2] for t in terms[0]])
            pairs = information.weights(m, wh, used)
            fast = information.worst_direction_mdfs(information.scaled(H, rho), pairs, d, n, lam0)
            for s, (sig, tau) in enumerate(zip(settings, taus, strict=True)):
                ref = detectability.worst_direction_mdf(
                    H, sig * rho, tau, dt, windows, gamma, 0.99, duration, wh
                )
                np.testing.assert_array_equal(np.isinf(fast[s]), np.isinf(ref))
                rtol = RTOL + 16 * EPS * _condition(H, d[s] / rho[:, None, :], wh, used)
                assert np.all(np.abs(fast[s] - ref) <= rtol * ref), np.max(
                    np.abs(fast[s] / ref - 1)
                )


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> Analysis:
    """A 10 s noisy log with 2 s at rest (static segments: a sensor and a model part)."""
    from ftaudit import pipeline

    cfg = noisy_config(seed=8, duration_s=10.0, rest_s=2.0)
    path = tmp_path_factory.mktemp("poses") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return pipeline.analyze(path, CellConfig())


def _close(got: np.ndarray, want: np.ndarray, rtol: float = RTOL) -> None:
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got, want, rtol=rtol)


def test_minimum_detectable_forces_from_the_maps_equal_the_reference(analysed):
    a = analysed
    dt, cfg = a.grid.period_ns * 1e-9, a.config.detection
    ref = detectability.minimum_detectable_forces(
        a.robot, a.grid.q, a.events, dt, cfg.window_s, cfg.detection_probability
    )
    maps = obs_.pose_maps(a.robot, a.grid.q)
    fast = detection_limits.minimum_detectable_forces(
        a.events, dt, cfg.window_s, cfg.detection_probability, maps
    )
    assert np.array_equal(fast.idx, ref.idx) and list(fast.mdf) == list(ref.mdf) == [
        "joints",
        "base",
    ]
    assert (fast.window_s, fast.detection_probability) == (ref.window_s, ref.detection_probability)
    for name in ref.mdf:
        _close(fast.mdf[name], ref.mdf[name])
        for axis in "xyz":
            _close(fast.ee_axes[name][axis], ref.ee_axes[name][axis])
    assert list(fast.links) == list(ref.links)
    assert any(np.all(np.isinf(per["joints"])) for per in ref.links.values())  # blind links
    for link, per in ref.links.items():
        assert list(fast.links[link]) == list(per)
        for name, x in per.items():
            _close(fast.links[link][name], x, RTOL_BLIND)


@pytest.mark.parametrize("target", [1e-6, 0.5, 5.0, 1e6])
def test_noise_sweep_from_the_maps_equals_the_reference(analysed, target):
    """Both curves, the floor and the required factor (the same bisection steps) for the
    log's own split, the whole noise as the sensor's, and half of it: targets below the
    floor, reached by bisection, and met at the bisection's top."""
    a = analysed
    dt = a.grid.period_ns * 1e-9
    maps = obs_.pose_maps(a.robot, a.grid.q)
    required = set()
    for name, f in a.events.filters.items():
        own = np.array([c.grid_std for c in a.noise[name].channels])
        for static in (own, None, 0.5 * f.noise.sigma):
            args = (a.detectability, a.events, name, static, dt, target, "test")
            ref = detectability.noise_sweep(a.robot, a.grid.q, *args)
            fast = detection_limits.noise_sweep(*args, maps)
            for field in ("sensor_median", "sensor_p95", "model_median", "model_p95"):
                _close(getattr(fast, field), getattr(ref, field))
            np.testing.assert_array_equal(fast.sigma_sensor, ref.sigma_sensor)
            np.testing.assert_array_equal(fast.sigma_model, ref.sigma_model)
            assert (fast.factors, fast.split, fast.target_N) == (ref.factors, ref.split, target)
            assert fast.floor_N == pytest.approx(ref.floor_N, rel=RTOL)
            assert fast.required_factor == ref.required_factor
            required.add(None if ref.required_factor is None else ref.required_factor < 400)
    assert {None, True} <= required or target == 1e6
