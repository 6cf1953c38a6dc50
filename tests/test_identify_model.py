"""Identification of the whole arm's inertial parameters (full mode) on simulated logs
whose robot differs from the model the log records: the simulator's perturbations and truth
files, the regressor identity, the base parameters, held-out residuals against the sensor noise
for several seeds, joints against base, the unidentifiable warning, and the CLI (identify, then
analyze --model)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import dynamics, identify, model
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.config import CellConfig
from ftaudit.identify import passes
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

runner = CliRunner()


def _cfg(seed: int, **kw: object) -> sim.SimConfig:
    return sim.SimConfig(
        duration_s=float(kw.pop("duration_s", 20.0)),  # type: ignore[arg-type]
        seed=seed,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
        **kw,  # type: ignore[arg-type]
    )


def test_perturbed_simulation_knows_its_truth(tmp_path):
    """Each body's mass is off by exactly +-20 %, its COM moved by 2 cm, the payload added to the
    EE's body; the motion is that of the unperturbed log of the same seed; the clean readings
    are the truth model's RNEA; the truth URDF loads back to the same parameters; the recorded
    URDF is the nominal one."""
    payload = sim.parse_payload("1.5:0.01,-0.02,0.05")
    cfg = _cfg(4, duration_s=2.0, perturb_mass=0.2, perturb_com=0.02, payload=payload)
    res = sim.simulate(cfg)
    plain = sim.simulate(_cfg(4, duration_s=2.0))
    np.testing.assert_array_equal(res.truth.q, plain.truth.q)
    nominal = model.load_robot(model.RobotSpec(name="lwa4d"))
    pi0, pi = res.truth.nominal_parameters, res.truth.body_parameters
    np.testing.assert_allclose(pi0, model.body_parameters(nominal))
    ee = nominal.joint_names.index(dynamics.ee_joint_name(nominal))
    load = dynamics.payload_parameters(nominal, payload.mass, payload.com, payload.inertia)
    for k in range(nominal.dof):
        body = pi[k] - (load if k == ee else 0.0)
        m0, c0, _ = dynamics.body_from_parameters(pi0[k])
        m, c, _ = dynamics.body_from_parameters(body)
        assert abs(m / m0 - 1.0) == pytest.approx(0.2)
        assert np.linalg.norm(c - c0) == pytest.approx(0.02)
        assert dynamics.physically_consistent(pi[k])
    e = dynamics.expected_wrenches(res.robot, res.truth.q, res.truth.v, res.truth.a)
    np.testing.assert_allclose(e.tau, res.truth.tau_clean, atol=1e-9)
    path = tmp_path / "p.mcap"
    sim.write_simulation(res, path, LogFormat.ROS2_MCAP, cfg)
    truth = np.load(str(path) + ".truth.npz")
    np.testing.assert_allclose(truth["body_parameters"], pi)
    back = model.load_robot(model.RobotSpec(urdf_path=tmp_path / "p.mcap.truth.urdf"))
    np.testing.assert_allclose(model.body_parameters(back), pi, atol=1e-8)
    assert res.robot_description == nominal.urdf
    same = sim.simulate(_cfg(9, duration_s=0.1, perturb_mass=0.2, perturb_com=0.02,
                             payload=payload, perturb_seed=4))  # fmt: skip
    np.testing.assert_array_equal(same.truth.body_parameters, pi)  # one robot, another motion
    meta = json.loads((tmp_path / "p.mcap.truth.json").read_text())
    assert meta["perturb_mass"] == 0.2 and meta["perturb_com"] == 0.02


def test_cli_simulate_perturbs(tmp_path):
    out = tmp_path / "s.mcap"
    args = ["simulate", str(out), "--duration", "1", "--seed", "3", "--no-contacts", "-q"]
    r = runner.invoke(app, [*args, "--perturb-mass", "0.2", "--perturb-com", "0.02"])
    assert r.exit_code == 0, r.output
    truth = np.load(str(out) + ".truth.npz")
    assert (
        np.abs(truth["body_parameters"][:, 0] / truth["nominal_parameters"][:, 0] - 1).min() > 0.19
    )
    r = runner.invoke(app, [*args, "--perturb-mass", "1.5"])
    assert r.exit_code == 2 and "perturb_mass" in r.stderr


PAYLOAD = sim.parse_payload("1.5:0.01,-0.02,0.05")
WHITE = np.r_[
    [sim.REALISTIC_JOINT_NOISE.white] * 7,
    [sim.REALISTIC_FORCE_NOISE.white] * 3,
    [sim.REALISTIC_MOMENT_NOISE.white] * 3,
]


def _perturbed_log(tmp_path, seed: int, **kw: object):
    """A log of the LWA 4D whose links are 20 % heavier or lighter and whose COMs are 2 cm off
    the recorded URDF's, carrying an unknown 1.5 kg load."""
    cfg = _cfg(seed, perturb_mass=0.2, perturb_com=0.02, payload=PAYLOAD, **kw)
    result = sim.simulate(cfg)
    path = tmp_path / f"perturbed{seed}.mcap"
    sim.write_simulation(result, path, LogFormat.ROS2_MCAP, cfg)
    return path, result


