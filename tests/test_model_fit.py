"""Model-fit statistics over contact-free samples and the model-error finding: flagged for a
wrong model, not for the exact one, nor for a gain on a prediction below the noise floor."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from ftaudit import residuals
from ftaudit import simulate as sim
from ftaudit.config import CellConfig, PayloadConfig, RobotConfig
from ftaudit.findings import fit_findings
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat
from ftaudit.residuals import Layout, ModelFit, fit_statistics

from .conftest import noisy_config

DEMO = Path(__file__).resolve().parents[1] / "datasets" / "demo.mcap"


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


@pytest.mark.parametrize("share", [1.0, 0.7, 0.0])
def test_contact_free_fit_equals_the_reference_and_leaves_the_excluded_out(share):
    """With an exclusion mask, the kernel's fit equals numpy's on copies, bit for bit, and
    equals the fit of a layout whose excluded samples are marked invalid."""
    rng = np.random.default_rng(21)
    M = 20_000
    pred = rng.standard_normal((M, 3)) * [1, 5, 0.1]
    meas = pred * 1.03 + rng.standard_normal((M, 3)) * 0.2 + 1.5
    exclude = np.zeros(M, dtype=bool)
    exclude[5000:6000] = True
    meas[exclude] += 40.0 * rng.standard_normal((1000, 3))  # a "contact" in the excluded samples
    lay = Layout.from_prediction(tuple("abc"), ("N",) * 3, meas, pred, rng.random(M) < share)
    a = fit_statistics(lay, exclude)
    b = residuals.fit_statistics_reference(lay, exclude)
    c = fit_statistics(replace(lay, valid=lay.valid & ~exclude))
    for f in fields(a):
        x, y, z = getattr(a, f.name), getattr(b, f.name), getattr(c, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
            assert np.array_equal(x, z, equal_nan=True), f.name
        else:
            assert x == y == z, f.name
    if share > 0:
        every = fit_statistics(lay)
        assert np.all(a.rms < 0.3) and np.all(every.rms > 5.0)  # the contact is left out
        assert a.samples < every.samples


def test_demo_fit_is_over_contact_free_samples():
    """The demo log's model is the simulator's: outside its two contacts the base force
    residual is the sensor noise (0.3 N white) and no gain is off, while over all samples the
    contacts dominate (base_fx about 11 N)."""
    a = analyze(DEMO, CellConfig())
    mf = a.fits["base"]
    k = mf.contact_free.channels.index("base_fx")
    assert mf.contact_free.rms[k] < 0.5
    assert mf.all_samples.rms[k] > 5.0
    readable = mf.gain_readable
    assert readable.any()
    for f in (a.fits["joints"], mf):
        g = f.contact_free.gain[f.gain_readable]
        assert np.all(np.abs(g) < 0.01), g
    assert _model_findings(a) == []


def _fit_of(pred_std: float, gain: float, sigma: float) -> ModelFit:
    """A one-channel fit whose residual is ``gain`` times its prediction (sinusoid of spread
    pred_std) plus white noise sigma."""
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 20.0, 20_001)
    pred = (pred_std * np.sqrt(2) * np.sin(2 * np.pi * 0.3 * t))[:, None]
    meas = pred * (1 + gain) + sigma * rng.standard_normal((t.size, 1))
    lay = Layout.from_prediction(("j",), ("N m",), meas, pred, np.ones(t.size, dtype=bool))
    fit = fit_statistics(lay)
    return ModelFit(fit, fit, np.array([sigma]))


def test_gain_floor_reads_a_gain_above_it():
    """A 20 % gain on a prediction of 40 sigma spread is read and warned about."""
    mf = _fit_of(pred_std=2.0, gain=0.2, sigma=0.05)
    assert mf.gain_readable[0]
    assert mf.contact_free.gain[0] == pytest.approx(0.2, abs=0.01)
    assert [f.id for f in fit_findings(mf, "joints")] == ["model_fit.joints"]


def test_gain_floor_hides_a_gain_on_a_prediction_within_the_noise():
    """A distal joint that carries almost nothing: a 3e-17 N m predicted spread that the
    sensor (quantised, sigma 1e-3 N m) reads as a constant. Residual = -prediction, so gain
    -100 % at correlation -1; below the floor it is neither read nor warned about."""
    t = np.linspace(0.0, 20.0, 20_001)
    pred = (3e-17 * np.sqrt(2) * np.sin(2 * np.pi * 0.3 * t))[:, None]
    lay = Layout.from_prediction(("j7",), ("N m",), np.zeros_like(pred), pred,
                                 np.ones(t.size, dtype=bool))  # fmt: skip
    fit = fit_statistics(lay)
    assert fit.gain[0] == pytest.approx(-1.0) and fit.corr[0] == pytest.approx(-1.0)
    mf = ModelFit(fit, fit, np.array([1e-3]))
    assert not mf.gain_readable[0]
    assert fit_findings(mf, "joints") == []
    assert not ModelFit(fit, fit, np.array([np.nan])).gain_readable[0]  # no noise estimate
    # just below and above the floor
    assert not _fit_of(pred_std=0.24, gain=0.0, sigma=0.05).gain_readable[0]
    assert _fit_of(pred_std=0.26, gain=0.0, sigma=0.05).gain_readable[0]


@pytest.fixture(scope="module")
def model_logs(tmp_path_factory):
    """noisy_config logs (contacts included) of the recorded model and of a robot whose masses
    are 30 % off from it, same motion and noise."""
    out = {}
    for label, kw in (("correct", {}), ("masses x1.3", {"perturb_mass": 0.3})):
        cfg = noisy_config(seed=3, **kw)
        path = tmp_path_factory.mktemp("verdict") / "log.mcap"
        sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
        out[label] = analyze(path, CellConfig(robot=RobotConfig(name="lwa4d")))
    return out


def _unexplained(a, layout):
    return [r for r in a.verdicts[layout].reasons if r.id == f"model_fit.{layout}.unexplained"]


def test_correct_model_is_assessed(model_logs):
    """The recorded model on its own noisy log: residual RMS outside the two contacts near the
    noise sigma on every channel, both layouts assessed."""
    a = model_logs["correct"]
    for name, mf in a.fits.items():
        ratio = mf.contact_free.rms / mf.noise_sigma
        assert np.all(ratio < 1.3), (name, ratio)
        assert _unexplained(a, name) == []
        assert a.verdicts[name].assessed
    assert set(a.fits) == {"joints", "base"}


def test_wrong_model_is_not_assessable(model_logs):
    """Masses 30 % off: the contact-free residual is many times the noise, both layouts are
    not assessable, with identification as the next step and the finding in the run's."""
    a = model_logs["masses x1.3"]
    for name in ("joints", "base"):
        v = a.verdicts[name]
        assert not v.assessed
        (reason,) = _unexplained(a, name)
        assert reason in a.findings
        assert "ftaudit identify LOG" in (v.next or "")
        mf = a.fits[name]
        assert np.nanmax(mf.contact_free.rms / mf.noise_sigma) > 10.0
