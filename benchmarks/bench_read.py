"""Benchmark: reading a generated 1 kHz 7-DOF log (JointState + base WrenchStamped) per format.

For each container it prints the wall time, messages/s and MB/s (file size / time) of
``load_log(path)`` (fast: chunks read directly, bulk decoding) and ``load_log(path, fast=False)``
(the reference: the libraries' readers, one rosbags decode per message), and a floor: the time to
read and decompress the file's chunks (or fetch its sqlite rows) alone, on one thread and on the
reader's thread count. Not a test.

    python benchmarks/bench_read.py                        # 10-minute logs, every container
    python benchmarks/bench_read.py --minutes 1 --no-reference
    python benchmarks/bench_read.py --container mcap --keep /tmp/logs
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from ftaudit import simulate as sim
from ftaudit.ingest import inspect_log, load_log
from ftaudit.ingest.chunks import decompress, workers
from ftaudit.records import LogFormat
from ftaudit.threads import ordered_map

T = TypeVar("T")

# name -> (format, file or folder name)
CONTAINERS = {
    "ros1-bag": (LogFormat.ROS1_BAG, "log.bag"),
    "ros2-sqlite3": (LogFormat.ROS2_SQLITE3, "bag_sqlite3"),
    "ros2-mcap-storage": (LogFormat.ROS2_MCAP, "bag_mcap"),
    "mcap": (LogFormat.ROS2_MCAP, "log.mcap"),
    "mcap-ros1": (LogFormat.MCAP_ROS1, "ros1.mcap"),
}


def size_of(path: Path) -> int:
    """Bytes of a file, or of the storage files in a folder."""
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def storage_file(path: Path) -> Path:
    if path.is_file():
        return path
    return next(p for p in sorted(path.iterdir()) if p.suffix in (".mcap", ".db3"))


def mcap_floor(path: Path, threads: int) -> float:
    """Seconds to pread and decompress every chunk of an MCAP file."""
    from mcap.reader import SeekingReader
    from mcap.records import ChunkIndex

    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
        assert summary is not None
        fd = f.fileno()

        def job(index: ChunkIndex) -> int:
            raw = os.pread(fd, index.chunk_length, index.chunk_start_offset)
            data = raw[len(raw) - index.compressed_size :]
            return len(decompress(data, index.compression, index.uncompressed_size))

        t = time.perf_counter()
        total = sum(ordered_map(job, summary.chunk_indexes, threads))
        assert total > 0
        return time.perf_counter() - t


def bag_floor(path: Path, threads: int) -> float:
    """Seconds to pread and decompress every chunk of a ROS 1 bag (index already parsed)."""
    from ftaudit.ingest.bag1 import IndexedBag

    with IndexedBag(path) as bag:
        assert bag.bio is not None
        fd = bag.bio.fileno()

        def job(pos: int) -> int:
            chunk = bag.chunks[pos]
            return len(chunk.decompressor(os.pread(fd, chunk.datasize, chunk.datapos)))

        t = time.perf_counter()
        sum(ordered_map(job, [c.pos for c in bag.chunk_infos], threads))
        return time.perf_counter() - t


def sqlite_floor(path: Path, threads: int) -> float:
    """Seconds to fetch every message row (timestamp and data) in rosbags' query order."""
    import sqlite3

    del threads
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        t = time.perf_counter()
        rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")
        for _ in rows:
            pass
        return time.perf_counter() - t


def floor(name: str, path: Path, threads: int) -> float:
    part = storage_file(path)
    if name == "ros1-bag":
        return bag_floor(part, threads)
    if name == "ros2-sqlite3":
        return sqlite_floor(part, threads)
    return mcap_floor(part, threads)


def timed(call: Callable[[], T]) -> tuple[float, T]:
    t = time.perf_counter()
    out = call()
    return time.perf_counter() - t, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--container", action="append", choices=list(CONTAINERS))
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the logs in")
    parser.add_argument("--no-reference", action="store_true", help="skip the slow reference")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="ftaudit-bench-read-"))
    folder.mkdir(parents=True, exist_ok=True)
    cfg = sim.SimConfig(
        duration_s=args.minutes * 60,
        seed=1,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )
    result: sim.SimResult | None = None
    threads = workers()
    print(f"{args.minutes:g}-minute logs in {folder}; reader threads: {threads}")
    for name in args.container or list(CONTAINERS):
        fmt, filename = CONTAINERS[name]
        path = folder / f"{args.minutes:g}min_{filename}"
        if not path.exists():
            result = result or sim.simulate(cfg)
            t, _ = timed(lambda: sim.write_simulation(result, path, fmt, cfg))  # noqa: B023
            print(f"  wrote {path.name} in {t:.1f} s")
        mb = size_of(path) / 1e6
        t_inspect, index = timed(lambda: inspect_log(path))  # noqa: B023
        messages = index.message_count
        t_fast, _ = timed(lambda: load_log(path))  # noqa: B023
        print(f"{name}: {messages:,} messages, {mb:.0f} MB")
        print(f"  inspect    {t_inspect:7.2f} s")
        print(
            f"  fast       {t_fast:7.2f} s  {messages / t_fast:12,.0f} msg/s  "
            f"{mb / t_fast:7.0f} MB/s"
        )
        if not args.no_reference:
            t_ref, _ = timed(lambda: load_log(path, fast=False))  # noqa: B023
            print(
                f"  reference  {t_ref:7.2f} s  {messages / t_ref:12,.0f} msg/s  "
                f"{mb / t_ref:7.0f} MB/s  ({t_ref / t_fast:.0f}x the fast path's time)"
            )
        one = floor(name, path, 1)
        many = floor(name, path, threads) if threads > 1 else one
        what = "fetch rows" if name == "ros2-sqlite3" else "read + decompress chunks"
        print(
            f"  floor      {one:7.2f} s ({what}, 1 thread), {many:.2f} s ({threads} threads): "
            f"{mb / many:.0f} MB/s"
        )


if __name__ == "__main__":
    main()