def _model_error(robot, pi, truth) -> np.ndarray:
    """RMS per channel (7 joints, 6 base) of a model's prediction minus the simulator's clean
    contact-free readings along the true motion, each channel's mean removed (a constant is an
    offset)."""
    x = dynamics.expected_wrenches(model.with_body_parameters(robot, pi), truth.q, truth.v, truth.a)
    d = np.hstack(
        [x.tau - truth.tau_clean + truth.tau_ext, x.base - truth.base_clean + truth.base_ext]
    )
    return np.sqrt(np.mean((d - d.mean(axis=0)) ** 2, axis=0))


def test_body_regressor_times_parameters_is_the_rnea():
    """Y pi equals the RNEA (joint torques and base wrench, non-identity sensor pose, with a
    payload merged) to 1e-9 relative at random states."""
    pose = np.eye(4)
    pose[:3, 3] = (0.02, -0.01, 0.08)
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    robot = model.load_robot(model.RobotSpec(name="lwa4d", sensor_pose=pose, payload=PAYLOAD))
    rng = np.random.default_rng(11)
    q, v, a = rng.uniform(-1.5, 1.5, (30, 7)), rng.normal(size=(30, 7)), rng.normal(size=(30, 7))
    Y_tau, Y_base = dynamics.body_regressor(robot, q, v, a)
    e = dynamics.expected_wrenches(robot, q, v, a)
    pi = model.body_parameters(robot).ravel()
    for Y, x in ((Y_tau, e.tau), (Y_base, e.base)):
        assert np.abs(Y @ pi - x).max() <= 1e-9 * np.abs(x).max()


def test_base_parameters_reproduce_the_regressor():
    """W pi = W_B (T pi) at states the QR never saw, for any pi; link 1's parameters other than
    its inertia about the vertical axis do not reach joint torque sensors at all; the base
    sensor identifies every combination the two layouts together do (Ayusawa et al. 2014)."""
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    sig = {"joints": np.full(7, 0.05), "base": np.r_[[0.3] * 3, [0.02] * 3]}
    st = {
        lay: identify.structure(robot, lay, sig)
        for lay in (("joints",), ("base",), ("joints", "base"))
    }
    rng = np.random.default_rng(12)
    q, v, a = rng.uniform(-2, 2, (50, 7)), rng.normal(size=(50, 7)), rng.normal(size=(50, 7))
    Y_tau, Y_base = dynamics.body_regressor(robot, q, v, a)
    pi = rng.normal(size=70) * np.tile(identify.BODY_SCALE, 7)
    for lay, Y in ((("joints",), Y_tau), (("base",), Y_base)):
        Yc = Y - Y.mean(axis=0)  # offsets projected out
        s = st[lay]
        np.testing.assert_allclose(
            Yc[:, :, s.B] @ (s.T @ pi), Yc @ pi, atol=1e-8 * np.abs(Yc @ pi).max()
        )
    joints_blind = {
        n for j, n in enumerate(st[("joints",)].names) if not st[("joints",)].T[:, j].any()
    }
    assert {f"arm_1_link.{p}" for p in identify.PARAMETERS if p != "Izz"} <= joints_blind
    assert st[("base",)].B.size == st[("joints", "base")].B.size > st[("joints",)].B.size


def _figures(label: str, est: identify.ModelEstimate) -> str:
    """The before/after held-out figures of an estimate against the simulated white noise."""
    white = {7: WHITE[:7], 6: WHITE[7:]}.get(len(est.checks), WHITE)
    rows = [
        f"{label}: {est.method}, {len(est.base)} base parameters "
        f"({len(est.not_excited)} not excited), condition {est.condition:.3g}"
    ]
    for c, w in zip(est.checks, white, strict=True):
        rows.append(
            f"  {c.channel:<12} held-out RMS {c.before:9.4g} -> {c.after:8.4g} {c.unit:<4}"
            f" (white {w:.3g}: {c.before / w:7.2f}x -> {c.after / w:.3f}x)"
        )
    return "\n".join(rows)


