"""The minimum detectable force ftaudit predicts is honest on the independent engine's logs.

Runs benchmarks/engine_mdf.py on one seed per layout: pushes in MuJoCo at factor x the log's own
predicted minimum detectable force (pose, direction, link, duration). The bounds come from the
binomial distribution of the found count under the promised detection probability.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from scipy.stats import binom

from ftaudit.config import CellConfig
from ftaudit.detect.records import Event
from ftaudit.pipeline import analyze
from tests.engine import motion, record

_spec = importlib.util.spec_from_file_location(
    "engine_mdf", Path(__file__).parents[1] / "benchmarks" / "engine_mdf.py"
)
assert _spec is not None and _spec.loader is not None
engine_mdf = importlib.util.module_from_spec(_spec)
sys.modules["engine_mdf"] = engine_mdf
_spec.loader.exec_module(engine_mdf)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["joints", "base"])
def test_engine_pushes_at_the_promised_force_are_found(layout: str, tmp_path: Path) -> None:
    """At 1x the log's own prediction the found count is what P_D = 0.99 allows (misses beyond
    the 0.1 % binomial tail fail); at 0.5x, finding is the exception (below half)."""
    half, one = engine_mdf.run(83, layout, tmp_path, duration_s=40.0)
    assert one.planned >= 10
    allowed_misses = int(binom.isf(1e-3, one.planned, 1 - engine_mdf.calibrate.P_DETECT))
    assert one.planned - one.hits <= allowed_misses, (one.hits, one.planned)
    assert half.hits < 0.5 * half.planned, (half.hits, half.planned)
    # the forces sat at their own prediction (within the fixed point's band, or close to it)
    assert one.ratio_min > 0.8 and half.ratio_max < 0.6, (one, half)


_Push = tuple[str, float, float, tuple[float, float, float]]  # link, start s, duration s, force N


def _base_only_events(
    seed: int, kind: motion.Kind, pushes: tuple[_Push, ...], folder: Path
) -> tuple[list[list[Event]], list[Event]]:
    """The events of a 40 s base-only panda log (the MDF benchmark's scenario) with
    ``pushes``, and each push's overlapping events."""
    sc = record.Scenario(
        robot="panda", duration_s=40.0, seed=seed, motion=kind, joint_torques=False,
        ft_rate_hz=1000.0,
        pushes=tuple(record.Push(f, t, d, F, (0.0, 0.0, 0.0), 0.002) for f, t, d, F in pushes),
    )  # fmt: skip
    path = folder / "weak.mcap"
    record.write(sc, path)
    events = analyze(path, CellConfig()).events.events
    spans = [(t, t + d) for _, t, d, _ in pushes]
    hits = [[e for e in events if e.t_start_s <= b and e.t_end_s >= a] for a, b in spans]
    outside = [e for e in events if not any(e.t_start_s <= b and e.t_end_s >= a for a, b in spans)]
    return hits, outside


_SEED87: tuple[_Push, ...] = (  # seed 87's pushes at their own MDF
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
    hits, outside = _base_only_events(87, motion.Kind.SINES, _SEED87, tmp_path)
    assert all(hits), [p[1] for p, h in zip(_SEED87, hits, strict=True) if not h]
    assert hits[9] and hits[10] and not set(map(id, hits[9])) & set(map(id, hits[10]))
    assert not outside, [(e.t_start_s, e.t_end_s) for e in outside]


_SEED84: tuple[_Push, ...] = (  # seed 84's pushes at their own MDF
    ("panda_link5", 2.0000, 0.1, (0.0405, -0.1369, -0.0520)),
    ("panda_link6", 3.8519, 0.5, (0.0171, 0.0626, 0.0006)),
    ("panda_link5", 6.1482, 0.1, (-0.1754, -0.0904, -0.0504)),
    ("panda_link6", 7.8553, 0.1, (-0.0483, -0.1239, -0.0559)),
    ("panda_link6", 10.2432, 0.5, (0.0581, -0.0114, -0.0129)),
    ("panda_link7", 13.1746, 0.5, (-0.0631, 0.0439, 0.0362)),
    ("panda_link6", 15.9809, 0.1, (0.1131, 0.2100, 0.1074)),
    ("panda_link5", 17.9177, 0.5, (0.0098, 0.0528, 0.0092)),
    ("panda_link7", 19.9939, 0.5, (0.0489, -0.0240, -0.0251)),
    ("panda_link5", 22.6951, 0.1, (0.0311, -0.1518, 0.1434)),
    ("panda_link7", 24.4166, 0.1, (0.1438, -0.0873, -0.0264)),
    ("panda_link7", 26.0297, 0.1, (-0.0947, -0.1394, 0.0104)),
    ("panda_link6", 27.9745, 0.5, (0.0513, -0.0536, 0.0365)),
    ("panda_link7", 30.4099, 0.5, (-0.0157, 0.1283, 0.1094)),
    ("panda_link7", 32.6347, 0.1, (0.1423, 0.0486, -0.0078)),
    ("panda_link6", 34.9004, 0.5, (-0.1498, -0.0381, -0.0581)),
    ("panda_link6", 37.8048, 0.1, (-0.1192, -0.0890, -0.0716)),
)


@pytest.mark.slow
def test_weak_held_pushes_found_with_the_bias_tracking_stand_frozen(tmp_path: Path) -> None:
    """Base sensor only, point-to-point moves, 17 pushes at their own MDF. The 0.06 N pushes
    held 0.5 s at 3.85 s and 10.24 s are found by a pass with the bias tracking; the next
    pass freezes the bias over them, and the frozen test (the bias error at the freeze shared
    by every sample) did not confirm them, so the passes found and lost them in turn and the
    fourth pass lost them. Every push overlaps an event, and no event lies outside them."""
    hits, outside = _base_only_events(84, motion.Kind.MOVES, _SEED84, tmp_path)
    assert all(hits), [p[1] for p, h in zip(_SEED84, hits, strict=True) if not h]
    assert not outside, [(e.t_start_s, e.t_end_s) for e in outside]
