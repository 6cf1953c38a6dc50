"""Benchmark: a long split rosbag2 bag (8 hours by default), written and read in time blocks.

Writes ``--hours`` of the benchmarks' 1 kHz log (``simlog.py``: a 7-DOF JointState with
position, velocity and effort + the base WrenchStamped, 20 s at rest, a contact every five
minutes) as a rosbag2 folder at ``--out``: one storage file per ``--split-minutes`` (rosbags'
writers, ``--storage mcap`` or ``sqlite3``) and one metadata.yaml, simulated and written one
minute at a time, so that memory stays bounded whatever the length. Then, each in a fresh
process, it reads the folder block by block (``ftaudit.ingest.read_blocks``, ``--block-s`` with
``--margin-s`` on each side) and, for comparison, one split (a 30-minute storage file, read as a
bare storage file) with ``load_log`` and block by block; prints the time to write, the folder's
size, and each read's wall time and peak RSS (the process's, and its RSS after the imports,
before reading); then the analysis's front end in time blocks (``ftaudit.streamed``: the
velocities' lag and the F/T clock offset fitted on the whole log, every block's grid, expected
wrenches and residuals) over the split and over the whole folder, with its time and peak RSS,
and the detection passes in blocks (``ftaudit.streamed.detection``, the front end's blocks
spilled to a scratch folder) likewise.

    python benchmarks/make_long_log.py --hours 8 --out /tmp/long8h
    python benchmarks/make_long_log.py --hours 8 --out /tmp/long8h --measure-only
    python benchmarks/make_long_log.py --hours 0.5 --out /tmp/half --storage sqlite3
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_hour import run_fresh
from simlog import generate_split_log


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")


def child(mode: str, path: Path, block_s: float, margin_s: float) -> dict[str, Any]:
    """One read in this (fresh) process: ``blocks`` or ``load``; its figures."""
    from ftaudit.ingest import load_log, read_blocks

    imported = _rss_mib()
    t = time.perf_counter()
    samples, blocks, largest = 0, 0, 0
    if mode == "front":
        return _front(path, block_s, margin_s, imported, t)
    if mode == "detect":
        return _detect(path, block_s, margin_s, imported, t)
    if mode == "load":
        log = load_log(path)
        samples = sum(len(s) for s in (*log.joints.values(), *log.wrenches.values()))
        largest = sum(
            a.nbytes
            for s in (*log.joints.values(), *log.wrenches.values())
            for a in vars(s).values()
            if hasattr(a, "nbytes")
        )
    else:
        for block in read_blocks(path, block_s, margin_s):
            own = block.own()
            samples += sum(len(s) for s in (*own.joints.values(), *own.wrenches.values()))
            streams = (*block.log.joints.values(), *block.log.wrenches.values())
            size = sum(a.nbytes for s in streams for a in vars(s).values() if hasattr(a, "nbytes"))
            largest = max(largest, size)
            blocks += 1
    return {
        "wall_s": time.perf_counter() - t,
        "samples": samples,
        "blocks": blocks,
        "largest_mib": largest / 2**20,
        "imported_mib": imported,
    }


def _front(
    path: Path, block_s: float, margin_s: float, imported: float, t: float
) -> dict[str, Any]:
    """The analysis's front end in time blocks (``ftaudit.streamed``): its fits on opening,
    then every block's residuals; the residuals' RMS over the valid rows, to show they are
    made (and what they are)."""
    from ftaudit.config import CellConfig
    from ftaudit.streamed import front_end

    fe = front_end(path, CellConfig(), block_s=block_s, margin_s=margin_s)
    fitted = time.perf_counter() - t
    rows, blocks, sums, counts = 0, 0, {}, {}
    for block in fe.blocks():
        rows += block.rows.hi - block.rows.lo
        blocks += 1
        for name, lay in block.layouts.items():
            r = lay.res[lay.valid]
            sums[name] = sums.get(name, 0.0) + (r**2).sum(axis=0)
            counts[name] = counts.get(name, 0) + r.shape[0]
    rms = {k: [round(float(x), 4) for x in (v / counts[k]) ** 0.5] for k, v in sums.items()}
    lag, off = fe.lag, fe.offset
    return {
        "wall_s": time.perf_counter() - t,
        "fits_s": fitted,
        "samples": rows,
        "blocks": blocks,
        "largest_mib": 0.0,
        "imported_mib": imported,
        "lag_ms": None if lag is None else lag.applied_s * 1e3,
        "offset_ms": None if off is None else off.applied_s * 1e3,
        "offset_stderr_ms": None if off is None or off.stderr_s is None else off.stderr_s * 1e3,
        "rms": rms,
    }


def _detect(
    path: Path, block_s: float, margin_s: float, imported: float, t: float
) -> dict[str, Any]:
    """The front end's blocks spilled to a scratch folder, then the detection stage on them
    (``ftaudit.streamed.detection``: passes, reported run, events, load), the model fits,
    plausibility slopes and sensor sanity (``streamed.fits``, ``streamed.sanity``)."""
    from ftaudit import numerics
    from ftaudit.config import CellConfig
    from ftaudit.streamed import front_end
    from ftaudit.streamed.detection import Blocks, detection_passes, momentum_rows
    from ftaudit.streamed.fits import model_fits, plausibility_slopes
    from ftaudit.streamed.front import DETECTION_KEYS, spill_blocks
    from ftaudit.streamed.sanity import layout_health
    from ftaudit.streamed.spill import Spill

    cfg = CellConfig()
    fe = front_end(path, cfg, block_s=block_s, margin_s=margin_s)
    sv = fe.joints
    dt = sv.period_ns * 1e-9
    with Spill() as spill:
        index = spill_blocks(fe.blocks(), spill, DETECTION_KEYS)
        spilled = time.perf_counter() - t
        layouts = {}
        for name in ("joints", "base"):
            if f"tested.{name}.res" in spill.columns:
                from ftaudit.residuals import BASE_CHANNELS, BASE_UNITS, Layout

                ch = fe.robot.joint_names if name == "joints" else BASE_CHANNELS
                units = ("N m",) * len(ch) if name == "joints" else BASE_UNITS
                layouts[name] = Layout(tuple(ch), tuple(units), *(None,) * 3)  # type: ignore[arg-type]
        rows = [(lo, hi) for _, lo, hi in index]
        blocks = Blocks(spill, rows, layouts, sv.rows, sv.t0_ns, sv.period_ns)
        p = cfg.alignment.accel_polyorder
        accel = numerics.savgol_coeffs(sv.accel_window, p, 1 if sv.has_v else 2, dt)
        integrated = momentum_rows(blocks, fe.robot, dt, sv.has_v)
        result = detection_passes(
            blocks, fe.robot, dt, cfg.filter, cfg.detection, sv.accel_window, accel, integrated
        )
        detected = time.perf_counter() - t
        sigma = {name: result.noise[name].sigma for name in result.noise}
        model_fits(blocks, result.mask, sigma)
        plausibility_slopes(blocks, result.mask, sigma)
        for name in blocks.layouts:
            ranges = cfg.joints.range if name == "joints" else cfg.base.range
            layout_health(blocks, name, result.mask, dt, ranges, cfg.noise.static_velocity)
        size = spill.bytes
    events = [(round(e.t_start_s, 2), round(e.t_end_s - e.t_start_s, 3)) for e in result.events]
    return {
        "wall_s": time.perf_counter() - t,
        "spilled_s": spilled,
        "detected_s": detected,
        "samples": sv.rows,
        "blocks": len(index),
        "largest_mib": 0.0,
        "imported_mib": imported,
        "spill_gb": size / 1e9,
        "passes": result.passes,
        "converged": result.converged,
        "events": len(events),
        "first_events": events[:4],
        "event_samples": int(result.mask.sum()),
    }


def run_child(mode: str, path: Path, block_s: float, margin_s: float) -> dict[str, Any]:
    """``child`` in a fresh process, started from a small one (``bench_hour.run_fresh``: a
    process started by this one would inherit its peak RSS, which Linux keeps across exec)."""
    cmd = [sys.executable, __file__, "--child", mode, str(path), str(block_s), str(margin_s)]
    out, _, peak = run_fresh(cmd)
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return {**result, "peak_mib": peak}


def command_line(bag: Path, first: Path, hours: float, naive_minutes: float) -> None:
    """``ftaudit analyze BAG`` (in time blocks by default for a long log; the full report) in
    a fresh process: wall time, peak RSS, the outputs' sizes, the events; beside the plain
    pipeline on the first ``naive_minutes`` of the first split, extrapolated to ``hours``."""
    from bench_sizes import plain_pipeline

    exe = Path(sys.executable).with_name("ftaudit")
    with tempfile.TemporaryDirectory(prefix="ftaudit-long-") as tmp:
        out = Path(tmp) / "out"
        _, wall, peak = run_fresh([str(exe), "analyze", str(bag), "-o", str(out), "--quiet",
                                   "--force"])  # fmt: skip
        summary = json.loads((out / "summary.json").read_text())
        sizes = {p.name: p.stat().st_size for p in out.iterdir() if p.is_file()}
        plain = plain_pipeline(first, hours * 60, naive_minutes, Path(tmp) / "naive")
    grid = summary["alignment"]["grid"]
    seconds = ", ".join(f"{k} {v:.0f}" for k, v in summary["stage_seconds"].items())
    print(f"ftaudit analyze {bag.name} (full report): {wall:.0f} s, peak RSS {peak:.0f} MiB; "
          f"{grid['samples']:,} grid samples; stages (s): {seconds}")  # fmt: skip
    print(f"  outputs: {', '.join(f'{n} {b / 1e9:.2f} GB' for n, b in sorted(sizes.items()))}")
    print(f"  {len(summary['events'])} events; clock offset "
          f"{summary['alignment']['clock_offset_s'] * 1e3:+.4f} ms; verdicts: "
          f"{ {n: v['status'] for n, v in summary['verdicts'].items()} }")  # fmt: skip
    print(
        f"plain pipeline (its first {naive_minutes:g} minutes, extrapolated to {hours:g} h): "
        f"{plain:.0f} s; ratio {plain / wall:.1f}x"
    )


def folder_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--hours", type=float, default=8.0)
    parser.add_argument("--out", type=Path, required=False)
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--split-minutes", type=float, default=30.0)
    parser.add_argument("--block-s", type=float, default=60.0)
    parser.add_argument("--margin-s", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--measure-only", action="store_true", help="read an existing --out")
    parser.add_argument("--no-measure", action="store_true", help="write only")
    parser.add_argument(
        "--command-line", action="store_true",
        help="only the command line on the whole bag (ftaudit analyze, in time blocks, full "
        "report) beside the plain pipeline",
    )  # fmt: skip
    parser.add_argument("--naive-minutes", type=float, default=3.0)
    parser.add_argument("--child", nargs=4, metavar=("MODE", "PATH", "BLOCK", "MARGIN"),
                        help=argparse.SUPPRESS)  # fmt: skip
    args = parser.parse_args()
    if args.child:
        mode, path, block_s, margin_s = args.child
        print(json.dumps(child(mode, Path(path), float(block_s), float(margin_s))))
        return
    if args.out is None:
        parser.error("--out is required")
    out: Path = args.out
    if not args.measure_only:
        if out.exists():
            parser.error(f"{out} exists: remove it, or pass --measure-only to read it")
        free = shutil.disk_usage(out.parent).free
        print(f"writing {args.hours:g} h to {out} ({args.storage}, {args.split_minutes:g}-minute "
              f"splits); {free / 1e9:.1f} GB free on its disk", flush=True)  # fmt: skip
        t = time.perf_counter()
        files = generate_split_log(
            out, args.hours * 60, args.storage, args.split_minutes, args.seed
        )
        wrote = time.perf_counter() - t
        size = folder_size(out)
        print(f"wrote {len(files)} storage files + metadata.yaml in {wrote:.0f} s "
              f"({wrote / args.hours:.0f} s per hour of log): {size / 1e9:.2f} GB, "
              f"{size / 2**30:.2f} GiB", flush=True)  # fmt: skip
    if args.no_measure:
        return
    files = sorted(p for p in out.iterdir() if p.suffix in (".mcap", ".db3"))
    print(f"{out}: {len(files)} storage files, {folder_size(out) / 1e9:.2f} GB")
    first = min(files, key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    if args.command_line:
        command_line(out, first, args.hours, args.naive_minutes)
        return
    runs = [
        (f"blocks of {args.block_s:g} s +- {args.margin_s:g} s, whole bag", "blocks", out),
        (f"blocks of {args.block_s:g} s +- {args.margin_s:g} s, one split", "blocks", first),
        ("load_log, one split", "load", first),
        ("front end in blocks, one split", "front", first),
        ("front end in blocks, whole bag", "front", out),
        ("detection passes in blocks, one split", "detect", first),
        ("detection passes in blocks, whole bag", "detect", out),
    ]
    print(f"one split: {first.name} ({first.stat().st_size / 1e9:.2f} GB)")
    print(f"  {'read':<44}{'wall s':>8}{'samples/s':>13}{'blocks':>8}{'largest MiB':>13}"
          f"{'imports MiB':>13}{'peak RSS MiB':>14}")  # fmt: skip
    for label, mode, path in runs:
        r = run_child(mode, path, args.block_s, args.margin_s)
        rate = r["samples"] / r["wall_s"]
        print(f"  {label:<44}{r['wall_s']:8.1f}{rate:13,.0f}{r['blocks'] or '-':>8}"
              f"{r['largest_mib']:13.0f}{r['imported_mib']:13.0f}{r['peak_mib']:14.0f}",
              flush=True)  # fmt: skip
        if mode == "front":
            print(f"    fits (survey, lag, offset) {r['fits_s']:.1f} s; velocity lag "
                  f"{r['lag_ms']:+.3f} ms applied; F/T clock offset {r['offset_ms']:+.4f} ms "
                  f"+- {r['offset_stderr_ms']:.4f}; residual RMS {r['rms']}",
                  flush=True)  # fmt: skip
        if mode == "detect":
            print(f"    front end and spill {r['spilled_s']:.1f} s ({r['spill_gb']:.2f} GB), "
                  f"detection to {r['detected_s']:.1f} s, fits and sanity after; "
                  f"{r['passes']} passes (converged: {r['converged']}); {r['events']} events "
                  f"(start s, length s: {r['first_events']} ...); {r['event_samples']} "
                  "event samples", flush=True)  # fmt: skip
    print("  (samples: joint states + wrenches, or for the front end grid rows; largest: the "
          "biggest block's arrays, or the whole log's for load_log; imports: RSS before "
          "reading)")  # fmt: skip


if __name__ == "__main__":
    main()
