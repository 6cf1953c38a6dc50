"""Benchmark: `ftaudit analyze` on a generated 1 kHz 7-DOF log (joint torques + base wrench).

Prints the wall time per stage, messages/s and seconds of analysis per hour of log, then the size
of report.html (and its largest figures) and the time headless Chromium (Debian's, driven by
Playwright) takes to render it: page load to the 'load' event, then a full-page screenshot. Not a
test.

    python benchmarks/bench_analyze.py               # 10-minute log (1.2 M messages)
    python benchmarks/bench_analyze.py --minutes 1   # quick look
"""

from __future__ import annotations

import argparse
import importlib.util
import resource
import shutil
import tempfile
import time
from pathlib import Path

from ftaudit import pipeline
from ftaudit import simulate as sim
from ftaudit import summary as summaries
from ftaudit.config import CellConfig
from ftaudit.outputs import write_residuals, write_summary
from ftaudit.records import LogFormat

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def report_size(path: Path, figs: dict[str, str]) -> None:
    """Print the size of report.html and how much of it the embedded figures take."""
    size = path.stat().st_size
    embedded = sum(len(v) for v in figs.values())
    print(
        f"report.html {size / 1e6:.2f} MB: {len(figs)} figures {embedded / 1e6:.2f} MB "
        f"(base64 PNG), the rest {(size - embedded) / 1e6:.2f} MB"
    )
    largest = sorted(figs.items(), key=lambda kv: -len(kv[1]))[:3]
    print("  largest figures: " + ", ".join(f"{k} {len(v) / 1e6:.2f} MB" for k, v in largest))


def render_time(path: Path) -> None:
    """Print how long headless Chromium takes to load report.html and screenshot the full page."""
    chromium = shutil.which("chromium")
    if chromium is None or importlib.util.find_spec("playwright") is None:
        missing = "chromium (apt-get install chromium)" if chromium is None else "playwright"
        print(f"render: skipped, {missing} is not installed")
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p, tempfile.TemporaryDirectory(prefix="ftaudit-chromium-") as profile:
        t = time.perf_counter()
        context = p.chromium.launch_persistent_context(
            user_data_dir=profile,
            executable_path=chromium,
            headless=True,
            args=CHROMIUM_ARGS,
        )
        t_launch = time.perf_counter() - t
        page = context.new_page()
        t = time.perf_counter()
        page.goto(path.as_uri(), wait_until="load", timeout=120_000)
        t_load = time.perf_counter() - t
        shot = path.with_name("report.png")
        t = time.perf_counter()
        page.screenshot(path=str(shot), full_page=True, timeout=120_000)
        t_shot = time.perf_counter() - t
        height = page.evaluate("document.documentElement.scrollHeight")
        context.close()
    print(
        f"render (headless chromium): {t_load + t_shot:.2f} s = {t_load:.2f} s to 'load' + "
        f"{t_shot:.2f} s full-page screenshot ({height} px tall, {shot}); "
        f"browser start {t_launch:.2f} s not included"
    )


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
    summary = summaries.summary(a)
    write_summary(out / "summary.json", summary)
    write_residuals(out / "residuals.parquet", a.residuals, a.events, summaries.sample_columns(a))
    t_write = time.perf_counter() - t
    t = time.perf_counter()
    from ftaudit.report import figures, write_report

    figs = figures(a)
    write_report(out / "report.html", summary, figs)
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
    report_size(out / "report.html", figs)
    render_time(out / "report.html")


if __name__ == "__main__":
    main()
