"""The report's verification, through real files: residuals (7)/(8) equal the direct transfer
(5)/(6) of the applied wrenches, and every format gives the same residuals."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ftaudit import align, dynamics, ingest, model, residuals
from ftaudit import simulate as sim
from ftaudit.config import AlignmentConfig, BaseSensorConfig, CellConfig, RobotConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

FORMAT_PATHS = {
    LogFormat.ROS1_BAG: "log.bag",
    LogFormat.ROS2_SQLITE3: "sqlite_bag",
    LogFormat.ROS2_MCAP: "log.mcap",
    LogFormat.MCAP_ROS1: "log_ros1.mcap",
    LogFormat.CSV: "log.csv",
    LogFormat.PARQUET: "log.parquet",
}


def _direct_transfer(robot: model.RobotModel, q: np.ndarray, truth: sim.Truth) -> dynamics.Expected:
    """Sum of the direct transfers (joints and base) over the applied loads."""
    tau = np.zeros_like(q)
    base = np.zeros((q.shape[0], 6))
    for frame, point, F in zip(truth.load_frames, truth.load_points, truth.load_F, strict=True):
        e = dynamics.contact_effect(robot, q, frame, point, F)
        tau += e.tau
        base += e.base
    return dynamics.Expected(tau=tau, base=base)


def _cell(cfg: sim.SimConfig, clock_offset: float | None = 0.0) -> CellConfig:
    """The cell as simulated: lwa4d, the simulated sensor pose T_0^b."""
    return CellConfig(
        robot=RobotConfig(name="lwa4d"),
        base=BaseSensorConfig(xyz=cfg.sensor_xyz, rpy=cfg.sensor_rpy),
        alignment=AlignmentConfig(clock_offset_s=clock_offset),
    )


def _stages_with_true_accel(
    path: Path, cfg: CellConfig, truth: sim.Truth, sensor_pose: np.ndarray
) -> tuple[model.RobotModel, residuals.Residuals]:
    """ingest -> align -> (true a) -> dynamics -> residuals, with the log's own q and v."""
    log = ingest.load_log(path)
    robot = model.load_robot(model.RobotSpec(name="lwa4d", sensor_pose=sensor_pose))
    js = log.joints["/joint_states"]
    grid, _ = align.align_joints(js, model.map_joints(robot, js.names), cfg.alignment)
    np.testing.assert_array_equal(grid.t_ns, truth.t_ns)
    grid = replace(grid, a=truth.a)
    exp = dynamics.expected_wrenches(robot, grid.q, grid.v, grid.a)
    ws = log.wrenches[sim.BASE_TOPIC]
    offset = align.ClockOffset(None, 0.0, "fixed")
    bgrid, _ = align.resample_wrench(ws, grid, offset, cfg.alignment)
    return robot, residuals.compute_residuals(grid, exp, robot.joint_names, bgrid)


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("fmt", [LogFormat.ROS2_MCAP, LogFormat.ROS1_BAG])
def test_residuals_equal_direct_transfer(identity_sim, tmp_path, fmt):
    """Noise-free log, true accelerations: dtau = -J^T F and dW = transport of F, to 1e-9."""
    cfg, result = identity_sim
    path = tmp_path / FORMAT_PATHS[fmt]
    sim.write_simulation(result, path, fmt, cfg)
    robot, res = _stages_with_true_accel(path, _cell(cfg), result.truth, result.robot.sensor_pose)
    direct = _direct_transfer(robot, result.truth.q, result.truth)
    assert res.joints is not None and res.base is not None
    assert np.abs(direct.tau).max() > 1.0  # the loads are not trivial
    assert np.abs(direct.base[:, :3]).max() > 10.0
    assert _rel_err(res.joints.res, direct.tau) < 1e-9
    assert _rel_err(res.base.res, direct.base) < 1e-9
    # joints distal to the middle-link contact respond only to the EE wrench
    assert res.joints.valid.all() and res.base.valid.all()


def test_estimated_acceleration_error(identity_sim, tmp_path):
    """With accelerations estimated from the logged velocities (centred Savitzky-Golay), the
    residual error stays far below the sensor noise of a real cell (0.05 N m, 0.3 N)."""
    cfg, result = identity_sim
    path = tmp_path / "log.mcap"
    sim.write_simulation(result, path, LogFormat.ROS2_MCAP, cfg)
    a = analyze(path, _cell(cfg), keep_motion=True)
    direct = _direct_transfer(a.robot, result.truth.q, result.truth)
    res = a.residuals
    assert res.joints is not None and res.base is not None
    inner = res.joints.valid.copy()
    w = a.grid.accel_window
    inner[:w] = inner[-w:] = False  # the polynomial edges are extrapolated
    err_tau = np.abs(res.joints.res - direct.tau)[inner].max()
    err_f = np.abs(res.base.res[:, :3] - direct.base[:, :3])[inner].max()
    err_a = np.abs(a.grid.a - result.truth.a)[inner].max()
    print(f"max |a err| {err_a:.3g} rad/s^2, tau err {err_tau:.3g} N m, force err {err_f:.3g} N")
    assert err_a < 1e-4
    assert err_tau < 1e-3
    assert err_f < 1e-3


def test_all_formats_identical(identity_sim, tmp_path):
    """The same simulated log in every format gives bit-identical residuals."""
    cfg, result = identity_sim
    outs = {}
    for fmt, name in FORMAT_PATHS.items():
        path = tmp_path / name
        sim.write_simulation(result, path, fmt, cfg)
        a = analyze(path, _cell(cfg, clock_offset=None))
        outs[fmt] = a
    ref = outs[LogFormat.ROS2_MCAP]
    assert ref.residuals.joints is not None and ref.residuals.base is not None
    for fmt, a in outs.items():
        assert a.residuals.joints is not None and a.residuals.base is not None, fmt
        np.testing.assert_array_equal(a.residuals.t_ns, ref.residuals.t_ns, err_msg=fmt.value)
        np.testing.assert_array_equal(a.residuals.joints.res, ref.residuals.joints.res, fmt.value)
        np.testing.assert_array_equal(a.residuals.base.res, ref.residuals.base.res, fmt.value)
        assert a.base_grid is not None and ref.base_grid is not None
        assert a.base_grid.offset.applied_s == ref.base_grid.offset.applied_s
