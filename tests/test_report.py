"""Report figures: the forked fast path renders the same PNG bytes as the plain loop."""

from __future__ import annotations

from ftaudit import report
from ftaudit import simulate as sim
from ftaudit.config import CellConfig
from ftaudit.pipeline import analyze
from ftaudit.records import LogFormat

from .conftest import noisy_config


def test_parallel_figures_equal_sequential(tmp_path):
    cfg = noisy_config(duration_s=4.0, rest_s=1.5)
    path = tmp_path / "log.mcap"
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    a = analyze(path, CellConfig())
    one = report.figures(a, workers=1)
    two = report.figures(a, workers=2)
    assert list(one) == list(two)  # same figures, same order
    assert len(one) >= 12
    for key in one:
        assert one[key] == two[key], key
        assert one[key].startswith("data:image/png;base64,")
