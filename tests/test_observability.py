"""Observability near singular poses and the minimum detectable force (docs/method.md §8)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import chi2

from ftaudit import detectability, dynamics, model, observability


@pytest.fixture(scope="module")
def stretched() -> tuple[model.RobotModel, np.ndarray, np.ndarray]:
    """A straight-line joint trajectory through the LWA 4D's stretched pose q = 0 at t = 2 s
    (the arm straight up: a vertical EE force loads no joint)."""
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    t = np.linspace(0.0, 4.0, 4001)
    q = np.outer(t - 2.0, [0.3, 0.5, 0.2, 0.6, 0.1, 0.4, 0.2])
    return robot, t, q


def test_singular_pose_is_flagged_where_it_happens(stretched):
    robot, t, q = stretched
    obs = observability.observability(robot, q)
    ee = [b for b in observability.blind_intervals(obs, t, q) if b.link == robot.ee_frame]
    assert len(ee) == 1
    b = ee[0]
    assert b.t_start_s < 2.0 < b.t_end_s and b.t_end_s - b.t_start_s < 1.0
    assert abs(b.direction[2]) > 0.99  # the blind force is vertical, along the arm
    assert np.allclose(b.q, 0.0, atol=0.01)
    # away from the pose the EE is seen in every direction
    far = np.abs(t[obs.idx] - 2.0) > 1.0
    assert obs.sigma_min[far, -1].min() > observability.BLIND_SIGMA_M
    # the base transport always contains the rotation: never below 1
    assert obs.base_sigma_min.min() >= 1.0 - 1e-9


def test_joint_side_mdf_diverges_at_the_singular_pose_and_the_base_does_not(stretched):
    robot, _, q = stretched
    k = np.array([0, 1000, 2000, 3000, 4000])  # t = 0, 1, 2, 3, 4 s
    J, p = dynamics.point_jacobians(robot, q[k], robot.ee_frame, np.zeros(3))
    H_j = -np.transpose(J[:, :3, :], (0, 2, 1))
    H_b = observability.force_transport(p, robot.sensor_pose)
    gamma = np.array([chi2.isf(1e-8, 7)])
    mdf_j = detectability.worst_direction_mdf(
        H_j, np.full(7, 0.05), np.full(7, np.inf), 1e-3, (100,), gamma, 0.99, 0.1
    )
    mdf_b = detectability.worst_direction_mdf(
        H_b, np.r_[[0.3] * 3, [0.02] * 3], np.full(6, np.inf), 1e-3, (100,), gamma, 0.99, 0.1
    )
    assert np.isinf(mdf_j[2]) or mdf_j[2] > 1e3 * mdf_j[[0, 4]].max()
    assert np.all(np.isfinite(mdf_j[[0, 1, 3, 4]]))
    assert np.all(np.isfinite(mdf_b)) and mdf_b.max() / mdf_b.min() < 2.0


def test_worst_direction_mdf_known_answer():
    """One window, no bias absorption, H = c I (3 channels): F_min = sqrt(lambda0 / (n c^2 /
    sigma^2)) in every direction; lambda0 from the noncentral chi-square at P_D."""
    from ftaudit import detectability

    c, sigma, n = 0.5, 0.05, 100
    gamma = float(chi2.isf(1e-8, 3))
    H = np.broadcast_to(c * np.eye(3), (2, 3, 3)).copy()
    got = detectability.worst_direction_mdf(
        H, np.full(3, sigma), np.full(3, np.inf), 1e-3, (n,), np.array([gamma]), 0.99, 1.0
    )
    want = np.sqrt(detectability.noncentrality(gamma, 3, 0.99) / (n * c**2 / sigma**2))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_iso_table_verdicts():
    det = detectability.Detectability(
        idx=np.arange(4),
        mdf={
            "base": np.array([10.0, 10.0, 10.0, 10.0]),
            "joints": np.array([50, 100, np.inf, 20.0]),
        },
        window_s=0.1,
        detection_probability=0.99,
    )
    rows = {(r["region"], r["kind"], r["layout"]): r for r in detectability.iso_table(det)}
    assert rows[("face", "quasi-static", "base")]["verdict"] == "met throughout"
    assert rows[("face", "quasi-static", "joints")]["share_met"] == 0.5
    assert rows[("face", "transient", "joints")]["verdict"] == "no transient contact allowed"
    assert rows[("thigh/knee", "transient", "joints")]["share_met"] == 0.75


def test_per_sample_spreading_is_nearest():
    v = np.array([1.0, 2.0, 3.0])
    idx = np.array([0, 10, 20])
    out = observability.per_sample(v, idx, 21)
    assert out[4] == 1.0 and out[6] == 2.0 and out[16] == 3.0 and out[20] == 3.0


@pytest.mark.parametrize("seed", range(6))
def test_per_sample_equals_the_search(seed):
    """The runs of repeated values give the nearest-pose search's array: ties, repeated poses,
    poses before the first sample and after the last, one pose, none."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(1, 400))
    for poses in (0, 1, 2, 7, 60):
        idx = np.sort(rng.integers(-5, M + 5, poses))  # repeats and poses outside 0..M-1
        values = rng.standard_normal(poses)
        fast = observability.per_sample(values, idx, M)
        plain = observability.per_sample_reference(values, idx, M)
        assert fast.dtype == plain.dtype and fast.shape == (M,)
        np.testing.assert_array_equal(fast, plain)
        column = observability.PerSample(values, idx, M)  # made for the rows asked for
        cuts = np.unique(np.concatenate([[0, M], rng.integers(0, M, 4)]))
        rows = [column[a:b] for a, b in itertools.pairwise(cuts)]
        np.testing.assert_array_equal(np.concatenate(rows), plain)
        assert column[:].dtype == plain.dtype


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """An 8 s noisy log (no static segment) analysed with a target MDF from the cell file."""
    from dataclasses import replace

    from ftaudit import simulate as sim
    from ftaudit.config import CellConfig, DetectionConfig, RobotConfig
    from ftaudit.pipeline import analyze
    from ftaudit.records import LogFormat

    from .conftest import noisy_config

    cfg = noisy_config(seed=5)
    path = tmp_path_factory.mktemp("sweep") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    cell = CellConfig(
        robot=RobotConfig(name="lwa4d"), detection=replace(DetectionConfig(), target_mdf_N=2.0)
    )
    return analyze(path, cell)


