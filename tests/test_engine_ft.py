"""The F/T stream on its own clock, against the independent engine: the anti-alias low-pass of a
faster F/T, the noise study on each sensor's own samples, and the clock offset only where the
motion makes it observable, with a standard error that covers the truth.

The engine draws its sensor noise on each sensor's own samples (``tests.engine.record``); the
study's figures must be that noise, at the rate of those samples. The slow tests are the
measurements the benchmark ``benchmarks/engine_noise_offset.py`` prints in full.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom, chi2

from ftaudit import align, antialias, dynamics, model, velocity_lag
from ftaudit.config import AlignmentConfig, CellConfig
from ftaudit.pipeline import analyze
from ftaudit.records import JointStream, WrenchStream
from ftaudit.summary import summary
from tests.engine import motion, record

CFG = AlignmentConfig()


@pytest.mark.parametrize(("rate", "grid"), [(2000.0, 1000.0), (5000.0, 1000.0), (1500.0, 1e3)])
def test_lowpass_equals_scipy(rate: float, grid: float) -> None:
    """The taps are scipy's firwin Kaiser design, and the compiled filter (mirrored runs between
    gaps) is scipy.ndimage's correlate1d with mode "reflect", run by run."""
    h = antialias.lowpass_taps(rate, grid)
    np.testing.assert_allclose(h, antialias.lowpass_taps(rate, grid, reference=True), atol=1e-15)
    assert h.size % 2 == 1 and h.sum() == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    n = 6000
    t = np.arange(n, dtype=np.int64) * round(1e9 / rate)
    t[2500:] += 10**8  # a gap: two runs
    t[5990:] += 10**8  # and a run shorter than half the filter
    x = rng.normal(size=(n, 6))
    fast = antialias.lowpass(x, t, 3e9 / rate, h)
    ref = antialias.lowpass(x, t, 3e9 / rate, h, reference=True)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)


def _streams(ft_rate: float, offset_s: float) -> tuple[JointStream, WrenchStream, np.ndarray]:
    """A still arm at 1 kHz for 3 s, and an F/T at ft_rate reading tones at 5, 100 and 700 Hz
    (true time), stamped ``true time + offset``. Returns the streams and the tones (Hz)."""
    t0 = 10**18
    tj = t0 + np.arange(3001, dtype=np.int64) * 1_000_000
    z = np.zeros((tj.size, 1))
    js = JointStream("/j", ("j1",), tj, tj, z, z, z)
    period = round(1e9 / ft_rate)
    tf = np.arange(round(3.0 * ft_rate) + 1, dtype=np.int64) * period
    f = np.array([5.0, 100.0, 700.0])
    s = tf * 1e-9
    w = np.zeros((tf.size, 6))
    for c in range(6):
        w[:, c] = np.sin(2 * np.pi * f[0] * s + c) + 0.5 * np.sin(2 * np.pi * f[1] * s + c)
        w[:, c] += np.sin(2 * np.pi * f[2] * s + 2 * c)
    header = t0 + tf + round(offset_s * 1e9)
    ws = WrenchStream("/ft", "ft", header, header, w)
    return js, ws, f


def test_a_faster_ft_is_low_passed_not_point_sampled() -> None:
    """F/T at 2 kHz, joints at 1 kHz, F/T clock 3.3 ms ahead: on the grid, the 700 Hz tone
    (above the grid's 500 Hz Nyquist frequency; point sampling folds it to 300 Hz at full
    amplitude) is 60 dB down, the 5 Hz and 100 Hz tones are there at their true times (the
    filter is zero-phase, the offset compensated), and the reference path gives the same."""
    js, ws, f = _streams(2000.0, 0.0033)
    grid, _ = align.align_joints(js, np.arange(1), CFG)
    off = align.ClockOffset(0.0033, 0.0033, "test")
    wg, _ = align.resample_wrench(ws, grid, off, CFG)
    ref, _ = align.resample_wrench(ws, grid, off, CFG, reference=True)
    np.testing.assert_allclose(wg.wrench, ref.wrench, rtol=0, atol=1e-12)
    s = (grid.t_ns - grid.t_ns[0]) * 1e-9
    inner = slice(100, -100)  # away from the mirrored ends
    for c in range(6):
        slow = np.sin(2 * np.pi * f[0] * s + c) + 0.5 * np.sin(2 * np.pi * f[1] * s + c)
        err = wg.wrench[inner, c] - slow[inner]
        assert np.abs(err).max() < 2e-3  # passband ripple and the 700 Hz tone's remainder
    # the plain interpolation of before: the 700 Hz tone folded to 300 Hz at full amplitude
    raw = align._interp(ws.header_ns, ws.wrench, grid.t_ns + 3_300_000)
    alias = (
        raw[inner, 0] - (np.sin(2 * np.pi * f[0] * s) + 0.5 * np.sin(2 * np.pi * f[1] * s))[inner]
    )
    assert np.abs(alias).max() > 0.9


