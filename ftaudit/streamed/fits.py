"""The model-fit statistics of a log in time blocks (``pipeline.model_fits``): each layout's
fit over its valid samples outside the events and over all of them, in the statistics' two
passes over the front end's blocks spilled (``residuals.FitAccumulator``)."""

from __future__ import annotations

import numpy as np

from ftaudit.residuals import FitAccumulator, Layout, ModelFit
from ftaudit.streamed.detection import Blocks


def model_fits(b: Blocks, mask: np.ndarray, sigma: dict[str, np.ndarray]) -> dict[str, ModelFit]:
    """Each layout's ModelFit (the residual as measured against the readings), with the filter's
    noise sigma per channel (``sigma``; NaN where a layout has none)."""
    out = {}
    for name, lay in b.layouts.items():
        acc = {outside: FitAccumulator(lay.channels, lay.units) for outside in (True, False)}
        for second in (False, True):
            for lo, hi in b.rows:
                block = Layout(
                    lay.channels,
                    lay.units,
                    b.column(f"tested.{name}.meas", lo, hi),  # the readings, as measured
                    b.column(f"layouts.{name}.res", lo, hi),
                    b.column(f"layouts.{name}.valid", lo, hi),
                )
                for outside, a in acc.items():
                    a.add(block, mask[lo:hi] if outside else None)
            if not second:
                for a in acc.values():
                    a.centre()
        s = sigma.get(name, np.full(len(lay.channels), np.nan))
        out[name] = ModelFit(acc[True].result(), acc[False].result(), np.asarray(s, np.float64))
    return out
