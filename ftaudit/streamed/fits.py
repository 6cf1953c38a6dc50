"""The model-fit statistics of a log in time blocks (``pipeline.model_fits``): each layout's
fit over its valid samples outside the events and over all of them, and its channels'
plausibility slopes (``plausibility.channel_slopes``), in the statistics' two passes over the
front end's blocks spilled (``residuals.FitAccumulator``)."""

from __future__ import annotations

import numpy as np

from ftaudit import plausibility
from ftaudit.residuals import FitAccumulator, Layout, ModelFit
from ftaudit.streamed.detection import Blocks


def _block(b: Blocks, name: str, lo: int, hi: int) -> Layout:
    """Rows lo..hi-1 of a layout: the readings, the residual as measured and its validity."""
    lay = b.layouts[name]
    return Layout(
        lay.channels,
        lay.units,
        b.column(f"tested.{name}.meas", lo, hi),
        b.column(f"layouts.{name}.res", lo, hi),
        b.column(f"layouts.{name}.valid", lo, hi),
    )


def model_fits(b: Blocks, mask: np.ndarray, sigma: dict[str, np.ndarray]) -> dict[str, ModelFit]:
    """Each layout's ModelFit (the residual as measured against the readings), with the filter's
    noise sigma per channel (``sigma``; NaN where a layout has none)."""
    out = {}
    for name, lay in b.layouts.items():
        acc = {outside: FitAccumulator(lay.channels, lay.units) for outside in (True, False)}
        for second in (False, True):
            for lo, hi in b.rows:
                block = _block(b, name, lo, hi)
                for outside, a in acc.items():
                    a.add(block, mask[lo:hi] if outside else None)
            if not second:
                for a in acc.values():
                    a.centre()
        s = sigma.get(name, np.full(len(lay.channels), np.nan))
        out[name] = ModelFit(acc[True].result(), acc[False].result(), np.asarray(s, np.float64))
    return out


def plausibility_slopes(
    b: Blocks, mask: np.ndarray, sigma: dict[str, np.ndarray]
) -> dict[str, plausibility.LayoutSlopes]:
    """Each layout's channel slopes over its valid, finite samples outside the events."""
    out = {}
    for name, lay in b.layouts.items():
        acc = FitAccumulator(lay.channels, lay.units)
        for second in (False, True):
            for lo, hi in b.rows:
                block = _block(b, name, lo, hi)
                acc.add(block, ~plausibility.plausible_rows(block, ~mask[lo:hi]))
            if not second:
                acc.centre()
        out[name] = plausibility.slopes_from_moments(name, lay.channels, *acc.moments(),
                                                     sigma[name])  # fmt: skip
    return out
