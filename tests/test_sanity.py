"""Sensor sanity (constant, stuck, saturated channels) and the verdict status it sets."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import sanity
from ftaudit.cli import app
from ftaudit.records import LogFormat
from ftaudit.residuals import Layout

from . import corpus

DT = 1e-3


def _layout(meas: np.ndarray, valid: np.ndarray | None = None) -> Layout:
    m = meas.shape[1]
    ok = np.ones(meas.shape[0], dtype=bool) if valid is None else valid
    return Layout(tuple(f"c{i}" for i in range(m)), ("N",) * m, meas, meas.copy(), ok)


def _numbers(h: sanity.LayoutHealth) -> np.ndarray:
    return np.array([dataclasses.astuple(c)[2:] for c in h.channels], dtype=float)


def _noisy(n: int, m: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 0.3, (n, m))


def test_noise_is_sane() -> None:
    h = sanity.layout_health("base", _layout(_noisy(20_000, 6)), np.zeros(20_000, bool), DT)
    assert h.sane
    assert all(c.stuck_s == DT and c.saturated_share < 1e-3 for c in h.channels)


def test_constant_channel() -> None:
    x = _noisy(5000, 3)
    x[:, 1] = 0.0
    h = sanity.layout_health("base", _layout(x), np.zeros(5000, bool), DT)
    assert [c.constant for c in h.channels] == [False, True, False]
    assert [f.id for f in h.problems] == ["sensors.base.constant"]
    assert "c1 = 0 N" in h.problems[0].message


@pytest.mark.parametrize(("seconds", "stuck"), [(0.9, False), (1.1, True)])
def test_stuck_threshold(seconds: float, stuck: bool) -> None:
    """A value repeated for 1.1 s is stuck, 0.9 s is not (STUCK_S = 1 s at 1 kHz)."""
    x = _noisy(5000, 2)
    n = round(seconds / DT)
    x[1000 : 1000 + n, 0] = x[1000, 0]
    h = sanity.layout_health("joints", _layout(x), np.zeros(5000, bool), DT)
    assert h.channels[0].stuck_s == pytest.approx(n * DT)
    assert [f.id for f in h.problems] == (["sensors.joints.stuck"] if stuck else [])


def test_stuck_needs_samples_on_a_slow_grid() -> None:
    """At 20 Hz, 1.5 s is 30 samples, fewer than STUCK_MIN_SAMPLES (50): not stuck; 2.6 s is."""
    dt = 0.05
    x = _noisy(400, 1)
    x[100:130, 0] = x[100, 0]
    assert sanity.layout_health("joints", _layout(x), np.zeros(400, bool), dt).sane
    x[200:252, 0] = x[200, 0]
    h = sanity.layout_health("joints", _layout(x), np.zeros(400, bool), dt)
    assert [f.id for f in h.problems] == ["sensors.joints.stuck"]


@pytest.mark.parametrize(("share", "saturated"), [(0.005, False), (0.02, True)])
def test_flat_extreme(share: float, saturated: bool) -> None:
    """Clipping a share of the samples at a level leaves that share on a flat maximum."""
    x = _noisy(20_000, 1)
    level = np.quantile(x[:, 0], 1 - share)
    x[:, 0] = np.minimum(x[:, 0], level)
    h = sanity.layout_health("base", _layout(x), np.zeros(20_000, bool), DT)
    assert h.channels[0].saturated_share == pytest.approx(share, abs=2e-4)
    assert h.channels[0].saturated_value == level
    assert [f.id for f in h.problems] == (["sensors.base.saturated"] if saturated else [])


def test_one_maximum_of_a_short_log_is_not_a_rail() -> None:
    """200 samples: the maximum, reached once, is 0.5 % of them; a clipped top of 5 samples
    is 2.5 % but fewer than SATURATED_MIN_SAMPLES (10); 12 samples are a rail."""
    x = _noisy(200, 1, seed=2)
    assert sanity.layout_health("base", _layout(x), np.zeros(200, bool), DT).sane
    for n, sane in ((5, True), (12, False)):
        y = x.copy()
        y[:, 0] = np.minimum(y[:, 0], np.sort(y[:, 0])[-n])
        assert sanity.layout_health("base", _layout(y), np.zeros(200, bool), DT).sane is sane


def test_range_and_constant_at_range() -> None:
    """With a configured range, readings at it count; a channel pinned at the range is
    saturated, not dead."""
    x = _noisy(5000, 2)
    x[:, 0] = np.clip(x[:, 0] * 1000, -40, 40)  # most samples at +-40
    x[:, 1] = 40.0
    h = sanity.layout_health("base", _layout(x), np.zeros(5000, bool), DT, (40.0,))
    assert h.channels[0].saturated_share > 0.8
    assert h.channels[1].constant and h.channels[1].saturated_share == 1.0
    assert [f.id for f in h.problems] == ["sensors.base.saturated"]


def test_events_and_invalid_samples_are_not_checked() -> None:
    """A contact that saturates the sensor, and a stretch of invalid (gap) samples at one
    value, say nothing of the sensor's health."""
    x = _noisy(10_000, 1)
    x[2000:3500, 0] = 50.0  # the contact: 1.5 s at the rail
    x[6000:7500, 0] = 0.0  # a gap filled with zeros
    valid = np.ones(10_000, bool)
    valid[6000:7500] = False
    events = np.zeros(10_000, bool)
    events[1990:3510] = True
    h = sanity.layout_health("base", _layout(x, valid), events, DT, (50.0,))
    assert h.sane and h.channels[0].samples == 10_000 - 1500 - 1520
    assert not sanity.layout_health("base", _layout(x, valid), np.zeros(10_000, bool), DT).sane


