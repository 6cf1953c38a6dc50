"""Sensor sanity: channels whose readings cannot carry a verdict (constant, stuck, saturated).

A layout's verdicts (minimum detectable force, ISO/TS 15066) rest on its measured noise. A
channel that never changes (a dead or disconnected sensor, a driver that publishes zeros), that
holds one value for long stretches (a frozen driver repeating its last reading), or that sits at
its range (saturation) has a noise that the log does not show, and a minimum detectable force
computed from it is meaningless. Such a channel is a warning finding and withholds its layout's
verdict. The checks use the layout's valid samples outside collision events (a hard contact may
saturate a sensor; that says nothing about its noise); all valid samples when events cover more
than half of them (the few left are then those the model happens to fit, often one stretch at
rest, whose extremes a stretch of one pose holds).

- constant: every such sample has one value;
- stuck: one value repeated for at least ``STUCK_S`` seconds (and ``STUCK_MIN_SAMPLES`` samples)
  in a row (a left-out sample, in an event or a gap, ends a run). Where the caller says when
  the robot moves, the runs also count the event samples in motion, unless the run holds the
  channel's extreme (a contact at the rail): a reading frozen while the arm moves departs from
  the model's prediction and is found as a contact, and left out with the events it would never
  be a run. At rest an event still ends a run (a quantised reading that does not change with a
  contact another layout saw is not stuck);
- saturated: at least ``SATURATED_SHARE`` of the samples (and ``SATURATED_MIN_SAMPLES``) at the
  sensor's range (``|x| >= 0.999 range``) when the cell file gives one, and otherwise on a flat
  extreme (exactly the channel's maximum or minimum, which noise reaches once and a clipped
  signal holds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import kernels
from ftaudit.records import Finding, Severity
from ftaudit.residuals import Layout

STUCK_S = 1.0  # s: a value repeated this long in a row is a stuck reading
STUCK_MIN_SAMPLES = 50  # and at least this many samples (a slow stream's repeats are not enough)
# at most this share of a layout's valid samples contact-free: events cover most of the log, and
# the few samples left are those the model happens to fit (every valid one is checked then)
QUIET_SHARE = 0.5
SATURATED_SHARE = 0.01  # share of contact-free samples at the range or a flat extreme
SATURATED_MIN_SAMPLES = 10  # and at least this many (one maximum of a short log is not a rail)
RANGE_FRACTION = 0.999  # |x| at or above this share of the configured range is at the range


@dataclass(frozen=True)
class ChannelHealth:
    """Sanity of one channel: constant (bool), the longest run of one value (s) and its value,
    and the share of the checked samples at the range or a flat extreme, with that value."""

    channel: str
    unit: str
    samples: int
    constant: bool
    stuck_s: float
    stuck_value: float
    saturated_share: float
    saturated_value: float


@dataclass(frozen=True)
class LayoutHealth:
    """Sanity of one layout's channels; ``problems`` are the findings that withhold its verdict."""

    layout: str
    channels: tuple[ChannelHealth, ...]
    problems: tuple[Finding, ...]
    checked: str = "valid samples outside events"  # or "all valid samples"

    @property
    def sane(self) -> bool:
        """True when no channel is constant, stuck or saturated."""
        return not self.problems


def _longest_run(x: np.ndarray, rows: np.ndarray) -> tuple[int, float]:
    """Length and value of the longest run of equal values of x (1-D, non-empty) in
    consecutive ``rows`` (the grid rows x was taken from: a row left out ends a run)."""
    change = np.flatnonzero((x[1:] != x[:-1]) | (np.diff(rows) != 1)) + 1
    bounds = np.concatenate(([0], change, [x.size]))
    lengths = np.diff(bounds)
    k = int(np.argmax(lengths))
    return int(lengths[k]), float(x[bounds[k]])


def _health(
    channel: str,
    unit: str,
    n: int,
    run: int,
    value: float,
    rail: tuple[int, float],
    dt: float,
    ranged: bool,
) -> ChannelHealth:
    if n == 0:
        return ChannelHealth(channel, unit, 0, False, 0.0, float("nan"), 0.0, float("nan"))
    constant = run == n
    # a constant channel's only value is its extreme: saturated only when at the given range
    share, at = (0.0, float("nan")) if constant and not ranged else (rail[0] / n, rail[1])
    return ChannelHealth(channel, unit, n, constant, run * dt, value, share, at)


