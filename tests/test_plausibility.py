"""Inverted and scaled channels: the measured-on-predicted slope over contact-free motion."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ftaudit import pipeline
from ftaudit import simulate as sim
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig, load_config
from ftaudit.plausibility import MIN_SPREAD, channel_slopes
from ftaudit.records import LogFormat
from ftaudit.residuals import Layout
from ftaudit.verdicts import Status
from tests.conftest import noisy_config


def _layout(meas: np.ndarray, pred: np.ndarray) -> Layout:
    names = tuple(f"c{i}" for i in range(meas.shape[1]))
    valid = np.ones(meas.shape[0], dtype=bool)
    return Layout.from_prediction(names, ("N m",) * len(names), meas, pred, valid)


def test_slopes_of_known_channels() -> None:
    """meas = s pred + b + noise gives s to within its standard error for s = 1, -1, 2, 0.1;
    a prediction that barely moves (spread under MIN_SPREAD sigma) is not judged; samples in
    events are left out."""
    rng = np.random.default_rng(5)
    n = 20_000
    t = np.arange(n) / 1000
    pred = np.stack([10 * np.sin(t), 10 * np.sin(2 * t), 10 * np.cos(t), 0.1 * np.sin(t)], 1)
    sigma = np.full(4, 0.5)
    true = np.array([1.0, -1.0, 2.0, 1.0])
    meas = pred * true + 3.0 + rng.normal(0, 0.5, (n, 4))
    quiet = np.ones(n, dtype=bool)
    quiet[:2000] = False
    meas[:2000] += 500.0  # a contact: outside the fit
    got = channel_slopes("joints", _layout(meas, pred.copy()), quiet, sigma)
    s = np.array([c.slope for c in got.channels])
    np.testing.assert_allclose(s[:3], true[:3], atol=0.01)
    assert [c.inverted for c in got.channels] == [False, True, False, False]
    assert [c.scaled for c in got.channels] == [False, False, True, False]
    assert got.channels[3].spread < MIN_SPREAD and not got.channels[3].judged
    assert [f.id for f in got.problems] == [
        "plausibility.joints.inverted",
        "plausibility.joints.scaled",
    ]
    assert "c1 (slope -1.00" in got.problems[0].message and "sign = [1, -1, 1, 1]" in got.steps[0]
    assert "c2 x 2" in got.problems[1].message and "scale = [1, 1, 0.5, 1]" in got.steps[1]
    none = channel_slopes("base", _layout(meas, pred.copy()), np.zeros(n, dtype=bool), sigma)
    assert none.problems == () and all(np.isnan(c.slope) for c in none.channels)


def test_compiled_moments_give_the_plain_sums_slopes() -> None:
    """The slopes from the compiled moments about the means equal those of the plain sums,
    with non-finite rows and invalid samples left out of both."""
    rng = np.random.default_rng(9)
    n = 30_000
    t = np.arange(n) / 1000
    pred = np.stack([200 + 10 * np.sin(t), -300 + 5 * np.cos(3 * t), 0.2 * t], 1)
    meas = pred * np.array([1.0, -0.8, 1.5]) + rng.normal(0, 0.3, (n, 3))
    meas[100, 1] = np.nan
    pred[200, 2] = np.inf
    quiet = rng.uniform(size=n) > 0.1
    lay = _layout(meas, pred.copy())
    fast = channel_slopes("base", lay, quiet, np.full(3, 0.3))
    plain = channel_slopes("base", lay, quiet, np.full(3, 0.3), reference=True)
    for f, p in zip(fast.channels, plain.channels, strict=True):
        assert f.samples == p.samples < int(quiet.sum())
        for a, b in ((f.slope, p.slope), (f.correlation, p.correlation), (f.spread, p.spread)):
            assert a == pytest.approx(b, rel=1e-9)


@pytest.fixture(scope="module")
def panda_sim() -> tuple[sim.SimConfig, sim.SimResult]:
    cfg = noisy_config(seed=3, robot="panda")
    return cfg, sim.simulate(cfg)


def _analyse(
    tmp_path: Path, panda_sim: tuple[sim.SimConfig, sim.SimResult], gain: float, cell: str = ""
) -> Analysis:
    """The simulated Panda log with joint 2's effort and the base fx times ``gain``."""
    cfg, res = panda_sim
    assert res.base is not None
    effort, wrench = res.joints.effort.copy(), res.base.wrench.copy()
    effort[:, 1] *= gain
    wrench[:, 0] *= gain
    edited = replace(
        res, joints=replace(res.joints, effort=effort), base=replace(res.base, wrench=wrench)
    )
    tmp_path.mkdir(exist_ok=True)
    path = tmp_path / "run.bag"
    sim.write_simulation(edited, path, LogFormat.ROS1_BAG, cfg)
    config = CellConfig()
    if cell:
        (tmp_path / "cell.toml").write_text(cell, encoding="utf-8")
        config = load_config(tmp_path / "cell.toml")
    return pipeline.analyze(path, config)


def _plausibility(a: Analysis) -> dict[str, str]:
    return {f.id: f.message for f in a.findings if f.id.startswith("plausibility.")}


def test_a_good_log_is_plausible(tmp_path: Path, panda_sim) -> None:
    """The simulated Panda: every channel's slope within 0.02 of 1 where the prediction moves;
    no finding, both layouts assessed."""
    a = _analyse(tmp_path, panda_sim, 1.0)
    assert _plausibility(a) == {}
    assert {k: v.status for k, v in a.verdicts.items()} == {
        "joints": Status.ASSESSED,
        "base": Status.ASSESSED,
    }


def test_an_inverted_channel_is_found_and_corrected(tmp_path: Path, panda_sim) -> None:
    """panda_joint2's effort and base_fx negated: a warning naming each, both layouts not
    assessable with the sign to set as next step; with that sign in the cell file the slopes
    are 1 again and the layouts assessed."""
    a = _analyse(tmp_path, panda_sim, -1.0)
    found = _plausibility(a)
    assert set(found) == {"plausibility.joints.inverted", "plausibility.base.inverted"}
    assert "panda_joint2 (slope -1.00" in found["plausibility.joints.inverted"]
    assert "base_fx (slope -1.00" in found["plausibility.base.inverted"]
    for name, sign in (("joints", "[1, -1, 1, 1, 1, 1, 1]"), ("base", "[-1, 1, 1, 1, 1, 1]")):
        v = a.verdicts[name]
        assert v.status is Status.NOT_ASSESSABLE and v.next is not None
        assert f"[sensors.{name}] sign = {sign}" in v.next
    cell = "[sensors.joints]\nsign = [1, -1, 1, 1, 1, 1, 1]\n"
    cell += "[sensors.base]\nsign = [-1, 1, 1, 1, 1, 1]"
    fixed = _analyse(tmp_path / "fixed", panda_sim, -1.0, cell + "\n")
    assert _plausibility(fixed) == {}
    assert all(v.assessed for v in fixed.verdicts.values())


def test_a_scaled_channel_is_found(tmp_path: Path, panda_sim) -> None:
    """panda_joint2's effort and base_fx doubled: a scale warning naming each, with the scale
    0.5 that would undo it."""
    a = _analyse(tmp_path, panda_sim, 2.0)
    found = _plausibility(a)
    assert set(found) == {"plausibility.joints.scaled", "plausibility.base.scaled"}
    assert "panda_joint2 x 2" in found["plausibility.joints.scaled"]
    assert "scale = [0.5" in found["plausibility.base.scaled"]
    assert not a.verdicts["joints"].assessed and not a.verdicts["base"].assessed
