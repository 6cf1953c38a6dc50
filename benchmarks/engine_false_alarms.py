"""Benchmark: false alarms per hour per detector on contact-free independent-engine logs.

MuJoCo logs (``tests.engine``: panda and lwa4d, SINES and MOVES, several seeds, the default
sensor noise) with the logged velocities' white noise at each ``--v-noise``; every event found
in them is a false alarm. The engine's noise-free runs are simulated once and cached under
``--cache`` (the noise is added when a log is written, so one run serves every noise level); the
logs are written there too. Prints, per noise level, the events per detector, the hours
simulated, the rate per hour and the budget's Poisson bound (the count that ``false_alarms_per_
hour`` times the hours exceeds with probability ``--level``), the median promised MDF (EE,
worst direction, per layout), and the analysis time.

    python benchmarks/engine_false_alarms.py                    # 1 h at each noise level
    python benchmarks/engine_false_alarms.py --minutes 7.5 --cases 2
    python benchmarks/engine_false_alarms.py --base-only --v-noise 1e-3   # no joint torques
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_engine_false_alarms import (
    CASES,
    count_events,
    engine_log,
    poisson_bound,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=7.5, help="length of each log")
    ap.add_argument("--cases", type=int, default=len(CASES), help="how many of the cases")
    ap.add_argument("--v-noise", type=float, nargs="+", default=[1e-3, 1e-4])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/fa-logs"))
    ap.add_argument("--level", type=float, default=0.01)
    ap.add_argument(
        "--base-only", action="store_true", help="logs without joint torques (base sensor only)"
    )
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    for vn in args.v_noise:
        totals: dict[str, int] = {}
        hours = 0.0
        mdf: dict[str, list[float]] = {}
        seconds = 0.0
        for robot, kind, seed in CASES[: args.cases]:
            path = engine_log(
                args.cache, robot, kind, seed, args.minutes * 60.0, vn, not args.base_only
            )
            t = time.perf_counter()
            counts, a = count_events(path)
            seconds += time.perf_counter() - t
            hours += args.minutes / 60.0
            for k, v in counts.items():
                totals[k] = totals.get(k, 0) + v
            for name, x in a.detectability.mdf.items():
                mdf.setdefault(name, []).append(float(np.median(x)))
            print(f"  {path.name}: {counts}", flush=True)
        bound = poisson_bound(hours, 1.0, args.level)
        print(f"v_noise {vn:g} rad/s: {hours:.2f} h simulated, analysis {seconds:.0f} s")
        for k in ("joints", "base", "fused", "events"):
            n = totals.get(k, 0)
            print(f"  {k:7s} {n:5d} in {hours:.2f} h = {n / hours:8.2f}/h (bound {bound})")
        for name, x in mdf.items():
            print(f"  median MDF {name}: {np.median(x):.2f} N")


if __name__ == "__main__":
    main()
