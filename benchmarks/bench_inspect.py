"""Benchmark: ``ftaudit inspect`` on a generated 1 kHz 7-DOF log (JointState + base
WrenchStamped + /robot_description) per container: the wall time of the index alone
(``ingest.inspect_log``, what inspect read before), of the survey (the stamps from the index and
the first messages of each decoded topic) and of the whole command in a fresh process (imports
included). Not a test.

    python benchmarks/bench_inspect.py                       # 10-minute logs: mcap, ros1, sqlite3
    python benchmarks/bench_inspect.py --minutes 1 --keep /tmp/logs
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ftaudit import simulate as sim
from ftaudit.ingest import inspect_log
from ftaudit.ingest.survey import survey_log
from ftaudit.records import LogFormat

CONTAINERS = {
    "mcap": (LogFormat.ROS2_MCAP, "log.mcap"),
    "ros1-bag": (LogFormat.ROS1_BAG, "log.bag"),
    "ros2-sqlite3": (LogFormat.ROS2_SQLITE3, "bag_sqlite3"),
}


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--keep", type=Path, help="write the logs here (reused when there)")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="ftaudit-inspect-"))
    folder.mkdir(parents=True, exist_ok=True)
    cfg = sim.SimConfig(duration_s=60.0 * args.minutes, seed=1)
    result = None
    print(f"{'container':<14} {'MB':>7} {'index s':>8} {'survey s':>9} {'command s':>10}")
    for name, (fmt, file) in CONTAINERS.items():
        path = folder / file
        if not path.exists():
            result = result or sim.simulate(cfg)
            sim.write_simulation(result, path, fmt, cfg)
        t = time.perf_counter()
        inspect_log(path)
        index_s = time.perf_counter() - t
        t = time.perf_counter()
        survey_log(path)
        survey_s = time.perf_counter() - t
        command = [sys.executable, "-c", "from ftaudit.cli import app; app()", "inspect", str(path)]
        t = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        command_s = time.perf_counter() - t
        print(
            f"{name:<14} {_size(path) / 1e6:7.0f} {index_s:8.2f} {survey_s:9.2f} {command_s:10.2f}"
        )


if __name__ == "__main__":
    main()
