"""Outliers and change points of the fleet's health metrics.

Flags, per cell and health metric (every ``C_noise_std``, ``C_sigma``, ``C_bias``,
``C_drift_per_h``, ``C_fit_rms``, ``L_mdf_p95_N``) over the cell's logs in time order:

- **change point**: the split into two stretches of at least ``MIN_SEGMENT`` logs with the
  largest two-sample t statistic (pooled variance) is a change when ``|t|`` exceeds the Student-t
  quantile with n - 2 degrees of freedom at ``1 - CHANGE_ALPHA / (2 K)``, K the number of
  candidate splits (Bonferroni: at most CHANGE_ALPHA false changes per series and metric on
  Gaussian scatter); flagged at the first log after it;
- **outlier**: within each stretch (the whole series, or either side of a change) of at least
  ``MIN_OUTLIER_SERIES`` logs, a log whose modified z-score ``0.6745 (x - median) / MAD``
  exceeds ``ROBUST_Z`` (Iglewicz and Hoaglin, 1993) and whose deviation from the other logs of
  the stretch, studentized by their spread (``(x_i - mean_-i) / (s_-i sqrt(1 + 1/(n-1)))``,
  Student t with n - 2 degrees of freedom), exceeds the quantile at ``1 - OUTLIER_ALPHA / (2 n)``
  (Bonferroni). The robust score alone would flag about 2 % of the logs of an 8-log stretch of
  Gaussian scatter (its MAD is that uncertain); with the test, at most OUTLIER_ALPHA false
  outliers per stretch and metric.

Both thresholds are significance levels on Gaussian scatter between logs; a metric whose
scatter has heavier tails is flagged more often.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

ROBUST_Z = 3.5  # modified z-score beyond which a log is an outlier (Iglewicz & Hoaglin)


CHANGE_ALPHA = 1e-3  # false change points per series and metric (Bonferroni over splits)


MIN_SEGMENT = 3  # logs on either side of a change point


MIN_OUTLIER_SERIES = 5  # logs a stretch needs before its outliers are flagged


OUTLIER_ALPHA = 1e-3  # false outliers per stretch and metric (Bonferroni over its logs)


class FlagKind(enum.Enum):
    """How a health metric stands out."""

    CHANGE = "change"  # the series steps here (change point)
    OUTLIER = "outlier"  # this log stands out of its stretch


@dataclass(frozen=True)
class Flag:
    """One flagged health metric at one log: value, reference (the stretch's median for an
    outlier, the mean before the change for a change), score (the test's |t|) and threshold."""

    cell: str
    sha256: str
    log: str
    t0_ns: int
    metric: str
    kind: FlagKind
    value: float
    reference: float
    score: float
    threshold: float

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data."""
        return {
            "cell": self.cell,
            "sha256": self.sha256,
            "log": self.log,
            "t0_ns": self.t0_ns,
            "metric": self.metric,
            "kind": self.kind.value,
            "value": self.value,
            "reference": self.reference,
            "score": self.score if np.isfinite(self.score) else None,
            "threshold": self.threshold,
        }


@dataclass(frozen=True)
class Change:
    """A change point: the series steps from ``before`` to ``after`` (means) at ``index``."""

    index: int  # first sample after the change
    t: float
    threshold: float
    before: float
    after: float


def change_point(x: np.ndarray, alpha: float = CHANGE_ALPHA, m: int = MIN_SEGMENT) -> Change | None:
    """The most significant single step in the mean of ``x`` (module docstring), or None."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 * m:
        return None
    y = x - x.mean()
    ks = np.arange(m, n - m + 1)
    c1, c2 = np.cumsum(y), np.cumsum(y * y)
    n1, n2 = ks.astype(float), (n - ks).astype(float)
    m1 = c1[ks - 1] / n1
    m2 = (c1[-1] - c1[ks - 1]) / n2
    ss = (c2[ks - 1] - n1 * m1**2) + (c2[-1] - c2[ks - 1] - n2 * m2**2)
    sp = np.sqrt(np.clip(ss, 0.0, None) / (n - 2))
    diff = m2 - m1
    tol = 1e-12 * (np.abs(x).max() + 1e-300)
    denom = sp * np.sqrt(1 / n1 + 1 / n2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom > tol, diff / denom, np.where(np.abs(diff) > tol, np.inf, 0.0))
    j = int(np.argmax(np.abs(t)))
    threshold = float(stats.t.ppf(1 - alpha / (2 * ks.size), n - 2))
    if not abs(t[j]) > threshold:
        return None
    mean = x.mean()
    return Change(int(ks[j]), float(abs(t[j])), threshold, m1[j] + mean, m2[j] + mean)


def robust_z(x: np.ndarray) -> np.ndarray:
    """Modified z-scores ``0.6745 (x - median) / MAD`` (zeros when the MAD is 0)."""
    x = np.asarray(x, dtype=float)
    med = np.median(x)
    mad = np.median(np.abs(x - med))
    if not mad > 0:
        return np.zeros_like(x)
    z: np.ndarray = 0.6745 * (x - med) / mad
    return z


def outliers(x: np.ndarray, alpha: float = OUTLIER_ALPHA) -> tuple[np.ndarray, np.ndarray, float]:
    """The outliers of ``x`` (module docstring): mask, leave-one-out |t| and its threshold."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < max(MIN_OUTLIER_SERIES, 3):
        return np.zeros(n, dtype=bool), np.zeros(n), np.inf
    y = x - x.mean()
    m = (y.sum() - y) / (n - 1)  # mean of the others
    var = (np.sum(y * y) - y * y - (n - 1) * m * m) / (n - 2)
    s = np.sqrt(np.clip(var, 0.0, None)) * np.sqrt(1 + 1 / (n - 1))
    d = y - m
    tol = 1e-12 * (np.abs(x).max() + 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(s > tol, np.abs(d) / s, np.where(np.abs(d) > tol, np.inf, 0.0))
    threshold = float(stats.t.ppf(1 - alpha / (2 * n), n - 2))
    return (np.abs(robust_z(x)) > ROBUST_Z) & (t > threshold), t, threshold
