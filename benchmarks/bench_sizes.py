"""Benchmark: `ftaudit analyze` at every size, beside the plain pipeline, in one run.

For each length (30 s, 10 minutes and an hour by default) it generates bench_hour.py's log
once (``simlog.py``: the LWA 4D's JointState with efforts and the base WrenchStamped at 1 kHz,
20 s at rest, a contact every five minutes; kept in ``--keep``), then, each in a fresh process
after a pause: the real command line with the full report (``ftaudit analyze LOG -o OUT
--quiet --force``: wall time and peak RSS, start-up and imports included), and the plain
pipeline (bench_hour.py's naive baseline: rosbags' deserializer per message, ``pin.rnea`` and
filterpy per sample, no detection passes, studies or report) on the first ``--naive-minutes``
of the log, extrapolated linearly to the whole log. It prints one table with the targets
beside the figures. The fleet batch's throughput is ``bench_batch.py``'s; the 8-hour bag's
reading in time blocks is ``make_long_log.py``'s.

    python benchmarks/bench_sizes.py --keep /tmp/sizes               # 0.5, 10, 60 minutes
    python benchmarks/bench_sizes.py --minutes 0.5 10 --runs 3        # the median of 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_hour import SETTLE_S, run_child, run_fresh  # the measurements of one size
from simlog import generate_log

TARGETS_S = {0.5: 2.0, 10.0: 5.0, 60.0: 12.0}  # the command line's wall time, report included


def command_line(log: Path, out: Path, runs: int) -> tuple[list[float], float]:
    """The command line's wall times over ``runs`` fresh processes, and its largest peak RSS
    (MiB)."""
    exe = Path(sys.executable).with_name("ftaudit")
    walls, peak = [], 0.0
    for _ in range(runs):
        time.sleep(SETTLE_S)  # memory freed just before goes back to the host first
        _, wall, rss = run_fresh([str(exe), "analyze", str(log), "-o", str(out), "--quiet",
                                  "--force"])  # fmt: skip
        walls.append(wall)
        peak = max(peak, rss)
    return walls, peak


def plain_pipeline(log: Path, minutes: float, naive_minutes: float, out: Path) -> float:
    """The plain pipeline's seconds on the first ``naive_minutes`` of the log, extrapolated
    to its ``minutes``."""
    first = min(naive_minutes, minutes)
    n = run_child(["--naive", str(log), f"{first:g}", str(out), "-"])
    return float(sum(n["stage_seconds"].values())) * minutes / first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[0.5, 10.0, 60.0])
    ap.add_argument("--runs", type=int, default=3, help="command-line runs per size (median)")
    ap.add_argument("--naive-minutes", type=float, default=3.0)
    ap.add_argument("--keep", type=Path, default=None, help="folder for the logs (reused)")
    args = ap.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="ftaudit-sizes-"))
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for minutes in args.minutes:
        log = folder / f"hour_{minutes:g}min.mcap"
        if not log.exists():
            t = time.perf_counter()
            generate_log(log, minutes)
            print(f"generated {log.name} ({log.stat().st_size / 1e6:.0f} MB) in "
                  f"{time.perf_counter() - t:.0f} s")  # fmt: skip
        walls, peak = command_line(log, folder / f"out_{minutes:g}", args.runs)
        plain = plain_pipeline(log, minutes, args.naive_minutes, folder / f"naive_{minutes:g}")
        wall = statistics.median(walls)
        rows.append((minutes, wall, walls, peak, plain))
        print(f"{minutes:g} min: command line {', '.join(f'{w:.2f}' for w in walls)} s, "
              f"peak {peak:.0f} MiB; plain pipeline {plain:.1f} s")  # fmt: skip
    print("\nlog       ftaudit analyze (full report)   peak RSS   plain pipeline   ratio   target")
    for minutes, wall, walls, peak, plain in rows:
        target = TARGETS_S.get(minutes)
        met = "" if target is None else f"<= {target:g} s: {'met' if wall <= target else 'not met'}"
        label = f"{minutes * 60:g} s" if minutes < 1 else f"{minutes:g} min"
        print(f"{label:<9} {wall:6.2f} s (median of {len(walls)})       {peak:6.0f} MiB "
              f"{plain:9.1f} s     {plain / wall:5.1f}x   {met}")  # fmt: skip
    print(
        "(the plain pipeline does less: one filter pass, no detection, noise study, "
        "detectability or report; it is extrapolated from its first "
        f"{args.naive_minutes:g} minutes)"
    )


if __name__ == "__main__":
    main()
