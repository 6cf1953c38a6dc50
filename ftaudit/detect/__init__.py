"""Collision detection on the residuals: the filter's noise model (``filter_noise``), multi-scale
GLR detection and the grouping of its alarms (``glr``), which segments stand (``confirm``), the
events' extents timed on the momentum residual (``timing``, ``extents``, and the change point's
``likelihood``), what each event was (``describe``), the filter's consistency
(``consistency``), a persistent load (``load``),
and the stage that runs them in passes (``analysis.analyse_events``). The records they exchange
are in ``records``."""

from ftaudit.detect.analysis import (
    analyse_events,
    detector_channels,
    innovation_covariance,
    per_layout,
    silenced,
)
from ftaudit.detect.filter_noise import estimate_noise, filter_params, noise_model
from ftaudit.detect.glr import (
    Cumulative,
    cumulative,
    detect,
    detect_reference,
    normalised_innovations,
    partition,
    runs,
    thresholds,
    valid_count,
    window_statistic,
)
from ftaudit.detect.load import static_load
from ftaudit.detect.records import (
    Consistency,
    Detection,
    Event,
    EventAnalysis,
    Extent,
    LayoutFilter,
    Noise,
    StaticLoad,
    Thresholds,
    Timing,
)

__all__ = [
    "Consistency",
    "Cumulative",
    "Detection",
    "Event",
    "EventAnalysis",
    "Extent",
    "LayoutFilter",
    "Noise",
    "StaticLoad",
    "Thresholds",
    "Timing",
    "analyse_events",
    "cumulative",
    "detect",
    "detect_reference",
    "detector_channels",
    "estimate_noise",
    "filter_params",
    "innovation_covariance",
    "noise_model",
    "normalised_innovations",
    "partition",
    "per_layout",
    "runs",
    "silenced",
    "static_load",
    "thresholds",
    "valid_count",
    "window_statistic",
]
