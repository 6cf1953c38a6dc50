"""Contact localisation on the independent engine (``tests/engine_locate.py``'s suite: pushes
at points MuJoCo finds on the panda's and the ur5's collision surfaces, and obstacles the
planned motion runs the links into): the link each layout isolates is the contact's, and the
point lies near the contact's. ``benchmarks/engine_locate.py`` prints the table."""

from __future__ import annotations

import numpy as np
import pytest

from tests.engine_locate import SUITE, Kind, Located, located

pytestmark = pytest.mark.slow

LINK_RIGHT = 0.95  # of the events a layout isolates
FUSED_ISOLATES = 0.9  # of the pushes, with both layouts
MEDIAN_M, P95_M = 0.03, 0.06  # point error with both layouts


@pytest.fixture(scope="module")
def rows() -> list[Located]:
    return list(located())


def _pushes(rows: list[Located]) -> list[Located]:
    return [r for r in rows if r.kind is Kind.PUSH]


def _errors(rows: list[Located], layout: str) -> np.ndarray:
    return np.array(
        [r.point_error_m for r in rows if r.layout == layout and r.point_error_m is not None]
    )


def _link_right(rows: list[Located]) -> dict[str, tuple[int, int]]:
    out = {}
    for layout in ("joints", "base", "fused"):
        iso = [r for r in rows if r.layout == layout and r.isolated]
        out[layout] = sum(r.link_right for r in iso), len(iso)
    return out


def test_every_push_is_an_event_and_each_layout_isolates_the_right_link(rows):
    rows = _pushes(rows)
    assert len({r.log for r in rows}) == len(SUITE) and all(r.found for r in rows)
    for layout, (right, iso) in _link_right(rows).items():
        assert iso and right >= LINK_RIGHT * iso, (layout, right, iso)
    fused = [r for r in rows if r.layout == "fused"]
    assert sum(r.isolated for r in fused) >= FUSED_ISOLATES * len(fused)


def test_the_point_with_both_layouts_within_3_cm_median(rows):
    err = _errors(_pushes(rows), "fused")
    assert err.size >= 20 and np.median(err) <= MEDIAN_M, np.median(err)


def test_the_point_with_both_layouts_within_6_cm_p95(rows):
    err = _errors(_pushes(rows), "fused")
    assert np.percentile(err, 95) <= P95_M, np.percentile(err, 95)


@pytest.mark.parametrize("kind", [Kind.OBSTACLE, None], ids=["obstacles", "all"])
def test_each_layout_isolates_the_right_link_of_every_contact(rows, kind):
    rows = [r for r in rows if kind is None or r.kind is kind]
    assert all(r.found for r in rows)
    for layout, (right, iso) in _link_right(rows).items():
        assert iso and right >= LINK_RIGHT * iso, (layout, right, iso)


@pytest.mark.parametrize("kind", [Kind.OBSTACLE, None], ids=["obstacles", "all"])
def test_the_point_of_every_contact_with_both_layouts_within_3_cm_median_6_cm_p95(rows, kind):
    err = _errors([r for r in rows if kind is None or r.kind is kind], "fused")
    assert err.size >= 10 and np.median(err) <= MEDIAN_M, np.median(err)
    assert np.percentile(err, 95) <= P95_M, np.percentile(err, 95)


COVERED = 0.9  # of a layout's points on the right link, within twice their stated uncertainty


@pytest.mark.parametrize("layout", ["joints", "base", "fused"])
def test_the_stated_uncertainty_covers_the_point_error(rows, layout):
    """The point's stated uncertainty (an RMS distance: the readings' noise, the surface's
    sampling and the point's motion over the event) is at least half its error in 90 % of
    every kind of contact a layout places on the right link."""
    placed = [r for r in rows if r.layout == layout and r.point_error_m is not None]
    err = np.array([r.point_error_m for r in placed])
    unc = np.array([r.point_uncertainty_m for r in placed])
    assert err.size >= 20 and np.mean(err <= 2 * unc) >= COVERED, np.mean(err <= 2 * unc)
