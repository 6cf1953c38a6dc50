"""False alarms on contact-free logs of the independent engine stay within the budget.

Every event found in a contact-free MuJoCo log (``tests.engine``) is a false alarm. The
detector's budget is ``false_alarms_per_hour`` (default 1) for each detector; over H hours the
count of one detector must not exceed the Poisson bound, the smallest k with ``P(N > k) <=
level`` for ``N ~ Poisson(rate H)``. The engine's noise-free runs are cached (the sensor noise
is added when a log is written), so the slow test's hour of logs costs its analysis only once
the runs exist.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from ftaudit import pipeline
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig
from tests.engine import motion, record

CASES = (
    ("panda", motion.Kind.SINES, 1),
    ("lwa4d", motion.Kind.MOVES, 1),
    ("panda", motion.Kind.MOVES, 2),
    ("lwa4d", motion.Kind.SINES, 2),
    ("panda", motion.Kind.SINES, 3),
    ("lwa4d", motion.Kind.MOVES, 3),
    ("panda", motion.Kind.MOVES, 4),
    ("lwa4d", motion.Kind.SINES, 4),
)
RUN_FIELDS = ("t_ns", "q", "v", "qacc", "tau", "wrench", "contact_force")
CACHE = Path(os.environ.get("FTAUDIT_ENGINE_CACHE", Path(tempfile.gettempdir()) / "fa-logs"))


def poisson_bound(hours: float, rate: float, level: float) -> int:
    """The smallest k with P(N > k) <= level for N ~ Poisson(rate * hours)."""
    lam = rate * hours
    k, term = 0, math.exp(-lam)
    cdf = term
    while 1.0 - cdf > level:
        k += 1
        term *= lam / k
        cdf += term
    return k


def _run(cache: Path, sc: record.Scenario) -> record.Run:
    """The engine's noise-free run of ``sc``, simulated once and kept in ``cache``."""
    path = cache / f"run-{sc.robot}-{sc.motion.value}-{sc.seed}-{sc.duration_s:g}.npz"
    if path.exists():
        z = np.load(path)
        names = tuple(str(x) for x in z["joint_names"])
        return record.Run(**{k: z[k] for k in RUN_FIELDS}, joint_names=names)
    run = record.simulate(sc)
    tmp = path.with_suffix(".part.npz")
    np.savez(tmp, **{k: getattr(run, k) for k in RUN_FIELDS}, joint_names=run.joint_names)
    tmp.rename(path)
    return run


def engine_log(
    cache: Path,
    robot: str,
    kind: motion.Kind,
    seed: int,
    duration_s: float,
    v_noise: float,
    joint_torques: bool = True,
) -> Path:
    """A contact-free engine log with the default sensor noise and ``v_noise`` (rad/s), with
    the joint torques or, not ``joint_torques``, the base sensor only."""
    only = "" if joint_torques else "-base"
    path = cache / f"log-{robot}-{kind.value}-{seed}-{duration_s:g}-{v_noise:g}{only}.mcap"
    if path.exists():
        return path
    sc = record.Scenario(
        robot=robot, duration_s=duration_s, seed=seed, motion=kind, v_noise=v_noise,
        joint_torques=joint_torques,
    )  # fmt: skip
    run = _run(cache, sc)
    js, ws = record.streams(sc, run)
    from ftaudit import ingest
    from ftaudit.records import LogFormat
    from tests.engine import scene

    text, _ = scene.urdf_text(robot)
    tmp = path.with_suffix(".part.mcap")
    tmp.unlink(missing_ok=True)
    ingest.write_log(
        tmp, LogFormat.ROS2_MCAP, joints=[js], wrenches=[ws] if ws else [], robot_description=text
    )
    tmp.rename(path)
    return path


def count_events(path: Path) -> tuple[dict[str, int], Analysis]:
    """Events per detector (an event counts for every detector that saw it) and in all."""
    a = pipeline.analyze(path, CellConfig())
    counts = {d: 0 for d in ("joints", "base", "fused")}
    for e in a.events.events:
        for d in e.detectors:
            counts[d] += 1
    counts["events"] = len(a.events.events)
    return counts, a


def test_poisson_bound_known_values() -> None:
    """P(N > 4) = 0.0037 and P(N > 3) = 0.019 for Poisson(1): the 1 % bound of one hour is 4."""
    assert poisson_bound(1.0, 1.0, 0.01) == 4
    assert poisson_bound(2.0, 1.0, 0.01) == 6
    assert poisson_bound(1 / 60, 1.0, 0.01) == 1


def test_a_short_noisy_engine_log_has_no_false_alarm(tmp_path: Path) -> None:
    """40 s of panda SINES with noisy logged velocities (1e-3 rad/s): no event in any detector
    (the budget allows 1/90 of one here; with the window sums taken as white, tens of them)."""
    path = engine_log(tmp_path, "panda", motion.Kind.SINES, 5, 40.0, 1e-3)
    counts, a = count_events(path)
    assert counts == {"joints": 0, "base": 0, "fused": 0, "events": 0}
    cov = a.events.window_cov
    assert cov is not None and cov.lag == 51
    # what the statistic accounts for (measured here: lag-1 autocorrelation 0.88..0.91 of the
    # base moments, 0.78 between a joint and a base channel): the velocity noise's derivative
    # is coloured and reaches both layouts
    g = cov.gamma
    assert np.min(np.diag(g[1])[10:] / np.diag(g[0])[10:]) > 0.6
    d = np.sqrt(np.diag(g[0]))
    assert np.abs(g[0][:7, 7:] / np.outer(d[:7], d[7:])).max() > 0.5


def _totals(cases: tuple[tuple[str, motion.Kind, int], ...], v_noise: float) -> dict[str, int]:
    CACHE.mkdir(parents=True, exist_ok=True)
    totals = {d: 0 for d in ("joints", "base", "fused")}
    for robot, kind, seed in cases:
        counts, _ = count_events(engine_log(CACHE, robot, kind, seed, 450.0, v_noise))
        for d in totals:
            totals[d] += counts[d]
    return totals


@pytest.mark.slow
@pytest.mark.parametrize("v_noise", [1e-3, 1e-4])
def test_an_hour_of_engine_logs_keeps_the_budget(v_noise: float) -> None:
    """One hour (8 logs of 7.5 min: panda and lwa4d, SINES and MOVES, 4 seeds; the panda's
    quintic moves make the jerk jump at every start and end, up to 480 rad/s^3): every
    detector's count within the Poisson bound of the default budget at the 1 % level."""
    totals = _totals(CASES, v_noise)
    bound = poisson_bound(1.0, CellConfig().detection.false_alarms_per_hour, 0.01)
    assert max(totals.values()) <= bound, totals


@pytest.mark.slow
@pytest.mark.parametrize("v_noise", [1e-3, 1e-4])
def test_engine_logs_without_acceleration_jumps_keep_the_budget(v_noise: float) -> None:
    """The 45 minutes of those logs whose accelerations do not jump (every SINES log and the
    lwa4d's moves): every detector within the Poisson bound of 0.75 h at the 1 % level."""
    smooth = tuple(c for c in CASES if not (c[0] == "panda" and c[1] is motion.Kind.MOVES))
    totals = _totals(smooth, v_noise)
    hours = len(smooth) * 450.0 / 3600.0
    bound = poisson_bound(hours, CellConfig().detection.false_alarms_per_hour, 0.01)
    assert max(totals.values()) <= bound, totals