CONTACTS = (
    sim.Contact("arm_ee_link", 8.0, 0.5, (0.0, 25.0, -30.0)),
    sim.Contact("arm_4_link", 14.0, 2.0, (40.0, 0.0, 0.0), profile=sim.Profile.CLAMP),
)


@pytest.mark.parametrize(
    ("seed", "contacts"), [(1, ()), (2, CONTACTS), pytest.param(3, (), marks=pytest.mark.slow)]
)
def test_identified_model_brings_heldout_residuals_to_the_sensor_noise(tmp_path, seed, contacts):
    """Issue 8's bound: the identified model brings the held-out residual RMS (5 contiguous
    folds) of every channel within 1.2x the simulated white noise, from up to ~100x before. And
    against the simulator's truth: the identified model's error on the clean readings (true
    motion, offsets removed) is below the sensor noise on every channel. With contacts (a bump
    on the EE, a 2 s clamp on link 4) only samples outside the filter's events are used."""
    path, result = _perturbed_log(tmp_path, seed, contacts=contacts)
    est, nominal = passes.identify_model([path], CellConfig())
    print(_figures(f"seed {seed}, joints+base, {len(contacts)} contacts", est))
    active = int(result.truth.contact_active.sum())
    assert est.samples <= result.truth.t_ns.size - active
    after = np.array([c.after for c in est.checks])
    before = np.array([c.before for c in est.checks])
    assert np.all(after <= 1.2 * WHITE), after / WHITE
    assert np.max(before / WHITE) > 10.0  # the model was wrong to begin with
    err = _model_error(nominal, est.pi, result.truth)
    err0 = _model_error(nominal, model.body_parameters(nominal), result.truth)
    print(f"  model error vs truth / white: {np.round(err / WHITE, 3)} (given model "
          f"{np.round(err0 / WHITE, 1)})")  # fmt: skip
    assert np.all(err < WHITE), err / WHITE
    assert all(dynamics.physically_consistent(p) for p in est.pi)


def test_joint_and_base_identification_agree(tmp_path):
    """On the same log, the model identified from the joint torque sensors alone and the one
    from the base F/T sensor alone predict the same joint torques (their difference below the
    joint sensors' noise), though the base-only fit never saw a joint torque; each reaches its
    own sensors' noise on held-out data."""
    path, result = _perturbed_log(tmp_path, 4)
    a = analyze(path, CellConfig(), keep_motion=True)
    nominal = a.robot
    est = {lay: identify.identify_model([a], (lay,)) for lay in ("joints", "base")}
    for lay, e in est.items():
        print(_figures(f"seed 4, {lay} only (one pass)", e))
    pred = {}
    for lay, e in est.items():
        x = dynamics.expected_wrenches(model.with_body_parameters(nominal, e.pi), result.truth.q,
                                       result.truth.v, result.truth.a)  # fmt: skip
        pred[lay] = x.tau - x.tau.mean(axis=0)
    diff = np.sqrt(np.mean((pred["joints"] - pred["base"]) ** 2, axis=0))
    print(f"  joints-only vs base-only joint torques, RMS / white: {np.round(diff / WHITE[:7], 3)}")
    assert np.all(diff < WHITE[:7]), diff
    err = _model_error(nominal, est["base"].pi, result.truth)[:7]
    assert np.all(err < WHITE[:7]), err / WHITE[:7]
    assert np.all(np.array([c.after for c in est["joints"].checks]) <= 1.2 * WHITE[:7])
    assert np.all(np.array([c.after for c in est["base"].checks]) <= 1.2 * WHITE[7:])


def test_a_static_log_is_refused_naming_the_combinations(tmp_path):
    """At rest only gravity acts: no combination of inertia parameters is excited, so identify
    writes no model: exit 5, one line naming the inertia combinations and the motion to record,
    nothing in the output folder; identify_model itself still returns the estimate with the
    unidentifiable warning."""
    path, _ = _perturbed_log(tmp_path, 5, duration_s=6.0, static=True)
    out = tmp_path / "m"
    r = runner.invoke(app, ["identify", str(path), "-o", str(out), "-q"])
    assert r.exit_code == 5, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no model written" in lines[0] and "Traceback" not in r.output
    assert "record a motion that moves every joint" in lines[0]
    assert not out.exists() or not any(out.iterdir())
    est = identify.identify_model([analyze(path, CellConfig(), keep_motion=True)])
    print(f"static log: {len(est.not_excited)} of {len(est.base)} not excited")
    inertia = [b.name for b in est.base if b.name.split(".")[1].startswith("I")]
    assert inertia and set(inertia) <= set(est.not_excited)
    assert all(n in lines[0] for n in inertia)
    assert est.warnings and identify.refusal(est) is not None


