"""Shared fixtures: small simulated logs written with the real writers into tmp folders."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from ftaudit import model
from ftaudit import simulate as sim

FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"


def identity_config(seed: int = 7) -> sim.SimConfig:
    """Noise-free report scenario: sinusoidal joints, the report's sinusoidal EE wrench, and a
    contact on a middle link; F/T clock aligned."""
    base = sim.SimConfig(
        robot="lwa4d",
        duration_s=3.0,
        rate_hz=1000.0,
        seed=seed,
        ee_wrench=(15.0, 1.5),
        clock_offset_s=0.0,
        sensor_xyz=(0.02, -0.01, 0.08),
        sensor_rpy=(0.0, 0.0, 0.4),
    )
    robot = model.load_robot(model.RobotSpec(name="lwa4d"))
    contact = sim.Contact(
        model.middle_link_frame(robot), 1.0, 1.2, (20.0, -10.0, 5.0), point=(0.0, 0.02, 0.05)
    )
    return replace(base, contacts=(contact,))


@pytest.fixture(scope="session")
def identity_sim() -> tuple[sim.SimConfig, sim.SimResult]:
    cfg = identity_config()
    return cfg, sim.simulate(cfg)


def noisy_config(seed: int = 3, **kw: object) -> sim.SimConfig:
    """Realistic sensor model, 2 ms F/T clock offset, default contacts."""
    cfg = sim.SimConfig(
        robot="lwa4d",
        duration_s=8.0,
        seed=seed,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )
    cfg = replace(cfg, **kw)  # type: ignore[arg-type]
    robot = model.load_robot(model.RobotSpec(name=cfg.robot))
    return replace(
        cfg, contacts=sim.default_contacts(cfg, robot.ee_frame, model.middle_link_frame(robot))
    )