def test_a_left_out_sample_ends_a_run() -> None:
    """A quantised channel reading one value before and after an event is not one long run:
    0.6 s, an event, 0.6 s at one value is not stuck; without the event it is (1.3 s)."""
    x = _noisy(5000, 1)
    x[1000:2300, 0] = 0.02
    events = np.zeros(5000, bool)
    events[1600:1700] = True
    h = sanity.layout_health("joints", _layout(x), events, DT)
    assert h.sane and h.channels[0].stuck_s == pytest.approx(0.6)
    h = sanity.layout_health("joints", _layout(x), np.zeros(5000, bool), DT)
    assert [f.id for f in h.problems] == ["sensors.joints.stuck"]


def test_a_reading_frozen_while_the_arm_moves_is_stuck_inside_its_event() -> None:
    """A reading frozen for 1.5 s departs from the moving model's prediction and is found as
    a contact: its run, inside that event, is stuck while the robot moves; at rest an event
    still ends the run; a contact at the rail while moving is saturation, not stuck."""
    x = _noisy(10_000, 2)
    x[3000:4500, 0] = x[3000, 0]  # frozen
    x[6000:7500, 1] = x[:, 1].max() + 5.0  # at its extreme (no range given)
    events = np.zeros(10_000, bool)
    events[3100:4400] = True
    events[5990:7510] = True
    moving = np.ones(10_000, bool)
    h = sanity.layout_health("joints", _layout(x), events, DT, moving=moving)
    assert [f.id for f in h.problems] == ["sensors.joints.stuck"]
    assert h.channels[0].stuck_s == pytest.approx(1.5) and h.channels[1].stuck_s < 0.01
    assert sanity.layout_health("joints", _layout(x), events, DT, moving=~moving).sane
    assert sanity.layout_health("joints", _layout(x), events, DT).sane
    ref = sanity.layout_health("joints", _layout(x), events, DT, moving=moving, reference=True)
    np.testing.assert_array_equal(_numbers(h), _numbers(ref))


def test_compiled_pass_equals_reference() -> None:
    """kernels.channel_runs gives the numpy reference's numbers: runs, ties, NaN, ranges."""
    rng = np.random.default_rng(5)
    x = np.round(rng.normal(0, 2, (30_000, 5)), 1)  # coarse: many repeats and ties
    x[:, 1] = np.clip(x[:, 1], -1.0, 1.0)
    x[:, 2] = 3.0
    x[::97, 3] = np.nan
    x[5000:7000, 4] = -2.5
    x[:, 0] = np.where(rng.random(30_000) < 0.01, np.inf, x[:, 0])
    valid = rng.random(30_000) > 0.05
    events = np.zeros(30_000, bool)
    events[12_000:13_000] = True
    lay = _layout(x, valid)
    moving = rng.random(30_000) > 0.3
    for ranges in (None, (1.0,), (5.0, 1.0, 3.0, 4.0, 2.5)):
        for move in (None, moving):
            fast = sanity.layout_health("joints", lay, events, DT, ranges, moving=move)
            ref = sanity.layout_health("joints", lay, events, DT, ranges, True, move)
            np.testing.assert_array_equal(_numbers(fast), _numbers(ref))
            assert [f.message for f in fast.problems] == [f.message for f in ref.problems]


def _analyze(log: Path, out: Path, *args: str) -> dict[str, object]:
    r = CliRunner().invoke(app, ["analyze", str(log), "-o", str(out), "-q", *args])
    assert r.exit_code == 0, r.output
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    return summary


@pytest.fixture(scope="module")
def dead_base(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    folder = tmp_path_factory.mktemp("dead")
    js, ws = corpus._streams()
    log = corpus.write(
        folder / "dead.mcap", LogFormat.ROS2_MCAP, js, replace(ws, wrench=0 * ws.wrench)
    )
    return _analyze(log, folder / "out")


def test_dead_base_sensor_gets_no_verdict(dead_base: dict[str, object]) -> None:
    """A base sensor reading exactly 0 throughout: a warning, the base layout not assessable,
    its ISO/TS 15066 rows "not assessable"; the joint layout keeps its verdicts."""
    v = dead_base["verdicts"]
    assert isinstance(v, dict)
    assert v["base"]["status"] == "not_assessable"
    ids = [r["id"] for r in v["base"]["reasons"]]
    assert ids[0] == "sensors.base.constant"  # and the model cannot explain a dead sensor
    # what else a dead sensor makes true: its residual is the whole prediction (unexplained, an
    # inconsistent filter, no contact-free stretch)
    assert set(ids) <= {
        "sensors.base.constant",
        "model_fit.base.unexplained",
        "verdicts.base.filter_inconsistent",
        "verdicts.base.too_short",
    }
    assert v["base"]["next"]
    assert v["joints"] == {"status": "assessed", "reasons": [], "next": None}
    det = dead_base["detectability"]
    assert isinstance(det, dict)
    rows = [r for r in det["iso_ts_15066"] if r["limit_N"] is not None]
    assert {r["verdict"] for r in rows if r["layout"] == "base"} == {"not assessable"}
    assert "not assessable" not in {r["verdict"] for r in rows if r["layout"] == "joints"}
    health = dead_base["sensor_health"]
    assert isinstance(health, dict)
    assert health["base"]["constant"] == [True] * 6


def test_good_log_is_assessed(tmp_path: Path) -> None:
    log = corpus.write(tmp_path / "good.mcap", LogFormat.ROS2_MCAP)
    s = _analyze(log, tmp_path / "out", "--no-report")
    v = s["verdicts"]
    assert isinstance(v, dict)
    assert {name: x["status"] for name, x in v.items()} == {
        "joints": "assessed",
        "base": "assessed",
    }
    assert not [f for f in s["findings"] if str(f["id"]).startswith("sensors.")]  # type: ignore[union-attr,index]
