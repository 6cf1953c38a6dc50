"""The sensor-noise study: Allan fits against the simulator's noise, quantisation, saturation,
static segments, the motion split, and the command."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import noise
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.config import BaseSensorConfig, CellConfig, NoiseConfig, RobotConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat
from ftaudit.residuals import Layout

DT = 1e-3


def _static_layouts(seed: int, duration_s: float) -> tuple[sim.SimResult, dict[str, Layout]]:
    cfg = sim.SimConfig(
        duration_s=duration_s,
        seed=seed,
        static=True,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.0,
    )
    r = sim.simulate(cfg)
    assert r.base is not None
    ones = np.ones(len(r.joints), dtype=bool)
    lays = {
        "joints": Layout.from_prediction(
            r.joints.names, ("N m",) * 7, r.joints.effort, r.truth.tau_clean, ones
        ),
        "base": Layout.from_prediction(
            ("fx", "fy", "fz", "mx", "my", "mz"), ("N",) * 3 + ("N m",) * 3, r.base.wrench,
            r.truth.base_clean, ones,
        ),
    }  # fmt: skip
    return r, lays


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fitted_noise_terms_match_the_simulator(seed):
    """600 s at rest: white-noise density N = sigma sqrt(dt) and random walk K of every channel
    within 15 % of the simulator's; its quantisation steps recovered (to 1e-9 relative)."""
    r, lays = _static_layouts(seed, 600.0)
    expect = {
        "joints": [sim.REALISTIC_JOINT_NOISE] * 7,
        "base": [sim.REALISTIC_FORCE_NOISE] * 3 + [sim.REALISTIC_MOMENT_NOISE] * 3,
    }
    for name, lay in lays.items():
        s = noise.study(lay, r.truth.v, DT, np.zeros(len(lay.res), bool), None, all_static=True)
        assert s.static_s == pytest.approx(600.0, abs=0.01)
        for c, model in zip(s.channels, expect[name], strict=True):
            assert c.white_density == pytest.approx(model.white * np.sqrt(DT), rel=0.15), c
            assert c.random_walk == pytest.approx(model.drift, rel=0.15), c
            assert c.quantum == pytest.approx(model.quantum, rel=1e-9), c


def test_allan_deviation_known_answers():
    """White noise: ADEV(n) = sigma / sqrt(n); random walk of intensity K (unit/sqrt(s)):
    ADEV(tau) = K sqrt(tau / 3); within the estimator's spread for 200 000 samples."""
    rng = np.random.default_rng(5)
    y = rng.normal(0.0, 2.0, (200_000, 1))
    n = np.array([1, 10, 100, 1000])
    adev = noise.allan_deviation(y, DT, n)[:, 0]
    np.testing.assert_allclose(adev, 2.0 / np.sqrt(n), rtol=0.1)
    rw = np.cumsum(rng.normal(0.0, 0.5 * np.sqrt(DT), (200_000, 1)), axis=0)
    adev = noise.allan_deviation(rw, DT, np.array([100, 1000]))[:, 0]
    np.testing.assert_allclose(adev, 0.5 * np.sqrt(np.array([0.1, 1.0]) / 3), rtol=0.15)


def test_fit_recovers_the_model_terms():
    """Noise-free Allan curve of the model: the fit returns its N, B and K."""
    taus = np.logspace(-3, 1, 40)
    N, B, K = 0.01, 0.002, 0.003
    adev = np.sqrt(N**2 / taus + noise.FLICKER * B**2 + K**2 * taus / 3)
    got = noise.fit_noise_terms(taus, adev, 300.0)
    np.testing.assert_allclose(got, (N, B, K), rtol=1e-6)


