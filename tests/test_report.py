"""Report figures: the forked fast path renders the same PNG bytes as the plain loop."""

from __future__ import annotations

import numpy as np
import pytest

from ftaudit import report
from ftaudit import simulate as sim
from ftaudit.config import CellConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

from .conftest import noisy_config


@pytest.fixture(scope="module")
def a(tmp_path_factory):
    cfg = noisy_config(duration_s=4.0, rest_s=1.5)
    path = tmp_path_factory.mktemp("report") / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return analyze(path, CellConfig())


def test_parallel_figures_equal_sequential(a):
    one = report.figures(a, workers=1)
    two = report.figures(a, workers=2)
    assert list(one) == list(two)  # same figures, same order
    assert len(one) >= 12
    for key in one:
        assert one[key] == two[key], key
        assert one[key].startswith("data:image/png;base64,")


def test_filter_figures_nis_series_equals_the_plain_one(a):
    """The NIS series made beside the filter figures (one recomputation of the outputs) is
    nis_series's, made from its own recomputation a few seconds at a time."""
    t_s = (a.grid.t_ns - a.grid.t_ns[0]) * 1e-9
    dt = a.grid.period_ns * 1e-9
    assert a.events.filters
    for f in a.events.filters.values():
        _, got = report.filter_figures(t_s, f, [], "t", a.events.mask)
        want = report.nis_series(f, a.events.mask, dt)
        assert got is not None and got[1:] == want[1:]
        assert got[0].size == want[0].size > 0
        np.testing.assert_array_equal(got[0], want[0])
