"""The pose studies of a log in time blocks (``pipeline._detectability``): the contact points'
maps at the sampled poses (at most ``observability.MAX_POSES`` of them, gathered block by
block), the joint side's observability and blind stretches, and every layout's minimum
detectable force, with the detection stage's noise, scales and whiteners (those along the
pose made for the sampled poses' blocks only)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ftaudit import detectability, detection_limits, model, noise, observability, whitening
from ftaudit.detect.records import EventAnalysis
from ftaudit.detectability import Detectability, NoiseSweep
from ftaudit.observability import BlindInterval, Observability, PoseMaps
from ftaudit.streamed.detection import Blocks, PassResult
from ftaudit.streamed.spill import SpilledRows


class _Seconds:
    """The grid's times in s from its first (as ``(t_ns - t_ns[0]) * 1e-9``), by row."""

    def __init__(self, period_ns: int) -> None:
        self.period = period_ns

    def __getitem__(self, k: int) -> float:
        return float(np.int64(int(k) * self.period)) * 1e-9


class _PoseTable:
    """A detector's whiteners along the pose, made for the blocks asked for."""

    def __init__(self, pw: whitening.PoseWhitening, detector: str) -> None:
        self.pw, self.detector = pw, detector
        self.shape = (pw.blocks,)

    def __getitem__(self, blocks: np.ndarray) -> np.ndarray:
        blocks = np.asarray(blocks, dtype=np.int64)
        wanted, where = np.unique(blocks, return_inverse=True)
        made = np.stack([self.pw.whiteners(int(b), int(b) + 1)[self.detector][0] for b in wanted])
        return np.asarray(made[where.reshape(blocks.shape)])


def pose_studies(
    b: Blocks, robot: model.RobotModel, result: PassResult, dt: float, window_s: float,
    p_detect: float,
) -> tuple[Observability, tuple[BlindInterval, ...], Detectability, PoseMaps]:  # fmt: skip
    """The observability, its blind intervals, the minimum detectable forces and the maps."""
    idx = observability.sample_poses(b.samples)
    q_at = []
    for lo, hi in b.rows:
        i0, i1 = np.searchsorted(idx, [lo, hi])
        q_at.append(b.column("q", lo, hi)[idx[i0:i1] - lo])
    maps = observability.pose_maps_at(robot, np.concatenate(q_at), idx)
    obs = observability.observability(robot, np.zeros((0, 0)), maps)
    q = SpilledRows(b.spill, "q")
    blind = tuple(observability.blind_intervals(obs, _Seconds(b.period_ns), q))  # type: ignore[arg-type]
    ev = event_analysis(result, dt)
    det = detection_limits.minimum_detectable_forces(ev, dt, window_s, p_detect, maps)
    return obs, blind, det, maps


def event_analysis(result: PassResult, dt: float) -> EventAnalysis:
    """The detection stage's outcome as the studies and outputs take it (the statistic read
    from the spill, the window covariance's whiteners along the pose made for the blocks
    asked for)."""
    cov = result.cov
    if result.pose_whitening is not None:
        local = {d: _PoseTable(result.pose_whitening, d) for d in cov.whiten}
        cov = replace(cov, local=local, local_block=_block(dt))  # type: ignore[arg-type]
    return EventAnalysis(
        filters=result.filters, events=result.events, mask=result.mask,
        thresholds=result.thresholds, statistic=result.statistic, consistency=result.consistency,  # type: ignore[arg-type]
        passes=result.passes, static_load=result.static_load, window_cov=cov,
        scale=result.scales,
    )  # fmt: skip


def noise_sweeps(
    result: PassResult, det: Detectability, study: dict[str, noise.LayoutNoise], dt: float,
    target_mdf_N: float | None, maps: PoseMaps,
) -> dict[str, NoiseSweep]:  # fmt: skip
    """Each layout's minimum detectable force as its noise is scaled, against the target
    (``pipeline._noise_sweep``'s)."""
    target, source = detectability.sweep_target(target_mdf_N)
    ev = event_analysis(result, dt)
    out = {}
    for name in ev.filters:
        static = np.array([c.grid_std for c in study[name].channels]) if name in study else None
        out[name] = detection_limits.noise_sweep(det, ev, name, static, dt, target, source, maps)
    return out


def _block(dt: float) -> int:
    """The pose blocks' length (samples)."""
    return max(1, round(whitening.POSE_BLOCK_S / dt))