def test_a_slower_ft_keeps_interpolation() -> None:
    """F/T at 500 Hz against 1 kHz joints: the grid values are the plain linear interpolation
    of the samples (nothing to low-pass)."""
    js, ws, _ = _streams(500.0, 0.0)
    grid, _ = align.align_joints(js, np.arange(1), CFG)
    wg, _ = align.resample_wrench(ws, grid, align.ClockOffset(None, 0.0, "test"), CFG)
    np.testing.assert_allclose(wg.wrench, align._interp(ws.header_ns, ws.wrench, grid.t_ns))


def _engine_log(tmp_path: Path, sc: record.Scenario) -> Path:
    path = tmp_path / f"{sc.robot}-{sc.motion.value}-{sc.ft_rate_hz:g}.mcap"
    record.write(sc, path)
    return path


def test_static_engine_log_noise_at_the_sensor_rate(tmp_path: Path) -> None:
    """A static engine log, F/T at 2 kHz against 1 kHz joints: the study's std is the sensor's
    per-sample noise (0.35 N, 0.02 N m; 0.05 N m on the joints) within 5 % (12 000 samples give
    a 0.7 % standard error), described as the F/T's own samples at 2 kHz; its white density is
    sigma / sqrt(2 kHz). The offset is not claimed: "not observable", the stamps kept, the
    finding raised."""
    sc = record.Scenario(duration_s=6.0, seed=5, motion=motion.Kind.STATIC, ft_rate_hz=2000.0)
    a = analyze(_engine_log(tmp_path, sc), CellConfig())
    base, joints = a.noise["base"], a.noise["joints"]
    assert (base.rate_hz, base.samples) == (pytest.approx(2000.0), "own")
    assert joints.rate_hz == pytest.approx(1000.0)
    truth = [sc.force_noise.white] * 3 + [sc.moment_noise.white] * 3
    for ch, sigma in zip(base.channels, truth, strict=True):
        assert ch.std == pytest.approx(sigma, rel=0.05), ch.channel
        assert ch.white_density * math.sqrt(2000.0) == pytest.approx(sigma, rel=0.05)
    for ch in joints.channels:
        assert ch.std == pytest.approx(sc.joint_noise.white, rel=0.05), ch.channel
    off = a.base_grid.offset if a.base_grid is not None else None
    assert off is not None and off.observable is False and off.applied_s == 0.0
    assert off.estimated_s is None
    assert any(f.id == "align.clock_offset_unobservable" for f in a.findings)
    s = summary(a)
    assert s["alignment"]["clock_offset_observable"] is False
    assert s["noise"]["base"]["rate_hz"] == pytest.approx(2000.0)


def _compensated(
    js: JointStream, robot: model.RobotModel
) -> tuple[align.JointGrid, dynamics.Expected]:
    """The joint grid and expected wrenches after the velocities' lag behind the efforts is
    compensated (the engine's half step, ``tests/test_velocity_lag``), as the analysis does."""
    grid, _ = align.align_joints(js, model.map_joints(robot, js.names), CFG)
    assert grid.v is not None and grid.a is not None
    e = dynamics.expected_wrenches(robot, grid.q, grid.v, grid.a)
    return velocity_lag.compensate(robot, grid, e)


def _offset_fit(
    js: JointStream,
    ws: WrenchStream,
    robot: model.RobotModel,
    compensated: tuple[align.JointGrid, dynamics.Expected] | None = None,
) -> align.OffsetFit:
    """The pipeline's call of the clock-offset fit on one log's streams (on ``compensated``,
    :func:`_compensated`'s result, when given)."""
    grid, e = compensated or _compensated(js, robot)
    lag = velocity_lag.offset_term(robot, grid)
    return align.estimate_clock_offset(
        grid,
        e.base,
        ws,
        CFG,
        ee_position=lambda i: dynamics.frame_positions(robot, grid.q[i], robot.ee_frame),
        sensor_pose=robot.sensor_pose,
        lag_term=lag,
    )


