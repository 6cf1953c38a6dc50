"""Cross-validation of identification: contiguous time folds, the held-out residual RMS per
channel before and after the fit, and whether a fit explains held-out data any better."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit.identify.records import ChannelCheck, HeldOut, Segments
from ftaudit.identify.samples import Rows

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis

FOLDS = 5


def held_out(
    a: Analysis, rows: Rows, layouts: tuple[str, ...], tests: list[np.ndarray],
    before: list[np.ndarray], after: list[np.ndarray],
) -> tuple[tuple[ChannelCheck, ...], HeldOut | None]:  # fmt: skip
    """Per channel RMS (channel units, the first log's weights) of the folds' held-out weighted
    residuals, and the residuals themselves."""
    if not tests:
        return (), None
    idx = np.concatenate(tests)
    eb, ea = np.concatenate(before), np.concatenate(after)
    rms_b = np.sqrt(np.mean(eb**2, axis=0)) / rows.w
    rms_a = np.sqrt(np.mean(ea**2, axis=0)) / rows.w
    checks = []
    c = 0
    for name in layouts:
        lay = getattr(a.residuals, name)
        sigma = a.events.filters[name].noise.sigma
        for k, (ch, unit) in enumerate(zip(lay.channels, lay.units, strict=True)):
            checks.append(ChannelCheck(ch, unit, float(sigma[k]), float(rms_b[c]),
                                       float(rms_a[c])))  # fmt: skip
            c += 1
    return tuple(checks), HeldOut(rows.t_s[idx], rows.log[idx], eb, ea)


def checks_list(checks: Sequence[ChannelCheck]) -> list[dict[str, Any]]:
    """The cross-validation for identify.json and summary.json (channel units)."""
    return [
        {
            "channel": c.channel,
            "unit": c.unit,
            "noise": c.noise,
            "heldout_rms_before": c.before,
            "heldout_rms_after": c.after,
        }
        for c in checks
    ]


def segments_list(segments: Segments) -> list[list[float]] | None:
    return [[s, e] for s, e in segments] if segments else None


# a payload's held-out fit the same to rounding: at rest its weight is constant, and the fit's
# RMS is about each channel's mean, so it neither helps nor hurts there
HELDOUT_SAME = 1e-6


def heldout_no_better(
    checks: Sequence[ChannelCheck], samples: int, given: str, record: str, same_ok: bool = False
) -> str | None:
    """Why the held-out fit (sum over channels of (RMS / noise)^2) is no better than before
    (``same_ok``: the same fit to rounding is accepted)."""
    if not checks:
        return f"too few samples for the cross-validation ({samples}); {record}"
    before = sum((c.before / c.noise) ** 2 for c in checks if c.noise > 0)
    after = sum((c.after / c.noise) ** 2 for c in checks if c.noise > 0)
    if after < before or (same_ok and after <= before * (1 + HELDOUT_SAME)):
        return None
    return (
        f"the identified model does not predict the held-out samples better than {given} (sum "
        f"of (RMS / noise)^2 over the channels {before:.4g} -> {after:.4g}); keep {given}, or "
        f"{record}"
    )
