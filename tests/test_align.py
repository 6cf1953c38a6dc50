"""Alignment: the grid, stamp health findings, clock offset, and lag-free acceleration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ftaudit import align, dynamics, model
from ftaudit import simulate as sim
from ftaudit.config import AlignmentConfig, TimeSource
from ftaudit.errors import AnalysisError
from ftaudit.records import JointStream

from .conftest import noisy_config

CFG = AlignmentConfig()


def _subset(js: JointStream, keep: np.ndarray) -> JointStream:
    return replace(
        js,
        log_ns=js.log_ns[keep],
        header_ns=js.header_ns[keep],
        position=js.position[keep],
        velocity=js.velocity[keep],
        effort=js.effort[keep],
    )


@pytest.fixture(scope="module")
def noisy() -> sim.SimResult:
    return sim.simulate(noisy_config(duration_s=6.0))


def test_uniform_stream_grid_is_its_stamps(identity_sim):
    _, result = identity_sim
    js = result.joints
    grid, findings = align.align_joints(js, np.arange(len(js.names)), CFG)
    np.testing.assert_array_equal(grid.t_ns, js.header_ns)
    np.testing.assert_array_equal(grid.q, js.position)
    assert grid.valid.all()
    assert findings == []
    assert grid.timing.rate_hz == pytest.approx(1000.0)


def test_gap_duplicates_out_of_order_nan_are_reported(identity_sim):
    _, result = identity_sim
    js = result.joints
    n = len(js)
    keep = np.ones(n, dtype=bool)
    keep[1000:1100] = False  # a 100 ms gap
    js = _subset(js, keep)
    order = np.sort(np.r_[np.arange(len(js)), [700, 701, 702]])  # three messages recorded twice
    order[[500, 501]] = order[[501, 500]]  # one swapped pair
    js = _subset(js, order)
    pos = js.position.copy()
    pos[1500, 2] = np.nan
    js = replace(js, position=pos)
    grid, findings = align.align_joints(js, np.arange(len(js.names)), CFG)
    t = grid.timing
    assert t.duplicates == 3
    assert t.out_of_order == 1
    assert t.nan_samples == 1
    assert len(t.gaps) == 1
    assert t.gaps[0].duration_s == pytest.approx(0.101, abs=1e-9)
    assert t.gaps[0].start_s == pytest.approx(0.999, abs=1e-9)
    # the gap plus half an acceleration window on each side is masked; the rest is valid
    invalid = np.flatnonzero(~grid.valid)
    half = grid.accel_window // 2
    assert invalid.min() == 1000 - half and invalid.max() == 1099 + half
    assert invalid.size == 100 + 2 * half
    text = " ".join(f.message for f in findings)
    assert "3 duplicate" in text and "1 out-of-order" in text and "1 gap" in text
    assert "1 samples with NaN" in text


def test_clock_jump_is_counted(identity_sim):
    _, result = identity_sim
    js = result.joints
    header = js.header_ns.copy()
    header[2000:] += 250_000_000  # the sensor clock jumps forward by 250 ms
    js = replace(js, header_ns=header)
    grid, _ = align.align_joints(js, np.arange(len(js.names)), CFG)
    assert grid.timing.jumps == 1
    assert len(grid.timing.gaps) == 1


def test_log_time_source(identity_sim):
    _, result = identity_sim
    js = result.joints
    grid, _ = align.align_joints(
        js, np.arange(len(js.names)), replace(CFG, time_source=TimeSource.LOG)
    )
    assert grid.timing.time_source is TimeSource.LOG
    assert grid.timing.header_minus_log_s == pytest.approx(-0.0003, abs=1e-4)


def test_clock_offset_recovered(noisy):
    """A 2 ms F/T clock offset is recovered from the noisy log to within 0.1 ms and 2 standard
    errors (which carry the residual's colour: 0.1 ms here, not the white-noise 0.03 ms)."""
    js = noisy.joints
    grid, _ = align.align_joints(js, np.arange(len(js.names)), CFG)
    exp = dynamics.expected_wrenches(noisy.robot, grid.q, grid.v, grid.a)
    assert noisy.base is not None
    est, stderr, *_ = align.estimate_clock_offset(grid, exp.base, noisy.base, CFG)
    assert est == pytest.approx(0.002, abs=1e-4)
    assert 0 < stderr < 2e-4
    assert abs(est - 0.002) < 2 * stderr


def test_acceleration_from_positions_only(identity_sim):
    """Positions only: v and a from the SG derivatives; error bounded, no lag."""
    cfg, _ = identity_sim
    result = sim.simulate(replace(cfg, velocity_logged=False))
    js = result.joints
    grid, findings = align.align_joints(js, np.arange(len(js.names)), CFG)
    assert grid.v_estimated
    assert any(f.id == "align.velocity_from_position" for f in findings)
    w = grid.accel_window
    inner = slice(w, -w)
    assert np.abs(grid.v - result.truth.v)[inner].max() < 1e-6
    assert np.abs(grid.a - result.truth.a)[inner].max() < 1e-3
    # a lag of one sample would leave an error of about max|jerk| * dt; check it is far smaller
    lag_err = np.abs(np.diff(result.truth.a, axis=0)).max()
    assert np.abs(grid.a - result.truth.a)[inner].max() < 0.1 * lag_err


def test_too_short_stream_is_an_analysis_error(identity_sim):
    _, result = identity_sim
    js = _subset(result.joints, np.arange(20))
    with pytest.raises(AnalysisError, match="acceleration window"):
        align.align_joints(js, np.arange(len(js.names)), CFG)


def test_erode_masks_neighbourhood():
    valid = np.ones(20, dtype=bool)
    valid[10] = False
    out = align.erode(valid, 2)
    assert np.flatnonzero(~out).tolist() == [8, 9, 10, 11, 12]


def test_model_joint_order_mapping(identity_sim):
    """Columns are taken by name: a log with reversed joint order aligns to the same arrays."""
    _, result = identity_sim
    js = result.joints
    rev = JointStream(
        topic=js.topic,
        names=tuple(reversed(js.names)),
        log_ns=js.log_ns,
        header_ns=js.header_ns,
        position=js.position[:, ::-1],
        velocity=js.velocity[:, ::-1],
        effort=js.effort[:, ::-1],
    )
    robot = result.robot
    g1, _ = align.align_joints(js, model.map_joints(robot, js.names), CFG)
    g2, _ = align.align_joints(rev, model.map_joints(robot, rev.names), CFG)
    np.testing.assert_array_equal(g1.q, g2.q)
    np.testing.assert_array_equal(g1.a, g2.a)


@pytest.mark.parametrize("robot", ["panda", "ur5", "kinova"])
def test_clock_offset_is_not_biased_by_contacts(robot):
    """Contacts are not model: with a bump and a clamp in the log, the 2 ms offset is still
    recovered (weighting by residual scale, contact samples and their edges masked)."""
    res = sim.simulate(noisy_config(robot=robot, duration_s=4.0))
    js = res.joints
    grid, _ = align.align_joints(js, model.map_joints(res.robot, js.names), CFG)
    exp = dynamics.expected_wrenches(res.robot, grid.q, grid.v, grid.a)
    assert res.base is not None and res.truth.contact_active.mean() > 0.1
    est, stderr, *_ = align.estimate_clock_offset(grid, exp.base, res.base, CFG)
    assert est == pytest.approx(0.002, abs=2e-4)
    assert stderr < 2e-4


def test_stamps_that_span_far_more_than_the_samples_are_refused():
    """Four stamps 1 ns apart and one 100 s later would ask for a grid of 1e11 samples."""
    t = 1_700_000_000 * 10**9 + np.array([0, 1, 2, 3, 100 * 10**9], dtype=np.int64)
    q = np.zeros((5, 2))
    js = JointStream("/j", ("a", "b"), t, t, q, q, q)
    with pytest.raises(AnalysisError, match="mostly gap"):
        align.align_joints(js, np.array([0, 1]), AlignmentConfig())


def test_an_absurd_acceleration_window_is_refused():
    """Four joint states 39 ns, 343 ns and 0.15 s apart: a 2.9 MHz grid whose 0.051 s
    acceleration window would be 148 689 samples (85 s of filtering before the bound); refused
    with exit 5, naming the window and the period. A 0.1 s window at 100 kHz is still taken."""
    header = 1_700_000_000 * 10**9 + np.cumsum(np.array([0, -39, -343, -151_728_662]))
    a = np.random.default_rng(0).standard_normal((3, 4, 2))
    js = JointStream("/j", ("a", "b"), header, header.copy(), *a)
    with pytest.raises(AnalysisError, match=r"148689 samples at its median period of 3\.43e-07"):
        align.align_joints(js, np.array([0, 1]), AlignmentConfig())
    assert align.savgol_window(100_000.0, 0.1, 3) <= align.MAX_ACCEL_WINDOW
