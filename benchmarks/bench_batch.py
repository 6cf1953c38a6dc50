"""Benchmark: `ftaudit batch` throughput, logs per minute, on local processes and on a local Ray
instance, beside the plain pipeline, over a generated fleet of one-minute 1 kHz logs.

The logs are bench_hour.py's (the LWA 4D's JointState with efforts and the base WrenchStamped at
1 kHz, 20 s at rest then motion, realistic sensor noise, an F/T clock 2 ms ahead), one seed per
log, as bare ROS 2 MCAP files in two cell folders. Each mode analyses logs into a fresh fleet
folder, so nothing is skipped:

1. local processes with one worker on a subset, then with every worker on all the logs: the
   ratio of their logs per minute is how the batch scales with the workers here;
2. a rerun into the second folder (every log skipped: the cost of a resumed run);
3. the same two on a local Ray instance (one CPU, then every CPU), each instance started anew;
4. the plain pipeline (bench_hour.py's naive baseline: rosbags per message, ``pin.rnea`` and
   filterpy per sample, no report) on one log in a fresh process: its logs per minute per core.

Wall time includes starting the workers and writing fleet.parquet and fleet.html. Per log, the
median of the analyses' own seconds (``Outcome.seconds``) is printed beside the first log of
each worker (which pays the worker's imports and compiled-kernel loading), and a cluster's
throughput is estimated from it. Not a test.

    python benchmarks/bench_batch.py                          # 60 logs of 1 min, reports
    python benchmarks/bench_batch.py --logs 20 --no-report --no-ray
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_hour  # the log generator and the naive baseline

from ftaudit.fleet import batch


def make_logs(root: Path, n: int, minutes: float) -> list[Path]:
    """n bench_hour.py logs of ``minutes``, seeds 1..n, alternately in two cell folders."""
    logs = []
    for i in range(n):
        path = root / f"cell-{i % 2}" / f"run-{i:04d}.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists():
            bench_hour.generate_log(path, minutes, seed=i + 1)
        logs.append(path)
    return logs


def timed(label: str, logs: list[Path], out: Path, **kw: Any) -> dict[str, Any]:
    """One batch run into ``out``: prints and returns its wall time, logs per minute and the
    analysed logs' own seconds."""
    t = time.perf_counter()
    result = batch.run_batch(logs, out, **kw)
    wall = time.perf_counter() - t
    counts = {s.value: result.count(s) for s in batch.Status}
    seconds = [o.seconds for o in result.outcomes if o.status is batch.Status.ANALYSED]
    rate = 60 * len(logs) / wall
    per_log = f"per log median {statistics.median(seconds):.2f} s" if seconds else ""
    print(
        f"  {label:<36} {wall:7.1f} s {rate:7.1f} logs/min  ({counts['analysed']} analysed, "
        f"{counts['skipped']} skipped, {counts['failed']} failed) {per_log}"
    )
    failed = [o for o in result.outcomes if o.status is batch.Status.FAILED]
    for o in failed[:3]:
        print(f"    failed: {o.path}: {o.error}")
    return {"wall": wall, "rate": rate, "seconds": seconds, "logs": len(logs)}


def naive_seconds(log: Path, minutes: float, out: Path) -> float:
    """The plain pipeline on the whole of ``log`` in a fresh process: its seconds."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, bench_hour.__file__, "--naive", str(log), f"{minutes:g}", str(out), "-"]
    proc = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True)
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    return float(sum(r["stage_seconds"].values()))


def ray_runs(logs: list[Path], subset: list[Path], root: Path, workers: int, report: bool) -> None:
    try:
        import ray
    except ImportError:
        print("  ray: skipped, not installed (pip install 'ftaudit[ray]')")
        return
    results = {}
    for cpus, these in ((1, subset), (workers, logs)):
        t = time.perf_counter()
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        print(f"  local Ray instance ({cpus} CPU) started in {time.perf_counter() - t:.1f} s")
        try:
            results[cpus] = timed(f"Ray tasks ({cpus} CPU)", these, root / f"ray{cpus}",
                                  ray_address="auto", report=report)  # fmt: skip
            if cpus == workers:
                timed("Ray, rerun (all done)", these, root / f"ray{cpus}", ray_address="auto",
                      report=report)  # fmt: skip
        finally:
            ray.shutdown()
    one, many = results[1]["rate"], results[workers]["rate"]
    print(f"  Ray: {many / one:.2f}x the logs per minute with {workers} CPUs as with 1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=60)
    ap.add_argument("--minutes", type=float, default=1.0, help="length of each log")
    ap.add_argument("--workers", type=int, default=None, help="default: the CPUs")
    ap.add_argument("--no-report", action="store_true", help="no report.html per log")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--no-naive", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="folder for the logs (reused)")
    args = ap.parse_args()
    workers = args.workers or batch.default_workers()
    report = not args.no_report
    with tempfile.TemporaryDirectory(prefix="ftaudit-bench-batch-") as tmp:
        root = Path(tmp)
        logs_dir = args.keep or root / "logs"
        t = time.perf_counter()
        logs = make_logs(logs_dir, args.logs, args.minutes)
        print(
            f"{args.logs} logs of {args.minutes:g} min ready in {time.perf_counter() - t:.1f} s "
            f"({sum(p.stat().st_size for p in logs) / 1e6:.0f} MB); {workers} workers; "
            f"report.html per log: {report}"
        )
        subset = logs[: max(2, len(logs) // workers)]
        one = timed("local, 1 worker (a subset)", subset, root / "one", workers=1, report=report)
        many = timed(f"local processes ({workers})", logs, root / "local", workers=workers,
                     report=report)  # fmt: skip
        timed("local, rerun (all done)", logs, root / "local", workers=workers, report=report)
        print(f"  local: {many['rate'] / one['rate']:.2f}x the logs per minute with {workers} "
              "workers as with 1")  # fmt: skip
        if not args.no_ray:
            ray_runs(logs, subset, root, workers, report)
        per_log = statistics.median(many["seconds"])
        print(
            f"\nper log, {workers} local workers: median {per_log:.2f} s, first log of a worker "
            f"{max(many['seconds'][:workers]):.2f} s (its imports and kernels)"
        )
        for nodes, cores in ((16, 2), (16, 16)):
            print(
                f"  a {nodes}-node cluster of {cores} cores each, at this cost per log and core: "
                f"about {nodes * cores * 60 / per_log:,.0f} logs/min, if its file system serves "
                f"the logs and outputs at that rate"
            )
        if not args.no_naive:
            s = naive_seconds(logs[0], args.minutes, root / "naive")
            print(
                f"plain pipeline (no report) on one log: {s:.2f} s, {60 / s:.1f} logs/min per core"
                f", {workers * 60 / s:.1f} on {workers} cores; ftaudit batch "
                f"{many['rate'] / (workers * 60 / s):.1f}x that, with a report per log"
                if report
                else f"plain pipeline on one log: {s:.2f} s"
            )


if __name__ == "__main__":
    main()
