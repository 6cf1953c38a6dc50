"""Whether the log supports a verdict for each sensor layout, and why not.

A layout's conclusions (its minimum detectable force, the ISO/TS 15066 verdicts, its detection
results) are given as conclusions only when the layout is ``assessed``; otherwise it is
``not_assessable``, with the reasons (the findings that withhold it) and the next step that would
make it assessable. The numbers stay in the detail sections, labelled as untrusted.

Rules (each a finding that names the channels):

- every channel of the layout changes, is not stuck on one value and is not saturated
  (:mod:`ftaudit.sanity`);
- no channel is measured with the opposite sign to the model's prediction or as a multiple of
  it far from 1 (:mod:`ftaudit.plausibility`).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ftaudit.records import Finding

if TYPE_CHECKING:  # the fleet reads the statuses without the analysis's kernels
    from ftaudit.plausibility import LayoutSlopes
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


def plausibility_reasons(slopes: dict[str, LayoutSlopes]) -> list[Reason]:
    """Channels inverted or scaled against the model (:mod:`ftaudit.plausibility`) withhold
    their layout; the next step is the cell-file setting its finding proposes."""
    return [
        Reason(name, f, step)
        for name, s in slopes.items()
        for f, step in zip(s.problems, s.steps, strict=True)
    ]
