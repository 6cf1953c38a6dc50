"""One log's analysis, the record the pipeline returns: every stage's result, the findings and
the verdicts; and the hashed inputs it was made from."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from ftaudit import (
    align,
    model,
    noise,
    sanity,
    vendor_estimate,
    verdicts,
)
from ftaudit.config import CellConfig
from ftaudit.detect import EventAnalysis
from ftaudit.detectability import Detectability, NoiseSweep
from ftaudit.observability import BlindInterval, Observability
from ftaudit.records import Finding, Log
from ftaudit.residuals import ChannelFit, ModelFit, Residuals

Progress = Callable[[str], None]  # called with the name of each stage as it starts


@dataclass(frozen=True)
class InputFile:
    """One input file: path, SHA-256 of its bytes, and the log format it was read as."""

    path: str
    sha256: str
    format: str


@dataclass(frozen=True)
class Analysis:
    """Everything one ``analyze`` run produced, stage by stage."""

    config: CellConfig
    inputs: tuple[InputFile, ...]
    log: Log  # index, findings, robot description; the streams are on the grid, not kept here
    robot: model.RobotModel
    joint_topic: str
    base_topic: str | None
    base_frame: str | None
    grid: align.JointGrid
    base_grid: align.WrenchGrid | None
    residuals: Residuals
    fits: dict[str, ModelFit]  # per layout: contact-free and all-samples fit, noise floor
    events: EventAnalysis
    observability: Observability
    blind: tuple[BlindInterval, ...]
    detectability: Detectability
    noise: dict[str, noise.LayoutNoise]
    sweep: dict[str, NoiseSweep]  # detectability versus noise, per layout
    health: dict[str, sanity.LayoutHealth]  # constant, stuck or saturated channels per layout
    verdicts: dict[str, verdicts.Verdict]  # whether the log supports each layout's verdicts
    findings: tuple[Finding, ...]
    stage_seconds: dict[str, float] = field(default_factory=dict)
    robot_estimate: vendor_estimate.VendorComparison | None = None  # against the robot's own

    @property
    def fit_joints(self) -> ChannelFit | None:
        """The joint layout's contact-free model fit (None without joint torques)."""
        return self.fits["joints"].contact_free if "joints" in self.fits else None

    @property
    def fit_base(self) -> ChannelFit | None:
        """The base layout's contact-free model fit (None without a base F/T sensor)."""
        return self.fits["base"].contact_free if "base" in self.fits else None
