"""Collision detection and bias estimation on seeded noisy logs from the simulator.

Bounds are derived from each test's own sample size and from the detector's stated
false-alarm budget, not tuned: see each docstring.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import poisson

from ftaudit import detect, detectability, dynamics, model, numerics, whitening
from ftaudit import simulate as sim
from ftaudit.config import CellConfig, DetectionConfig, FilterConfig, LayoutNoiseConfig, RobotConfig
from ftaudit.detect import load
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

from .conftest import noisy_config

RATE = 1000.0
DT = 1.0 / RATE


def _write(cfg: sim.SimConfig, path: Path) -> sim.SimResult:
    result = sim.simulate(cfg)
    sim.write_simulation(result, path, LogFormat.ROS2_MCAP, cfg)
    return result


def _cell(**detection: float) -> CellConfig:
    return CellConfig(
        robot=RobotConfig(name="lwa4d"), detection=replace(DetectionConfig(), **detection)
    )


def _truth_noise(layout: str) -> tuple[np.ndarray, np.ndarray]:
    """White sigma and bias random-walk intensity of the simulated sensors, per channel."""
    if layout == "joints":
        n = sim.REALISTIC_JOINT_NOISE
        return np.full(7, n.white), np.full(7, n.drift)
    f, m = sim.REALISTIC_FORCE_NOISE, sim.REALISTIC_MOMENT_NOISE
    return np.r_[[f.white] * 3, [m.white] * 3], np.r_[[f.drift] * 3, [m.drift] * 3]


def smallest_visible_force(
    robot: model.RobotModel, q: np.ndarray, frame: str, u: np.ndarray, duration_s: float
) -> dict[str, float]:
    """F_min (N) of each layout's own detector for a step force along u on ``frame``'s origin,
    at the contact's poses (the worst of them), with the simulated sensor noise (docs/method.md
    §8.3)."""
    J, p = dynamics.point_jacobians(robot, q, frame, np.zeros(3))
    H = {"joints": -np.einsum("kij,i->kj", J[:, :3, :], u)}
    R, r = robot.sensor_pose[:3, :3], robot.sensor_pose[:3, 3]
    f_b = u @ R.T  # force, sensor axes
    mu_b = np.cross(p, u) @ R.T + np.cross(r, f_b)  # moment about the sensor origin
    H["base"] = np.column_stack([np.broadcast_to(f_b, mu_b.shape), mu_b])
    th = detect.thresholds(
        {"joints": 7, "base": 6, "fused": 13}, RATE, DetectionConfig().windows_s, DetectionConfig()
    )
    out = {}
    for layout, h in H.items():
        sigma, rw = _truth_noise(layout)
        tau = detectability.bias_time_constant(sigma**2, rw**2, DT)
        f = detectability.force_detectability(
            h, sigma, tau, DT, th.windows, th.on[layout], 0.99, duration_s
        )
        out[layout] = float(f.max())
    return out


def _contacts(seed: int, duration: float) -> tuple[sim.SimConfig, list[dict]]:
    """Step contacts of 3x the smallest force the better layout sees, on random links."""
    rng = np.random.default_rng(1000 + seed)
    base_cfg = replace(noisy_config(duration_s=duration, seed=seed), contacts=())
    free = sim.simulate(base_cfg)
    robot = free.robot
    frames = [*model.link_frames(robot)[2:], robot.ee_frame]
    contacts, meta = [], []
    t = 2.0
    while t + 1.5 < duration:
        d = float(rng.choice([0.05, 0.2, 1.0]))
        frame = str(rng.choice(frames))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        k = slice(round(t * RATE), round((t + d) * RATE))
        fmin = smallest_visible_force(robot, free.truth.q[k][::10], frame, u, d)
        best = min(fmin.values())
        force = 3 * best * u
        contacts.append(sim.Contact(frame, t, d, tuple(force), profile=sim.Profile.STEP))
        meta.append({"t": t, "d": d, "frame": frame, "F": 3 * best, "fmin": fmin})
        t += d + float(rng.uniform(2.0, 3.0))
    return replace(base_cfg, contacts=tuple(contacts)), meta


@pytest.mark.slow
def test_contacts_at_three_times_the_smallest_visible_force_are_found(tmp_path):
    """Three seeds, ~40 step contacts on random links and directions, each 3x the F_min of the
    better layout (P_D 0.99 at F_min, so at 3x the miss probability is far below 1 %): at least
    99 % are found (with this sample size, all of them), each starting within 20 ms."""
    found = starts = total = 0
    misses = []
    for seed in (31, 32, 33):
        cfg, meta = _contacts(seed, 60.0)
        _write(cfg, tmp_path / f"c{seed}.mcap")
        a = analyze(tmp_path / f"c{seed}.mcap", _cell())
        evs = a.events.events
        for m in meta:
            total += 1
            hit = [e for e in evs if e.t_start_s <= m["t"] + m["d"] and e.t_end_s >= m["t"]]
            if hit:
                found += 1
                if abs(hit[0].t_start_s - m["t"]) <= 0.020:
                    starts += 1
            else:
                misses.append(m)
    print(f"found {found}/{total}, start within 20 ms {starts}/{found}")
    assert total >= 30
    assert found / total >= 0.99, misses
    assert starts == found


@pytest.mark.slow
def test_false_events_stay_within_the_budget(tmp_path):
    """Contact-free logs, 5 x 120 s = 10 min. At the default budget of 1/h the expected count is
    at most 1/6; P(N >= 3) < 1e-3 (Poisson), so N <= 2. At a budget of 60/h (expected at most
    10, the union bound makes it fewer) P(N >= 22) < 1e-3, so N <= 21. The bias estimate is
    within its covariance: |b - b_true| / sigma_b is N(0, 1) if the filter is consistent; at the
    end of each log every channel is within 4 sigma (P(fail) ~ 13 x 6e-5 per log), and over 10
    check points per log at most 2 % of the normalised errors exceed 3 sigma (expected 0.27 %)."""
    n1 = n60 = 0
    minutes = 0.0
    zs = []
    for seed in range(41, 46):
        cfg = replace(noisy_config(duration_s=120.0, seed=seed), contacts=())
        res = _write(cfg, tmp_path / f"q{seed}.mcap")
        a = analyze(tmp_path / f"q{seed}.mcap", _cell())
        n1 += len(a.events.events)
        n60 += len(
            analyze(tmp_path / f"q{seed}.mcap", _cell(false_alarms_per_hour=60)).events.events
        )
        minutes += cfg.duration_s / 60
        for name, truth in (("joints", res.truth.joint_offset), ("base", res.truth.base_offset)):
            out = a.events.filters[name].run.outputs(("b", "var_b"))
            z = (out["b"] - truth) / np.sqrt(out["var_b"])
            assert np.all(np.abs(z[-1]) < 4), (name, z[-1])
            zs.append(z[np.linspace(5000, len(z) - 1, 10).astype(int)].ravel())
            assert a.events.consistency[name].consistent
    assert minutes == pytest.approx(10.0)
    assert n1 <= poisson.isf(1e-3, 1 / 6), n1
    assert n60 <= poisson.isf(1e-3, 10), n60
    zs_all = np.concatenate(zs)
    assert np.mean(np.abs(zs_all) > 3) <= 0.02


def test_slow_ramp_is_an_event_not_drift(tmp_path):
    """0 to 60 N over 20 s on the EE: one event covering the ramp; the bias does not absorb it
    (at the end of the ramp the base bias estimate is within 5 sigma of the true sensor offset,
    while 60 N would be hundreds of sigma)."""
    cfg = replace(noisy_config(duration_s=40.0, seed=8), contacts=())
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    ramp = sim.Contact(
        robot.ee_frame,
        10.0,
        20.0,
        (0.0, 60.0 / np.sqrt(2), -60.0 / np.sqrt(2)),
        profile=sim.Profile.RAMP,
    )
    res = _write(replace(cfg, contacts=(ramp,)), tmp_path / "ramp.mcap")
    a = analyze(tmp_path / "ramp.mcap", _cell())
    evs = [e for e in a.events.events if e.t_end_s > 10.0 and e.t_start_s < 30.0]
    assert len(evs) == 1, [(e.t_start_s, e.t_end_s) for e in a.events.events]
    e = evs[0]
    assert e.t_start_s < 11.0 and e.t_end_s > 29.5
    assert "base" in e.layouts and "joints" in e.layouts
    assert e.peak_force_N == pytest.approx(60.0, rel=0.05)
    k = round(29.9 * RATE)
    out = a.events.filters["base"].run.outputs(("b", "var_b", "e"), k, k + 1)
    z = (out["b"][0] - res.truth.base_offset[k]) / np.sqrt(out["var_b"][0])
    assert np.all(np.abs(z[:3]) < 5), z
    # and the external estimate carries the ramp
    assert np.linalg.norm(out["e"][0, :3]) == pytest.approx(60 * 19.9 / 20, rel=0.05)


def test_event_attributes_on_the_demo_scenario(tmp_path):
    """The demo's two contacts: EE bump (|F| 39.05 N) and a 40 N clamp on link 4."""
    cfg = noisy_config(duration_s=10.0, seed=1)
    _write(cfg, tmp_path / "d.mcap")
    a = analyze(tmp_path / "d.mcap", _cell())
    evs = a.events.events
    assert len(evs) == 2
    bump, clamp = evs
    assert bump.t_start_s == pytest.approx(3.5, abs=0.02)
    assert bump.t_end_s == pytest.approx(3.8, abs=0.02)
    assert clamp.t_start_s == pytest.approx(7.0, abs=0.02)
    assert clamp.t_end_s == pytest.approx(9.0, abs=0.05)
    assert bump.peak_force_N == pytest.approx(np.hypot(25, 30), rel=0.03)
    assert clamp.peak_force_N == pytest.approx(40.0, rel=0.03)
    for e in evs:
        assert set(e.layouts) == {"joints", "base"}
        assert e.false_alarm_probability < 1e-6
        assert e.peak_force_by_layout["joints"] == pytest.approx(e.peak_force_N, rel=0.1)
    # the true contact links: the EE force acts through joint 7's axis (so joint 7 is silent)
    # and the clamp's through the axes of joints 3 and 4, yet the candidate search finds them
    assert bump.link_hint == "arm_ee_link"
    assert clamp.link_hint == "arm_4_link"
    # the base line of action passes near the contact link's origin
    line = clamp.link_hint_detail["base"]
    assert line["distance_m"] < 0.02


