"""The findings that the analysis's studies raise: noise, observability and detectability, and
the model's fit of the contact-free motion."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ftaudit import (
    align,
    detectability,
    noise,
    observability,
)
from ftaudit.config import CellConfig
from ftaudit.records import Finding, Severity
from ftaudit.residuals import ModelFit

Progress = Callable[[str], None]  # called with the name of each stage as it starts


def noise_findings(study: dict[str, noise.LayoutNoise], cfg: CellConfig) -> list[Finding]:
    """No static data to study, and saturated channels."""
    out = []
    for name, s in study.items():
        if s.static_s == 0:
            out.append(
                Finding(
                    f"noise.{name}.no_static",
                    Severity.INFO,
                    f"{name}: no static segment (all joints below {cfg.noise.static_velocity} "
                    f"rad/s for {cfg.noise.min_static_s} s); the noise study needs one, or "
                    "[noise] static = true for a recording at rest",
                )
            )
        sat = [(c.channel, c.saturated) for c in s.channels if c.saturated]
        if sat:
            out.append(
                Finding(
                    f"noise.{name}.saturated",
                    Severity.WARNING,
                    f"{name}: readings at the sensor range: "
                    + ", ".join(f"{ch} {n} samples" for ch, n in sat),
                )
            )
    return out


def observability_findings(
    blind: tuple[observability.BlindInterval, ...], det: detectability.Detectability
) -> list[Finding]:
    """Blind stretches of the joint sensors, and layouts that never detect at the ISO limits."""
    out = []
    if blind:
        total = sum(b.t_end_s - b.t_start_s for b in blind)
        links = sorted({b.link for b in blind})
        out.append(
            Finding(
                "observability.blind",
                Severity.WARNING,
                f"{len(blind)} interval(s), {total:.2f} s in all, where the joint torque sensors "
                f"are blind to a force direction on {', '.join(links)} (smallest singular value "
                f"of J^T below {observability.BLIND_SIGMA_M} m); the base sensor sees every "
                "direction",
            )
        )
    low = min(limit for _, limit, _ in detectability.ISO_TS_15066)
    for layout, mdf in det.mdf.items():
        share = float(np.mean(mdf <= low)) if mdf.size else 0.0
        if share < 1.0:
            out.append(
                Finding(
                    f"detectability.{layout}",
                    Severity.WARNING,
                    f"{layout}: the minimum detectable EE force exceeds the lowest ISO/TS 15066 "
                    f"limit ({low:g} N, face) in {100 * (1 - share):.1f} % of the motion",
                )
            )
    return out


GAIN_WARNING = 0.05


CORR_WARNING = 0.8


def pm_ms(stderr_s: float | None) -> str:
    """The " ± x" (ms) of a standard error given in s; empty without one."""
    return f" ± {stderr_s * 1e3:.3f}" if stderr_s is not None and np.isfinite(stderr_s) else ""


def lag_finding(lag: align.ClockOffset | None, period_s: float) -> list[Finding]:
    """The finding when a velocities' lag of a tenth of a period or more was applied."""
    if lag is None or not abs(lag.applied_s) > 0.1 * period_s:
        return []
    return [
        Finding(
            "align.velocity_lag",
            Severity.INFO,
            f"joint velocities lag the efforts by {lag.applied_s * 1e3:+.3f} ms"
            f"{pm_ms(lag.stderr_s)} ({lag.method}); the acceleration is taken that much later",
        )
    ]


def offset_finding(offset: align.ClockOffset, joint_rate_hz: float) -> list[Finding]:
    """The finding when an F/T clock offset of half a joint period or more was applied."""
    if not abs(offset.applied_s) > 0.5 / joint_rate_hz:
        return []
    return [
        Finding(
            "align.clock_offset",
            Severity.INFO,
            f"F/T clock is offset by {offset.applied_s * 1e3:+.3f} ms"
            f"{pm_ms(offset.stderr_s)} against the joint clock ({offset.method}); compensated",
        )
    ]


def fit_findings(mf: ModelFit | None, layout: str) -> list[Finding]:
    """Warn about channels whose contact-free residual follows the prediction: a model (not
    sensor) error.

    A channel is flagged when its predicted motion-induced spread stands above the noise floor
    (``ModelFit.gain_readable``), the residual's regression gain on the prediction exceeds
    GAIN_WARNING (5 %) and their correlation exceeds CORR_WARNING (0.8): a model error then
    dominates the residual. Lower correlations are shown in the report but not claimed: over a
    few cycles of slow motion, drift correlates with the prediction by chance.
    """
    if mf is None or mf.contact_free.samples == 0:
        return []
    fit = mf.contact_free
    out = []
    for ch, unit, gain, corr, sd, readable in zip(
        fit.channels, fit.units, fit.gain, fit.corr, fit.pred_std, mf.gain_readable, strict=True
    ):
        if readable and abs(gain) > GAIN_WARNING and abs(corr) > CORR_WARNING:
            out.append(
                Finding(
                    f"model_fit.{layout}",
                    Severity.WARNING,
                    f"{ch}: the residual follows the prediction with gain {100 * gain:+.1f} % "
                    f"(correlation {corr:+.2f}, predicted motion-induced std {sd:.4g} {unit}); "
                    "the model's masses, inertias, payload or sensor pose are likely off",
                )
            )
    return out
