"""The joint velocities' lag behind the efforts, on the independent engine: its semi-implicit
Euler step holds the efforts over the step that the logged velocity starts, so the acceleration
they produce belongs half an engine step later. The fit must find that half step (at two engine
steps), claim nothing on a static log, and, compensated, leave the F/T clock offset at its
true value instead of absorbing the half step."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ftaudit import align, dynamics, model, velocity_lag
from ftaudit.config import AlignmentConfig, CellConfig
from ftaudit.pipeline import analyze
from ftaudit.summary import summary
from tests.engine import motion, record

CFG = AlignmentConfig()


def _lag(sc: record.Scenario) -> tuple[align.ClockOffset, align.JointGrid, dynamics.Expected]:
    robot = model.load_robot(model.RobotSpec(name=sc.robot))
    js, _ = record.streams(sc, record.simulate(sc))
    grid, _ = align.align_joints(js, model.map_joints(robot, js.names), CFG)
    assert grid.v is not None and grid.a is not None
    e = dynamics.expected_wrenches(robot, grid.q, grid.v, grid.a)
    grid, e = velocity_lag.compensate(robot, grid, e)
    assert grid.velocity_lag is not None
    return grid.velocity_lag, grid, e


@pytest.mark.parametrize("substeps", [1, 4])
def test_the_engine_half_step_is_found(substeps: int) -> None:
    """Panda point-to-point moves, 20 s, joints at 1 kHz with the default noise: the lag is
    half the engine's step (0.5 ms at 1 step per sample, 0.125 ms at 4) within 3 standard
    errors, resolved (the standard error under half of it), and applied."""
    sc = record.Scenario(
        duration_s=20.0, seed=8, motion=motion.Kind.MOVES, ft_rate_hz=None, substeps=substeps
    )
    lag, _, _ = _lag(sc)
    truth = 0.5e-3 / substeps
    assert lag.observable and lag.estimated_s is not None and lag.stderr_s is not None
    assert abs(lag.estimated_s - truth) < 3 * lag.stderr_s
    assert lag.stderr_s < 0.5 * truth
    assert lag.applied_s == lag.estimated_s


def _largest_window_mean(r: np.ndarray, n: int = 100) -> float:
    c = np.cumsum(np.vstack([np.zeros((1, r.shape[1])), r[n:-n]]), axis=0)
    return float(np.abs((c[n:] - c[:-n]) / n).max())


def test_compensation_removes_the_inertial_residual() -> None:
    """Noise-free engine moves: with the lag applied, the joint residual's largest mean over
    0.1 s is a fraction of what it was (what is left is the acceleration estimate's error at
    the moves' corners, whose mean over a window longer than the estimate's is near 0)."""
    sc = record.Scenario(
        duration_s=10.0, seed=8, motion=motion.Kind.MOVES, ft_rate_hz=None, **record.NOISE_FREE
    )
    robot = model.load_robot(model.RobotSpec(name=sc.robot))
    js, _ = record.streams(sc, record.simulate(sc))
    grid, _ = align.align_joints(js, model.map_joints(robot, js.names), CFG)
    assert grid.v is not None and grid.a is not None and grid.tau is not None
    before = dynamics.expected_wrenches(robot, grid.q, grid.v, grid.a).tau
    peak0 = _largest_window_mean(grid.tau - before)
    a0 = grid.a.copy()
    grid, e = velocity_lag.compensate(robot, grid, dynamics.Expected(before, np.zeros((0, 6))))
    lag = grid.velocity_lag
    assert lag is not None and lag.applied_s == pytest.approx(0.5e-3, abs=0.01e-3)
    peak1 = _largest_window_mean(grid.tau - e.tau)
    assert peak1 < 0.3 * peak0
    ref = np.empty_like(a0)  # the acceleration at t + lag, by np.interp
    k = np.arange(a0.shape[0], dtype=np.float64)
    for c in range(a0.shape[1]):
        ref[:, c] = np.interp(k + lag.applied_s / 1e-3, k, a0[:, c])
    assert grid.a is not None
    np.testing.assert_allclose(grid.a, ref, rtol=0, atol=1e-12)


def test_a_static_log_claims_no_lag() -> None:
    """A held pose: the inertial torque does not move, the fit has no information, nothing is
    applied."""
    sc = record.Scenario(duration_s=6.0, seed=5, motion=motion.Kind.STATIC, ft_rate_hz=None)
    lag, _, _ = _lag(sc)
    assert lag.observable is False and lag.applied_s == 0.0 and lag.estimated_s is None


def test_the_clock_offset_is_no_longer_pulled_by_the_half_step(tmp_path: Path) -> None:
    """The whole analysis of an engine log with an F/T stamped 7 ms ahead: the velocity lag is
    found and reported (summary, finding), and the F/T clock offset, estimated after it, lies
    within 3 standard errors of the true 7 ms; without the compensation (the lag fixed at 0 in
    the cell file) it is pulled by the half step, more than 3 standard errors."""
    sc = record.Scenario(duration_s=8.0, seed=8, motion=motion.Kind.MOVES, clock_offset_s=0.007)
    path = tmp_path / "moves.mcap"
    record.write(sc, path)
    a = analyze(path, CellConfig())
    s = summary(a)["alignment"]
    assert s["velocity_lag_s"] == pytest.approx(0.5e-3, abs=3 * s["velocity_lag_stderr_s"])
    assert s["velocity_lag_observable"] is True
    assert any(f.id == "align.velocity_lag" for f in a.findings)
    assert abs(s["clock_offset_s"] - 0.007) < 3 * s["clock_offset_stderr_s"]
    cfg = CellConfig()
    fixed = dataclasses.replace(cfg, alignment=dataclasses.replace(cfg.alignment, velocity_lag_s=0))
    b = summary(analyze(path, fixed))["alignment"]
    assert b["velocity_lag_s"] == 0 and b["velocity_lag_method"] == "fixed by configuration"
    assert abs(b["clock_offset_s"] - 0.007) > 3 * b["clock_offset_stderr_s"]


def test_without_efforts_the_base_wrench_gives_the_lag(tmp_path: Path) -> None:
    """A log with the base sensor only (no efforts) of point-to-point moves, F/T stamped 3 ms
    ahead: the half step is estimated from the base wrench beside the clock offset, within 3
    standard errors of 0.5 ms, the offset within 3 of its 3 ms, and no event. With the lag
    fixed at 0 in the cell file, the uncompensated half step leaves events at the moves'
    acceleration jumps and pulls the offset."""
    sc = record.Scenario(
        duration_s=20.0, seed=86, motion=motion.Kind.MOVES, joint_torques=False,
        clock_offset_s=0.003,
    )  # fmt: skip
    path = tmp_path / "base-only.mcap"
    record.write(sc, path)
    a = analyze(path, CellConfig())
    s = summary(a)["alignment"]
    assert s["velocity_lag_observable"] is True
    assert "from the base wrench" in s["velocity_lag_method"]
    assert s["velocity_lag_s"] == pytest.approx(0.5e-3, abs=3 * s["velocity_lag_stderr_s"])
    assert abs(s["clock_offset_s"] - 0.003) < 3 * s["clock_offset_stderr_s"]
    assert a.events.events == ()
    cfg = CellConfig()
    fixed = dataclasses.replace(cfg, alignment=dataclasses.replace(cfg.alignment, velocity_lag_s=0))
    b = analyze(path, fixed)
    t = summary(b)["alignment"]
    assert t["velocity_lag_method"] == "fixed by configuration"
    assert abs(t["clock_offset_s"] - 0.003) > 3 * t["clock_offset_stderr_s"]
    assert len(b.events.events) > 0


def test_a_static_log_without_efforts_claims_no_lag(tmp_path: Path) -> None:
    """A held pose with the base sensor only: nothing to estimate the lag from, none applied."""
    sc = record.Scenario(duration_s=6.0, seed=5, motion=motion.Kind.STATIC, joint_torques=False)
    path = tmp_path / "static.mcap"
    record.write(sc, path)
    lag = analyze(path, CellConfig()).grid.velocity_lag
    assert lag is not None and lag.observable is False and lag.applied_s == 0.0