def test_wrong_noise_makes_the_filter_inconsistent(tmp_path):
    """A cell file claiming 5x less joint noise than the sensor has: NIS far above m, flagged."""
    cfg = replace(noisy_config(duration_s=6.0, seed=2), contacts=())
    _write(cfg, tmp_path / "n.mcap")
    good = analyze(tmp_path / "n.mcap", _cell())
    assert good.events.consistency["joints"].consistent
    wrong = replace(_cell(), filter=FilterConfig(joints=LayoutNoiseConfig(noise_std=(0.01,))))
    a = analyze(tmp_path / "n.mcap", wrong)
    c = a.events.consistency["joints"]
    assert not c.consistent and c.nis_mean > 3 * c.dof
    assert any(f.id == "filter.joints.inconsistent" for f in a.findings)


def test_detectability_formula_known_answer():
    """Without bias adaptation (tau = inf), one channel, H = 1, sigma = 1, n samples: F_min =
    sqrt(lambda0 / n); lambda0 for chi2_1 at gamma = 7.9^2... a worked
    number: at 1 kHz and one false alarm per 8 h, alpha = 3.5e-8 and a single-sample scalar test
    at P_D = 0.99 needs about 7.9 sigma."""
    from scipy.stats import chi2

    alpha = 1 / (8 * 3600 * 1000)
    assert alpha == pytest.approx(3.5e-8, rel=0.01)
    gamma = chi2.isf(alpha, 1)
    f = detectability.force_detectability(
        np.ones((1, 1)), np.ones(1), np.array([np.inf]), DT, (1,), np.array([gamma]), 0.99, 1.0
    )
    assert f[0] == pytest.approx(7.9, abs=0.1)
    # n samples divide the variance by n
    f100 = detectability.force_detectability(
        np.ones((1, 1)), np.ones(1), np.array([np.inf]), DT, (100,), np.array([gamma]), 0.99, 1.0
    )
    assert f100[0] == pytest.approx(f[0] / 10, rel=1e-9)


