"""Contact-free model-fit statistics per channel for correct and wrong models: the numbers the
``model_fit.unexplained`` verdict rule's threshold was chosen from.

Usage: python benchmarks/model_fit_rule.py [OUT_DIR] [--real DIR]
Simulated 8 s noisy logs (tests/conftest.py's noisy_config) of four robots and three seeds with
the recorded model, then the same motion of a robot that differs from it (an unknown payload,
scaled masses); with --real, the KUKA LWR log and its placeholder-inertia URDF. Prints, per
layout, the worst channel's residual RMS / noise sigma, and the explained variance and gain
where the gain is readable.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from ftaudit import model
from ftaudit import simulate as sim
from ftaudit.config import CellConfig, RobotConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

ROBOTS = ("lwa4d", "panda", "ur5", "kinova")
SEEDS = (3, 5, 11)
WRONG = {
    "payload 1 kg": {"payload": model.Payload(1.0, np.zeros(3), np.zeros((3, 3)))},
    "payload 0.3 kg": {"payload": model.Payload(0.3, np.zeros(3), np.zeros((3, 3)))},
    "masses x1.1": {"perturb_mass": 0.1},
    "masses x1.3": {"perturb_mass": 0.3},
}
DRIFT = sim.SensorNoise(white=0.05, bias_std=0.2, drift=0.05, quantum=0.001)  # 25 x realistic


def noisy(robot: str, seed: int, **kw: object) -> sim.SimConfig:
    """tests/conftest.py's noisy_config."""
    cfg = sim.SimConfig(
        robot=robot, duration_s=8.0, seed=seed, joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE, base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )  # fmt: skip
    cfg = replace(cfg, **kw)  # type: ignore[arg-type]
    rm = model.load_robot(model.RobotSpec(name=robot))
    return replace(
        cfg, contacts=sim.default_contacts(cfg, rm.ee_frame, model.middle_link_frame(rm))
    )


def row(label: str, path: Path, cfg: CellConfig) -> None:
    """One line per layout: the worst channels' statistics."""
    a = analyze(path, cfg)
    for name, mf in a.fits.items():
        f = mf.contact_free
        ratio = f.rms / mf.noise_sigma
        k = int(np.nanargmax(ratio))
        rd = mf.gain_readable
        gain = np.where(rd, np.abs(f.gain), np.nan)
        expl = np.where(rd, f.explained, np.nan)
        follow = np.abs(f.corr) * ratio  # the part of the residual linear in the prediction
        st = a.verdicts[name].status.value
        print(
            f"{label:<34} {name:<6} rms/sigma max {ratio[k]:8.2f} ({f.channels[k]}); "
            f"|corr| rms/sigma max {np.nanmax(follow):7.2f}; "
            f"|gain| max {np.nanmax(gain, initial=0):6.3f}; explained min "
            f"{np.nanmin(expl, initial=1):7.4f}; events {len(a.events.events)}; {st}",
            flush=True,
        )


def main() -> None:
    """Print the table."""
    args = sys.argv[1:]
    real = Path(args[args.index("--real") + 1]) if "--real" in args else None
    out = Path(args[0]) if args and not args[0].startswith("--") else Path(tempfile.mkdtemp())
    for robot in ROBOTS:
        cell = CellConfig(robot=RobotConfig(name=robot))
        for seed in SEEDS:
            cases: dict[str, dict[str, object]] = {"correct": {}}
            if seed == SEEDS[0]:
                cases |= WRONG | {"correct, joint drift x25": {"joint_noise": DRIFT}}
            for label, kw in cases.items():
                cfg = noisy(robot, seed, **kw)
                path = out / f"{robot}-{seed}-{label.replace(' ', '_')}.mcap"
                sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
                row(f"{robot} seed {seed} {label}", path, cell)
    if real is not None:
        urdf = real / "kuka_lwr_spoon.urdf"
        row("kuka_lwr_test.bag (spoon URDF)", real / "kuka_lwr_test.bag",
            CellConfig(robot=RobotConfig(urdf=urdf)))  # fmt: skip


if __name__ == "__main__":
    main()
