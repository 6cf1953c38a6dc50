"""Whether the log supports a verdict for each sensor layout, and why not.

A layout's conclusions (its minimum detectable force, the ISO/TS 15066 verdicts, its detection
results) are given as conclusions only when the layout is ``assessed``; otherwise it is
``not_assessable``, with the reasons (the findings that withhold it) and the next step that would
make it assessable. The numbers stay in the detail sections, labelled as untrusted.

Rules (each a finding that names the channels):

- every channel of the layout changes, is not stuck on one value and is not saturated
  (:mod:`ftaudit.sanity`);
- the model explains the contact-free motion: every channel's residual RMS outside events is
  at most UNEXPLAINED_LIMIT times its sensor noise sigma (:func:`model_fit_reasons`).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.records import Finding, Severity

if TYPE_CHECKING:  # the fleet reads the statuses without the analysis's kernels
    from ftaudit.residuals import ModelFit
    from ftaudit.sanity import LayoutHealth

NOT_ASSESSABLE = "not assessable"  # in place of a verdict the log does not support


class Status(enum.Enum):
    """Whether a layout's verdicts are supported by the log."""

    ASSESSED = "assessed"
    NOT_ASSESSABLE = "not_assessable"


@dataclass(frozen=True)
class Verdict:
    """One layout's status, the findings that withhold it (empty when assessed) and what to do."""

    layout: str
    status: Status
    reasons: tuple[Finding, ...] = ()
    next: str | None = None

    @property
    def assessed(self) -> bool:
        """True when the layout's conclusions stand."""
        return self.status is Status.ASSESSED

    def as_dict(self) -> dict[str, object]:
        """summary.json's ``verdicts.<layout>``."""
        return {
            "status": self.status.value,
            "reasons": [{"id": f.id, "message": f.message} for f in self.reasons],
            "next": self.next,
        }


@dataclass(frozen=True)
class Reason:
    """One rule's objection to a layout's verdicts: the finding (also in the run's findings)
    and the step that would lift it (a command or a cell-file key)."""

    layout: str
    finding: Finding
    next: str


def layout_verdicts(layouts: Iterable[str], reasons: Iterable[Reason]) -> dict[str, Verdict]:
    """The verdict status of every layout present: assessed unless a rule objects; the next
    steps of its reasons, each once, in the rules' order."""
    by_layout: dict[str, list[Reason]] = {name: [] for name in layouts}
    for r in reasons:
        by_layout.setdefault(r.layout, []).append(r)
    out = {}
    for name, rs in by_layout.items():
        if not rs:
            out[name] = Verdict(name, Status.ASSESSED)
            continue
        steps = "; ".join(dict.fromkeys(r.next for r in rs))
        out[name] = Verdict(name, Status.NOT_ASSESSABLE, tuple(r.finding for r in rs), steps)
    return out


SENSOR_NEXT = "check the sensor, its driver and its cabling, then record the log again"


def sensor_reasons(health: dict[str, LayoutHealth]) -> list[Reason]:
    """Constant, stuck or saturated channels (:mod:`ftaudit.sanity`) withhold their layout."""
    return [Reason(name, f, SENSOR_NEXT) for name, h in health.items() for f in h.problems]


UNEXPLAINED_LIMIT = 3.0  # contact-free residual RMS / sensor noise sigma a model may leave
MODEL_NEXT = (
    "identify the model from this log: ftaudit identify LOG --robot URDF -o model/, "
    "then ftaudit analyze LOG --model model/"
)


def model_fit_reasons(fits: dict[str, ModelFit]) -> list[Reason]:
    """A layout whose model does not explain its contact-free motion: on some channel the
    residual RMS outside events exceeds UNEXPLAINED_LIMIT times the filter's noise sigma.

    A correct model leaves the sensor's noise (ratio about 1.0; 1.5 with 25 times a realistic
    drift); a wrong one leaves its error on top (ratio 4.7 and more for an unknown 0.3 kg
    payload or masses 10 % off).
    """
    out = []
    for name, mf in fits.items():
        fit = mf.contact_free
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = fit.rms / mf.noise_sigma
        over = np.flatnonzero(np.isfinite(ratio) & (ratio > UNEXPLAINED_LIMIT))
        if over.size == 0:
            continue
        worst = over[np.argsort(-ratio[over])]
        shown = ", ".join(
            f"{fit.channels[k]} {fit.rms[k]:.3g} {fit.units[k]} ({ratio[k]:.1f} sigma)"
            for k in worst[:4]
        )
        more = f" and {worst.size - 4} more" if worst.size > 4 else ""
        finding = Finding(
            f"model_fit.{name}.unexplained",
            Severity.WARNING,
            f"the model does not explain the {name} layout's contact-free motion: residual RMS "
            f"outside events {shown}{more}, against at most {UNEXPLAINED_LIMIT:g} x the sensor "
            "noise sigma; its masses, inertias, payload or sensor pose are off",
        )
        out.append(Reason(name, finding, MODEL_NEXT))
    return out
