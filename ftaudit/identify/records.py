"""The records of identification: per-channel checks, held-out residuals, the payload and
whole-arm estimates, the time segments a fit may use."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    pass

PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


@dataclass(frozen=True)
class ChannelCheck:
    """Held-out residual RMS of one channel (channel unit), before and after the payload."""

    channel: str
    unit: str
    noise: float
    before: float
    after: float


@dataclass(frozen=True)
class PayloadEstimate:
    """An identified EE payload: mass (kg), COM (m, EE frame), inertia about the COM (kg m^2,
    EE axes), the dynamic parameters in the joint frame with their standard errors, the sensor
    offsets, the excitation check and the cross-validation."""

    mass: float
    mass_std: float
    com: np.ndarray
    com_std: np.ndarray
    inertia: np.ndarray
    pi: np.ndarray
    pi_std: np.ndarray
    method: str
    layouts: tuple[str, ...]
    samples: int
    trimmed: int
    condition: float
    unidentifiable: tuple[str, ...]
    offsets: dict[str, np.ndarray]
    checks: tuple[ChannelCheck, ...]
    segments: Segments = None
    heldout: HeldOut | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class HeldOut:
    """The cross-validation's held-out samples: residuals before/after of every channel in
    units of that channel's noise (each log's own), at their times (s from their log's start)."""

    t_s: np.ndarray  # (N,)
    log: np.ndarray  # (N,)
    before: np.ndarray  # (N, C)
    after: np.ndarray  # (N, C)


Segments = tuple[tuple[float, float], ...] | None
"""Time ranges [start, end) in seconds from a log's first grid sample (the report's time axis),
the same for every log; None: no ranges given."""


@dataclass(frozen=True)
class BaseParameter:
    """One identifiable combination: ``name`` (an independent parameter, 'link.param') plus
    ``sum(coefficient * parameter)`` of the dependent ones it lumps; value and standard error
    (inf when the logs do not excite it), the nominal model's value; units of ``name``."""

    name: str
    combination: tuple[tuple[str, float], ...]
    value: float
    std: float
    nominal: float
    excited: bool


@dataclass(frozen=True)
class ModelEstimate:
    """An identified arm: per body dynamic parameters (dof, 10) of the physically consistent
    model to write (one of the models with the identified base parameters, the closest to the
    nominal one), the base parameters, the excitation check and the cross-validation."""

    links: tuple[str, ...]
    pi: np.ndarray
    pi_nominal: np.ndarray
    base: tuple[BaseParameter, ...]
    method: str
    layouts: tuple[str, ...]
    samples: int
    trimmed: int
    contact_free: bool
    condition: float
    not_excited: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    offsets: dict[str, np.ndarray]
    checks: tuple[ChannelCheck, ...]
    warnings: tuple[str, ...]
    segments: Segments = None
    heldout: HeldOut | None = None
    whole_log: tuple[ChannelCheck, ...] = ()  # every valid sample, events included
