"""Calibration of the predicted minimum detectable force (issue 4: "predictions are honest").

Single-layout simulated logs (joints only, base only) carry step contacts at 0.5x, 1x and 2x the
force ftaudit predicts for each contact's pose, direction and duration, from the noise the
pipeline estimates on the same seed's contact-free log (contacts draw no random numbers, so the
motion and the sensor noise are identical). The prediction promises P_D = 0.99 at 1x. Prints
detected / planned per factor. Not a test: it prints figures.

    python benchmarks/calibrate_mdf.py [--seeds 61 62]
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from ftaudit import dynamics, events, model, observability
from ftaudit import simulate as sim
from ftaudit.config import CellConfig, RobotConfig
from ftaudit.pipeline import Analysis, analyze
from ftaudit.records import LogFormat

RATE = 1000.0
DT = 1.0 / RATE
FACTORS = (0.5, 1.0, 2.0)


def log_config(seed: int, layout: str) -> sim.SimConfig:
    """60 s, realistic sensor model, one sensor layout, no contacts."""
    return sim.SimConfig(
        duration_s=60.0,
        seed=seed,
        joints_present=layout == "joints",
        base_present=layout == "base",
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )


def predicted(
    robot: model.RobotModel, q: np.ndarray, frame: str, u: np.ndarray, d: float, a: Analysis,
    layout: str,
) -> float:  # fmt: skip
    """Predicted minimum detectable force (N) along u at frame's origin, worst pose of q."""
    J, p = dynamics.point_jacobians(robot, q, frame, np.zeros(3))
    if layout == "joints":
        H = -np.einsum("kij,i->kj", J[:, :3, :], u)
    else:
        H = np.einsum("kij,j->ki", observability.force_transport(p, robot.sensor_pose), u)
    f = a.events.filters[layout]
    tau = events.bias_time_constant(f.noise.sigma**2, f.noise.bias_rw**2, DT)
    th = a.events.thresholds
    fmin = events.force_detectability(H, f.noise.sigma, tau, DT, th.windows, th.on[layout], 0.99, d)
    return float(fmin.max())


def run(seed: int, layout: str, folder: Path) -> dict[float, tuple[int, int]]:
    """Detected and planned contacts per factor for one seed and layout."""
    base = log_config(seed, layout)
    free = sim.simulate(base)
    path = folder / f"free{seed}{layout}.mcap"
    sim.write_simulation(free, path, LogFormat.ROS2_MCAP, base)
    cell = CellConfig(robot=RobotConfig(name="lwa4d"))
    a_free = analyze(path, cell)
    rng = np.random.default_rng(500 + seed)
    robot = free.robot
    frames = [*model.link_frames(robot)[4:], robot.ee_frame]
    plan = []
    t = 2.0
    while t + 1.5 < base.duration_s:
        d = float(rng.choice([0.1, 0.5]))
        frame = str(rng.choice(frames))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        k = slice(round(t * RATE), round((t + d) * RATE))
        fmin = predicted(robot, free.truth.q[k][::5], frame, u, d, a_free, layout)
        if np.isfinite(fmin) and fmin < 200:
            plan.append((t, d, frame, u, fmin))
        t += d + float(rng.uniform(1.5, 2.5))
    out = {}
    for factor in FACTORS:
        contacts = tuple(
            sim.Contact(fr, t0, d, tuple(factor * fm * u), profile=sim.Profile.STEP)
            for t0, d, fr, u, fm in plan
        )
        cfg = replace(base, contacts=contacts)
        p = folder / f"c{seed}{layout}{factor}.mcap"
        sim.write_simulation(sim.simulate(cfg), p, LogFormat.ROS2_MCAP, cfg)
        evs = analyze(p, cell).events.events
        hits = sum(
            any(e.t_start_s <= t0 + d and e.t_end_s >= t0 for e in evs) for t0, d, *_ in plan
        )
        out[factor] = (hits, len(plan))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[61, 62])
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="ftaudit-calib-"))
    total = dict.fromkeys(FACTORS, (0, 0))
    for seed in args.seeds:
        for layout in ("joints", "base"):
            r = run(seed, layout, folder)
            print(
                f"seed {seed} {layout:6s} " + "  ".join(f"{k}x: {h}/{n}" for k, (h, n) in r.items())
            )
            for k, (h, n) in r.items():
                total[k] = (total[k][0] + h, total[k][1] + n)
    print(
        "total  " + "  ".join(f"{k}x: {h}/{n} ({100 * h / n:.0f} %)" for k, (h, n) in total.items())
    )


if __name__ == "__main__":
    main()