def test_bias_time_constant_matches_the_filter():
    """The steady-state bias gain of the Kalman filter gives the time constant used above."""
    from ftaudit import kalman

    R, q = np.array([0.0025]), np.array([4e-6])
    M = 20000
    p = kalman.FilterParams(
        R=R,
        q_b=q,
        q_d=np.zeros(1),
        q_e=np.ones(1),
        p0_b=np.ones(1),
        p0_d=np.zeros(1),
        p0_e=np.ones(1),
        b0=np.zeros(1),
    )
    run = kalman.run_filter(np.zeros((M, 1)), np.zeros(M, bool), np.ones(M, bool), DT, p)
    pred = run.var_b[-2, 0] + q[0] * DT
    K = pred / (pred + R[0])
    tau = detectability.bias_time_constant(R, q, DT)[0]
    assert tau == pytest.approx(-DT / np.log1p(-K), rel=1e-6)


def test_bias_time_constant_of_a_bias_that_follows_at_once():
    """A random walk far above the white noise (a noise figure at its placeholder): the gain is
    1 to rounding, the time constant 0 or a fraction of a sample, never NaN; a zero random walk
    never absorbs a step."""
    with np.errstate(all="raise"):
        tau = detectability.bias_time_constant(
            np.array([1e-18, 1e-18, 0.0025, 0.0025]), np.array([5e-4, 1.0, 0.0, 4e-6]), DT
        )
    assert np.all(tau[:2] >= 0) and np.all(tau[:2] < DT)
    assert tau[2] == np.inf and 0.5 < tau[3] < 5.0