def test_static_segments_and_quantum():
    v = np.zeros((5000, 2))
    v[1000:1500, 0] = 0.5  # moving for 0.5 s
    v[3000:3200, 1] = 0.2
    segs = noise.static_segments(v, np.ones(5000, bool), DT, 0.01, 1.0)
    assert segs == [(0, 999), (1500, 2999), (3200, 4999)]
    assert noise.static_segments(v, np.ones(5000, bool), DT, 0.01, 1.5) == [
        (1500, 2999),
        (3200, 4999),
    ]
    assert noise.quantum(np.round(np.random.default_rng(1).normal(0, 1, 1000) / 0.05) * 0.05) == (
        pytest.approx(0.05)
    )
    assert noise.quantum(np.random.default_rng(1).normal(0, 1, 1000)) is None


def test_noise_command_on_a_static_recording(tmp_path):
    """`ftaudit noise --static` on a static log: the table, JSON with the summary's shape, and
    the F/T clock offset left unapplied (at rest it is not observable)."""
    path = tmp_path / "static.mcap"
    cfg = sim.SimConfig(
        duration_s=20.0, seed=4, static=True, joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE, base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
    )  # fmt: skip
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    runner = CliRunner()
    r = runner.invoke(app, ["noise", str(path), "--static"])
    assert r.exit_code == 0, r.output
    assert "white /rtHz" in r.stdout and "base_fz" in r.stdout
    r = runner.invoke(app, ["noise", str(path), "--static", "--json"])
    out = json.loads(r.stdout)
    base = out["noise"]["base"]
    assert base["static_segments_s"] == pytest.approx(20.0, abs=0.01)
    assert base["quantum"][:3] == [pytest.approx(0.01)] * 3
    assert base["std"][2] == pytest.approx(0.3, rel=0.15)  # not smoothed by an interpolation
    assert any(f["id"] == "align.clock_offset_unobservable" for f in out["findings"])


def test_saturation_against_the_configured_range(tmp_path):
    """A base range of 100 N while the arm weighs more: fz readings counted as saturated."""
    path = tmp_path / "s.mcap"
    cfg = sim.SimConfig(duration_s=5.0, seed=2, static=True)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    cell = CellConfig(
        robot=RobotConfig(name="lwa4d"),
        base=BaseSensorConfig(range=(100.0,)),
        noise=NoiseConfig(static=True),
    )
    a = analyze(path, cell)
    sat = {c.channel: c.saturated for c in a.noise["base"].channels}
    assert sat["base_fz"] == 5000 and sat["base_fx"] == 0
    assert any(f.id == "noise.base.saturated" for f in a.findings)