def test_cli_identify_then_analyze_with_the_model(tmp_path):
    """identify writes model.urdf (loads, physically consistent), model.toml and identify.json;
    analyze --model then leaves residuals at the sensor noise where the given URDF left newton
    metres; payload.toml folders keep working (tests/test_identify.py); --friction is refused
    with the reason."""
    path, _ = _perturbed_log(tmp_path, 7, duration_s=12.0)
    out = tmp_path / "model"
    r = runner.invoke(app, ["identify", str(path), "-o", str(out)])
    assert r.exit_code == 0, r.output
    print(r.stdout)
    info = json.loads((out / "identify.json").read_text())
    assert info["mode"] == "model" and len(info["cross_validation"]) == 13
    assert 'urdf = "model.urdf"' in (out / "model.toml").read_text()
    robot = model.load_robot(model.RobotSpec(urdf_path=out / "model.urdf"))
    assert all(dynamics.physically_consistent(p) for p in model.body_parameters(robot))
    rms = {}
    for name, extra in (("plain", []), ("model", ["--model", str(out)])):
        r = runner.invoke(
            app, ["analyze", str(path), "-o", str(tmp_path / f"a_{name}"), "-q", *extra]
        )
        assert r.exit_code == 0, r.output
        s = json.loads((tmp_path / f"a_{name}" / "summary.json").read_text())
        rms[name] = np.r_[s["model_fit"]["joints"]["rms"], s["model_fit"]["base"]["rms"]]
    print(f"analyze RMS / white, given URDF: {np.round(rms['plain'] / WHITE, 2)}")
    print(f"analyze RMS / white, --model:    {np.round(rms['model'] / WHITE, 3)}")
    assert rms["plain"].max() > 10 * WHITE[rms["plain"].argmax()]
    assert np.all(rms["model"] <= 1.2 * WHITE), rms["model"] / WHITE
    r = runner.invoke(app, ["identify", str(path), "--friction", "-o", str(tmp_path / "f")])
    assert r.exit_code == 2 and "gearbox" in r.stderr
    # the reports: identify's own (held-out fit before/after, both figures) and analyze's
    html = (out / "report.html").read_text()
    assert "Model fit before and after, on held-out samples" in html
    assert html.count("data:image/svg+xml;base64,") == 2
    for c in info["cross_validation"]:
        assert f"{c['heldout_rms_after']:.4g}" in html and f"{c['heldout_rms_before']:.4g}" in html
    s = json.loads((tmp_path / "a_model" / "summary.json").read_text())
    im = s["identified_model"]
    assert im["dir"] == str(out) and im["cross_validation"] == info["cross_validation"]
    assert "identified_model" not in json.loads((tmp_path / "a_plain" / "summary.json").read_text())
    analyzed = (tmp_path / "a_model" / "report.html").read_text()
    assert (
        "Identified model" in analyzed
        and "Identified model" not in (tmp_path / "a_plain" / "report.html").read_text()
    )


