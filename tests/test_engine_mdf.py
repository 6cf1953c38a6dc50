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
