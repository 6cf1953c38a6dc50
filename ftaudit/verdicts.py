"""Whether the log supports a verdict for each sensor layout, and why not.

A layout's conclusions (its minimum detectable force, the ISO/TS 15066 verdicts, its detection
results) are given as conclusions only when the layout is ``assessed``; otherwise it is
``not_assessable``, with the reasons (the findings that withhold it) and the next step that would
make it assessable. The numbers stay in the detail sections, labelled as untrusted.

Rules (each a warning finding, in summary.json's findings too):

- every channel of the layout changes, is not stuck on one value and is not saturated
  (:mod:`ftaudit.sanity`);
- the residual filter is consistent on contact-free data (:func:`filter_reasons`);
- the arm moves (:func:`motion_reasons`);
- the log has at least the longest detection window of contact-free data
  (:func:`length_reasons`);
- no channel is measured with the opposite sign to the model's prediction or as a multiple of
  it far from 1 (:mod:`ftaudit.plausibility`);
- the model explains the contact-free motion: every channel's residual RMS outside events is
  at most UNEXPLAINED_LIMIT times its sensor noise sigma, and the events leave at least
  1 - EVENT_SHARE_LIMIT of its valid samples contact-free (:func:`model_fit_reasons`).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.records import Finding, Severity
from ftaudit.sanity import QUIET_SHARE

if TYPE_CHECKING:  # the fleet reads the statuses without the analysis's kernels
    from ftaudit.detect import Consistency
    from ftaudit.plausibility import LayoutSlopes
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


def withheld_for(verdicts: Mapping[str, Verdict], layout: str) -> tuple[str, ...]:
    """The layouts not assessable among those a conclusion of ``layout`` rests on (``fused``:
    every layout present): empty when the log supports it."""
    used = tuple(verdicts) if layout == "fused" else (layout,)
    return tuple(n for n in used if n in verdicts and not verdicts[n].assessed)


SENSOR_NEXT = "check the sensor, its driver and its cabling, then record the log again"


def sensor_reasons(health: dict[str, LayoutHealth]) -> list[Reason]:
    """Constant, stuck or saturated channels (:mod:`ftaudit.sanity`) withhold their layout."""
    return [Reason(name, f, SENSOR_NEXT) for name, h in health.items() for f in h.problems]


NIS_RATIO_LIMIT = 1.5  # mean NIS over its degrees of freedom, on contact-free blocks
FILTER_NEXT = (
    "correct the model (ftaudit identify LOG -o model/, then analyze --model model/) or set the "
    "sensors' noise ([filter.{layout}] noise_std, bias_rw in the cell file), so that the "
    "filter's noise model fits the contact-free residual"
)


def filter_reasons(consistency: Mapping[str, Consistency]) -> list[Reason]:
    """A filter whose mean NIS on contact-free blocks exceeds ``NIS_RATIO_LIMIT`` times its
    degrees of freedom: its false-alarm rate and minimum detectable force rest on a noise model
    the log contradicts. Seeded simulated logs (lwa4d, panda, ur5; both layouts) give
    0.96-1.02; the real KUKA LWR log with a placeholder model about 17 000."""
    out = []
    for name, c in consistency.items():
        ratio = c.nis_mean / c.dof if c.dof else float("nan")
        if np.isfinite(ratio) and ratio > NIS_RATIO_LIMIT:
            f = Finding(
                f"verdicts.{name}.filter_inconsistent",
                Severity.WARNING,
                f"{name}: the filter's mean NIS on {c.samples} {c.basis} 10 ms blocks is "
                f"{c.nis_mean:.4g} against {c.dof} expected ({ratio:.3g}x, above "
                f"{NIS_RATIO_LIMIT:g}x): the residual is not the noise the filter assumes; no "
                "verdict for this layout",
            )
            out.append(Reason(name, f, FILTER_NEXT.format(layout=name)))
    return out


MIN_MOTION_S = 1.0  # s of samples with a joint faster than [noise] static_velocity
MOTION_NEXT = (
    "record the cell's working motion (at least 1 s of the arm moving); the sensor noise at "
    "rest is what `ftaudit noise LOG --static` studies"
)


def motion_reasons(
    layouts: Iterable[str], speed: np.ndarray, dt: float, static_velocity: float
) -> list[Reason]:
    """A log in which the arm (nearly) never moves (less than ``MIN_MOTION_S`` of samples with
    a joint above ``static_velocity`` rad/s, ``speed`` (M,) the largest joint speed): nothing
    about detection during motion can be concluded, for every layout."""
    moving_s = float(np.count_nonzero(speed > static_velocity)) * dt
    return no_motion_reasons(layouts, moving_s, static_velocity)


def no_motion_reasons(
    layouts: Iterable[str], moving_s: float, static_velocity: float
) -> list[Reason]:
    """:func:`motion_reasons` of a log whose arm moves during ``moving_s`` seconds."""
    if moving_s >= MIN_MOTION_S:
        return []
    out = []
    for name in layouts:
        f = Finding(
            f"verdicts.{name}.no_motion",
            Severity.WARNING,
            f"{name}: the arm moves during {moving_s:.3g} s of the log (a joint faster than "
            f"{static_velocity:g} rad/s), less than {MIN_MOTION_S:g} s: the log says nothing "
            "about detection during motion; no verdict for this layout",
        )
        out.append(Reason(name, f, MOTION_NEXT))
    return out


def length_reasons(
    layouts: Mapping[str, np.ndarray], event_mask: np.ndarray, dt: float, longest_window_s: float
) -> list[Reason]:
    """A layout with less contact-free valid data (``layouts``: its valid mask (M,)) than the
    longest detection window: that window's threshold and the noise estimate cannot be
    checked on the log."""
    free = {n: float(np.count_nonzero(valid & ~event_mask)) * dt for n, valid in layouts.items()}
    return short_reasons(free, longest_window_s)


def short_reasons(free: Mapping[str, float], longest_window_s: float) -> list[Reason]:
    """:func:`length_reasons` of layouts with ``free`` seconds of contact-free valid data."""
    out = []
    for name, free_s in free.items():
        if free_s < longest_window_s:
            f = Finding(
                f"verdicts.{name}.too_short",
                Severity.WARNING,
                f"{name}: {free_s:.3g} s of contact-free valid samples, shorter than the longest "
                f"detection window ({longest_window_s:g} s); no verdict for this layout",
            )
            out.append(Reason(name, f, "record a longer log"))
    return out


def plausibility_reasons(slopes: dict[str, LayoutSlopes]) -> list[Reason]:
    """Channels inverted or scaled against the model (:mod:`ftaudit.plausibility`) withhold
    their layout; the next step is the cell-file setting its finding proposes."""
    return [
        Reason(name, f, step)
        for name, s in slopes.items()
        for f, step in zip(s.problems, s.steps, strict=True)
    ]


UNEXPLAINED_LIMIT = 3.0  # contact-free residual RMS / sensor noise sigma a model may leave
EVENT_SHARE_LIMIT = 1.0 - QUIET_SHARE  # share of the valid samples inside events a model may leave
MODEL_NEXT = (
    "identify the model from this log: ftaudit identify LOG --robot URDF -o model/, "
    "then ftaudit analyze LOG --model model/"
)


def model_fit_reasons(fits: dict[str, ModelFit]) -> list[Reason]:
    """A layout whose model does not explain its contact-free motion: on some channel the
    residual RMS outside events exceeds UNEXPLAINED_LIMIT times the filter's noise sigma.

    A correct model leaves the sensor's noise (ratio about 1.0; 1.5 with 25 times a realistic
    drift); a wrong one leaves its error on top (ratio 4.7 and more for an unknown 0.3 kg
    payload or masses 10 % off). A model that does not explain the motion also makes the events
    cover most of the log, and the few samples left outside them are those it happens to fit:
    more than EVENT_SHARE_LIMIT of the valid samples inside events is the same reason.
    """
    out = []
    for name, mf in fits.items():
        fit = mf.contact_free
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = fit.rms / mf.noise_sigma
        over = np.flatnonzero(np.isfinite(ratio) & (ratio > UNEXPLAINED_LIMIT))
        total = mf.all_samples.samples
        share = 1.0 - fit.samples / total if total else 0.0
        if over.size == 0 and share > EVENT_SHARE_LIMIT:
            finding = Finding(
                f"model_fit.{name}.unexplained",
                Severity.WARNING,
                f"events cover {100 * share:.0f} % of the {name} layout's valid samples (at "
                f"most {100 * EVENT_SHARE_LIMIT:g} % expected): the model does not explain the "
                "motion (its masses, inertias, payload or sensor pose are off) or a contact "
                "lasts through the log; the residual outside events is no measure of the model",
            )
            out.append(Reason(name, finding, MODEL_NEXT))
            continue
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