def test_a_pass_too_broken_up_for_the_random_walk_keeps_the_previous_noise():
    """Samples whose 0.5 s blocks are never 90 % valid do not measure the random walk: the
    previous pass's figure stands rather than the floor (1e-3 of sigma); the white noise, which
    10 ms blocks still measure, is the samples' own; with nothing valid both are the
    previous pass's."""
    rng = np.random.default_rng(8)
    M = 20000
    z = rng.normal(0.0, 0.1, (M, 2)) + np.cumsum(rng.normal(0.0, 0.002, (M, 2)), axis=0)
    valid = np.ones(M, dtype=bool)
    given, fcfg = LayoutNoiseConfig(), FilterConfig()
    whole = detect.noise_model(z, valid, DT, given, fcfg)
    broken = valid.copy()
    for k in range(0, M, 400):
        broken[k : k + 100] = False
    alone = detect.noise_model(z, broken, DT, given, fcfg)
    kept = detect.noise_model(z, broken, DT, given, fcfg, previous=whole)
    assert np.allclose(alone.bias_rw, 1e-3 * alone.sigma)
    assert np.array_equal(kept.bias_rw, whole.bias_rw)
    assert np.all(whole.bias_rw > 10 * alone.bias_rw)
    assert np.array_equal(kept.sigma, alone.sigma) and np.allclose(kept.sigma, 0.1, rtol=0.1)
    none = detect.noise_model(z, np.zeros(M, dtype=bool), DT, given, fcfg, previous=whole)
    assert np.array_equal(none.sigma, whole.sigma) and np.array_equal(none.bias_rw, whole.bias_rw)


