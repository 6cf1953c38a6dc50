"""Benchmark: `ftaudit batch` throughput, logs per minute, on local processes and on a local Ray
instance, over generated fleets of short 1 kHz logs (joint torques + base wrench, the LWA 4D).

Each mode analyses the same logs into a fresh fleet folder (so nothing is skipped), then once
more into the same folder (every log skipped: the cost of a resumed run). Wall time includes
starting the workers (and Ray), and writing fleet.parquet and fleet.html. Not a test.

    python benchmarks/bench_batch.py                       # 16 logs of 10 s, with report.html
    python benchmarks/bench_batch.py --logs 8 --seconds 5 --no-report
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from ftaudit import model
from ftaudit import simulate as sim
from ftaudit.fleet import batch
from ftaudit.records import LogFormat


def make_logs(root: Path, n: int, seconds: float) -> list[Path]:
    """n logs of the realistic sensor model, 1.5 s at rest then motion with an EE contact, in
    two cells."""
    ee = model.load_robot(model.RobotSpec(name="lwa4d")).ee_frame
    logs = []
    for i in range(n):
        cfg = sim.SimConfig(
            duration_s=seconds,
            rest_s=1.5,
            seed=i,
            joint_noise=sim.REALISTIC_JOINT_NOISE,
            base_force_noise=sim.REALISTIC_FORCE_NOISE,
            base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
            clock_offset_s=0.002,
        )
        cfg = replace(cfg, contacts=(sim.Contact(ee, 0.75 * seconds, 0.2, (0.0, 25.0, -30.0)),))
        path = root / f"cell-{i % 2}" / f"run-{i:03d}.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
        logs.append(path)
    return logs


def timed(label: str, logs: list[Path], out: Path, **kw: object) -> None:
    t = time.perf_counter()
    result = batch.run_batch(logs, out, **kw)  # type: ignore[arg-type]
    wall = time.perf_counter() - t
    counts = {s.value: result.count(s) for s in batch.Status}
    print(
        f"{label:<34} {wall:7.1f} s  {60 * len(logs) / wall:7.1f} logs/min  "
        f"({counts['analysed']} analysed, {counts['skipped']} skipped, {counts['failed']} failed)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of each log")
    ap.add_argument("--workers", type=int, default=None, help="default: the CPUs")
    ap.add_argument("--no-report", action="store_true", help="no report.html per log")
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    workers = args.workers or batch.default_workers()
    with tempfile.TemporaryDirectory(prefix="ftaudit-bench-batch-") as tmp:
        root = Path(tmp)
        t = time.perf_counter()
        logs = make_logs(root / "logs", args.logs, args.seconds)
        print(
            f"{args.logs} logs of {args.seconds:g} s generated in {time.perf_counter() - t:.1f} s; "
            f"{workers} workers; report.html per log: {not args.no_report}"
        )
        report = not args.no_report
        timed("sequential (1 process)", logs[: max(2, workers)], root / "seq", workers=1,
              report=report)  # fmt: skip
        timed(f"local processes ({workers})", logs, root / "local", workers=workers, report=report)
        timed("local, rerun (all done)", logs, root / "local", workers=workers, report=report)
        if args.no_ray:
            return
        try:
            import ray
        except ImportError:
            print("ray: skipped, not installed (pip install 'ftaudit[ray]')")
            return
        t = time.perf_counter()
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        print(f"local Ray instance ({workers} CPUs) started in {time.perf_counter() - t:.1f} s")
        try:
            timed(f"Ray tasks ({workers} CPUs)", logs, root / "ray", ray_address="auto",
                  report=report)  # fmt: skip
            timed("Ray, rerun (all done)", logs, root / "ray", ray_address="auto", report=report)
        finally:
            ray.shutdown()


if __name__ == "__main__":
    main()
