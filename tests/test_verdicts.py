"""The verdict rules of ftaudit.verdicts, each both ways, and how reasons join per layout."""

from __future__ import annotations

import numpy as np

from ftaudit import verdicts
from ftaudit.detect import Consistency
from ftaudit.records import Finding, Severity


def _consistency(nis_mean: float, dof: int = 7) -> Consistency:
    return Consistency(1000, dof, nis_mean, (dof * 0.9, dof * 1.1), 0.01, True, "contact-free")


def test_filter_rule() -> None:
    """1.4x the degrees of freedom passes, 1.6x withholds the layout."""
    ok = {"joints": _consistency(7 * 1.4), "base": _consistency(6 * 1.0, 6)}
    assert verdicts.filter_reasons(ok) == []
    bad = verdicts.filter_reasons({"joints": _consistency(7 * 1.6), "base": _consistency(6, 6)})
    assert [(r.layout, r.finding.id) for r in bad] == [
        ("joints", "verdicts.joints.filter_inconsistent")
    ]
    assert "[filter.joints]" in bad[0].next and "1.6x" in bad[0].finding.message


def test_motion_rule() -> None:
    """0.9 s of motion (1 kHz) withholds every layout, 1.1 s does not."""
    speed = np.zeros(10_000)
    speed[:900] = 0.5
    reasons = verdicts.motion_reasons(["joints", "base"], speed, 1e-3, 0.01)
    assert [r.finding.id for r in reasons] == [
        "verdicts.joints.no_motion",
        "verdicts.base.no_motion",
    ]
    speed[:1100] = 0.5
    assert verdicts.motion_reasons(["joints", "base"], speed, 1e-3, 0.01) == []


def test_length_rule() -> None:
    """Contact-free valid samples shorter than the longest window withhold that layout."""
    valid = np.ones(3000, bool)
    events = np.zeros(3000, bool)
    assert verdicts.length_reasons({"base": valid}, events, 1e-3, 2.0) == []
    events[500:1600] = True  # 1.9 s left
    reasons = verdicts.length_reasons({"base": valid, "joints": valid}, events, 1e-3, 2.0)
    assert [r.layout for r in reasons] == ["base", "joints"]


def test_reasons_join_per_layout() -> None:
    f1 = Finding("a.x", Severity.WARNING, "one")
    f2 = Finding("a.y", Severity.WARNING, "two")
    v = verdicts.layout_verdicts(
        ["joints", "base"],
        [verdicts.Reason("base", f1, "do A"), verdicts.Reason("base", f2, "do A")],
    )
    assert v["joints"].assessed and v["joints"].as_dict() == {
        "status": "assessed",
        "reasons": [],
        "next": None,
    }
    assert v["base"].as_dict() == {
        "status": "not_assessable",
        "reasons": [{"id": "a.x", "message": "one"}, {"id": "a.y", "message": "two"}],
        "next": "do A",
    }