def test_moving_engine_log_offset_is_observable() -> None:
    """Panda moving, F/T at 1 kHz stamped 7 ms ahead: observable (information far above what
    noise gives), the estimate within 3 standard errors of 7 ms, and the standard error below
    half a period (the analysis applies it). The 6 s leave the velocities' lag (the engine's
    half step, 0.5 ms) within its noise of 0, so it is not applied and its uncertainty is part
    of the offset's."""
    sc = record.Scenario(duration_s=6.0, seed=8, clock_offset_s=0.007)
    js, ws = record.streams(sc, record.simulate(sc))
    assert ws is not None
    fit = _offset_fit(js, ws, model.load_robot(model.RobotSpec(name="panda")))
    assert fit.observable and fit.information_z > 5 * fit.required_z
    assert abs(fit.offset_s - 0.007) < 3 * fit.stderr_s
    assert fit.stderr_s < 0.5e-3


@pytest.mark.slow
@pytest.mark.parametrize("rate", [500.0, 1000.0, 2000.0])
def test_noise_terms_within_5_percent_of_the_engine(tmp_path: Path, rate: float) -> None:
    """120 s static engine logs, F/T at 500 Hz, 1 kHz, 2 kHz against 1 kHz joints: the white
    density and the random walk of every channel within 5 % of what the engine drew.

    The random walks are set where 120 s resolve them: a random walk K against a white sigma
    at rate f crosses it near ``K / (2 pi sigma / sqrt(f))`` Hz, and the fit's relative error
    is about ``1 / sqrt(seconds x crossover)``; the engine's default drift (0.01 N/sqrt(s)
    against 0.35 N) crosses at 0.14 Hz, which 120 s resolve only to about 25 %
    (``benchmarks/engine_noise_offset.py`` prints both). Here K crosses at 15-30 Hz: about 2 %.
    """
    base = record.Scenario(duration_s=120.0, seed=11, motion=motion.Kind.STATIC, ft_rate_hz=rate)
    sc = dataclasses.replace(
        base,
        joint_noise=dataclasses.replace(base.joint_noise, drift=0.5),
        force_noise=dataclasses.replace(base.force_noise, drift=1.2),
        moment_noise=dataclasses.replace(base.moment_noise, drift=0.07),
    )
    a = analyze(_engine_log(tmp_path, sc), CellConfig())
    truth = {
        "joints": ([sc.joint_noise] * 7, sc.joint_rate_hz),
        "base": ([sc.force_noise] * 3 + [sc.moment_noise] * 3, rate),
    }
    for layout, (noises, f) in truth.items():
        study = a.noise[layout]
        assert study.rate_hz == pytest.approx(f)
        for ch, n in zip(study.channels, noises, strict=True):
            white = math.sqrt(n.white**2 + n.quantum**2 / 12)
            assert ch.white_density * math.sqrt(f) == pytest.approx(white, rel=0.05), ch.channel
            assert ch.random_walk == pytest.approx(n.drift, rel=0.05), ch.channel


@pytest.mark.slow
def test_random_walk_intervals_cover_the_engine_at_its_default_drift(tmp_path: Path) -> None:
    """120 s static engine logs at the engine's default drift (crossing the white noise at
    tau of a few seconds, so 120 s resolve it only roughly), F/T at 1 kHz, seeds 11-13: each
    channel's random walk is either resolved with the truth within 2 standard errors, or
    reported as not resolved with the truth below its bound, on all but the 99.5 % quantile of
    Binomial(n, 4.55 %) of the channels."""
    misses, n = 0, 0
    for seed in (11, 12, 13):
        sc = record.Scenario(duration_s=120.0, seed=seed, motion=motion.Kind.STATIC)
        folder = tmp_path / str(seed)
        folder.mkdir()
        a = analyze(_engine_log(folder, sc), CellConfig())
        truth = {
            "joints": [sc.joint_noise.drift] * 7,
            "base": [sc.force_noise.drift] * 3 + [sc.moment_noise.drift] * 3,
        }
        for layout, drifts in truth.items():
            for ch, k in zip(a.noise[layout].channels, drifts, strict=True):
                n += 1
                if math.isfinite(ch.random_walk_stderr):
                    misses += abs(ch.random_walk - k) > 2 * ch.random_walk_stderr
                else:
                    misses += not k <= ch.random_walk_upper
    assert n == 39
    assert misses <= binom.ppf(0.995, n, 0.0455), misses


