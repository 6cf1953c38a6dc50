"""Onset and release of events on independent-engine contacts: pushes rising over 1-3 ms and
obstacle impacts, timed against the engine's truth.

The logs carry 1e-4 rad/s of velocity noise: at the engine's default 1e-3 the fused detector's
false alarms (a matter of the noise model, not of timing) fall next to the contacts and join
them; the benchmark ``benchmarks/engine_timing.py --v-noise 1e-3`` gives both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from ftaudit.config import AlignmentConfig, CellConfig
from ftaudit.pipeline import analyze
from tests.engine import motion, record
from tests.engine_contacts import ROBOTS, Timing, log_for, scenario, timings

ONSET_MEDIAN_S, ONSET_WORST_S, RELEASE_MEDIAN_S = 0.005, 0.010, 0.020


def _short() -> record.Scenario:
    """Panda, 4 s: two pushes (40 N on link 5 rising over 2 ms, 150 N on link 7 over 1 ms) and
    one impact of the hand's probe on an obstacle."""
    return record.Scenario(
        robot="panda",
        duration_s=4.0,
        seed=5,
        motion=motion.Kind.SINES,
        pushes=(
            record.Push("panda_link5", 1.5, 0.2, (0.0, 30.0, -26.5), (0.0, 0.0, 0.05), 0.002),
            record.Push("panda_link7", 2.4, 0.15, (120.0, 0.0, 90.0), (0.0, 0.02, 0.0), 0.001),
        ),
        obstacles=(
            record.Obstacle("panda_hand", 3.2, 0.02, probe=(0.0, 0.0, 0.05), timeconst_s=0.01),
        ),
        v_noise=1e-4,
    )


def test_a_short_log_is_timed_within_bounds(tmp_path: Path) -> None:
    got, tails, _ = timings(log_for(_short(), tmp_path))
    assert len(got) == 3 and all(r.start_error_s is not None for r in got)
    on = np.array([r.start_error_s for r in got], dtype=float)
    off = np.array([r.end_error_s for r in got], dtype=float)
    assert np.median(np.abs(on)) <= ONSET_MEDIAN_S and np.abs(on).max() <= ONSET_WORST_S, on
    assert np.median(np.abs(off)) <= RELEASE_MEDIAN_S, off
    assert tails == 0
    # the onset's uncertainty is reported, and it is a fraction of a window, not zero
    u = np.array([r.start_uncertainty_s for r in got], dtype=float)
    assert np.all(np.isfinite(u)) and np.all((u > 0) & (u < 0.01)), u


def test_two_held_pushes_are_two_events_timed_at_both_ends(tmp_path: Path) -> None:
    """The ur5's two pushes on tool0, 119 N held 0.53 s and 141 N, 1.5 s apart: the filter's
    bias follows the held force, so a detection pass sees only each push's onset and release;
    followed on the momentum residual into the release, each push is one event timed within
    1 ms at both ends, and no other event is reported."""
    cfg = CellConfig(alignment=AlignmentConfig(clock_offset_s=0.0))
    got, tails, other = timings(log_for(scenario("ur5", 2), tmp_path), cfg)
    pushes = [r for r in got if r.kind == "push"]
    assert len(pushes) == 2 and tails == 0 and other == 0
    for r in pushes:
        assert r.start_error_s is not None and r.end_error_s is not None
        assert abs(r.start_error_s) <= 1e-3 and abs(r.end_error_s) <= 1e-3, r


@pytest.mark.slow
def test_many_contacts_are_timed_within_bounds() -> None:
    """Three robots x four seeds, two pushes and one impact each (10-300 N, links from the
    third out, rises of 1-3 ms): median and worst onset error, median release error, no tail
    events. The F/T clock offset is given (the engine's, 0) as a cell file would give it: an
    estimate off by a fraction of a millisecond leaves, after a violent push, a base residual
    of the wrench's rate times that error, which is the alignment's matter, not the timing's."""
    rows, tails = _isolated()
    found = [r for r in rows if r.start_error_s is not None]
    assert len(rows) >= 20 and len(found) >= 0.95 * len(rows)
    on = np.abs(np.array([r.start_error_s for r in found], dtype=float))
    off = np.abs(np.array([r.end_error_s for r in found], dtype=float))
    assert np.median(on) <= ONSET_MEDIAN_S and on.max() <= ONSET_WORST_S, on
    assert np.median(off) <= RELEASE_MEDIAN_S, off
    assert tails == 0