def test_noise_sweep_at_factor_one_is_the_reported_mdf(analysed):
    """The sweep's factor-1 point is the analysis' own detectability, and with the whole
    residual counted as sensor noise (no static segment) the MDF scales exactly with the
    factor: sigma and the bias random walk scale together, so the bias time constant stays."""
    a = analysed
    one = a.sweep["joints"].factors.index(1.0)
    for layout, sw in a.sweep.items():
        mdf = a.detectability.mdf[layout]
        p95 = float(np.percentile(mdf, 95, method="higher"))
        med = float(np.percentile(mdf, 50, method="nearest"))
        assert sw.sensor_p95[one] == pytest.approx(p95, rel=1e-9)
        assert sw.sensor_median[one] == pytest.approx(med, rel=1e-9)
        assert sw.split.startswith("no static segment")
        assert np.all(sw.sigma_model == 0)
        k = np.asarray(sw.factors)
        np.testing.assert_allclose(sw.sensor_p95, k * p95, rtol=1e-6)
        np.testing.assert_allclose(sw.model_p95, p95, rtol=1e-9)  # no model part to scale
        # the required factor puts the p95 on the cell file's target
        assert sw.target_N == 2.0 and sw.target_source == "cell file"
        assert sw.required_factor == pytest.approx(2.0 / p95, rel=1e-4)


def test_noise_sweep_split_has_a_model_error_floor(analysed):
    """With half the noise from the sensor (static spread), a perfect sensor leaves the model
    error's MDF: above zero, below the measured one; scaling the model error moves the curve."""
    a = analysed
    f = a.events.filters["joints"]
    sw = detectability.noise_sweep(
        a.robot, a.grid.q, a.detectability, a.events, "joints", 0.5 * f.noise.sigma,
        a.grid.period_ns * 1e-9, 1e-6, "test",
    )  # fmt: skip
    np.testing.assert_allclose(sw.sigma_model, np.sqrt(0.75) * f.noise.sigma, rtol=1e-12)
    one = sw.factors.index(1.0)
    assert 0 < sw.floor_N < sw.sensor_p95[one]
    assert sw.required_factor is None  # 1 uN is below the floor: no sensor reaches it
    assert np.all(np.diff(sw.sensor_p95) > 0) and np.all(np.diff(sw.model_p95) > 0)
    assert sw.sensor_p95[0] >= sw.floor_N


def test_mdf_per_link_and_axis(analysed):
    """Per link: a force on the first link's middle loads only joint 1, so two of its
    directions are invisible to the joint sensors (inf) while the base sees it; along any
    single axis the EE force is never harder to see than in the worst direction."""
    det = analysed.detectability
    first = next(iter(det.links))
    assert np.all(np.isinf(det.links[first]["joints"]))
    assert np.all(np.isfinite(det.links[first]["base"]))
    for layout, worst in det.mdf.items():
        for axis in "xyz":
            assert np.all(det.ee_axes[layout][axis] <= worst * (1 + 1e-9))
        # some axis is the worst direction only by accident: at most poses the worst is worse
        best_axis = np.minimum.reduce([det.ee_axes[layout][a] for a in "xyz"])
        assert np.median(best_axis / worst) < 1


@pytest.mark.parametrize("name", model.builtin_robots())
def test_every_builtin_has_its_link_midpoints_and_observability(name: str) -> None:
    """Every built-in robot gives a contact point per joint's link, inside the link's reach, and
    the joint-side observability at a few poses (z1 names a joint frame and a body frame alike:
    the body's is taken)."""
    robot = model.load_robot(model.RobotSpec(name=name))
    mids = model.link_midpoints(robot)
    assert len(mids) == robot.dof
    assert all(np.all(np.isfinite(p)) and np.linalg.norm(p) < 1.0 for _, p in mids)
    q = np.random.default_rng(2).uniform(-1.0, 1.0, (5, robot.dof))
    obs = observability.observability(robot, q)
    assert obs.sigma_min.shape[1] == robot.dof + 1 and np.all(obs.sigma_min >= 0)