def channel_health(
    channel: str,
    unit: str,
    column: np.ndarray,
    keep: np.ndarray,
    dt: float,
    limit: float | None,
    runs: np.ndarray | None = None,
) -> ChannelHealth:
    """The sanity of one channel's samples ``column`` (M,) on a grid of period dt s, over the
    rows where ``keep`` and the value is finite, its runs also over ``runs`` (a superset of
    ``keep``; see the module docstring), with numpy (the reference of :func:`layout_health`'s
    compiled pass)."""
    rows = np.flatnonzero(keep & np.isfinite(column))
    x = column[rows]
    if x.size == 0:
        return _health(channel, unit, 0, 0, float("nan"), (0, float("nan")), dt, False)
    run, value = _longest_run(x, rows)
    if runs is not None:
        wide = np.flatnonzero(runs & np.isfinite(column))
        y = column[wide]
        longer, held = _longest_run(y, wide)
        railed = held in (y.max(), y.min())
        railed |= limit is not None and abs(held) >= RANGE_FRACTION * limit
        if longer > run and not railed:
            run, value = longer, held
    if limit is not None:
        at = np.abs(x) >= RANGE_FRACTION * limit
        n_at = int(np.count_nonzero(at))
        rail = (n_at, float(x[at][0]) if n_at else float("nan"))
    else:
        hi, lo = float(x.max()), float(x.min())
        n_hi, n_lo = int(np.count_nonzero(x == hi)), int(np.count_nonzero(x == lo))
        rail = (n_hi, hi) if n_hi >= n_lo else (n_lo, lo)
    return _health(channel, unit, int(x.size), run, value, rail, dt, limit is not None)


def _limits(ranges: tuple[float, ...] | None, m: int) -> list[float | None]:
    if not ranges:
        return [None] * m
    return list(ranges) if len(ranges) == m else [ranges[0]] * m


def _problems(name: str, channels: tuple[ChannelHealth, ...], dt: float) -> list[Finding]:
    stuck_s = max(STUCK_S, STUCK_MIN_SAMPLES * dt)
    clipped = [
        c
        for c in channels
        if c.saturated_share >= SATURATED_SHARE
        and c.saturated_share * c.samples >= SATURATED_MIN_SAMPLES
    ]
    dead = [c for c in channels if c.constant and c not in clipped]
    stuck = [c for c in channels if not c.constant and c.stuck_s >= stuck_s and c not in clipped]
    why = f"no verdict for the {name} layout; check the sensor, its driver and its cabling"
    out = []
    if dead:
        out.append(
            Finding(
                f"sensors.{name}.constant",
                Severity.WARNING,
                "readings that never change over the analysis: "
                + ", ".join(f"{c.channel} = {c.stuck_value:.6g} {c.unit}" for c in dead)
                + f" (a dead or disconnected sensor); {why}",
            )
        )
    if stuck:
        out.append(
            Finding(
                f"sensors.{name}.stuck",
                Severity.WARNING,
                "one value repeated for a long stretch: "
                + ", ".join(
                    f"{c.channel} = {c.stuck_value:.6g} {c.unit} for {c.stuck_s:.3g} s"
                    for c in stuck
                )
                + f" (at least {stuck_s:.3g} s in a row is a stuck reading); {why}",
            )
        )
    if clipped:
        out.append(
            Finding(
                f"sensors.{name}.saturated",
                Severity.WARNING,
                "readings at the sensor's range or on a flat extreme outside contacts: "
                + ", ".join(
                    f"{c.channel} {100 * c.saturated_share:.3g} % at {c.saturated_value:.6g} "
                    f"{c.unit}"
                    for c in clipped
                )
                + f" (at least {100 * SATURATED_SHARE:g} % is saturation); {why}",
            )
        )
    return out


def dead(lay: Layout) -> bool:
    """Every channel of the layout holds one value over all its valid samples, events or not
    (a dead sensor: its residual is the whole prediction, and what its detectors find is no
    contact; detection leaves it out, ``ftaudit.detect.silenced``)."""
    first = np.flatnonzero(lay.valid)[:1]
    if first.size == 0:
        return False
    # compared in place (a boolean per reading), not on a copy of the valid rows
    changed = (lay.meas != lay.meas[first]).any(axis=1)
    return not bool(np.any(changed & lay.valid))


