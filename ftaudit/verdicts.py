"""Whether the log supports a verdict for each sensor layout, and why not.

A layout's conclusions (its minimum detectable force, the ISO/TS 15066 verdicts, its detection
results) are given as conclusions only when the layout is ``assessed``; otherwise it is
``not_assessable``, with the reasons (the findings that withhold it) and the next step that would
make it assessable. The numbers stay in the detail sections, labelled as untrusted.

Rules (each a finding that names the channels):

- every channel of the layout changes, is not stuck on one value and is not saturated
  (:mod:`ftaudit.sanity`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ftaudit.records import Finding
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


SENSOR_NEXT = "check the sensor, its driver and its cabling, then record the log again"


def layout_verdicts(health: dict[str, LayoutHealth]) -> dict[str, Verdict]:
    """The verdict status of every layout present (``health``: its sensor sanity)."""
    out = {}
    for name, h in health.items():
        if h.sane:
            out[name] = Verdict(name, Status.ASSESSED)
        else:
            out[name] = Verdict(name, Status.NOT_ASSESSABLE, h.problems, SENSOR_NEXT)
    return out
