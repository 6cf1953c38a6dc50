"""The detection stage's records: the noise model, thresholds, detections, event extents,
the persistent load, each layout's filter, the events and the stage's whole result."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit import kalman
from ftaudit.residuals import Layout
from ftaudit.whitening import WindowCovariance

if TYPE_CHECKING:
    from ftaudit.contact.locate import ContactEstimate

STATIC_LOAD_MIN_VARIATION = 0.01  # share of a direction's effect that changes with the pose
STATIC_LOAD_MAX_WEIGHTS = 1.0  # a plausible persistent load force is at most the arm's weight


@dataclass(frozen=True)
class Noise:
    """The noise model of one layout, per channel: sigma (unit), bias_rw (unit/sqrt s),
    drift_rw (unit/s/sqrt s), and where each came from ("log" or "cell file")."""

    sigma: np.ndarray
    bias_rw: np.ndarray
    drift_rw: np.ndarray
    source: dict[str, str]


@dataclass(frozen=True)
class Thresholds:
    """Per detector: degrees of freedom and, per window, the alarm and release levels of T_w."""

    windows: tuple[int, ...]  # samples
    alpha: float  # per-test false-alarm probability
    dof: dict[str, int]
    on: dict[str, np.ndarray]
    off: dict[str, np.ndarray]


@dataclass(frozen=True)
class Detection:
    """One detector's finding: sample range [start, end], the peak statistic and its window."""

    detector: str
    start: int
    end: int
    peak_T: float
    window: int


class Timing(enum.Enum):
    """How an event's extent was timed."""

    MOMENTUM = "momentum"  # change points of the momentum residual (no accelerations)
    INNOVATIONS = "innovations"  # the detector's change points of the filter's innovations


@dataclass(frozen=True)
class Extent:
    """An event's reported sample range [start, end], the onset's and release's uncertainty
    (samples, about one standard error; None with the detector's change points) and how they
    were timed."""

    start: int
    end: int
    start_uncertainty: float | None = None
    end_uncertainty: float | None = None
    timing: Timing = Timing.INNOVATIONS


Integrated = Callable[[int, int], "np.ndarray | None"]
"""``integrated(lo, hi)``: the momentum residual (hi - lo + 1, m) of samples lo..hi, every
layout's channels side by side (``momentum.window_residuals``), or None where it cannot be made."""


@dataclass(frozen=True)
class StaticLoad:
    """A persistent external wrench at the EE origin fitted jointly with the sensor biases.

    wrench: (6,) [f; mu] BY the environment ON the robot, F_0 axes, N and N m (an unmodelled
    payload's weight, a cable), its identifiable part; cov: (6, 6) its covariance; chi2:
    ``wrench^T info wrench`` (chi-square with as many dof as identifiable directions if there is
    no load); significant: chi2 above the level at STATIC_LOAD_ALPHA; samples: contact-free
    samples used. variation: (6,) ascending, per direction of the wrench, the share of its effect
    on the residuals that changes with the pose (the rest a constant bias absorbs): 0 at one
    pose; a direction is identifiable from STATIC_LOAD_MIN_VARIATION. weight_N: the arm's own
    weight, the bound of a plausible load force (STATIC_LOAD_MAX_WEIGHTS of it).
    """

    wrench: np.ndarray
    cov: np.ndarray
    chi2: float
    threshold: float
    significant: bool
    samples: int
    variation: np.ndarray
    weight_N: float

    @property
    def identifiable(self) -> bool:
        """True when the poses visited separate some direction of the wrench from the biases."""
        return bool(np.any(self.variation >= STATIC_LOAD_MIN_VARIATION))

    @property
    def plausible(self) -> bool:
        """True when the fitted force is at most STATIC_LOAD_MAX_WEIGHTS of the arm's weight."""
        return bool(np.linalg.norm(self.wrench[:3]) <= STATIC_LOAD_MAX_WEIGHTS * self.weight_N)

    @property
    def reported(self) -> bool:
        """An identifiable, plausible and significant load: the one the analysis reports."""
        return self.identifiable and self.plausible and self.significant


@dataclass(frozen=True)
class LayoutFilter:
    """Filter results of one layout on the grid (channel units): the run as a
    ``kalman.FilterTrack``, whose ``outputs`` give any of the filter's (M, m) arrays."""

    name: str
    layout: Layout
    noise: Noise
    params: kalman.FilterParams
    run: kalman.FilterTrack


@dataclass(frozen=True)
class Consistency:
    """NIS of one layout's contact-free samples against its chi-square bounds."""

    samples: int  # 10 ms blocks of contact-free data
    dof: int
    nis_mean: float
    bounds: tuple[float, float]  # 99 % two-sided bounds of the mean NIS for this many blocks
    exceed_fraction: float  # share of blocks with NIS above the 99 % quantile (expect 0.01)
    consistent: bool
    basis: str  # which blocks: "contact-free", or all of them when too few are


@dataclass(frozen=True)
class Event:
    """One collision event (times in s from the grid start; forces N; see summary.json)."""

    start: int
    end: int
    t_start_s: float
    t_end_s: float
    layouts: tuple[str, ...]
    detectors: tuple[str, ...]
    peak_force_N: float | None
    peak_force_by_layout: dict[str, float]
    peak_residual: dict[str, dict[str, Any]]
    link_hint: str | None
    link_hint_detail: dict[str, Any]
    peak_T_ratio: float  # largest statistic / alarm level
    false_alarm_probability: float  # of an event this strong anywhere in this log, if no contact
    start_uncertainty_s: float | None = None  # of the onset, about one standard error
    end_uncertainty_s: float | None = None  # of the release
    timing: Timing = Timing.INNOVATIONS
    contact: dict[str, ContactEstimate] = field(default_factory=dict)  # per layout: where


@dataclass(frozen=True)
class EventAnalysis:
    """Filters, events, thresholds, per-sample detection statistic and consistency."""

    filters: dict[str, LayoutFilter]
    events: tuple[Event, ...]
    mask: np.ndarray  # (M,) bool, event samples including the freeze margin
    thresholds: Thresholds
    statistic: dict[str, np.ndarray]  # per detector (M,): max over windows of T_w / alarm level
    consistency: dict[str, Consistency]
    passes: int
    static_load: StaticLoad | None = None
    window_cov: WindowCovariance | None = None  # the window sums' covariance the detector used
    # per layout: (block length n, (ceil(M / n), m) rho), the noise's local scale it divided by
    scale: dict[str, tuple[int, np.ndarray]] | None = None
