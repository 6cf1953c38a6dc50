"""The minimum detectable force ftaudit predicts is honest.

Runs benchmarks/calibrate_mdf.py's fixed-point calibration on one seed per layout: step contacts
at factor x the log's own predicted minimum detectable force (pose, direction, link, duration).
Bounds come from the binomial distribution of the detected count under the promised
detection probability, not from tuning.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from scipy.stats import binom

_spec = importlib.util.spec_from_file_location(
    "calibrate_mdf", Path(__file__).parents[1] / "benchmarks" / "calibrate_mdf.py"
)
assert _spec is not None and _spec.loader is not None
calibrate = importlib.util.module_from_spec(_spec)
sys.modules["calibrate_mdf"] = calibrate  # dataclasses look their module up
_spec.loader.exec_module(calibrate)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["joints", "base"])
def test_predicted_mdf_is_detected_with_the_promised_probability(layout, tmp_path):
    """At 1x the log's own prediction, the detected count is what P_D = 0.99 allows (misses
    beyond the 0.1 % binomial tail fail); at 0.5x, detection is the exception (below half)."""
    half, one = calibrate.run(71, layout, tmp_path, duration_s=40.0, factors=(0.5, 1.0))
    assert one.planned >= 10
    # the fixed point was reached: every contact sits at (or just above) its own prediction
    assert one.in_band and half.in_band, (one, half)
    allowed_misses = int(binom.isf(1e-3, one.planned, 1 - calibrate.P_DETECT))
    assert one.planned - one.hits <= allowed_misses, (one.hits, one.planned)
    assert half.hits < 0.5 * half.planned, (half.hits, half.planned)
