"""The minimum detectable force checked on the independent engine's logs.

The promise: a force of the size ftaudit reports as the minimum detectable force of a log (for
the contact's poses, direction, link and duration) is found with ``detection_probability``
(0.99); at half of it clearly less often. The logs come from MuJoCo (``tests.engine``): a
panda tracking a planned motion, one sensor layout per log (joint torques only, or the base
sensor only), pushes on the distal links rising in 2 ms, held 0.1 s or 0.5 s. Each push's force
is the factor times the prediction of the analysis of the log itself (the noise the analysis
estimates depends on the pushes it finds or misses), iterated like benchmarks/calibrate_mdf.py
to the fixed point ``F = factor x predicted(log with F)``; the motion and the sensor noise stay
the same across iterations (the pushes draw no random numbers; the controller's reaction to a
push is the engine's). Prints found / planned per factor and layout, and the same over the
pushes whose force lies within the band of the factor times their own prediction
(calibrate_mdf.band): where the fixed point is not reached (the noise the analysis estimates
with a push missed is larger, and its prediction with it; with it found, smaller), a log holds
pushes on both sides of the promise, and only those in the band test it.

    python benchmarks/engine_mdf.py [--seeds 81 82] [--duration 60]

tests/test_engine_mdf.py runs the same code on one seed per layout (slow).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1]))
from ftaudit import model
from ftaudit.config import CellConfig
from ftaudit.pipeline import Analysis, analyze
from tests.engine import motion, record

_spec = importlib.util.spec_from_file_location(
    "calibrate_mdf", Path(__file__).parent / "calibrate_mdf.py"
)
assert _spec is not None and _spec.loader is not None
calibrate = importlib.util.module_from_spec(_spec)
sys.modules["calibrate_mdf"] = calibrate
_spec.loader.exec_module(calibrate)

FACTORS = (0.5, 1.0)


@dataclasses.dataclass(frozen=True)
class Found:
    """One factor's outcome: pushes found / planned, the fixed point's ratios, and the events
    that overlap no push (false alarms of the same analysis)."""

    factor: float
    hits: int
    planned: int
    iterations: int
    ratio_min: float
    ratio_max: float
    in_band: bool
    false_events: int
    hours: float
    band_hits: int = 0  # of the pushes whose own ratio lies within the band: found
    band_planned: int = 0  # ... and their number


RATE = 1000.0
MAX_ITERATIONS = 4


def scenario(seed: int, layout: str, duration_s: float, substeps: int = 1) -> record.Scenario:
    """A moving panda with one sensor layout and the engine suite's default noise, the engine
    at ``substeps`` steps per sensor sample."""
    return record.Scenario(
        robot="panda",
        duration_s=duration_s,
        seed=seed,
        motion=motion.Kind.SINES if seed % 2 else motion.Kind.MOVES,
        joint_torques=layout == "joints",
        ft_rate_hz=1000.0 if layout == "base" else None,
        substeps=substeps,
    )


def plan(seed: int, robot: model.RobotModel, duration_s: float) -> list[calibrate.Planned]:
    """Pushes 0.1 s or 0.5 s long on the distal links, 1.5-2.5 s apart, from 2 s on."""
    rng = np.random.default_rng(900 + seed)
    links = [
        f for f in model.link_frames(robot) if f in ("panda_link5", "panda_link6", "panda_link7")
    ]
    out = []
    t = 2.0
    while t + 1.5 < duration_s:
        d = float(rng.choice([0.1, 0.5]))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        frame = str(rng.choice(links))
        out.append(calibrate.Planned(t, d, frame, u, slice(round(t * RATE), round((t + d) * RATE))))
        t += d + float(rng.uniform(1.5, 2.5))
    return out


def _analyse(
    sc: record.Scenario, todo: list[calibrate.Planned], forces: list[float], path: Path
) -> Analysis:
    pushes = tuple(
        record.Push(c.frame, c.t_s, c.duration_s, tuple(f * c.u), (0.0, 0.0, 0.0), 0.002)
        for c, f in zip(todo, forces, strict=True)
    )
    record.write(dataclasses.replace(sc, pushes=pushes), path)
    return analyze(path, CellConfig())


def run(  # type: ignore[no-untyped-def]
    seed: int, layout: str, folder: Path, duration_s: float = 60.0, factors=FACTORS,
    substeps: int = 1,
):  # fmt: skip
    """Found and planned pushes per factor for one seed and layout."""
    sc = scenario(seed, layout, duration_s, substeps)
    free = record.simulate(sc)
    a_free = _analyse(sc, [], [], folder / f"free{seed}{layout}.mcap")
    robot = a_free.robot
    q = free.q[:: round(1e9 / RATE / (free.t_ns[1] - free.t_ns[0]))]  # at the sensors' samples
    todo, start = [], []
    for c in plan(seed, robot, duration_s):
        f = calibrate.predicted(robot, q, c, a_free, layout)
        if np.isfinite(f) and f < 200:
            todo.append(c)
            start.append(f)
    out = []
    for factor in factors:
        forces = [factor * f for f in start]
        lo, hi = calibrate.band(factor)
        tried = []
        for it in range(1, MAX_ITERATIONS + 1):
            a = _analyse(sc, todo, forces, folder / f"p{seed}{layout}{factor}-{it}.mcap")
            own = np.array([calibrate.predicted(robot, q, c, a, layout) for c in todo])
            ratio = np.asarray(forces) / own
            tried.append((ratio, a))
            if lo <= ratio.min() and ratio.max() <= hi:
                break
            forces = list(np.sqrt(np.asarray(forces) * factor * own))
        ratio, a = min(tried, key=lambda t: calibrate._distance(t[0], factor))
        evs = a.events.events
        found = [
            any(e.t_start_s <= c.t_s + c.duration_s and e.t_end_s >= c.t_s for e in evs)
            for c in todo
        ]
        hits = sum(found)
        band = (lo <= ratio) & (ratio <= hi)
        false = sum(
            not any(e.t_start_s <= c.t_s + c.duration_s and e.t_end_s >= c.t_s for c in todo)
            for e in evs
        )
        out.append(
            Found(
                factor, hits, len(todo), len(tried), float(ratio.min()), float(ratio.max()),
                bool(lo <= ratio.min() and ratio.max() <= hi), false, duration_s / 3600,
                int(np.sum(band & np.array(found))), int(band.sum()),
            )
        )  # fmt: skip
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[81, 82])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument(
        "--engine-substeps", type=int, default=1,
        help="engine steps per sensor sample (the velocities lag the efforts by half a step)",
    )  # fmt: skip
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="ftaudit-engine-mdf-"))
    total = {(f, lay): (0, 0) for f in FACTORS for lay in ("joints", "base")}
    in_band = dict(total)
    for seed in args.seeds:
        for layout in ("joints", "base"):
            for o in run(seed, layout, folder, args.duration, substeps=args.engine_substeps):
                print(
                    f"seed {seed} {layout:6s} {o.factor}x: {o.hits}/{o.planned} found "
                    f"({o.iterations} iterations, force / own prediction "
                    f"{o.ratio_min:.2f}..{o.ratio_max:.2f}{'' if o.in_band else ', OUT OF BAND'}; "
                    f"{o.false_events} events outside the pushes; of the pushes in the band "
                    f"{o.band_hits}/{o.band_planned})",
                    flush=True,
                )
                h, n = total[o.factor, layout]
                total[o.factor, layout] = (h + o.hits, n + o.planned)
                h, n = in_band[o.factor, layout]
                in_band[o.factor, layout] = (h + o.band_hits, n + o.band_planned)
    for (f, lay), (h, n) in total.items():
        hb, nb = in_band[f, lay]
        print(
            f"total {lay:6s} {f}x: {h}/{n} ({100 * h / max(n, 1):.0f} %); pushes whose force lies"
            f" in the band of {f}x their own prediction: {hb}/{nb} ({100 * hb / max(nb, 1):.1f} %)"
        )


if __name__ == "__main__":
    main()
