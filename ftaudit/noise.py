"""Sensor-noise study: static segments, Allan deviation, PSD, noise terms,
quantisation and saturation, and the residual noise during motion split into sensor noise and
model/acceleration error.

Static segments: every joint slower than ``v_threshold`` (rad/s) for at least ``min_static_s``.
On the longest one, per residual channel (the sensor reading minus the model; at rest the model
only removes the constant gravity load):

- the overlapping Allan variance ``AVAR(tau) = <(mean_{k+n} - mean_k)^2> / 2`` of block means of
  n samples (tau = n dt), for tau log-spaced from dt to a thirtieth of the segment (MIN_BLOCKS);
- the noise terms by non-negative least squares on the standard model (IEEE 952)
  ``AVAR(tau) = N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3``, each point weighted by the
  inverse of its relative standard error ``AVAR sqrt(tau / duration)``: N the white-noise
  density (unit/sqrt(Hz), the ADEV at tau = 1 s on the -1/2 slope), B the bias instability
  (unit, the flat minimum / 0.664), K the random walk (unit/sqrt(s), the ADEV at tau = 3 s on
  the +1/2 slope), with K's standard error and an upper bound (:func:`random_walk_error`): a
  log too short for the random walk to stand out of the white noise does not resolve it
  (standard error infinite), and then only the bound is a figure;
- the Welch PSD (unit^2/Hz);
- the quantisation step: the smallest step between distinct readings, when every step is a whole
  multiple of it (None for a continuous signal).

The figures describe the sensor's own samples where the caller gives them (``own`` of
:func:`study`: the reading at the stream's own stamps, less the model's load at rest brought to
those stamps), at the stream's own rate (``LayoutNoise.rate_hz``); interpolating a stream onto
another clock, or low-passing it there, averages neighbouring samples and would under-report
the sensor. Without them, the layout's residual on the grid. ``ChannelNoise.grid_std`` is the
static spread on the grid (what the filter and the detectors see there).

Saturation: readings at or beyond 99.9 % of the configured sensor range ([sensors.*] range).
During motion (valid samples, outside events and static segments) the residual's spread is
``sigma_motion``; with the static sensor noise ``sigma_static`` the part the model (and the
acceleration estimate) adds is ``sqrt(max(sigma_motion^2 - sigma_static^2, 0))``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ftaudit import numerics
from ftaudit.detect import runs
from ftaudit.residuals import Layout

FLICKER = 2 * np.log(2) / np.pi  # AVAR of bias instability B: FLICKER * B^2 (0.664^2)
MIN_TAUS = 4
MIN_BLOCKS = 30  # the longest tau leaves this many blocks: a random walk's long-tau points need
# them (with fewer, a single realisation's wander at long scales dominates the fit)


@dataclass(frozen=True)
class ChannelNoise:
    """Noise of one channel (channel units): see the module docstring."""

    channel: str
    unit: str
    std: float
    white_density: float
    bias_instability: float
    random_walk: float
    quantum: float | None
    saturated: int
    sigma_motion: float | None
    model_error: float | None
    grid_std: float = float("nan")
    random_walk_stderr: float = float("nan")  # K's standard error (unit/sqrt(s))
    random_walk_upper: float = float("nan")  # K below this at about 2 standard errors


@dataclass(frozen=True)
class LayoutNoise:
    """Noise study of one layout: per channel terms, and the curves for plotting."""

    channels: tuple[ChannelNoise, ...]
    static_s: float  # seconds of static data found
    segment: tuple[int, int] | None  # the longest static segment (sample range) analysed
    taus: np.ndarray  # (T,) s
    adev: np.ndarray  # (T, m) channel units
    psd_f: np.ndarray  # (F,) Hz
    psd: np.ndarray  # (F, m) unit^2/Hz
    rate_hz: float = float("nan")  # the rate of the samples the figures describe
    samples: str = "grid"  # "own": the sensor's own samples at its stamps; "grid": the grid


@dataclass(frozen=True)
class OwnSamples:
    """A layout's static stretch on the sensor's own samples: t_ns (n,) int64 (grid clock);
    meas, res (n, m) channel units (res: the reading less the model's load at rest); rate_hz:
    the stream's own rate."""

    t_ns: np.ndarray
    meas: np.ndarray
    res: np.ndarray
    rate_hz: float


OwnSource = Callable[[int, int], OwnSamples]  # inclusive grid range -> the samples in it


@dataclass(frozen=True)
class SegmentNoise:
    """The noise terms of one contiguous static stretch (N, m) sampled every dt: per channel
    std, (N, B, K) of :func:`fit_noise_terms` (NaN when too short), and the curves."""

    std: np.ndarray
    terms: list[tuple[float, float, float]]
    taus: np.ndarray
    adev: np.ndarray
    psd_f: np.ndarray
    psd: np.ndarray
    k_errors: list[tuple[float, float]] | None = None  # per channel (stderr, upper) of K


def segment_noise(y: np.ndarray, dt: float) -> SegmentNoise:
    """Std, Allan fit and PSD of a contiguous stretch y (N, m) sampled every dt (its mean
    removed first); the raw-sample noise of a sensor when y is its reading at its own stamps
    less the model (reusable by any stage that wants a sensor's own noise)."""
    m = y.shape[1]
    if y.shape[0] < 2:
        nan = np.full(m, np.nan)
        empty = np.array([])
        return SegmentNoise(
            nan, [(np.nan,) * 3] * m, empty, np.zeros((0, m)), empty, np.zeros((0, m))
        )
    y = y - y.mean(axis=0)
    taus, adev = np.array([]), np.zeros((0, m))
    psd_f, psd = np.array([]), np.zeros((0, m))
    terms = [(np.nan, np.nan, np.nan)] * m
    n_max = y.shape[0] // MIN_BLOCKS
    if n_max >= MIN_TAUS:
        taus_n = np.unique(np.round(np.logspace(0, np.log10(n_max), 30)).astype(int))
        taus = taus_n * dt
        adev = allan_deviation(y, dt, taus_n)
        seg_s = y.shape[0] * dt
        terms = [fit_noise_terms(taus, adev[:, c], seg_s) for c in range(m)]
        k_errors = [random_walk_error(taus, terms[c], seg_s) for c in range(m)]
        psd_f, psd = numerics.welch(y, 1 / dt, min(y.shape[0], 4096))
        return SegmentNoise(y.std(axis=0), terms, taus, adev, psd_f, psd, k_errors)
    return SegmentNoise(y.std(axis=0), terms, taus, adev, psd_f, psd)


SPEED_CHUNK = 1 << 18  # samples of joint velocities taken at a time by joint_speed


def joint_speed(v: np.ndarray) -> np.ndarray:
    """The largest joint speed ``max_j |v_j|`` (M,) of velocities v (M, dof), a chunk of
    samples at a time (NaN where a velocity is NaN)."""
    out = np.empty(v.shape[0])
    for a in range(0, v.shape[0], SPEED_CHUNK):
        np.max(np.abs(v[a : a + SPEED_CHUNK]), axis=1, out=out[a : a + SPEED_CHUNK])
    return out


def static_segments(
    speed: np.ndarray, valid: np.ndarray, dt: float, v_threshold: float, min_s: float
) -> list[tuple[int, int]]:
    """Inclusive sample ranges where every joint is slower than v_threshold for min_s or more;
    ``speed``: the joint velocities (M, dof) or their :func:`joint_speed` (M,)."""
    if speed.ndim == 2:
        speed = joint_speed(speed)
    still = valid & (speed < v_threshold)
    n_min = round(min_s / dt)
    return [(a, b) for a, b in runs(still) if b - a + 1 >= n_min]


def allan_deviation(y: np.ndarray, dt: float, taus_n: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation (T, m) of a contiguous segment y (N, m) at n samples per tau."""
    C = np.zeros((y.shape[0] + 1, y.shape[1]))
    np.cumsum(y, axis=0, out=C[1:])
    out = np.empty((taus_n.size, y.shape[1]))
    for i, n in enumerate(taus_n):
        means = (C[n:] - C[:-n]) / n  # every block of n samples
        d = means[n:] - means[:-n]
        out[i] = np.sqrt(np.mean(d**2, axis=0) / 2)
    return out


def fit_noise_terms(
    taus: np.ndarray, adev: np.ndarray, duration_s: float | None = None
) -> tuple[float, float, float]:
    """(N, B, K) from one channel's Allan deviation by weighted non-negative least squares.

    Each point is weighted by the inverse of its relative standard error,
    ``1 / (AVAR sqrt(tau / duration))``: the few blocks at long tau count less.
    The bias-instability term competes with the random walk at mid tau; it is kept only when it
    halves the weighted residual of the two-term fit (N, K), otherwise B = 0.
    """
    avar = adev**2
    ok = avar > 0
    if ok.sum() < 3:
        return float("nan"), float("nan"), float("nan")
    # each point's relative error grows as sqrt(tau / segment): weight by its inverse
    rel = np.sqrt(taus / (duration_s or 4 * taus.max()))
    w = 1.0 / (avar * rel)
    basis = np.column_stack([1 / taus, np.full(taus.size, FLICKER), taus / 3])[ok] * w[ok, None]
    target = w[ok] * avar[ok]
    c2, r2 = numerics.nnls(basis[:, [0, 2]], target)
    c3, r3 = numerics.nnls(basis, target)
    if r3**2 < 0.5 * r2**2:
        return float(np.sqrt(c3[0])), float(np.sqrt(c3[1])), float(np.sqrt(c3[2]))
    return float(np.sqrt(c2[0])), 0.0, float(np.sqrt(c2[1]))


def random_walk_error(
    taus: np.ndarray, terms: tuple[float, float, float], duration_s: float
) -> tuple[float, float]:
    """K's standard error and an upper bound on it, ``(stderr, upper)`` (unit/sqrt(s)).

    The random walk rests on the longest taus, whose few blocks make AVAR uncertain. At the
    longest tau T the overlapping AVAR of a random walk has ``edf = (1 - 3 x + 4 x^2) / x``
    equivalent degrees of freedom, ``x = T / duration`` (the long-record limit of the
    random-walk-FM formula for the overlapping Allan variance, NIST SP 1065), so a relative
    standard error of ``sqrt(2 / edf)``. The fitted model's AVAR there carries ``K^2 T / 3``;
    all of that point's error counted against the random walk (a conservative reading, the
    white noise and bias instability there taken as known), K^2 has the standard error
    ``se2 = 3 AVAR(T) sqrt(2 / edf) / T``. K's standard error is ``se2 / (2 K)``. The bound
    is the K_up whose own AVAR the estimate would lie 2 of its standard errors below,
    ``K_up^2 = K^2 + 2 se2(K_up)``: ``(K^2 + 6 r (N^2 / T + F B^2) / T) / (1 - 2 r)``, r =
    sqrt(2 / edf). Where K^2 is not more than two of se2 above 0 the log does not resolve the
    random walk (stderr inf), and the bound is all it tells."""
    N, B, K = terms
    if not (np.isfinite(K) and taus.size):
        return float("nan"), float("nan")
    T = float(taus.max())
    avar = N**2 / T + FLICKER * B**2 + K**2 * T / 3
    x = T / duration_s
    edf = (1 - 3 * x + 4 * x**2) / x
    r = float(np.sqrt(2 / edf))
    se2 = 3 * avar * r / T
    upper = float(np.sqrt((K**2 + 6 * r * (N**2 / T + FLICKER * B**2) / T) / max(1 - 2 * r, 0.1)))
    if not K**2 > 2 * se2:
        return float("inf"), upper
    return float(se2 / (2 * K)), upper


def quantum(x: np.ndarray) -> float | None:
    """The quantisation step of a reading, or None when the reading looks continuous."""
    u = np.unique(x[np.isfinite(x)])
    if u.size < 3:
        return None
    steps = np.diff(u)
    q = float(steps.min())
    spread = float(np.std(x[np.isfinite(x)]))
    if q <= 1e-9 * max(spread, 1e-300):
        return None
    ratio = steps / q
    if np.all(np.abs(ratio - np.round(ratio)) < 1e-3) and q < spread:
        return q
    return None


def _static(
    layout: Layout, speed: np.ndarray, dt: float, event_mask: np.ndarray, v_threshold: float,
    min_static_s: float, all_static: bool,
) -> tuple[np.ndarray, tuple[int, int] | None]:  # fmt: skip
    """The layout's valid samples at rest outside events (M,) bool, and the longest static
    segment (first, last sample) or None."""
    if all_static:
        segs = [(0, layout.res.shape[0] - 1)] if layout.valid.any() else []
    else:
        segs = static_segments(speed, layout.valid & ~event_mask, dt, v_threshold, min_static_s)
    static = np.zeros(layout.res.shape[0], dtype=bool)
    for a, b in segs:
        static[a : b + 1] = True
    static &= layout.valid
    return static, (max(segs, key=lambda s: s[1] - s[0]) if segs else None)


def study(
    layout: Layout,
    speed: np.ndarray,
    dt: float,
    event_mask: np.ndarray,
    ranges: tuple[float, ...] | None,
    v_threshold: float = 0.01,
    min_static_s: float = 1.0,
    all_static: bool = False,
    own: OwnSource | None = None,
) -> LayoutNoise:
    """The noise study of one layout (module docstring); ``speed``: the joint velocities
    (M, dof) or their :func:`joint_speed` (M,), which tells the static segments; ``own``: the
    sensor's own samples over a static range of the grid (None: the grid's residual)."""
    m = len(layout.channels)
    static, longest = _static(layout, speed, dt, event_mask, v_threshold, min_static_s, all_static)
    rate, kind = 1 / dt, "grid"
    seg = None
    meas_static: np.ndarray | None = None
    if longest is not None:
        if own is not None:
            samples = own(*longest)
            rate, kind = samples.rate_hz, "own"
            seg = segment_noise(samples.res, 1 / rate)
            meas_static = samples.meas
        else:
            seg = segment_noise(layout.res[longest[0] : longest[1] + 1], dt)
    moving = layout.valid & ~event_mask & ~static
    any_static, n_moving = bool(static.any()), int(moving.sum())
    channels = []
    for c, (ch, unit) in enumerate(zip(layout.channels, layout.units, strict=True)):
        # one contiguous copy of the column, then every selection from it (the same values)
        res_c = np.ascontiguousarray(layout.res[:, c])
        meas_c = np.ascontiguousarray(layout.meas[:, c])
        grid_std = float(res_c[static].std()) if any_static else float("nan")
        std = grid_std if seg is None or kind == "grid" else float(seg.std[c])
        s_motion = float(res_c[moving].std()) if n_moving > 10 else None
        model_err = None
        if s_motion is not None and np.isfinite(grid_std):
            model_err = float(np.sqrt(max(s_motion**2 - grid_std**2, 0.0)))
        limit = ranges[c] if ranges is not None and len(ranges) == m else (
            ranges[0] if ranges else None
        )  # fmt: skip
        sat = int(np.count_nonzero(np.abs(meas_c) >= 0.999 * limit)) if limit else 0
        N, B, K = seg.terms[c] if seg is not None else (np.nan, np.nan, np.nan)
        k_se, k_up = seg.k_errors[c] if seg is not None and seg.k_errors else (np.nan, np.nan)
        q_in = meas_static[:, c] if meas_static is not None else meas_c[static]
        channels.append(
            ChannelNoise(
                channel=ch,
                unit=unit,
                std=std,
                white_density=N,
                bias_instability=B,
                random_walk=K,
                quantum=quantum(q_in) if any_static else None,
                saturated=sat,
                sigma_motion=s_motion,
                model_error=model_err,
                grid_std=grid_std,
                random_walk_stderr=k_se,
                random_walk_upper=k_up,
            )
        )
    return LayoutNoise(
        channels=tuple(channels),
        static_s=float(static.sum() * dt),
        segment=longest,
        taus=seg.taus if seg is not None else np.array([]),
        adev=seg.adev if seg is not None else np.zeros((0, m)),
        psd_f=seg.psd_f if seg is not None else np.array([]),
        psd=seg.psd if seg is not None else np.zeros((0, m)),
        rate_hz=rate,
        samples=kind,
    )
