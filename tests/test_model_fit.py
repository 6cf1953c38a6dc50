"""Model-fit statistics and the model-error finding: flagged for a wrong model, not for the
exact one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ftaudit import simulate as sim
from ftaudit.config import CellConfig, PayloadConfig, RobotConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat
from ftaudit.residuals import Layout, fit_statistics

from .conftest import noisy_config


@pytest.fixture(scope="module")
def clean_motion_log(tmp_path_factory):
    """Realistic sensor noise, bias and drift, no contacts."""
    cfg = replace(noisy_config(duration_s=8.0, seed=11), contacts=())
    path = tmp_path_factory.mktemp("fit") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return path


def _model_findings(a):
    return [f for f in a.findings if f.id.startswith("model_fit.")]


def test_exact_model_is_not_flagged(clean_motion_log):
    a = analyze(clean_motion_log, CellConfig(robot=RobotConfig(name="lwa4d")))
    assert _model_findings(a) == []
    assert a.fit_joints is not None
    # the residual is the sensor model: RMS near the white-noise 0.05 N m plus a little drift
    assert np.all(a.fit_joints.rms < 0.08)
    # nothing in the residual follows the prediction (the gain itself is meaningless where the
    # prediction hardly varies, e.g. joint 7 carrying 0.05 kg)
    assert np.all(np.abs(a.fit_joints.corr) < 0.2)


def test_phantom_payload_is_flagged(clean_motion_log):
    """A 2 kg payload configured but not carried: the residual follows the prediction."""
    cfg = CellConfig(robot=RobotConfig(name="lwa4d", payload=PayloadConfig(mass=2.0)))
    a = analyze(clean_motion_log, cfg)
    flagged = {f.message.split(":")[0] for f in _model_findings(a)}
    assert "arm_2_joint" in flagged
    assert a.fit_joints is not None
    k = a.fit_joints.channels.index("arm_2_joint")
    assert a.fit_joints.gain[k] < -0.05  # the model predicts more load than the sensor reads


def test_fit_statistics_known_values():
    """res = 0.1 * pred_centred + 0.5 offset: gain 0.1, rms 0.1 * std(pred), mean 0.5."""
    t = np.linspace(0, 10, 1001)
    pred = np.column_stack([3 + 2 * np.sin(t)])
    meas = pred + 0.1 * (pred - pred.mean()) + 0.5
    layout = Layout.from_prediction(("c",), ("N",), meas, pred, np.ones(t.size, dtype=bool))
    f = fit_statistics(layout)
    assert f.gain[0] == pytest.approx(0.1, rel=1e-12)
    assert f.corr[0] == pytest.approx(1.0, rel=1e-12)
    assert f.mean[0] == pytest.approx(0.5, rel=1e-12)
    assert f.rms[0] == pytest.approx(0.1 * pred.std(), rel=1e-12)
    assert f.explained[0] == pytest.approx(1 - 0.01 / 1.21, rel=1e-12)
