"""Benchmark: `ftaudit analyze` on a generated 1 kHz 7-DOF log (joint torques + base wrench).

Prints the wall time per stage, messages/s and seconds of analysis per hour of log. Not a test.

    python benchmarks/bench_analyze.py               # 10-minute log (1.2 M messages)
    python benchmarks/bench_analyze.py --minutes 1   # quick look
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from ftaudit import export, pipeline
from ftaudit import simulate as sim
from ftaudit.config import CellConfig
from ftaudit.records import LogFormat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--format", default="ros2-mcap", choices=[f.value for f in LogFormat])
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the log in")
    args = parser.parse_args()
    fmt = LogFormat(args.format)
    suffix = {
        "ros1": ".bag",
        "ros2-mcap": ".mcap",
        "mcap-ros1": ".mcap",
        "csv": ".csv",
        "parquet": ".parquet",
    }.get(fmt.value, "")
    folder = args.keep or Path(tempfile.mkdtemp(prefix="ftaudit-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / f"bench_{args.minutes:g}min{suffix}"
    if not log.exists():
        cfg = sim.SimConfig(
            duration_s=args.minutes * 60,
            seed=1,
            joint_noise=sim.REALISTIC_JOINT_NOISE,
            base_force_noise=sim.REALISTIC_FORCE_NOISE,
            base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
            clock_offset_s=0.002,
        )
        t = time.perf_counter()
        result = sim.simulate(cfg)
        t_sim = time.perf_counter() - t
        t = time.perf_counter()
        sim.write_simulation(result, log, fmt, cfg)
        print(
            f"generated {log} in {t_sim:.1f} s (simulate) + {time.perf_counter() - t:.1f} s (write)"
        )
    t_all = time.perf_counter()
    a = pipeline.analyze(log, CellConfig())
    t_analyze = time.perf_counter() - t_all
    out = folder / "out"
    t = time.perf_counter()
    summary = pipeline.summary(a)
    export.write_summary(out / "summary.json", summary)
    export.write_residuals(
        out / "residuals.parquet", a.residuals, a.events, pipeline.sample_columns(a)
    )
    t_write = time.perf_counter() - t
    t = time.perf_counter()
    from ftaudit.report import figures, write_report

    write_report(out / "report.html", summary, figures(a))
    t_report = time.perf_counter() - t
    wall = time.perf_counter() - t_all
    messages = a.log.index.message_count
    samples = a.grid.t_ns.size
    hours = summary["log"]["duration_s"] / 3600
    print(
        f"log: {log.name} ({fmt.value}), {messages} messages, {samples} grid samples, "
        f"{summary['log']['duration_s']:.0f} s"
    )
    for stage, s in a.stage_seconds.items():
        print(f"  {stage:<10} {s:8.2f} s")
    print(f"  {'outputs':<10} {t_write:8.2f} s   (summary.json + residuals.parquet)")
    print(f"  {'report':<10} {t_report:8.2f} s   (report.html)")
    print(
        f"analyze total {wall:.2f} s wall: {messages / wall:,.0f} messages/s, "
        f"{samples / t_analyze:,.0f} samples/s (pipeline), {wall / hours:.1f} s per hour of log"
    )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak:.0f} MiB (includes generating the log when it was generated here)")


if __name__ == "__main__":
    main()
