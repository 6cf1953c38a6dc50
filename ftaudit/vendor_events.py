"""The robot's own "events": where its external torque estimate exceeds its collision
thresholds, and which of them match ftaudit's events.

Franka's default lower torque collision thresholds are 20, 20, 18, 18, 16, 14, 12 N m: the
defaults franka_ros passes to ``franka::Robot::setCollisionBehavior``
(github.com/frankaemika/franka_ros at c11f000c, ``franka_hw/src/franka_hw.cpp``,
``FrankaHW::initParameters`` and ``connect``; also ``franka_control/config/
franka_control_node.yaml``). Runs of samples over them closer than ``MERGE_GAP_S`` are one
event; an ftaudit event and a robot event are the same when they overlap within
``MATCH_TOLERANCE_S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FRANKA_LOWER_TORQUE_THRESHOLDS_NM = (20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0)
THRESHOLDS_SOURCE = (
    "Franka's default lower torque collision thresholds (franka_ros franka_hw/src/franka_hw.cpp, "
    "passed to franka::Robot::setCollisionBehavior)"
)
MERGE_GAP_S = 0.1  # threshold crossings closer than this are one robot event
MATCH_TOLERANCE_S = 0.1  # an ftaudit event and a robot event this close in time are the same


@dataclass(frozen=True)
class RobotEvent:
    """Where the robot's estimate exceeds its thresholds: s from the grid start, the joints
    over their thresholds, and the largest |tau_ext_hat| / threshold."""

    t_start_s: float
    t_end_s: float
    joints: tuple[str, ...]
    peak_ratio: float


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """[start, end] index pairs of the True runs of a bool array."""
    d = np.diff(np.r_[0, flag.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(),
                    strict=True))  # fmt: skip


def robot_events(
    t_s: np.ndarray, tau_ext: np.ndarray, thresholds: np.ndarray, names: tuple[str, ...]
) -> tuple[RobotEvent, ...]:
    """The robot's events: runs of samples where some ``|tau_ext_j| > threshold_j``, merged
    when closer than MERGE_GAP_S. t_s (N,) ascending, tau_ext (N, n), thresholds (n,)."""
    with np.errstate(invalid="ignore"):
        ratio = np.abs(tau_ext) / thresholds
    over = np.nan_to_num(ratio, nan=0.0) > 1.0
    merged: list[list[int]] = []
    for a, b in _runs(over.any(axis=1)):
        if merged and t_s[a] - t_s[merged[-1][1]] < MERGE_GAP_S:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        hit = over[a : b + 1].any(axis=0)
        out.append(
            RobotEvent(
                float(t_s[a]),
                float(t_s[b]),
                tuple(n for n, h in zip(names, hit, strict=True) if h),
                float(np.nanmax(ratio[a : b + 1])),
            )
        )
    return tuple(out)


def match_events(
    ours: list[tuple[float, float]], theirs: list[tuple[float, float]]
) -> tuple[tuple[tuple[int, int], ...], tuple[int, ...], tuple[int, ...]]:
    """Pairs of overlapping events (within MATCH_TOLERANCE_S), ours alone, theirs alone."""
    tol = MATCH_TOLERANCE_S
    pairs = tuple(
        (i, j)
        for i, (s0, e0) in enumerate(ours)
        for j, (s1, e1) in enumerate(theirs)
        if s0 <= e1 + tol and s1 <= e0 + tol
    )
    mine = {i for i, _ in pairs}
    other = {j for _, j in pairs}
    only_ours = tuple(i for i in range(len(ours)) if i not in mine)
    return pairs, only_ours, tuple(j for j in range(len(theirs)) if j not in other)
