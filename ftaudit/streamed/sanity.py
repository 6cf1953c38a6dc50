"""The sensors' sanity of a log in time blocks (``sanity.layout_health``): every channel's
runs of one value, extremes and clipping over the front end's blocks spilled, the statistics'
pass carried from block to block (``kernels.channel_runs_step``)."""

from __future__ import annotations

import numpy as np

from ftaudit import kernels, sanity
from ftaudit.streamed.detection import Blocks


def layout_health(
    b: Blocks,
    name: str,
    event_mask: np.ndarray,
    dt: float,
    ranges: tuple[float, ...] | None,
    static_velocity: float | None,
) -> sanity.LayoutHealth:
    """``sanity.layout_health`` of a layout, with the robot moving where its largest joint
    speed is above ``static_velocity`` (None: no moving samples counted in)."""
    lay = b.layouts[name]
    m = len(lay.channels)
    valid = np.concatenate([b.column(f"layouts.{name}.valid", lo, hi) for lo, hi in b.rows])
    keep, checked = sanity.health_rows(valid, event_mask)
    thresholds = sanity.health_thresholds(ranges, m)
    state = kernels.channel_runs_state(m)
    wide = kernels.channel_runs_state(m) if static_velocity is not None else None
    for lo, hi in b.rows:
        meas = np.ascontiguousarray(b.column(f"tested.{name}.meas", lo, hi))
        kernels.channel_runs_step(meas, keep[lo:hi], thresholds, *state)
        if wide is not None:
            moving = b.column("speed", lo, hi) > static_velocity
            runs = keep[lo:hi] | (valid[lo:hi] & event_mask[lo:hi] & moving)
            kernels.channel_runs_step(meas, runs, thresholds, *wide)
    stats = _finished(state)
    return sanity.health_of_runs(name, lay, stats, None if wide is None else _finished(wide), dt,
                                 thresholds, checked)  # fmt: skip


def _finished(state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    out, _, _, first_at = state
    out[:, 8] = first_at
    return out
