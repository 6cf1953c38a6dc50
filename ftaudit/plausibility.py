"""Plausibility of the measured channels against the model: an inverted or scaled channel.

A sensor wired with the opposite sign, or read in other units or through another gear ratio,
still gives a smooth signal that follows the motion; its residual then carries the whole effort
(twice it, when inverted), which the filter reads as a large bias and the report as a model that
fits badly. Over the contact-free valid samples each channel's measurement is regressed on the
model's prediction, ``meas = s pred + b`` (least squares, ``s = cov(pred, meas) / var(pred)``);
a correct sensor with a fitting model gives s ~ 1.

The slope is judged only where it is measured: the prediction's contact-free standard deviation
at least ``MIN_SPREAD`` times the channel's white-noise sigma (the filter's noise model), and the
measurement following the prediction closely (correlation ``|r| >= MIN_CORRELATION``; a model
that does not explain the motion leaves a low r, which is the model-fit rule's finding, not this
one). Then:

- inverted: ``s <= INVERTED_SLOPE`` (nearer -1 than 0);
- scaled: ``s > 0`` and ``s`` outside ``[1 / SCALE_FACTOR, SCALE_FACTOR]`` (units, a gear
  ratio, or link masses off by that factor).

The bounds sit far from what a correct sensor gives on ftaudit's noisy simulated logs (s within
0.01 of 1 wherever the spread passes) and near what a negated or doubled channel gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import kernels
from ftaudit.records import Finding, Severity
from ftaudit.residuals import Layout

MIN_SPREAD = 3.0  # prediction's contact-free std over the channel's noise sigma
MIN_CORRELATION = 0.9  # |r| of measurement and prediction for the slope to be judged
INVERTED_SLOPE = -0.5
SCALE_FACTOR = 1.5
CHUNK = 1 << 16  # rows taken at a time (the prediction is never made for the whole log)


@dataclass(frozen=True)
class ChannelSlope:
    """One channel's measured-on-predicted fit over contact-free samples: slope s, correlation
    r, the prediction's spread over the noise sigma, and the samples used (NaN: not defined)."""

    channel: str
    slope: float
    correlation: float
    spread: float
    samples: int

    @property
    def judged(self) -> bool:
        """True when the prediction moves well above the noise and the measurement follows it."""
        return self.spread >= MIN_SPREAD and abs(self.correlation) >= MIN_CORRELATION

    @property
    def inverted(self) -> bool:
        """The measurement follows the prediction with the opposite sign."""
        return self.judged and self.slope <= INVERTED_SLOPE

    @property
    def scaled(self) -> bool:
        """The measurement follows the prediction times a factor far from 1."""
        s = self.slope
        return self.judged and s > 0 and not 1 / SCALE_FACTOR <= s <= SCALE_FACTOR


@dataclass(frozen=True)
class LayoutSlopes:
    """The slopes of one layout's channels; ``problems`` are the findings that withhold its
    verdict, ``steps`` the cell-file setting that each proposes."""

    layout: str
    channels: tuple[ChannelSlope, ...]
    problems: tuple[Finding, ...]
    steps: tuple[str, ...]


def _moments(lay: Layout, quiet: np.ndarray) -> tuple[int, np.ndarray]:
    """n and the sums (5, m) of p, x, p^2, p x, x^2 over the valid quiet finite rows, where
    x is the measurement and p = x - res the prediction, in chunks."""
    m = lay.meas.shape[1]
    sums = np.zeros((5, m))
    n = 0
    for lo in range(0, lay.meas.shape[0], CHUNK):
        x, r = lay.meas[lo : lo + CHUNK], lay.res[lo : lo + CHUNK]
        ok = lay.valid[lo : lo + CHUNK] & quiet[lo : lo + CHUNK]
        ok &= np.isfinite(x).all(axis=1) & np.isfinite(r).all(axis=1)
        x = x[ok]
        p = x - r[ok]
        n += x.shape[0]
        sums += np.stack([p.sum(0), x.sum(0), (p * p).sum(0), (p * x).sum(0), (x * x).sum(0)])
    return n, sums


