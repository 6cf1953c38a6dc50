"""Identification of the whole arm's inertial parameters (issue 8, full mode) on simulated logs
whose robot differs from the model the log records: the simulator's perturbations and truth
files, the regressor identity, the base parameters, held-out residuals against the sensor noise
for several seeds, joints against base, the unidentifiable warning, and the CLI (identify, then
analyze --model)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import dynamics, model
from ftaudit import simulate as sim
from ftaudit.cli import app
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
