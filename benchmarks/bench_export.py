"""Benchmark: results.mcap (``write_results_mcap``) for a generated 1 kHz 7-DOF log.

Generates the log with ``ftaudit simulate`` (realistic sensors, the default contacts) unless it
is in ``--keep`` already, analyses it, then times the export: encoding alone (bulk, and with
``--reference`` rosbags per message), and the whole write (encoding + the mcap writer + rename).
Prints messages, file size, seconds and messages/s. Not a test.

    python benchmarks/bench_export.py                 # 10-minute log (~5 M result messages)
    python benchmarks/bench_export.py --minutes 1     # quick look
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from ftaudit import pipeline
from ftaudit.cli import app
from ftaudit.config import CellConfig
from ftaudit.ingest.typestores import ros2_store
from ftaudit.outputs import results_record, write_results_mcap
from ftaudit.outputs.results_encoding import Results, results_series, write_results


def encode_seconds(record: Results, reference: bool) -> tuple[int, int, float]:
    """Messages, bytes and seconds to encode every topic (nothing written)."""
    t = time.perf_counter()
    count = size = 0
    for s in results_series(ros2_store(), record, reference):
        for payload in s.payloads:
            count += 1
            size += len(payload)
    return count, size, time.perf_counter() - t


def peak_mib() -> float:
    """Peak resident set size of this process so far (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the log in")
    parser.add_argument("--reference", action="store_true", help="also time rosbags per message")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="ftaudit-bench-export-"))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / f"bench_export_{args.minutes:g}min.mcap"
    if not log.exists():
        t = time.perf_counter()
        app(["simulate", str(log), "--duration", str(args.minutes * 60), "--seed", "1", "-q"],
            standalone_mode=False)  # fmt: skip
        print(f"generated {log} in {time.perf_counter() - t:.1f} s")
    t = time.perf_counter()
    a = pipeline.analyze(log, CellConfig())
    print(f"analyzed {a.grid.t_ns.size} grid samples in {time.perf_counter() - t:.1f} s")
    peak_before = peak_mib()

    t = time.perf_counter()
    record = results_record(a)
    t_record = time.perf_counter() - t
    count, size, t_bulk = encode_seconds(record, reference=False)
    print(f"results record {t_record:.2f} s; {count:,} messages, {size / 1e6:.0f} MB of CDR")
    print(f"  encode, bulk       {t_bulk:7.2f} s  {count / t_bulk:12,.0f} messages/s")
    if args.reference:
        _, _, t_ref = encode_seconds(record, reference=True)
        print(f"  encode, reference  {t_ref:7.2f} s  {count / t_ref:12,.0f} messages/s")

    out = folder / "results.mcap"
    t = time.perf_counter()
    write_results_mcap(a, out)
    t_write = time.perf_counter() - t
    print(
        f"  write_results_mcap {t_write:7.2f} s  {count / t_write:12,.0f} messages/s "
        f"-> {out} ({out.stat().st_size / 1e6:.0f} MB, LZ4)"
    )
    if args.reference:
        t = time.perf_counter()
        write_results(folder / "results_reference.mcap", record, reference=True)
        t_ref_write = time.perf_counter() - t
        print(f"  write, reference   {t_ref_write:7.2f} s  {count / t_ref_write:12,.0f} messages/s")
    print(f"peak RSS {peak_before:.0f} MiB after the analysis, {peak_mib():.0f} MiB at the end")


if __name__ == "__main__":
    main()