def test_window_statistic_equals_the_plain_sum():
    """The cumulative-sum statistic equals the window sums written out, invalid samples too."""
    rng = np.random.default_rng(3)
    w = rng.normal(size=(300, 4))
    valid = rng.random(300) > 0.1
    w[~valid] = 0.0
    C, cv = detect.cumulative(w, valid)
    for n in (1, 5, 37):
        T = detect.window_statistic(C, cv, n)
        for k in range(300):
            lo = max(0, k + 1 - n)
            cnt = valid[lo : k + 1].sum()
            want = np.sum(w[lo : k + 1].sum(axis=0) ** 2) / cnt if cnt >= max(1, n // 2) else 0.0
            assert T[k] == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_persistent_payload_is_told_from_bias_by_pose_change(tmp_path):
    """A 1 kg payload the model does not know (a constant 9.81 N down at the EE for the whole
    log): at one pose it would look like bias; across poses it is identified (within 3 sigma
    of its covariance and 1 % of 9.81 N) and reported, no event is claimed for it, the filters
    say that their bias no longer explains the residual (inconsistent), and the F/T clock
    offset is not pulled by it (within 0.2 ms of 2 ms; before the offset search fitted the load
    as a nuisance it came out at -7.4 ms)."""
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    cfg = replace(noisy_config(duration_s=40.0, seed=13), contacts=())
    load = sim.Contact(robot.ee_frame, 0.0, 40.0, (0.0, 0.0, -9.81), profile=sim.Profile.STEP)
    _write(replace(cfg, contacts=(load,)), tmp_path / "payload.mcap")
    a = analyze(tmp_path / "payload.mcap", _cell())
    L = a.events.static_load
    assert L is not None and L.significant
    err = L.wrench[:3] - np.array([0.0, 0.0, -9.81])
    assert np.all(np.abs(err) < 3 * np.sqrt(np.diag(L.cov)[:3]) + 1e-3)
    assert abs(L.wrench[2] + 9.81) < 0.0981
    assert L.identifiable and L.plausible and L.reported and L.variation.min() > 0.01
    assert a.events.events == ()
    assert any(f.id == "filter.static_load" for f in a.findings)
    assert not any(c.consistent for c in a.events.consistency.values())
    assert a.base_grid is not None
    assert a.base_grid.offset.applied_s == pytest.approx(0.002, abs=2e-4)


@pytest.mark.parametrize("layout", ["both", "base"])
def test_no_persistent_load_claimed_without_one(tmp_path, layout):
    """No payload: the load test stays below its level (P(false) = 1e-6), with contacts in the
    log and with the base sensor alone, where the wrench is only partly identifiable (f and mu
    are collinear with the biases except through p(t) x f)."""
    cfg = noisy_config(duration_s=8.0, seed=21, joints_present=layout == "both")
    _write(cfg, tmp_path / "n.mcap")
    a = analyze(tmp_path / "n.mcap", _cell())
    L = a.events.static_load
    assert L is not None and not L.significant and L.identifiable
    assert not [f for f in a.findings if f.id.startswith("filter.static_load")]
    assert len(a.events.events) == 2


def test_no_load_is_told_at_a_single_pose(tmp_path):
    """A log at rest (one pose): a wrench and the sensor biases are one, so no direction of
    the load is identifiable (its effect changes by < 1e-12 of itself) and no load is reported
    (before, simulated Panda logs at rest gave up to 112 kN); a finding says so instead."""
    cfg = replace(noisy_config(seed=3, robot="panda", static=True, duration_s=6.0), contacts=())
    _write(cfg, tmp_path / "rest.mcap")
    a = analyze(tmp_path / "rest.mcap", CellConfig(robot=RobotConfig(name="panda")))
    L = a.events.static_load
    assert L is not None and not L.identifiable and not L.reported
    assert L.variation.max() < 1e-9 and np.all(L.wrench == 0)
    ids = [f.id for f in a.findings]
    assert "filter.static_load_unidentifiable" in ids and "filter.static_load" not in ids


def test_a_load_beyond_the_arm_weight_is_not_reported(tmp_path):
    """A constant EE force of twice the lwa4d's weight (2 x 117 N) over a moving log is
    identifiable but beyond any payload the arm is rated for: not reported as a load; a
    finding names the fitted force and the arm's weight."""
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    weight = sum(i.mass for i in robot.pin_model.inertias[1:]) * load.G0
    cfg = replace(noisy_config(duration_s=10.0, seed=13), contacts=())
    push = sim.Contact(robot.ee_frame, 0.0, 10.0, (0.0, 0.0, -2 * weight), profile=sim.Profile.STEP)
    _write(replace(cfg, contacts=(push,)), tmp_path / "push.mcap")
    a = analyze(tmp_path / "push.mcap", _cell())
    L = a.events.static_load
    assert L is not None and L.identifiable and L.significant and not L.plausible
    assert not L.reported and L.weight_N == pytest.approx(weight)
    assert abs(np.linalg.norm(L.wrench[:3]) - 2 * weight) < 0.05 * weight
    found = {f.id: f.message for f in a.findings}
    assert "filter.static_load" not in found
    assert f"own weight ({weight:.0f} N" in found["filter.static_load_implausible"]


def _ma_innovations(rng: np.random.Generator, M: int, theta: float) -> np.ndarray:
    """Two layouts' innovations (3 + 2 channels) sharing a coloured part: an MA(1) process
    ``e_t + theta e_{t-1}`` of one common source in every channel, plus unit white noise (no
    direction quieter than the filter's unit variance)."""
    e = rng.standard_normal(M + 1)
    common = e[1:] + theta * e[:-1]
    return 0.8 * common[:, None] + rng.standard_normal((M, 5))


def test_window_covariance_known_answer():
    """An MA(1) common part: Gamma(0) = 0.64 (1 + theta^2) + 1 on the diagonal and 0.64 (1 +
    theta^2) off it, Gamma(1) = 0.64 theta everywhere; P_n = Gamma(0) + 2 (n - 1) / n Gamma(1),
    estimated within 0.03 from 262 k of the 400 k samples (COV_SAMPLES), the FFT path equal to
    the plain lag sums."""
    rng = np.random.default_rng(5)
    theta, M = 0.9, 400_000
    w = _ma_innovations(rng, M, theta)
    ok = np.ones(M, dtype=bool)
    C, _ = detect.cumulative(w, ok)
    parts = [C[:, :3], C[:, 3:]]
    gamma, blocks, dropped = whitening.autocovariance(parts, ok, 5)
    ref, _, _ = whitening.autocovariance(parts, ok, 5, reference=True)
    np.testing.assert_allclose(gamma, ref, rtol=1e-9, atol=1e-12)
    assert blocks == min(M, whitening.COV_SAMPLES) // whitening.COV_BLOCK and dropped == 0
    g0 = np.full((5, 5), 0.64 * (1 + theta**2)) + np.eye(5)
    g1 = np.full((5, 5), 0.64 * theta)
    np.testing.assert_allclose(gamma[0], g0, atol=0.03)
    np.testing.assert_allclose(gamma[1], g1, atol=0.03)
    assert np.abs(gamma[2:]).max() < 0.02
    for n in (1, 5, 100):
        want = g0 + 2 * (n - 1) / n * g1
        np.testing.assert_allclose(whitening.window_covariance(gamma, n), want, atol=0.06)


def _compiled_and_reference(
    Cj: np.ndarray,
    Cb: np.ndarray,
    cv: np.ndarray,
    th: detect.Thresholds,
    cov: whitening.WindowCovariance,
) -> tuple[list[detect.Detection], list[detect.Detection]]:
    """The compiled detection of the joint, base and fused detectors against detect_reference
    per detector: the same detections and maxima (returned: compiled, reference)."""
    C = {
        "joints": detect.Cumulative((Cj,), cv),
        "base": detect.Cumulative((Cb,), cv),
        "fused": detect.Cumulative((Cj, Cb), cv),
    }
    found, stat = detect.detect(C, th, cov)
    want: list[detect.Detection] = []
    for name, Cn in {"joints": Cj, "base": Cb, "fused": np.hstack([Cj, Cb])}.items():
        d, s = detect.detect_reference(name, Cn, cv, th, cov)
        want += d
        np.testing.assert_allclose(stat[name], s, rtol=1e-9, atol=1e-12)
    assert len(found) == len(want)
    for x, y in zip(found, want, strict=True):
        assert (x.detector, x.start, x.end, x.window) == (y.detector, y.start, y.end, y.window)
        assert x.peak_T == pytest.approx(y.peak_T, rel=1e-9)
    return found, want


def _two_layout_sums(
    w: np.ndarray, ok: np.ndarray, dof: dict[str, int]
) -> tuple[detect.Thresholds, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The thresholds of ``dof`` and the cumulative sums of the joint columns (the first
    ``dof["joints"]``), the base columns and both, with the valid counts."""
    th = detect.thresholds(dof, RATE, DetectionConfig().windows_s, DetectionConfig())
    Cj, cv = detect.cumulative(w[:, : dof["joints"]], ok)
    Cb, _ = detect.cumulative(w[:, dof["joints"] :], ok)
    return th, Cj, Cb, np.hstack([Cj, Cb]), cv


def test_whitened_statistic_is_chi_square_and_the_kernel_equals_the_reference():
    """On correlated innovations without contact the whitened window statistic has mean m in
    every window (the white form gives the fused sums' mean 1 + 0.64 (1 + 0.9)^2 5 = 12.6 per
    channel at long windows), and the compiled detection equals detect_reference per detector."""
    rng = np.random.default_rng(8)
    M = 60_000
    w = _ma_innovations(rng, M, 0.9)
    w[20_000:20_300] += 2.0  # a contact
    ok = np.ones(M, dtype=bool)
    dof = {"joints": 3, "base": 2, "fused": 5}
    th, Cj, Cb, Cf, cv = _two_layout_sums(w, ok, dof)
    quiet = ok.copy()
    quiet[19_000:22_000] = False
    cov = detect.innovation_covariance([Cj, Cb], quiet, 5, dof, th)
    for i, n in enumerate(th.windows):
        S = (Cf[n:] - Cf[:-n])[quiet[n - 1 :]]
        for d, sl in detect.detector_channels(dof).items():
            T = np.sum((S[:, sl] @ cov.whiten[d][i].T) ** 2, axis=1) / n
            # the mean of T / m over S.size / n independent windows: std sqrt(2 / (m windows))
            tol = 4 * np.sqrt(2 / (dof[d] * S.shape[0] / n)) + 0.03
            assert T.mean() / dof[d] == pytest.approx(1.0, abs=tol), (d, n)
    found, _ = _compiled_and_reference(Cj, Cb, cv, th, cov)
    assert len(found) >= 3
    # every detection is the contact's
    assert all(19_500 < x.start < 20_400 for x in found)


def _pose_innovations(
    rng: np.random.Generator, M: int, n: int
) -> tuple[np.ndarray, whitening.PoseInertia]:
    """Unit white noise in 4 channels (2 + 2) plus the acceleration noise of 2 joints (white
    velocity noise through a 21-sample cubic derivative filter) reaching them through inertial
    directions that turn with the pose (a full turn in 40 blocks of n samples)."""
    d = numerics.savgol_coeffs(21, 3, 1, 1.0)
    nv = rng.standard_normal((M + d.size, 2))
    eps = np.stack([np.convolve(nv[:, i], d, mode="valid")[:M] for i in range(2)], axis=1)
    eps /= eps.std()
    nb = -(-M // n)
    th = 2 * np.pi * np.arange(nb) / 40
    A = 3.0 * np.stack(
        [
            np.stack([np.cos(th), 0.5 + 0 * th], 1),
            np.stack([np.sin(th), 1.0 + 0 * th], 1),
            np.stack([np.cos(th), 0.3 + 0 * th], 1),
            np.stack([0.2 + 0 * th, np.sin(th)], 1),
        ],
        axis=1,
    )  # (nb, 4, 2)
    x = rng.standard_normal((M, 4)) + np.einsum("kci,ki->kc", np.repeat(A, n, axis=0)[:M], eps)
    acf = np.array([float(d[: d.size - j] @ d[j:]) for j in range(d.size)])
    return x, whitening.PoseInertia(n, A, acf / acf[0])


def test_per_pose_whiteners_give_each_pose_its_own_detectability():
    """force_detectability and worst_direction_mdf with a whitener per sample (N, W, m, m)
    equal the same calls sample by sample with that sample's (W, m, m)."""
    rng = np.random.default_rng(22)
    N, m, windows = 5, 3, (5, 20, 100)
    H = rng.normal(size=(N, m, 3))
    sigma = np.array([0.1, 0.2, 0.05])
    tau = np.array([0.5, np.inf, 2.0])
    gamma = np.array([40.0, 38.0, 36.0])
    W = np.eye(m) + 0.3 * rng.normal(size=(N, len(windows), m, m))
    u = np.array([0.6, 0.0, 0.8])
    found = {}
    for fn, Hx in (
        (detectability.force_detectability, H @ u),
        (detectability.worst_direction_mdf, H),
    ):
        each = [
            fn(Hx[k : k + 1], sigma, tau, DT, windows, gamma, 0.99, 0.2, W[k])[0] for k in range(N)
        ]
        found[fn] = fn(Hx, sigma, tau, DT, windows, gamma, 0.99, 0.2, W)
        np.testing.assert_allclose(found[fn], each, rtol=1e-12)
    each, got = found.values()
    assert np.all(got >= each * (1 - 1e-12))  # the worst direction is at least as hard


def test_the_covariance_along_the_pose_makes_every_pose_chi_square():
    """Acceleration noise through inertial directions that turn with the pose: the measured
    (pose-averaged) covariance whitens the 5-sample window sums to a mean T/m far from 1 at
    some poses, the covariance along the pose to 1 at every pose (eighths of the turn), and
    the compiled detection with it equals detect_reference per detector."""
    rng = np.random.default_rng(21)
    M, n = 240_000, 200
    w, pose = _pose_innovations(rng, M, n)
    ok = np.ones(M, dtype=bool)
    dof = {"joints": 2, "base": 2, "fused": 4}
    th, Cj, Cb, Cf, cv = _two_layout_sums(w, ok, dof)
    chans = detect.detector_channels(dof)
    cov = detect.innovation_covariance([Cj, Cb], ok, 21, dof, th)
    ones = (100, np.ones((-(-M // 100), 2)))
    local = whitening.along_the_pose(cov, pose, np.ones(4), [ones, ones], ok, chans)
    assert local.local is not None and local.local_block == n
    i, k = 0, th.windows[0]
    S = Cf[k:] - Cf[:-k]
    mid = (np.arange(k - 1, M) - (k - 1) // 2) // n
    eighth = (mid % 40) // 5
    for d, sl in chans.items():
        Tg = np.sum((S[:, sl] @ cov.whiten[d][i].T) ** 2, axis=1) / k / dof[d]
        Wl = local.local[d][np.minimum(mid, local.local[d].shape[0] - 1), i]
        Tl = np.einsum("kij,kj->ki", Wl, S[:, sl])
        Tl = np.sum(Tl**2, axis=1) / k / dof[d]
        off_global = max(abs(Tg[eighth == j].mean() - 1) for j in range(8))
        off_local = max(abs(Tl[eighth == j].mean() - 1) for j in range(8))
        assert off_local < 0.05, (d, off_local)
        if d != "base":  # the base's two directions change too little with this pose
            assert off_global > 3 * off_local and off_global > 0.12, (d, off_global)
    _compiled_and_reference(Cj, Cb, cv, th, local)


def test_the_detectability_uses_the_tested_covariance():
    """A window covariance of 4 I (innovations twice as noisy as the filter says) doubles the
    minimum detectable force; the identity leaves it as the white form gives it."""
    H = np.array([[1.0, 0.5]])
    sigma, tau = np.ones(2), np.full(2, np.inf)
    gamma = np.array([30.0, 30.0])
    plain = detectability.force_detectability(H, sigma, tau, DT, (5, 20), gamma, 0.99, 1.0)
    eye = np.broadcast_to(np.eye(2), (2, 2, 2))
    same = detectability.force_detectability(H, sigma, tau, DT, (5, 20), gamma, 0.99, 1.0, eye)
    half = detectability.force_detectability(H, sigma, tau, DT, (5, 20), gamma, 0.99, 1.0, eye / 2)
    assert same[0] == pytest.approx(plain[0], rel=1e-12)
    assert half[0] == pytest.approx(2 * plain[0], rel=1e-12)
    P, W = whitening.whitener(4 * np.eye(2))
    np.testing.assert_allclose(W, np.eye(2) / 2)
    # a covariance below the filter's unit variance is raised to it
    P, W = whitening.whitener(np.diag([0.25, 4.0]))
    np.testing.assert_allclose(P, np.diag([1.0, 4.0]), atol=1e-12)


def test_local_scale_follows_the_noise_and_ignores_a_contact():
    """White noise whose std is 2 in the last third of the log: rho 1 then 2, a step of 50
    sigma (a contact) leaves it at 1; the compiled block sums equal numpy's, and the rescaled
    sums (compiled and numpy) equal the innovations divided by rho and summed."""
    rng = np.random.default_rng(2)
    M = 30_000
    z = rng.standard_normal((M, 2))
    z[20_000:] *= 2.0
    z[5_000:8_000, 0] += 50.0
    ok = np.ones(M, dtype=bool)
    n, rho = whitening.local_scale(z, ok, 51, DT)
    assert n == 100 and rho.shape == (300, 2)
    # a running median of 11 blocks of 100 differences: about 4 % scatter of its own
    # (relative to the median block, which the noisier third pulls up by a few %)
    low, high = np.median(rho[10:190], axis=0), np.median(rho[210:290], axis=0)
    np.testing.assert_allclose(low, 1.0, atol=0.05)
    np.testing.assert_allclose(high / low, 2.0, rtol=0.05)
    assert np.abs(rho[10:190] / low - 1.0).max() < 0.15
    assert rho[50:80, 0].max() < 1.15 * low[0]  # the contact's level is not noise
    ref_n, ref = whitening.local_scale(z, ok, 51, DT, reference=True)
    assert ref_n == n
    np.testing.assert_allclose(rho, ref, rtol=1e-12)
    C, _ = detect.cumulative(z, ok)
    want, _ = detect.cumulative(z / whitening.expand(rho, n, M), ok)
    np.testing.assert_allclose(whitening.rescaled(C, n, rho), want, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(whitening.rescaled(C, n, rho, reference=True), want, atol=1e-8)
    whitening.rescaled(C, n, rho, in_place=True)
    np.testing.assert_allclose(C, want, rtol=1e-9, atol=1e-8)
