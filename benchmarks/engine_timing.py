"""Onset and release errors of ftaudit's events on independent-engine contacts.

Logs (cached under /tmp/tm-logs) with two pushes and one obstacle impact each, on several
robots and seeds; prints the onset and release error (median, worst), the onset uncertainty's
coverage, the misses and the tail events.

    PYTHONPATH=. python benchmarks/engine_timing.py [--seeds N] [--robots panda,lwa4d,ur5]
        [--v-noise 1e-4] [--before] [--known-offset] [--verbose]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ftaudit import momentum
from ftaudit.config import AlignmentConfig, CellConfig
from tests.engine_contacts import ROBOTS, Timing, log_for, scenario, timings

CACHE = Path("/tmp/tm-logs")


def main() -> None:
    """Run the scenarios and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--robots", default=",".join(ROBOTS))
    ap.add_argument("--v-noise", type=float, default=1e-4, help="rad/s on the logged velocities")
    ap.add_argument("--before", action="store_true", help="the detector's own extents")
    ap.add_argument(
        "--known-offset", action="store_true", help="the F/T clock offset given (0), not estimated"
    )
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    if args.before:
        momentum.window_residuals = lambda *a, **k: lambda lo, hi: None  # type: ignore[assignment]
    cfg = CellConfig()
    if args.known_offset:
        cfg = CellConfig(alignment=AlignmentConfig(clock_offset_s=0.0))
    rows = []
    tails = other = 0
    for robot in args.robots.split(","):
        for seed in range(args.seeds):
            path = log_for(scenario(robot, seed, v_noise=args.v_noise), CACHE)
            got, t, o = timings(path, cfg)
            rows += got
            tails += t
            other += o
            if args.verbose:
                for r in got:
                    print(
                        f"{r.log:22s} {r.kind:8s} {r.link:16s} {r.peak_N:7.1f} N  "
                        f"start {_ms(r.start_error_s)}  end {_ms(r.end_error_s)}  "
                        f"+- {_ms(r.start_uncertainty_s)}"
                    )
                if t or o:
                    print(f"{path.name}: {t} tail, {o} other unmatched event(s)")
    _figures("all contacts", rows)
    _figures("isolated contacts (no other within 0.3 s)", [r for r in rows if r.isolated])
    print(f"tail events {tails}, other unmatched events {other}")


def _figures(title: str, rows: list[Timing]) -> None:
    """Onset and release errors (median, worst) of the found contacts among rows."""
    found = [r for r in rows if r.start_error_s is not None]
    print(f"{title}: {len(rows)}, found {len(found)}, missed {len(rows) - len(found)}")
    if not found:
        return
    on = np.array([r.start_error_s for r in found], dtype=float)
    off = np.array([r.end_error_s for r in found], dtype=float)
    print(
        f"  onset error (event start - true first contact): median {np.median(on) * 1e3:+.2f} "
        f"ms, median |.| {np.median(np.abs(on)) * 1e3:.2f} ms, worst |.| "
        f"{np.abs(on).max() * 1e3:.2f} ms"
    )
    print(
        f"  release error (event end - true release): median {np.median(off) * 1e3:+.2f} ms, "
        f"median |.| {np.median(np.abs(off)) * 1e3:.2f} ms, worst |.| "
        f"{np.abs(off).max() * 1e3:.2f} ms"
    )
    u = np.array(
        [np.nan if r.start_uncertainty_s is None else r.start_uncertainty_s for r in found]
    )
    ok = np.isfinite(u)
    if ok.any():
        cover = np.mean(np.abs(on[ok]) <= 2 * u[ok])
        print(
            f"  onset uncertainty: median {np.nanmedian(u) * 1e3:.2f} ms; truth within 2 "
            f"uncertainties in {100 * cover:.0f} % of {ok.sum()}"
        )


def _ms(x: float | None) -> str:
    return "   n/a  " if x is None else f"{x * 1e3:+8.2f}"


if __name__ == "__main__":
    main()
