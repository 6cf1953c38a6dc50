"""Benchmark: the residual Kalman filter, numba fast path against the filterpy reference.

Generates a seeded 1 kHz residual set (13 channels: 7 joint torques [Nm], 6 base wrench components
[N, N m]) with a few collision events, then prints the fast path's throughput (cold: first call,
including numba compile or cache load; warm: best of 3), the reference's throughput, their ratio and
the largest relative difference. Not a test.

    python benchmarks/bench_filter.py                  # 10 minutes
    python benchmarks/bench_filter.py --minutes 1      # quick look
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import fields

import numpy as np

from ftaudit.kalman import FilterParams, FilterRun, run_filter, run_filter_reference

RATE_HZ = 1000.0
M_JOINTS, M_BASE = 7, 6

_COLD_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
from ftaudit.kalman import FilterParams, run_filter
from ftaudit.kernels import filter_steps
t1 = time.perf_counter()
p = FilterParams(*(np.ones(2) for _ in range(8)))
run_filter(np.zeros((10, 2)), np.zeros(10, bool), np.ones(10, bool), 1e-3, p)
t2 = time.perf_counter()
hits = sum(filter_steps.stats.cache_hits.values())
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {hits}")
"""


def make_data(
    minutes: float, seed: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, FilterParams]:
    """Residuals z (M, 13), event and valid masks (M,), dt [s] and per-channel parameters."""
    rng = np.random.default_rng(seed)
    M = round(minutes * 60.0 * RATE_HZ)
    m = M_JOINTS + M_BASE
    dt = 1.0 / RATE_HZ
    sigma = np.r_[np.full(M_JOINTS, 0.05), np.full(3, 0.3), np.full(3, 0.02)]  # Nm | N | N m
    q_b = (0.05 * sigma) ** 2  # bias wanders ~5 % of sigma in 1 s
    q_d = (0.01 * sigma) ** 2
    bias = rng.normal(0.0, 5.0, m) * sigma + np.cumsum(
        rng.normal(0.0, np.sqrt(q_b * dt), (M, m)), axis=0
    )
    z = bias + sigma * rng.standard_normal((M, m))
    event = np.zeros(M, bool)
    n_events = max(1, int(minutes))
    starts = np.sort(rng.choice(np.arange(M // 20, M - M // 20), n_events, replace=False))
    for a in starts:
        n = int(rng.uniform(0.2, 3.0) * RATE_HZ)
        event[a : a + n] = True
        ramp = np.minimum(1.0, np.linspace(0.0, 3.0, len(z[a : a + n])))  # slowly building clamp
        z[a : a + n] += ramp[:, None] * rng.normal(0.0, 40.0, m) * sigma
    valid = rng.random(M) > 1e-3
    p = FilterParams(
        R=sigma**2,
        q_b=q_b,
        q_d=q_d,
        q_e=(20.0 * sigma) ** 2,
        p0_b=(10.0 * sigma) ** 2,
        p0_d=(0.1 * sigma) ** 2,
        p0_e=(10.0 * sigma) ** 2,
        b0=np.zeros(m),
    )
    return z, event, valid, dt, p


def cold_start_figures() -> list[tuple[str, float, float, int]]:
    """Fresh interpreters: (label, import s, first small call s, cache hits), compile then load."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="ftaudit-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty cache (compile)", "warm cache (load)"):
            out = subprocess.run(
                [sys.executable, "-c", _COLD_SNIPPET], env=env, check=True, capture_output=True
            ).stdout.split()
            rows.append((label, float(out[0]), float(out[1]), int(out[2])))
    return rows


def max_rel_diff(a: FilterRun, r: FilterRun) -> tuple[str, float]:
    """Largest per-array difference, relative to that array's largest finite |reference|."""
    worst = ("", 0.0)
    for f in fields(FilterRun):
        x, y = getattr(a, f.name), getattr(r, f.name)
        ok = np.isfinite(y)
        if not np.array_equal(x[~ok], y[~ok], equal_nan=True):
            return (f.name, float("inf"))
        if ok.any():
            err = float(np.max(np.abs(x[ok] - y[ok]))) / max(float(np.max(np.abs(y[ok]))), 1e-300)
            if err > worst[1]:
                worst = (f.name, err)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument(
        "--ref-budget", type=float, default=180.0, help="run the reference on all data if its "
        "estimated time is below this (s), else on a prefix of about a third of it"
    )  # fmt: skip
    args = parser.parse_args()

    z, event, valid, dt, p = make_data(args.minutes)
    M, m = z.shape
    print(f"data: {args.minutes:g} min at {RATE_HZ:g} Hz, M = {M} samples x m = {m} channels, ")
    print(f"      {int(event.sum())} event samples, {int((~valid).sum())} invalid samples")

    for label, t_import, t_first, hits in cold_start_figures():
        print(
            f"fresh process, {label}: import ftaudit.kalman {t_import:.2f} s, "
            f"first call (10 x 2) {t_first:.3f} s, cache hits {hits}"
        )

    from ftaudit.kernels import filter_steps

    t0 = time.perf_counter()
    fast = run_filter(z, event, valid, dt, p)
    cold = time.perf_counter() - t0
    hits = sum(filter_steps.stats.cache_hits.values())
    warm = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fast = run_filter(z, event, valid, dt, p)
        warm = min(warm, time.perf_counter() - t0)
    how = "cache load" if hits else "compile"
    print(
        f"fast, cold (first call, incl. {how}): {cold:.3f} s  "
        f"{M * m / cold:.3g} channel-samples/s  {M / cold:.3g} samples/s"
    )
    print(
        f"fast, warm (best of 3):              {warm:.3f} s  "
        f"{M * m / warm:.3g} channel-samples/s  {M / warm:.3g} samples/s"
    )

    n_probe = min(M, 2000)
    t0 = time.perf_counter()
    run_filter_reference(z[:n_probe], event[:n_probe], valid[:n_probe], dt, p)
    probe_rate = n_probe / (time.perf_counter() - t0)
    if M / probe_rate < args.ref_budget:
        n_ref, note = M, "full data"
    else:
        n_ref = min(M, int(probe_rate * args.ref_budget / 3.0))
        est = M / probe_rate
        note = f"prefix of {n_ref / RATE_HZ:.0f} s (full data would take ~{est:.0f} s)"
    t0 = time.perf_counter()
    ref = run_filter_reference(z[:n_ref], event[:n_ref], valid[:n_ref], dt, p)
    t_ref = time.perf_counter() - t0
    print(
        f"filterpy reference, {note}: {t_ref:.1f} s  "
        f"{n_ref * m / t_ref:.3g} channel-samples/s  {n_ref / t_ref:.3g} samples/s"
    )
    print(f"ratio fast (warm) / reference: {(M / warm) / (n_ref / t_ref):.0f}x")
    sub = FilterRun(**{f.name: getattr(fast, f.name)[:n_ref] for f in fields(FilterRun)})
    name, err = max_rel_diff(sub, ref)
    print(f"max |fast - ref| / max|ref| over {n_ref} samples: {err:.2e} (worst array: {name})")


if __name__ == "__main__":
    main()
