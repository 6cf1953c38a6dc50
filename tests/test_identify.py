"""Payload identification (payload mode) on simulated logs whose robot carries a load
the analysis does not know: the regressor identity, physical consistency, the estimate against
the simulator's truth for several seeds, joints against base, the excitation warning on a static
log, and the CLI (identify, then analyze --model)."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from ftaudit import dynamics, identify, model
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.config import CellConfig
from ftaudit.identify import passes
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

PAYLOAD = model.Payload(
    mass=1.5,
    com=np.array([0.01, -0.02, 0.05]),
    inertia=np.array([[0.004, 0.0, 0.0002], [0.0, 0.003, 0.0], [0.0002, 0.0, 0.002]]),
)
WHITE = {"joints": sim.REALISTIC_JOINT_NOISE.white}
BASE_WHITE = np.r_[[sim.REALISTIC_FORCE_NOISE.white] * 3, [sim.REALISTIC_MOMENT_NOISE.white] * 3]
runner = CliRunner()


def _log(tmp_path, seed: int, **kw) -> object:
    cfg = sim.SimConfig(
        duration_s=kw.pop("duration_s", 20.0),
        seed=seed,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
        payload=PAYLOAD,
        **kw,
    )
    path = tmp_path / f"payload{seed}.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return path


def test_regressor_times_parameters_is_the_payloads_rnea():
    """Y pi equals RNEA with the payload merged minus RNEA without it, both layouts, to 1e-9
    relative, at random states (with a non-identity sensor pose)."""
    pose = np.eye(4)
    pose[:3, 3] = (0.02, -0.01, 0.08)
    robot = model.load_robot(model.RobotSpec(name="lwa4d", sensor_pose=pose))
    loaded = model.load_robot(model.RobotSpec(name="lwa4d", sensor_pose=pose, payload=PAYLOAD))
    rng = np.random.default_rng(3)
    q, v, a = rng.uniform(-1.5, 1.5, (40, 7)), rng.normal(size=(40, 7)), rng.normal(size=(40, 7))
    Y_tau, Y_base = dynamics.payload_regressor(robot, q, v, a)
    pi = dynamics.payload_parameters(robot, PAYLOAD.mass, PAYLOAD.com, PAYLOAD.inertia)
    e0, e1 = dynamics.expected_wrenches(robot, q, v, a), dynamics.expected_wrenches(loaded, q, v, a)
    for Y, d in ((Y_tau, e1.tau - e0.tau), (Y_base, e1.base - e0.base)):
        assert np.abs(Y @ pi - d).max() <= 1e-9 * np.abs(d).max()
    m, c, inertia = dynamics.payload_in_ee_frame(robot, pi)
    assert (
        m == pytest.approx(1.5)
        and np.allclose(c, PAYLOAD.com)
        and np.allclose(inertia, PAYLOAD.inertia)
    )


def test_pseudo_inertia_is_pinocchios_and_tells_physical_bodies():
    """dynamics.pseudo_inertia (linear in pi, the consistency refit's constraint) equals
    pinocchio's toPseudoInertia on random real bodies, and is positive definite on them."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        a, b = rng.uniform(0.001, 0.02, 2)
        inertia = R @ np.diag([a, b, rng.uniform(abs(a - b), a + b)]) @ R.T
        pi = dynamics.dynamic_parameters(rng.uniform(0.1, 5), rng.normal(0, 0.1, 3), inertia)
        J = np.asarray(pin.Inertia.FromDynamicParameters(pi).toPseudoInertia().toMatrix())
        np.testing.assert_allclose(dynamics.pseudo_inertia(pi), J, atol=1e-14)
        assert np.linalg.eigvalsh(J).min() > 0 and dynamics.physically_consistent(pi)
    assert not dynamics.physically_consistent(np.r_[-1.0, np.zeros(9)])
    # a point mass (degenerate, the limit of real bodies) is consistent; an inertia that breaks
    # a triangle inequality (Ixx > Iyy + Izz) is not: pi = m, m c, Ixx, Ixy, Iyy, Ixz, Iyz, Izz
    assert dynamics.physically_consistent(np.r_[2.0, np.zeros(9)])
    assert not dynamics.physically_consistent(np.r_[2.0, 0.0, 0.0, 0.0, 1.0, 0, 0.2, 0, 0, 0.2])


CONTACTS = (
    sim.Contact("arm_ee_link", 6.0, 0.3, (0.0, 25.0, -30.0)),
    sim.Contact("arm_4_link", 13.0, 2.0, (40.0, 0.0, 0.0), profile=sim.Profile.CLAMP),
)


@pytest.mark.parametrize(("seed", "contacts"), [(1, ()), (2, CONTACTS)])
def test_payload_recovered_and_residuals_reach_the_sensor_noise(tmp_path, seed, contacts):
    """Mass within 2 %, COM within 5 mm from both layouts, joints alone and
    base alone, which agree with each other within the same bounds; held-out residual RMS after
    identification within 1.2x the simulator's white noise on every channel. Two passes (the
    unknown load had pulled the F/T clock offset to about +10 ms against a true +2 ms); with
    contacts (a bump on the EE, a 2 s clamp on link 4), the second pass uses only the samples
    outside the filter's events."""
    path = _log(tmp_path, seed, contacts=contacts)
    est = {
        lay: passes.identify_payload([path], CellConfig(), lay)
        for lay in (None, ("joints",), ("base",))
    }
    for e in est.values():
        assert e.mass == pytest.approx(PAYLOAD.mass, rel=0.02), e.mass
        assert np.linalg.norm(e.com - PAYLOAD.com) < 0.005, e.com
        assert not e.unidentifiable
    j, b = est[("joints",)], est[("base",)]
    assert abs(j.mass - b.mass) < 0.02 * PAYLOAD.mass
    assert np.linalg.norm(j.com - b.com) < 0.005
    both = est[None]
    white = np.r_[[WHITE["joints"]] * 7, BASE_WHITE]
    after = np.array([c.after for c in both.checks])
    before = np.array([c.before for c in both.checks])
    assert np.all(after <= 1.2 * white), after / white
    assert np.any(before > 10 * white)  # the load was there to be found


def test_a_static_log_cannot_identify_the_inertia(tmp_path):
    """At rest only gravity acts: no inertia parameter is identified, and the CLI says which."""
    path = _log(tmp_path, 5, duration_s=6.0, static=True)
    a = analyze(path, CellConfig(), keep_motion=True)
    e = identify.identify_payload([a])
    assert {"Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"} <= set(e.unidentifiable)
    r = runner.invoke(app, ["identify", str(path), "--payload", "-o", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    assert "do not excite" in r.stderr and "Ixx" in r.stderr


def test_cli_identify_then_analyze_with_the_model(tmp_path):
    path = _log(tmp_path, 7, duration_s=12.0)
    out = tmp_path / "model"
    r = runner.invoke(app, ["identify", str(path), "--payload", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    info = json.loads((out / "identify.json").read_text())
    assert info["mass_kg"] == pytest.approx(1.5, rel=0.02)
    assert "[robot.payload]" in (out / "payload.toml").read_text()
    rms = {}
    for name, extra in (("plain", []), ("model", ["--model", str(out)])):
        r = runner.invoke(app, ["analyze", str(path), "-o", str(tmp_path / name), "-q", *extra])
        assert r.exit_code == 0, r.output
        s = json.loads((tmp_path / name / "summary.json").read_text())
        rms[name] = np.array(s["model_fit"]["joints"]["rms"])
    assert rms["plain"].max() > 1.0  # the unknown load: newtons-metres of model error
    assert np.all(rms["model"] <= 1.2 * WHITE["joints"]), rms["model"]
    # without --payload, identify is the whole arm's identification (tests/test_identify_model.py)


def test_analyze_with_a_model_folder_naming_a_builtin(tmp_path):
    """A model.toml written by hand that names a built-in robot (here with the true payload) is
    the model of analyze --model (it was an AssertionError); one that names no model is one
    error line, exit 2."""
    path = _log(tmp_path, 9, duration_s=6.0)
    folder = tmp_path / "by-hand"
    folder.mkdir()
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    inertia = ", ".join(str(PAYLOAD.inertia[i, j]) for i, j in pairs)
    (folder / "model.toml").write_text(
        '[robot]\nname = "lwa4d"\n[robot.payload]\nmass = 1.5\n'
        f"com = [0.01, -0.02, 0.05]\ninertia = [{inertia}]\n"
    )
    args = ["analyze", str(path), "-q", "--no-report", "--model", str(folder), "-o"]
    r = runner.invoke(app, [*args, str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["robot"]["name"] == "lwa4d"
    assert np.all(np.array(s["model_fit"]["joints"]["rms"]) <= 1.2 * WHITE["joints"])
    (folder / "model.toml").write_text('[robot]\nee_frame = "arm_ee_link"\n')
    r = runner.invoke(app, [*args, str(tmp_path / "o2")])
    assert r.exit_code == 2 and "names no robot model" in r.stderr, r.output
    assert len(r.stderr.strip().splitlines()) == 1


def _estimate(excited: int, before: float, after: float, whole_after: float):
    """A full-mode estimate of 8 combinations, `excited` of them excited, with one channel's
    held-out RMS before/after and its whole-log RMS (1.0 before), noise 0.1."""
    base = tuple(
        identify.BaseParameter(f"arm_{k}_link.m", (), 1.0, 0.1, 1.0, k < excited) for k in range(8)
    )
    ch = identify.ChannelCheck("arm_1_joint", "N m", 0.1, before, after)
    whole = identify.ChannelCheck("arm_1_joint", "N m", 0.1, 1.0, whole_after)
    return identify.ModelEstimate(
        links=(), pi=np.zeros((0, 10)), pi_nominal=np.zeros((0, 10)), base=base, method="",
        layouts=("joints",), samples=1000, trimmed=0, contact_free=True, condition=10.0,
        not_excited=tuple(b.name for b in base if not b.excited), unidentifiable=(),
        offsets={}, checks=(ch,), warnings=(), whole_log=(whole,),
    )  # fmt: skip


def test_the_refusal_rules_both_ways():
    """identify.refusal: an estimate that excites enough combinations, improves the held-out fit
    and leaves every channel's whole-log residual within 1.1x is written (None); too few excited
    combinations (named), a held-out fit no better, or a channel made worse over the whole log
    (named, with both RMS) is refused, in one line naming the motion to record."""
    assert identify.refusal(_estimate(8, 1.0, 0.2, 0.3)) is None
    assert identify.refusal(_estimate(2, 1.0, 0.2, 0.3)) is None  # 25 %: enough
    why = identify.refusal(_estimate(1, 1.0, 0.2, 0.3))
    assert why is not None and "excite 1 of the 8" in why and "arm_7_link.m" in why
    assert "arm_0_link.m" not in why.split("not excited:")[1]
    why = identify.refusal(_estimate(8, 0.2, 0.2, 0.3))
    assert why is not None and "held-out" in why and "4 -> 4" in why
    why = identify.refusal(_estimate(8, 1.0, 0.2, 1.2))
    assert why is not None and "arm_1_joint's residual RMS over the whole log from 1 to 1.2" in why
    assert identify.refusal(_estimate(8, 1.0, 0.2, 1.09)) is None  # within 1.1x
    for w in (_estimate(1, 1, 0.2, 0.3), _estimate(8, 0.2, 0.2, 0.3), _estimate(8, 1, 0.2, 2)):
        why = identify.refusal(w)
        assert why is not None and "\n" not in why and "record a motion" in why


def test_identify_on_a_segment_at_rest_is_refused_in_one_line(tmp_path):
    """--segment over the log's first 2.5 s, where the arm rests: a system that excites no
    inertia (singular but for gravity) is exit 5 and one line naming the combinations not
    excited, and writes nothing; no traceback."""
    path = _log(tmp_path, 12, duration_s=6.0, rest_s=3.0)
    out = tmp_path / "m"
    r = runner.invoke(app, ["identify", str(path), "-o", str(out), "--segment", "0:2.5"])
    assert r.exit_code == 5, r.output
    assert isinstance(r.exception, SystemExit) and "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ftaudit: error: identify: no model written")
    assert "not excited: " in lines[0] and ".Izz" in lines[0]
    assert not out.exists() or not any(out.iterdir())


def _payload(unidentifiable: tuple[str, ...], before: float, after: float):
    """A payload estimate with one channel's held-out RMS before/after (noise 0.1)."""
    ch = identify.ChannelCheck("arm_1_joint", "N m", 0.1, before, after)
    z = np.zeros(3)
    return identify.PayloadEstimate(
        mass=1.0, mass_std=0.01, com=z, com_std=z, inertia=np.eye(3), pi=np.zeros(10),
        pi_std=np.zeros(10), method="", layouts=("joints",), samples=1000, trimmed=0,
        condition=10.0, unidentifiable=unidentifiable, offsets={}, checks=(ch,),
    )  # fmt: skip


def test_the_payload_refusal_both_ways():
    """identify.payload_refusal: a payload whose mass is excited and that improves the held-out
    fit is written (an unexcited inertia alone is a warning); an unexcited mass or a held-out
    fit no better than without the payload is refused in one line."""
    assert identify.payload_refusal(_payload((), 1.0, 0.2)) is None
    assert identify.payload_refusal(_payload(("Ixx", "Iyy"), 1.0, 0.2)) is None
    why = identify.payload_refusal(_payload(("m", "Ixx"), 1.0, 0.2))
    assert why is not None and "mass" in why and "not excited: m, Ixx" in why
    why = identify.payload_refusal(_payload((), 0.2, 0.21))
    assert why is not None and "without a payload" in why and "\n" not in why
