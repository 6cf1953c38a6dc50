"""Axis scales of the report's SVG figures: data limits with a margin, the map from data values
to pixels (linear or log10), and ticks with their labels (linear: steps of 1, 2, 2.5 or 5 times
a power of ten; log: decades, or the digits of one decade; dates: calendar steps in UTC)."""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

MARGIN = 0.05  # of the data's span, each side (log: of its span in decades)


@dataclass(frozen=True)
class Scale:
    """Data values lo..hi (log: both > 0) onto pixels p0..p1 (a y scale runs p0 > p1)."""

    lo: float
    hi: float
    p0: float
    p1: float
    log: bool = False

    def px(self, v: np.ndarray | float) -> np.ndarray:
        """Pixels of the values ``v`` (log: the non-positive ones NaN)."""
        x = np.asarray(v, dtype=np.float64)
        a, b = self.lo, self.hi
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.where(x > 0, np.log10(np.where(x > 0, x, 1.0)), np.nan)
            a, b = math.log10(a), math.log10(b)
        return np.asarray(self.p0 + (x - a) * ((self.p1 - self.p0) / (b - a)))


def limits(values: list[np.ndarray], log: bool, margin: float = MARGIN) -> tuple[float, float]:
    """The axis limits of the finite ``values`` (log: the positive ones), ``margin`` of their
    span added each side; no value: 0..1 (log: 1..10); one value: a unit span (log: a decade)
    around it."""
    parts = [np.asarray(v, dtype=np.float64).ravel() for v in values]
    x = np.concatenate(parts) if parts else np.empty(0)
    x = x[np.isfinite(x) & (x > 0)] if log else x[np.isfinite(x)]
    if x.size == 0:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = float(x.min()), float(x.max())
    if log:
        a, b = math.log10(lo), math.log10(hi)
        if b - a < 1e-9:
            a, b = a - 0.5, b + 0.5
        d = margin * (b - a)
        return 10.0 ** (a - d), 10.0 ** (b + d)
    if hi - lo <= 1e-12 * max(1.0, abs(lo)):
        return lo - 0.5, hi + 0.5
    d = margin * (hi - lo)
    return lo - d, hi + d


@dataclass(frozen=True)
class Ticks:
    """Major tick values with their labels, and the minor tick values (log scales)."""

    major: np.ndarray
    labels: list[str]
    minor: np.ndarray


STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)


def linear_ticks(lo: float, hi: float, most: int) -> Ticks:
    """Ticks at the multiples of the smallest step in ``STEPS`` x 10^k that gives at most
    ``most`` (>= 2) of them in lo..hi."""
    most = max(most, 2)
    e = math.floor(math.log10((hi - lo) / most))
    for k0 in (e, e + 1):
        for m0 in STEPS:
            m, k = (1.0, k0 + 1) if m0 == 10.0 else (m0, k0)
            step = m * 10.0**k
            first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
            if last - first + 1 <= most:
                ks = np.arange(first, last + 1)
                big = max(abs(first), abs(last)) * step
                sci = not 1e-3 <= big < 1e6 or k < -5
                return Ticks(ks * step, [_label(int(i), m, k, sci) for i in ks], np.empty(0))
    raise AssertionError("unreachable: a step of 10^(e + 2) leaves at most two ticks")


def _label(i: int, m: float, k: int, sci: bool) -> str:
    """The label of the tick i x m x 10^k: fixed decimals, or (``sci``) a mantissa with the
    digits the step needs and an exponent."""
    if i == 0:
        return "0"
    v = i * m * 10.0**k
    extra = 1 if m == 2.5 else 0
    if not sci:
        return f"{v:.{max(0, extra - k)}f}"
    e = math.floor(math.log10(abs(v)) + 1e-9)
    return f"{v / 10.0**e:.{max(0, e - k + extra)}f}e{e}"


def decade(k: int) -> str:
    """The label of 10^k: a plain number from 0.001 to 10000, else 1e{k}."""
    if 0 <= k <= 4:
        return str(10**k)
    return f"{10.0**k:.{-k}f}" if -3 <= k < 0 else f"1e{k}"


def log_ticks(lo: float, hi: float, most: int) -> Ticks:
    """Decades in lo..hi (every other one labelled, or fewer, when more than ``most``) with the
    digits 2..9 of each decade as minor ticks; a range with fewer than two decades in it gets
    the digits of its decades as labelled ticks, and one narrower than that linear ticks."""
    a, b = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
    digits = np.array(
        [m * 10.0**k for k in range(a - 1, b + 1) for m in range(1, 10)], dtype=np.float64
    )
    digits = digits[(digits >= lo * (1 - 1e-9)) & (digits <= hi * (1 + 1e-9))]
    if b - a + 1 >= 2:
        # every decade a tick, every ``stride``-th labelled; the digits too unless they crowd
        stride = max(1, math.ceil((b - a + 1) / max(most, 2)))
        ks = [k for k in range(a, b + 1) if stride <= 3 or k % stride == 0]
        labels = [decade(k) if k % stride == 0 else "" for k in ks]
        minor = digits if stride <= 3 else np.empty(0)
        return Ticks(10.0 ** np.array(ks, dtype=np.float64), labels, minor)
    lead = np.round(digits / 10.0 ** np.floor(np.log10(digits) + 1e-9))
    for allowed in ((1, 2, 3, 4, 5, 6, 7, 8, 9), (1, 2, 5), (1, 3), (1,)):
        keep = digits[np.isin(lead, allowed)]
        if 2 <= keep.size <= max(most, 2):
            return Ticks(keep, [f"{v:.12g}" for v in keep], digits)
    return linear_ticks(lo, hi, most)


DATE_STEPS_S = (1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200, 10800, 21600,
                43200, 86400, 2 * 86400, 3 * 86400, 7 * 86400, 14 * 86400, 28 * 86400,
                91 * 86400, 182 * 86400, 364 * 86400)  # fmt: skip


def date_ticks(lo: float, hi: float, most: int) -> Ticks:
    """Ticks of an axis of UTC times (s since 1970): the multiples of the smallest calendar
    step giving at most ``most`` of them, labelled to the minute, the second or the day."""
    for step in DATE_STEPS_S:
        first, last = math.ceil(lo / step), math.floor(hi / step)
        if last - first + 1 <= max(most, 2):
            break
    ticks = np.arange(first, last + 1, dtype=np.float64) * step
    fmt = "%Y-%m-%d" if step >= 86400 else "%Y-%m-%d %H:%M" + (":%S" if step < 60 else "")
    labels = [dt.datetime.fromtimestamp(v, tz=dt.UTC).strftime(fmt) for v in ticks]
    return Ticks(ticks, labels, np.empty(0))
