"""Contact localisation on the independent engine (``tests/engine_locate.py``'s suite: pushes
at points MuJoCo finds on the panda's and the ur5's collision surfaces): the link each layout
isolates is the push's, and the point lies near the push's. ``benchmarks/engine_locate.py``
prints the table."""

from __future__ import annotations

import numpy as np
import pytest

from tests.engine_locate import SUITE, Located, localisation, log_for

pytestmark = pytest.mark.slow

LINK_RIGHT = 0.95  # of the events a layout isolates
FUSED_ISOLATES = 0.9  # of the pushes, with both layouts
MEDIAN_M, P95_M = 0.03, 0.06  # point error with both layouts


@pytest.fixture(scope="module")
def rows() -> list[Located]:
    out: list[Located] = []
    for case in SUITE:
        out += localisation(case, log_for(case))
    return out


def _errors(rows: list[Located], layout: str) -> np.ndarray:
    return np.array(
        [r.point_error_m for r in rows if r.layout == layout and r.point_error_m is not None]
    )


def test_every_push_is_an_event_and_each_layout_isolates_the_right_link(rows):
    assert len({r.log for r in rows}) == len(SUITE) and all(r.found for r in rows)
    for layout in ("joints", "base", "fused"):
        iso = [r for r in rows if r.layout == layout and r.isolated]
        right = sum(r.link_right for r in iso)
        assert iso and right >= LINK_RIGHT * len(iso), (layout, right, len(iso))
    fused = [r for r in rows if r.layout == "fused"]
    assert sum(r.isolated for r in fused) >= FUSED_ISOLATES * len(fused)


def test_the_point_with_both_layouts_within_3_cm_median(rows):
    err = _errors(rows, "fused")
    assert err.size >= 20 and np.median(err) <= MEDIAN_M, np.median(err)


def test_the_point_with_both_layouts_within_6_cm_p95(rows):
    err = _errors(rows, "fused")
    assert np.percentile(err, 95) <= P95_M, np.percentile(err, 95)