def _covariances(
    lay: Layout, quiet: np.ndarray, reference: bool
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """n and, per channel (m,), var p, var x and cov(p, x) over the valid quiet finite rows:
    from the compiled fit moments about the means (``kernels.column_moments``: cov(p, x) =
    var p + cov(p, r), as x = p + r), or (``reference``) from :func:`_moments`' plain sums."""
    if reference:
        n, (sp, sx, spp, spx, sxx) = _moments(lay, quiet)
        with np.errstate(divide="ignore", invalid="ignore"):
            var_p = spp / n - (sp / n) ** 2
            var_x = sxx / n - (sx / n) ** 2
            cov = spx / n - sp * sx / n**2
        return n, var_p, var_x, cov
    meas = np.ascontiguousarray(lay.meas, dtype=np.float64)
    res = np.ascontiguousarray(lay.res, dtype=np.float64)
    n, mo = kernels.column_moments(res, meas, plausible_rows(lay, quiet), False)
    return n, mo[4], mo[6], mo[4] + mo[5]


def channel_slopes(
    name: str, lay: Layout, quiet: np.ndarray, sigma: np.ndarray, reference: bool = False
) -> LayoutSlopes:
    """The measured-on-predicted slope of each channel over the valid samples where ``quiet``
    (outside events), with sigma (m,) the channels' white-noise sigma, and the findings
    (``reference``: the plain sums, :func:`_covariances`)."""
    return slopes_of(name, lay.channels, *_covariances(lay, quiet, reference), sigma)


def plausible_rows(lay: Layout, quiet: np.ndarray) -> np.ndarray:
    """The rows the slopes are over: valid, ``quiet`` and finite in the readings and residual."""
    meas = np.ascontiguousarray(lay.meas, dtype=np.float64)
    res = np.ascontiguousarray(lay.res, dtype=np.float64)
    return np.asarray(lay.valid & quiet & kernels.finite_rows(meas) & kernels.finite_rows(res))


def slopes_from_moments(
    name: str, channels: tuple[str, ...], n: int, mo: np.ndarray, sigma: np.ndarray
) -> LayoutSlopes:
    """:func:`channel_slopes` from ``kernels.column_moments``' moments of its rows."""
    return slopes_of(name, channels, n, mo[4], mo[6], mo[4] + mo[5], sigma)


def slopes_of(
    name: str, channels: tuple[str, ...], n: int, var_p: np.ndarray, var_x: np.ndarray,
    cov: np.ndarray, sigma: np.ndarray,
) -> LayoutSlopes:  # fmt: skip
    """:func:`channel_slopes` from n and the per-channel var p, var x and cov(p, x)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = cov / var_p
        corr = cov / np.sqrt(var_p * var_x)
        spread = np.sqrt(np.maximum(var_p, 0.0)) / sigma
    if n < 2:
        slope = corr = spread = np.full(len(channels), np.nan)
    made = tuple(
        ChannelSlope(c, float(s), float(r), float(k), n)
        for c, s, r, k in zip(channels, slope, corr, spread, strict=True)
    )
    found = _findings(name, made)
    return LayoutSlopes(name, made, tuple(f for f, _ in found), tuple(s for _, s in found))


def _findings(name: str, channels: tuple[ChannelSlope, ...]) -> list[tuple[Finding, str]]:
    """The inverted and the scaled channels' findings, each with its next step."""
    out = []
    key = f"[sensors.{name}]"
    inverted = [c for c in channels if c.inverted]
    if inverted:
        sign = [(-1 if c.inverted else 1) for c in channels]
        step = f"set {key} sign = {sign} in the cell file"
        seen = ", ".join(
            f"{c.channel} (slope {c.slope:.2f}, r {c.correlation:.2f})" for c in inverted
        )
        message = (
            f"measured with the opposite sign to the model's prediction over the contact-free "
            f"motion: {seen}; the residual carries twice the measured value; {step} and analyse "
            "again"
        )
        out.append((Finding(f"plausibility.{name}.inverted", Severity.WARNING, message), step))
    scaled = [c for c in channels if c.scaled]
    if scaled:
        scale = [float(f"{1 / c.slope:.3g}") if c.scaled else 1 for c in channels]
        step = f"set {key} scale = {scale} in the cell file, or identify the model"
        seen = ", ".join(f"{c.channel} x {c.slope:.3g} (r {c.correlation:.2f})" for c in scaled)
        message = (
            f"measured as a multiple of the model's prediction over the contact-free motion: "
            f"{seen}; units or a gear ratio in the log, or link masses off by that factor; set "
            f"{key} scale = {scale} if the sensor's scale is wrong, else identify the model "
            "(ftaudit identify)"
        )
        out.append((Finding(f"plausibility.{name}.scaled", Severity.WARNING, message), step))
    return out