def layout_health(
    name: str,
    lay: Layout,
    event_mask: np.ndarray,
    dt: float,
    ranges: tuple[float, ...] | None = None,
    reference: bool = False,
    moving: np.ndarray | None = None,
) -> LayoutHealth:
    """The sanity of every channel of one layout over its finite valid samples outside events
    (``event_mask`` (M,) bool; all of them when at most QUIET_SHARE are outside), on a grid
    of period dt s; ``ranges``: the sensor's range; ``moving`` (M,) bool: where the robot
    moves (the runs then count the event samples there, see the module docstring).
    One compiled pass over the rows (``kernels.channel_runs``, two with ``moving``), or with
    ``reference`` numpy per channel (the same numbers, tested)."""
    keep, checked = health_rows(lay.valid, event_mask)
    runs = None if moving is None else keep | (lay.valid & event_mask & moving)
    limits = _limits(ranges, len(lay.channels))
    names = zip(lay.channels, lay.units, strict=True)
    if reference:
        found = tuple(
            channel_health(ch, unit, lay.meas[:, c], keep, dt, limits[c], runs)
            for c, (ch, unit) in enumerate(names)
        )
    else:
        thresholds = health_thresholds(ranges, len(lay.channels))
        stats = kernels.channel_runs(lay.meas, keep, thresholds)
        wide = None if runs is None else kernels.channel_runs(lay.meas, runs, thresholds)
        return health_of_runs(name, lay, stats, wide, dt, thresholds, checked)
    return LayoutHealth(name, found, tuple(_problems(name, found, dt)), checked)


def health_rows(valid: np.ndarray, event_mask: np.ndarray) -> tuple[np.ndarray, str]:
    """The samples a layout's sanity is checked on, and what they are: its valid samples
    outside events, or all valid ones when at most QUIET_SHARE of them are outside."""
    keep = valid & ~event_mask
    if np.count_nonzero(keep) <= QUIET_SHARE * np.count_nonzero(valid):
        return valid, "all valid samples"
    return keep, "valid samples outside events"


def health_thresholds(ranges: tuple[float, ...] | None, m: int) -> np.ndarray:
    """The clipping levels per channel (NaN: no range known)."""
    return np.array([np.nan if v is None else RANGE_FRACTION * v for v in _limits(ranges, m)])


def health_of_runs(
    name: str, lay: Layout, stats: np.ndarray, wide: np.ndarray | None, dt: float,
    thresholds: np.ndarray, checked: str,
) -> LayoutHealth:  # fmt: skip
    """:func:`layout_health` from ``kernels.channel_runs``' statistics of its rows (and of the
    wider rows with the moving event samples, ``wide``)."""
    names = zip(lay.channels, lay.units, strict=True)
    found = tuple(
        _from_stats(ch, unit, s, dt, thresholds[c], None if wide is None else wide[c])
        for c, ((ch, unit), s) in enumerate(zip(names, stats, strict=True))
    )
    return LayoutHealth(name, found, tuple(_problems(name, found, dt)), checked)


def _from_stats(
    channel: str, unit: str, s: np.ndarray, dt: float, at_range: float, wide: np.ndarray | None
) -> ChannelHealth:
    """A channel's health from its row of ``kernels.channel_runs``: at the range (``|x| >=
    at_range``; NaN: no range), or at the more populated extreme (the max on a tie); the
    longest run from ``wide`` (the row over the runs' samples) where it is longer and not at
    the extreme or the range."""
    ranged = bool(np.isfinite(at_range))
    if ranged:
        rail = int(s[7]), float(s[8])
    else:
        rail = (int(s[4]), float(s[3])) if s[4] >= s[6] else (int(s[6]), float(s[5]))
    run, value = int(s[1]), float(s[2])
    if wide is not None and wide[1] > run:
        at = float(wide[2])
        railed = at in (wide[3], wide[5]) or abs(at) >= at_range
        if not railed:
            run, value = int(wide[1]), at
    return _health(channel, unit, int(s[0]), run, value, rail, dt, ranged)