def test_motion_split_known_answer():
    """Half the log at rest with white noise 0.05, half moving with the same noise plus a model
    error of amplitude 0.1 (a sinusoid, spread 0.1/sqrt(2)): the split returns the sensor noise
    and the model error."""
    rng = np.random.default_rng(9)
    M = 20000
    res = rng.normal(0.0, 0.05, (M, 1))
    v = np.zeros((M, 1))
    v[M // 2 :] = 0.3
    res[M // 2 :, 0] += 0.1 * np.sin(np.linspace(0, 40 * np.pi, M // 2))
    lay = Layout(("j",), ("N m",), res, res, np.ones(M, bool))
    c = noise.study(lay, v, DT, np.zeros(M, bool), None).channels[0]
    assert c.std == pytest.approx(0.05, rel=0.05)
    assert c.model_error == pytest.approx(0.1 / np.sqrt(2), rel=0.05)


def _k_estimates(sigma: float, K: float, seconds: float, runs: int) -> list[tuple[float, ...]]:
    """(K, stderr, upper) of segment_noise on ``runs`` white + random-walk channels at 1 kHz."""
    rng = np.random.default_rng(17)
    n = round(seconds / DT)
    y = rng.normal(0.0, sigma, (n, runs))
    y += np.cumsum(rng.normal(0.0, K * np.sqrt(DT), (n, runs)), axis=0)
    seg = noise.segment_noise(y, DT)
    assert seg.k_errors is not None
    return [(seg.terms[c][2], *seg.k_errors[c]) for c in range(runs)]


def test_random_walk_error_covers_the_truth_where_resolved():
    """A random walk that crosses the white noise well inside the log (K 0.5 against sigma
    0.05 at 1 kHz, 120 s): resolved on every channel, the truth within 2 standard errors on
    at least 90 % of 40 (the error counts the longest tau's whole spread against K, so it may
    be wide, not narrow), and the standard error a few percent of K."""
    got = _k_estimates(0.05, 0.5, 120.0, 40)
    assert all(np.isfinite(se) for _, se, _ in got)
    inside = sum(abs(k - 0.5) <= 2 * se for k, se, _ in got)
    assert inside >= 36, inside
    assert np.median([se / k for k, se, _ in got]) < 0.2


def test_an_unresolved_random_walk_gives_a_bound_not_a_figure():
    """A random walk below the white noise over the whole log (K 0.001 against sigma 0.05 at
    1 kHz: the two cross at tau = sqrt(3) N / K = 2.7 s, and 60 s of log reach tau = 2 s):
    not resolved on most of 40 channels, and the truth below the bound on every one of
    them."""
    got = _k_estimates(0.05, 0.001, 60.0, 40)
    unresolved = [(k, up) for k, se, up in got if se == float("inf")]
    assert len(unresolved) >= 30
    assert all(0.001 <= up for _, up in unresolved)


def test_the_segment_study_in_chunks_is_the_whole_and_the_reference():
    """``Segment`` given a stretch in uneven chunks: the one-chunk study's figures exactly;
    its Allan deviation numpy's :func:`allan_deviation` of the centred stretch, its density
    SciPy's Welch and its spread numpy's."""
    import scipy.signal

    rng = np.random.default_rng(3)
    y = rng.normal(0, 1, (50_000, 3)).cumsum(axis=0) * 1e-3 + rng.normal(0, 1, (50_000, 3))
    whole = noise.segment_noise(y, DT)
    seg = noise.Segment(3, DT)
    cuts = [0, 7, 4096, 4097, 12_000, 33_333, 50_000]
    for second in (False, True):
        for a, b in itertools.pairwise(cuts):
            seg.add(y[a:b])
        if not second:
            seg.centre()
    got = seg.result()
    for field in ("std", "taus", "adev", "psd_f", "psd"):
        np.testing.assert_array_equal(getattr(got, field), getattr(whole, field), field)
    assert got.terms == whole.terms and got.k_errors == whole.k_errors
    centred = y - y.mean(axis=0)
    taus_n = np.round(whole.taus / DT).astype(int)
    np.testing.assert_allclose(whole.adev, noise.allan_deviation(centred, DT, taus_n), rtol=1e-12)
    f, p = scipy.signal.welch(centred, fs=1 / DT, nperseg=4096, axis=0)
    np.testing.assert_array_equal(whole.psd_f, f)
    np.testing.assert_allclose(whole.psd, p, rtol=1e-12)
    np.testing.assert_allclose(whole.std, centred.std(axis=0), rtol=1e-14)


def test_levels_and_spread_in_chunks():
    """The quantisation step and a masked spread from chunks are the whole's; more distinct
    readings than LEVELS_CAP read as continuous."""
    rng = np.random.default_rng(4)
    x = np.round(rng.normal(0, 1, 20_000) / 0.05) * 0.05
    x[::97] = np.nan
    keep = rng.random(x.size) < 0.7
    spread, levels = noise.Spread(1), noise.Levels()
    for second in (False, True):
        for a in range(0, x.size, 3001):
            spread.add(x[a : a + 3001], keep[a : a + 3001])
            levels.add(x[a : a + 3001])
        if not second:
            spread.centre()
            levels.centre()
    assert levels.quantum() == noise.quantum(x) and abs(levels.quantum() - 0.05) < 1e-12
    np.testing.assert_allclose(spread.std()[0], np.std(x[keep]), rtol=1e-13)  # NaN both
    finite = keep & np.isfinite(x)
    one = noise.Spread(1)
    for second in (False, True):
        one.add(x, finite)
        if not second:
            one.centre()
    np.testing.assert_allclose(one.std()[0], np.std(x[finite]), rtol=1e-13)
    many = np.arange(noise.LEVELS_CAP + 5) * 0.5
    assert noise.quantum(many) is None and noise.quantum(many[:1000]) == 0.5