def test_identify_from_given_segments(tmp_path):
    """--segment: only samples inside the given time ranges are used (not the filter's event
    mask), recorded in identify.json and the report; the held-out fit reaches the noise with a
    2 s clamp left out by the segments; malformed ranges and ranges outside the log get one
    line and their exit codes (2: a bad flag, 5: no data there)."""
    clamp = (sim.Contact("arm_4_link", 6.0, 1.5, (40.0, 0.0, 0.0), profile=sim.Profile.CLAMP),)
    path, result = _perturbed_log(tmp_path, 8, duration_s=14.0, contacts=clamp)
    out = tmp_path / "seg"
    args = ["identify", str(path), "-o", str(out), "--segment", "0.5:5.9", "--segment", "7.6:14"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "samples in 0.5-5.9 s, 7.6-14 s" in r.stdout
    info = json.loads((out / "identify.json").read_text())
    assert info["segments_s"] == [[0.5, 5.9], [7.6, 14.0]]
    t = (result.truth.t_ns - result.truth.t_ns[0]) * 1e-9
    inside = ((t >= 0.5) & (t < 5.9)) | ((t >= 7.6) & (t < 14.0))
    assert 0.9 * inside.sum() <= info["samples"] <= inside.sum()
    assert not (inside & result.truth.contact_active).any()
    after = np.array([c["heldout_rms_after"] for c in info["cross_validation"]])
    print("segments: held-out after / white", np.round(after / WHITE, 3))
    assert np.all(after <= 1.2 * WHITE), after / WHITE
    assert "0.5–5.9 s" in (out / "report.html").read_text()
    for bad, code, words in (("5", 2, "START:END"), ("4:2", 2, "START < END"),
                             ("30:40", 5, "30-40 s")):  # fmt: skip
        r = runner.invoke(app, ["identify", str(path), "-o", str(tmp_path / bad.replace(":", "_")),
                                "--segment", bad])  # fmt: skip
        assert r.exit_code == code, r.output
        assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_consistent_minimum_is_the_constrained_optimum():
    """The barrier method's result for bodies the data push out of physical consistency: every
    body consistent; no consistent point along the way to a random consistent model is better
    (first-order optimality over the convex set); a consistent target is returned as it is;
    a rounding-sized change of the problem moves the result by a rounding-sized amount (the
    fit is reproducible from run to run); an inconsistent start ends at the same minimum."""
    rng = np.random.default_rng(3)
    n_b = 3
    S = np.tile(identify.BODY_SCALE, n_b)
    real = []
    for m in (1.5, 2.0, 0.8):
        inertia = np.diag(rng.uniform(0.01, 0.03, 3))
        real.append(dynamics.dynamic_parameters(m, rng.uniform(-0.1, 0.1, 3), inertia))
    target = np.concatenate(real) / S
    target[4:7] = [-0.5, 0.0, 2.0]  # body 0: Ixx < 0 about the origin (no real body)
    target[20] = -0.3  # body 2: negative mass
    A = rng.normal(size=(60, 10 * n_b))
    H = A.T @ A + 1e-4 * np.eye(10 * n_b)
    g = H @ target
    start = np.concatenate(real) / S
    x = identify.consistent_minimum(H, g, start, S)
    bodies = (S * x).reshape(n_b, 10)
    assert all(dynamics.physically_consistent(b) for b in bodies)
    assert not dynamics.physically_consistent((S * target)[:10])

    def q(y: np.ndarray) -> float:
        return float(0.5 * y @ H @ y - g @ y)

    for _ in range(200):
        other = np.concatenate([
            dynamics.dynamic_parameters(rng.uniform(0.2, 3), rng.uniform(-0.2, 0.2, 3),
                                        np.diag(rng.uniform(0.001, 0.05, 3)))
            for _ in range(n_b)
        ]) / S  # fmt: skip
        for step in (1e-6, 1e-3, 0.1, 1.0):
            assert q(x + step * (other - x)) >= q(x) - 1e-6 * abs(q(x))
    inside = identify.consistent_minimum(H, H @ start, start + 0.01, S)
    np.testing.assert_allclose(inside, start, atol=1e-6)
    nudged = identify.consistent_minimum(H * (1 + 1e-13), g, start, S)
    np.testing.assert_allclose(nudged, x, rtol=0, atol=1e-7 * np.abs(x).max())
    from_outside = identify.consistent_minimum(H, g, target, S)  # an inconsistent start
    np.testing.assert_allclose(from_outside, x, rtol=0, atol=1e-5 * np.abs(x).max())


@pytest.mark.slow
def test_two_logs_of_one_robot(tmp_path):
    """Two 10 s logs of the same perturbed robot (one perturb_seed, two motion seeds), each with
    its own offsets and F/T clock: one model, held-out residuals within 1.2x the noise."""
    paths = []
    for seed in (11, 12):
        cfg = _cfg(seed, duration_s=10.0, perturb_mass=0.2, perturb_com=0.02, payload=PAYLOAD,
                   perturb_seed=11)  # fmt: skip
        paths.append(tmp_path / f"two{seed}.mcap")
        sim.write_simulation(sim.simulate(cfg), paths[-1], LogFormat.ROS2_MCAP, cfg)
    est, _ = passes.identify_model(paths, CellConfig())
    print(_figures("seeds 11+12 (perturb_seed 11), two 10 s logs", est))
    after = np.array([c.after for c in est.checks])
    assert np.all(after <= 1.2 * WHITE), after / WHITE