@pytest.mark.slow
def test_clock_offset_standard_error_carries_the_velocities_lag() -> None:
    """The engine at 4 steps per sample of the fastest sensor (its half-step lead of the
    inertial wrench then lies within the standard errors); three moving runs of
    benchmarks/engine_noise_offset.py whose offsets the velocities' lag moves most (the
    engine's half step, an eighth to a quarter of a millisecond, which 12 s often leave within
    its noise of 0, so that it is not applied), 16 noise realisations each. The claimed
    estimates lie within 2 standard errors of the true offset as often as a normal error would
    (at most the 99.5 % quantile of Binomial(n, 4.55 %) outside) and spread as the standard
    errors say (the rms of error / SE within the 99 % chi-square band); without the lag's error
    in the standard error, 13 of 48 lay outside, at an rms of 1.7."""
    runs = [
        ("panda", motion.Kind.MOVES, 500.0, 0.000904, 103),
        ("panda", motion.Kind.MOVES, 2000.0, 0.012299, 115),
        ("ur5", motion.Kind.SINES, 1000.0, 0.007763, 108),
    ]
    z, kept = [], 0
    for robot_name, kind, rate, offset, seed in runs:
        sc = record.Scenario(
            robot=robot_name, duration_s=12.0, seed=seed, motion=kind, ft_rate_hz=rate,
            clock_offset_s=offset, substeps=4,
        )  # fmt: skip
        run = record.simulate(sc)
        robot = model.load_robot(model.RobotSpec(name=robot_name))
        for k in range(16):
            js, ws = record.streams(dataclasses.replace(sc, seed=sc.seed * 100 + k), run)
            assert ws is not None
            grid, e = _compensated(js, robot)
            assert grid.velocity_lag is not None
            kept += grid.velocity_lag.applied_s == 0.0
            fit = _offset_fit(js, ws, robot, (grid, e))
            if fit.observable and fit.stderr_s < 0.5 / rate:
                z.append((fit.offset_s - offset) / fit.stderr_s)
    zz = np.array(z)
    n = zz.size
    assert n >= 40 and kept >= 8
    assert int(np.sum(np.abs(zz) > 2)) <= binom.ppf(0.995, n, 0.0455)
    rms = float(np.sqrt(np.mean(zz**2)))
    assert math.sqrt(chi2.ppf(0.005, n) / n) < rms < math.sqrt(chi2.ppf(0.995, n) / n)


@pytest.mark.slow
def test_clock_offset_standard_error_covers_the_truth() -> None:
    """Moving engine runs (panda, lwa4d, ur5; SINES, MOVES; F/T at 500 Hz, 1 kHz, 2 kHz; offsets
    -20..+20 ms), 4 noise realisations of each: the claimed estimates lie within 2 standard
    errors of the true offset as often as a normal error would (the count outside at most the
    99.5 % quantile of Binomial(n, 4.55 %)), and their spread is what the standard errors say
    (the rms of error / sd within the 99 % chi-square band of n). The velocities' lag behind
    the efforts (the engine's half step) is compensated first, as the analysis does. Static
    runs claim nothing."""
    rng = np.random.default_rng(20)
    robots = ("panda", "lwa4d", "ur5")
    z = []
    for i in range(12):
        sc = record.Scenario(
            robot=robots[i % 3],
            duration_s=12.0,
            seed=500 + i,
            motion=(motion.Kind.SINES, motion.Kind.MOVES)[(i // 3) % 2],
            ft_rate_hz=(500.0, 1000.0, 2000.0)[i % 3],
            clock_offset_s=round(float(rng.uniform(-0.02, 0.02)), 6),
        )
        run = record.simulate(sc)
        robot = model.load_robot(model.RobotSpec(name=sc.robot))
        fits = []
        for k in range(4):
            js, ws = record.streams(dataclasses.replace(sc, seed=sc.seed * 100 + k), run)
            assert ws is not None
            fits.append(_offset_fit(js, ws, robot))
        ok = [f for f in fits if f.observable and f.stderr_s < 0.5e-3]
        z += [(f.offset_s - sc.clock_offset_s) / f.stderr_s for f in ok]
    zz = np.array(z)
    n = zz.size
    assert n >= 36  # most runs make the offset observable
    outside = int(np.sum(np.abs(zz) > 2))
    assert outside <= binom.ppf(0.995, n, 0.0455)
    rms = float(np.sqrt(np.mean(zz**2)))
    assert math.sqrt(chi2.ppf(0.005, n) / n) < rms < math.sqrt(chi2.ppf(0.995, n) / n)
    for i in range(3):
        sc = record.Scenario(
            robot=robots[i], duration_s=30.0, seed=600 + i, motion=motion.Kind.STATIC,
            ft_rate_hz=(500.0, 1000.0, 2000.0)[i],
        )  # fmt: skip
        js, ws = record.streams(sc, record.simulate(sc))
        assert ws is not None
        assert not _offset_fit(js, ws, model.load_robot(model.RobotSpec(name=sc.robot))).observable
