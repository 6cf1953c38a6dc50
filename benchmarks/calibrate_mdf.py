"""Calibration of the predicted minimum detectable force: are the predictions honest?

The promise under test: a force of the size ftaudit reports as the minimum detectable force of a
log (for a pose, direction and contact duration) is detected with ``detection_probability``
(0.99) by the analysis of that same log. Single-layout simulated logs (joints only, base only)
carry step contacts at 0.5x, 1x and 2x the force predicted for each contact's pose, direction,
link and duration. The prediction is the log's own: the noise and bias random walk that the
analysis of the log with the contacts estimated (contacts it does not find make the bias look
busier, which makes the filter absorb faster and the prediction larger). Force and prediction
depend on each other, so the contact forces are iterated to the fixed point
``F = factor x predicted(log with F)``, damped; the prediction jumps when a contact is found or
missed, so iteration stops once every contact is within band(factor). Contacts draw no random
numbers, so motion and sensor noise stay identical across iterations. Prints detected / planned
per factor.

    python benchmarks/calibrate_mdf.py [--seeds 61 62]

tests/test_calibration.py runs the same code on fewer seeds with a binomial bound.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ftaudit import detectability, dynamics, model, observability
from ftaudit import simulate as sim
from ftaudit.config import CellConfig, RobotConfig
from ftaudit.pipeline import Analysis, analyze
from ftaudit.records import LogFormat

RATE = 1000.0
DT = 1.0 / RATE
FACTORS = (0.5, 1.0, 2.0)
P_DETECT = 0.99
FIXED_POINT_TOL = 0.03  # a contact may sit this much on the wrong side of factor x prediction
BAND = 0.25  # ... and this much on the conservative side (above it at 1x, 2x; below at 0.5x)
MAX_ITERATIONS = 10


def band(factor: float) -> tuple[float, float]:
    """Accepted range of force / own prediction for a factor: at 1x and above the contacts must
    not sit below the factor (the promise is "at 1x and above"), at 0.5x not above it."""
    if factor >= 1:
        return factor * (1 - FIXED_POINT_TOL), factor * (1 + BAND)
    return factor * (1 - BAND), factor * (1 + FIXED_POINT_TOL)


@dataclass(frozen=True)
class Planned:
    t_s: float
    duration_s: float
    frame: str
    u: np.ndarray  # unit direction, world axes
    poses: slice  # samples of the contact


@dataclass(frozen=True)
class Outcome:
    factor: float
    hits: int
    planned: int
    iterations: int
    ratio_min: float  # min over contacts of force / own prediction at the last iteration
    ratio_max: float
    in_band: bool  # every contact's ratio within band(factor)


def log_config(seed: int, layout: str, duration_s: float = 60.0) -> sim.SimConfig:
    """Realistic sensor model, one sensor layout, no contacts."""
    return sim.SimConfig(
        duration_s=duration_s,
        seed=seed,
        joints_present=layout == "joints",
        base_present=layout == "base",
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )


def predicted(
    robot: model.RobotModel, q: np.ndarray, c: Planned, a: Analysis, layout: str
) -> float:
    """The analysis' minimum detectable force (N) along c.u at c.frame's origin, worst pose."""
    J, p = dynamics.point_jacobians(robot, q[c.poses][::5], c.frame, np.zeros(3))
    if layout == "joints":
        H = -np.einsum("kij,i->kj", J[:, :3, :], c.u)
    else:
        H = np.einsum("kij,j->ki", observability.force_transport(p, robot.sensor_pose), c.u)
    idx = np.arange(q.shape[0])[c.poses][::5]
    fmin = detectability.directed_mdf(a.events, layout, H, idx, DT, P_DETECT, c.duration_s)
    return float(fmin.max())


def _distance(ratio: np.ndarray, factor: float) -> tuple[bool, float]:
    """Sort key: logs within the band first, then the largest |log(ratio / factor)|."""
    lo, hi = band(factor)
    return not (lo <= ratio.min() and ratio.max() <= hi), float(
        np.abs(np.log(ratio / factor)).max()
    )


def plan(seed: int, robot: model.RobotModel, duration_s: float) -> list[Planned]:
    """Contacts 0.1 s or 0.5 s long, on the distal links and the EE, 1.5-2.5 s apart."""
    rng = np.random.default_rng(500 + seed)
    frames = [*model.link_frames(robot)[4:], robot.ee_frame]
    out = []
    t = 2.0
    while t + 1.5 < duration_s:
        d = float(rng.choice([0.1, 0.5]))
        frame = str(rng.choice(frames))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        out.append(Planned(t, d, frame, u, slice(round(t * RATE), round((t + d) * RATE))))
        t += d + float(rng.uniform(1.5, 2.5))
    return out


def _analyse(cfg: sim.SimConfig, forces: list[float], todo: list[Planned], path: Path) -> Analysis:
    contacts = tuple(
        sim.Contact(c.frame, c.t_s, c.duration_s, tuple(f * c.u), profile=sim.Profile.STEP)
        for c, f in zip(todo, forces, strict=True)
    )
    run = replace(cfg, contacts=contacts)
    sim.write_simulation(sim.simulate(run), path, LogFormat.ROS2_MCAP, run)
    return analyze(path, CellConfig(robot=RobotConfig(name="lwa4d")))


def run(
    seed: int, layout: str, folder: Path, duration_s: float = 60.0, factors=FACTORS
) -> list[Outcome]:  # fmt: skip
    """Detected and planned contacts per factor for one seed and layout."""
    cfg = log_config(seed, layout, duration_s)
    free = sim.simulate(cfg)
    path = folder / f"free{seed}{layout}.mcap"
    sim.write_simulation(free, path, LogFormat.ROS2_MCAP, cfg)
    a_free = analyze(path, CellConfig(robot=RobotConfig(name="lwa4d")))
    q = free.truth.q
    robot = free.robot
    todo = []
    start = []
    for c in plan(seed, robot, duration_s):
        f = predicted(robot, q, c, a_free, layout)
        if np.isfinite(f) and f < 200:  # contacts the layout can see at all
            todo.append(c)
            start.append(f)
    out = []
    for factor in factors:
        forces = [factor * f for f in start]
        lo, hi = band(factor)
        tried = []
        for it in range(1, MAX_ITERATIONS + 1):
            a = _analyse(cfg, forces, todo, folder / f"c{seed}{layout}{factor}-{it}.mcap")
            own = np.array([predicted(robot, q, c, a, layout) for c in todo])
            ratio = np.asarray(forces) / own  # of the log just analysed
            tried.append((ratio, a))
            if lo <= ratio.min() and ratio.max() <= hi:
                break
            forces = list(np.sqrt(np.asarray(forces) * factor * own))  # damped: no 2-cycle

        # the log whose contacts sit closest to the factor (selected on the ratios alone,
        # never on what was detected)
        ratio, a = min(tried, key=lambda t: _distance(t[0], factor))
        evs = a.events.events
        hits = sum(
            any(e.t_start_s <= c.t_s + c.duration_s and e.t_end_s >= c.t_s for e in evs)
            for c in todo
        )
        out.append(
            Outcome(
                factor,
                hits,
                len(todo),
                len(tried),
                float(ratio.min()),
                float(ratio.max()),
                bool(lo <= ratio.min() and ratio.max() <= hi),
            )
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[61, 62])
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="ftaudit-calib-"))
    total = dict.fromkeys(FACTORS, (0, 0))
    for seed in args.seeds:
        for layout in ("joints", "base"):
            for o in run(seed, layout, folder):
                print(
                    f"seed {seed} {layout:6s} {o.factor}x: {o.hits}/{o.planned} detected "
                    f"({o.iterations} iterations, force / own prediction "
                    f"{o.ratio_min:.2f}..{o.ratio_max:.2f}{'' if o.in_band else ', OUT OF BAND'})"
                )
                h, n = total[o.factor]
                total[o.factor] = (h + o.hits, n + o.planned)
    print(
        "total  " + "  ".join(f"{k}x: {h}/{n} ({100 * h / n:.0f} %)" for k, (h, n) in total.items())
    )


if __name__ == "__main__":
    main()