def _isolated() -> tuple[list[Timing], int]:
    """The isolated contacts of three robots x four seeds with their events, and the tail
    events of all."""
    cfg = CellConfig(alignment=AlignmentConfig(clock_offset_s=0.0))
    rows, tails = [], 0
    for robot in ROBOTS:
        for seed in range(4):
            got, t, _ = timings(log_for(scenario(robot, seed), Path("/tmp/tm-logs")), cfg)
            rows += got
            tails += t
    # back-to-back contacts (a grazing obstacle touching again, a push as the probe leaves the
    # sphere) have no release of their own to time: the bounds are on isolated contacts
    return [r for r in rows if r.isolated], tails


@pytest.mark.slow
def test_the_onset_uncertainty_covers_the_truth() -> None:
    """The same contacts: the true first contact lies within 2 reported uncertainties of the
    event's start as often as a normal error would (the count outside at most the 99.5 %
    quantile of Binomial(n, 4.55 %))."""
    rows, _ = _isolated()
    found = [r for r in rows if r.start_error_s is not None and r.start_uncertainty_s]
    err = np.array([r.start_error_s for r in found], dtype=float)
    u = np.array([r.start_uncertainty_s for r in found], dtype=float)
    outside = int(np.sum(np.abs(err) > 2 * u))
    assert len(found) >= 20
    assert outside <= binom.ppf(0.995, len(found), 0.0455), (outside, len(found))


_WEAK_PUSHES = (  # (link, start s, duration s, force N): pushes of seed 87 at their own MDF
    ("panda_link7", 2.0000, 0.1, (-0.1436, 0.0067, -0.0397)),
    ("panda_link5", 3.8086, 0.1, (0.1796, 0.0717, 0.0574)),
    ("panda_link6", 6.0816, 0.5, (0.0048, 0.0442, 0.0398)),
    ("panda_link5", 8.6825, 0.1, (0.1349, -0.1361, 0.0703)),
    ("panda_link6", 10.2838, 0.5, (-0.0222, 0.0661, 0.0033)),
    ("panda_link7", 12.5064, 0.1, (-0.1107, -0.1130, -0.0474)),
    ("panda_link6", 14.2166, 0.5, (-0.0360, -0.0617, -0.0245)),
    ("panda_link5", 16.7650, 0.5, (0.0825, -0.0359, -0.0074)),
    ("panda_link5", 19.4445, 0.5, (0.0559, -0.0243, -0.0693)),
    ("panda_link7", 21.8833, 0.5, (-0.0119, -0.0947, 0.0993)),
    ("panda_link5", 24.3261, 0.5, (0.0007, -0.0594, 0.0022)),
    ("panda_link5", 26.8000, 0.1, (-0.1025, 0.0015, 0.1467)),
    ("panda_link5", 28.9604, 0.1, (-0.1633, 0.0118, -0.0301)),
    ("panda_link7", 30.7399, 0.5, (0.0387, 0.0416, -0.0212)),
    ("panda_link5", 33.1865, 0.1, (0.1241, 0.0764, 0.0164)),
    ("panda_link5", 34.8086, 0.1, (-0.0465, -0.1286, -0.1874)),
    ("panda_link6", 36.9741, 0.1, (0.0192, 0.1204, -0.1293)),
)


@pytest.mark.slow
def test_weak_pushes_summed_by_a_long_window_stay_apart(tmp_path: Path) -> None:
    """Base sensor only, 17 pushes of 0.03-0.25 N each at its own minimum detectable force. A
    long detection window summed the pushes at 21.9 s and 24.3 s (and two more) into one
    event of 5 s; timed on the momentum residual as one stretch, the sensor's drift over it
    and the velocities' white noise, shared by the wrench's six channels, made three stretches
    of a few ms beside the pushes, and both pushes were lost. Each push overlaps an event,
    those two are separate events, and no event lies outside the pushes."""
    sc = record.Scenario(
        robot="panda",
        duration_s=40.0,
        seed=87,
        motion=motion.Kind.SINES,
        joint_torques=False,
        ft_rate_hz=1000.0,
        pushes=tuple(
            record.Push(link, t, d, f, (0.0, 0.0, 0.0), 0.002) for link, t, d, f in _WEAK_PUSHES
        ),
    )
    path = tmp_path / "weak.mcap"
    record.write(sc, path)
    events = analyze(path, CellConfig()).events.events
    spans = [(t, t + d) for _, t, d, _ in _WEAK_PUSHES]
    hits = [[e for e in events if e.t_start_s <= b and e.t_end_s >= a] for a, b in spans]
    assert all(hits), [s for s, h in zip(spans, hits, strict=True) if not h]
    assert hits[9] and hits[10] and not set(map(id, hits[9])) & set(map(id, hits[10]))
    outside = [e for e in events if not any(e.t_start_s <= b and e.t_end_s >= a for a, b in spans)]
    assert not outside, [(e.t_start_s, e.t_end_s) for e in outside]
