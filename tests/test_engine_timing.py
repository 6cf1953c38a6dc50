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
