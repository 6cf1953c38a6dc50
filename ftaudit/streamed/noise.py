"""The noise study of a log in time blocks (``pipeline._noise_study``): each layout's plan
(its samples at rest and in motion outside the events, its longest static segment) from masks
of a byte a sample, then ``noise.LayoutStudy``'s two passes over the front end's blocks spilled
and over the sensor's own samples of the longest segment (the joint torques' on the grid, the
F/T stream's read again from the log, ``streamed.front.FrontEnd.wrench_samples``), each less
the model's load at rest made for the rows they lie between."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from ftaudit import dynamics, model, noise
from ftaudit.config import CellConfig
from ftaudit.streamed.detection import Blocks

WrenchSamples = Callable[[int, int], Iterator[tuple[np.ndarray, np.ndarray]]]
OWN_CHUNK = 1 << 16  # grid rows of the joint torques' own samples made at a time


def noise_studies(
    b: Blocks, robot: model.RobotModel, mask: np.ndarray, cfg: CellConfig,
    wrench: WrenchSamples | None, wrench_rate_hz: float | None,
) -> dict[str, noise.LayoutNoise]:  # fmt: skip
    """Each layout's ``noise.LayoutNoise``, with the events' ``mask``; ``wrench``: the F/T
    stream's own samples between two grid times (None without a base sensor) at
    ``wrench_rate_hz``."""
    dt = b.period_ns * 1e-9
    ncfg = cfg.noise
    still = np.concatenate([b.column("speed", lo, hi) < ncfg.static_velocity for lo, hi in b.rows])
    out = {}
    for name, lay in b.layouts.items():
        valid = np.concatenate([b.column(f"layouts.{name}.valid", lo, hi) for lo, hi in b.rows])
        plan = noise.study_plan(valid, still, mask, dt, ncfg.min_static_s, ncfg.static)
        del valid
        base = name == "base" and wrench is not None
        rate = wrench_rate_hz if base else 1e9 / b.period_ns
        ranges = cfg.joints.range if name == "joints" else cfg.base.range
        acc = noise.LayoutStudy(lay, plan, ranges, dt, rate)
        for second in (False, True):
            for lo, hi in b.rows:
                acc.add_grid(lo, b.column(f"layouts.{name}.res", lo, hi),
                             b.column(f"tested.{name}.meas", lo, hi))  # fmt: skip
            if plan.longest is not None:
                a, z = plan.longest
                if base:
                    assert wrench is not None
                    for meas, res in _own_wrench(b, robot, wrench, a, z):
                        acc.add_own(meas, res)
                else:
                    for meas, res in _own_torques(b, robot, a, z):
                        acc.add_own(meas, res)
            if not second:
                acc.centre()
        out[name] = acc.result()
    return out


def _own_torques(
    b: Blocks, robot: model.RobotModel, a: int, z: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The joint torques of grid rows a..z (inclusive) and the same less the load at rest."""
    for lo in range(a, z + 1, OWN_CHUNK):
        hi = min(lo + OWN_CHUNK, z + 1)
        meas = b.column("tested.joints.meas", lo, hi)
        yield meas, meas - dynamics.load_at_rest(robot, b.column("q", lo, hi)).tau


def _own_wrench(
    b: Blocks, robot: model.RobotModel, wrench: WrenchSamples, a: int, z: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The F/T stream's own samples between grid rows a and z and the same less the load at
    rest interpolated to their times from the grid rows either side (as ``np.interp`` over the
    segment's rows, times from row a)."""
    period, t_a = b.period_ns, b.t0_ns + a * b.period_ns
    for t, w in wrench(t_a, b.t0_ns + z * b.period_ns):
        r0 = max(a, a + (int(t[0]) - t_a) // period - 1)
        r1 = min(z, a + math.ceil((int(t[-1]) - t_a) / period) + 1)
        rest = dynamics.load_at_rest(robot, b.column("q", r0, r1 + 1)).base
        x = (t - t_a).astype(np.float64)
        xp = (np.arange(r0 - a, r1 - a + 1, dtype=np.int64) * period).astype(np.float64)
        pred = np.column_stack([np.interp(x, xp, rest[:, c]) for c in range(6)])
        yield w, w - pred
