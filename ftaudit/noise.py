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

from ftaudit import kernels, numerics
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


class Spread:
    """The mean and the standard deviation (numpy's: about the mean, divided by the count) of
    each column of the rows given where ``keep``, in two passes over them in one order:
    ``add`` every block, ``centre``, ``add`` every block again, ``std``. Sums run row by row
    (``kernels.moment_sums``, ``kernels.centred_sums``), so that rows given in blocks give the
    whole's figures, bit for bit."""

    def __init__(self, k: int) -> None:
        self.sums = np.zeros((3, k))
        self.acc = np.zeros((5, k))
        self.n = 0
        self.means: np.ndarray | None = None

    def add(self, x: np.ndarray, keep: np.ndarray | None = None) -> None:
        """Rows x (r, k) or (r,), those where ``keep`` (r,) (None: all)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        x = x.reshape(x.shape[0], -1)
        every = keep is None
        k = _NONE if keep is None else np.ascontiguousarray(keep, dtype=bool)
        if self.means is None:
            self.n += kernels.moment_sums(x, x, k, every, self.sums)
        else:
            kernels.centred_sums(x, x, k, every, self.means, self.acc)

    def centre(self) -> None:
        """The first pass is over."""
        self.means = self.sums / self.n if self.n else np.full_like(self.sums, np.nan)

    @property
    def mean(self) -> np.ndarray:
        assert self.means is not None
        return np.asarray(self.means[0])

    def std(self) -> np.ndarray:
        """The columns' standard deviations (NaN without rows)."""
        if not self.n:
            return np.full(self.sums.shape[1], np.nan)
        return np.asarray(np.sqrt(self.acc[0] / self.n))


_NONE = np.zeros(0, dtype=bool)


class Segment:
    """:func:`segment_noise` of a contiguous stretch (m columns, every dt) given in blocks, in
    two passes (``add`` every block, ``centre``, ``add`` every block again, ``result``): the
    first its mean, the second its spread, the Allan variance's sums
    (``kernels.overlapping_allan_sums``: the cumulative sums' last 2 n_max + 1 rows held) and
    the Welch density (a segment's rows held)."""

    def __init__(self, m: int, dt: float) -> None:
        self.m, self.dt = m, dt
        self.spread = Spread(m)
        self.k = 0
        self.taus_n = np.zeros(0, dtype=np.int64)

    def add(self, y: np.ndarray) -> None:
        self.spread.add(y)
        if self.spread.means is None or self.N < 2:
            return
        z = np.asarray(y, dtype=np.float64) - self.spread.mean
        if self.taus_n.size:
            kernels.overlapping_allan_sums(z, self.k, self.taus_n, self.ring, self.acc)
            self.welch.add(z)
        self.k += z.shape[0]

    def centre(self) -> None:
        self.spread.centre()
        self.N = N = self.spread.n
        n_max = N // MIN_BLOCKS
        if N < 2 or n_max < MIN_TAUS:
            return
        self.taus_n = np.unique(np.round(np.logspace(0, np.log10(n_max), 30)).astype(np.int64))
        span = 2 * int(self.taus_n.max()) + 1
        self.ring = np.zeros((1 << (span - 1).bit_length(), self.m))
        self.acc = np.zeros((self.taus_n.size, self.m))
        self.welch = numerics.Welch(N, self.m, 1 / self.dt, min(N, 4096))

    def result(self) -> SegmentNoise:
        m, dt = self.m, self.dt
        empty = np.array([])
        if self.N < 2:
            nan = np.full(m, np.nan)
            return SegmentNoise(
                nan, [(np.nan,) * 3] * m, empty, np.zeros((0, m)), empty, np.zeros((0, m))
            )
        std = self.spread.std()
        if not self.taus_n.size:
            return SegmentNoise(std, [(np.nan,) * 3] * m, empty, np.zeros((0, m)), empty,
                                np.zeros((0, m)))  # fmt: skip
        taus = self.taus_n * dt
        counts = (self.N - 2 * self.taus_n + 1).astype(np.float64)
        adev = np.sqrt(self.acc / counts[:, None] / 2)
        seg_s = self.N * dt
        terms = [fit_noise_terms(taus, adev[:, c], seg_s) for c in range(m)]
        k_errors = [random_walk_error(taus, terms[c], seg_s) for c in range(m)]
        psd_f, psd = self.welch.result()
        return SegmentNoise(std, terms, taus, adev, psd_f, psd, k_errors)


def segment_noise(y: np.ndarray, dt: float) -> SegmentNoise:
    """Std, Allan fit and PSD of a contiguous stretch y (N, m) sampled every dt (its mean
    removed first); the raw-sample noise of a sensor when y is its reading at its own stamps
    less the model (reusable by any stage that wants a sensor's own noise). One run of
    :class:`Segment`."""
    seg = Segment(y.shape[1], dt)
    for second in (False, True):
        seg.add(y)
        if not second:
            seg.centre()
    return seg.result()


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
    return still_segments(valid & (speed < v_threshold), dt, min_s)


def still_segments(still: np.ndarray, dt: float, min_s: float) -> list[tuple[int, int]]:
    """Inclusive sample ranges where ``still`` (M,) holds for ``min_s`` seconds or more."""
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


LEVELS_CAP = 1 << 20  # distinct readings at rest kept per channel: with more, continuous


class Levels:
    """A channel's distinct finite readings given in blocks (``add`` in both passes of a
    :class:`Spread`, ``centre`` between), and their spread: what :func:`quantum` judges. With
    more than LEVELS_CAP distinct readings the reading is taken as continuous (their set is
    not kept)."""

    def __init__(self) -> None:
        self.values = np.zeros(0)
        self.over = False
        self.spread = Spread(1)

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        x = x[np.isfinite(x)]
        first = self.spread.means is None
        self.spread.add(x)
        if first and not self.over and x.size:
            self.values = np.union1d(self.values, x)
            if self.values.size > LEVELS_CAP:
                self.over, self.values = True, np.zeros(0)

    def centre(self) -> None:
        self.spread.centre()

    def quantum(self) -> float | None:
        """The quantisation step, or None when the reading looks continuous."""
        u = self.values
        if self.over or u.size < 3:
            return None
        steps = np.diff(u)
        q = float(steps.min())
        spread = float(self.spread.std()[0])
        if q <= 1e-9 * max(spread, 1e-300):
            return None
        ratio = steps / q
        if np.all(np.abs(ratio - np.round(ratio)) < 1e-3) and q < spread:
            return q
        return None


def quantum(x: np.ndarray) -> float | None:
    """The quantisation step of a reading, or None when the reading looks continuous
    (:class:`Levels` of its samples)."""
    levels = Levels()
    for second in (False, True):
        levels.add(x)
        if not second:
            levels.centre()
    return levels.quantum()


@dataclass(frozen=True)
class StudyPlan:
    """Where a layout's noise study looks (M,) samples: its valid samples at rest outside
    events (``static``), the longest static segment (first, last sample; None: none), and
    the valid samples in motion outside events (``moving``)."""

    static: np.ndarray
    longest: tuple[int, int] | None
    moving: np.ndarray


def study_plan(
    valid: np.ndarray, still: np.ndarray, event_mask: np.ndarray, dt: float, min_static_s: float,
    all_static: bool,
) -> StudyPlan:  # fmt: skip
    """The plan of a layout of validity ``valid`` (M,), the arm at rest where ``still`` (M,:
    every joint slower than the static velocity), with the events' mask; ``all_static``: the
    whole log is at rest."""
    M = valid.shape[0]
    if all_static:
        segs = [(0, M - 1)] if valid.any() else []
    else:
        segs = still_segments(valid & ~event_mask & still, dt, min_static_s)
    static = np.zeros(M, dtype=bool)
    for a, b in segs:
        static[a : b + 1] = True
    static &= valid
    longest = max(segs, key=lambda s: s[1] - s[0]) if segs else None
    return StudyPlan(static, longest, valid & ~event_mask & ~static)


class LayoutStudy:
    """A layout's noise study (:func:`study`) of its rows given in blocks, in two passes
    (``add_grid`` every block of the grid's rows and, with the sensor's own samples of the
    longest segment, ``add_own`` each block of them; ``centre``; the same again; ``result``):
    the static and in-motion spreads on the grid, the saturated readings, the readings' levels
    and the longest segment's :class:`Segment` (of the own samples at ``own_rate_hz``, else of
    the grid's residual)."""

    def __init__(
        self, layout: Layout, plan: StudyPlan, ranges: tuple[float, ...] | None, dt: float,
        own_rate_hz: float | None = None,
    ) -> None:  # fmt: skip
        m = len(layout.channels)
        self.channels, self.units = layout.channels, layout.units
        self.plan, self.dt = plan, dt
        self.own = own_rate_hz is not None and plan.longest is not None
        self.rate = own_rate_hz if self.own and own_rate_hz is not None else 1 / dt
        self.grid, self.motion = Spread(m), Spread(m)
        self.levels = [Levels() for _ in range(m)]
        self.segment = Segment(m, 1 / self.rate) if plan.longest is not None else None
        limits = [
            ranges[c] if ranges is not None and len(ranges) == m else (ranges[0] if ranges else 0.0)
            for c in range(m)
        ]
        self.limits = np.asarray([x or 0.0 for x in limits], dtype=np.float64)
        self.saturated = np.zeros(m, dtype=np.int64)
        self.first = True

    def add_grid(self, lo: int, res: np.ndarray, meas: np.ndarray) -> None:
        """The grid's rows lo.. of the layout: residual and reading (r, m)."""
        hi = lo + res.shape[0]
        static = self.plan.static[lo:hi]
        self.grid.add(res, static)
        self.motion.add(res, self.plan.moving[lo:hi])
        if self.first:
            for c, limit in enumerate(self.limits):
                if limit:
                    self.saturated[c] += np.count_nonzero(np.abs(meas[:, c]) >= 0.999 * limit)
        if not self.own and static.any():
            for c, levels in enumerate(self.levels):
                levels.add(meas[static, c])
        if not self.own and self.segment is not None and self.plan.longest is not None:
            a, b = self.plan.longest
            i0, i1 = max(a, lo), min(b + 1, hi)
            if i0 < i1:
                self.segment.add(res[i0 - lo : i1 - lo])

    def add_own(self, meas: np.ndarray, res: np.ndarray) -> None:
        """The next of the sensor's own samples in the longest segment: readings and the
        readings less the model's load at rest (r, m)."""
        assert self.own and self.segment is not None
        for c, levels in enumerate(self.levels):
            levels.add(meas[:, c])
        self.segment.add(res)

    def centre(self) -> None:
        """The first pass is over."""
        self.first = False
        self.grid.centre()
        self.motion.centre()
        for levels in self.levels:
            levels.centre()
        if self.segment is not None:
            self.segment.centre()

    def result(self) -> LayoutNoise:
        m = len(self.channels)
        seg = self.segment.result() if self.segment is not None else None
        any_static = self.grid.n > 0
        grid_std, s_motion = self.grid.std(), self.motion.std()
        moving = self.motion.n > 10
        channels = []
        for c, (ch, unit) in enumerate(zip(self.channels, self.units, strict=True)):
            g = float(grid_std[c]) if any_static else float("nan")
            std = g if seg is None or not self.own else float(seg.std[c])
            motion = float(s_motion[c]) if moving else None
            model_err = None
            if motion is not None and np.isfinite(g):
                model_err = float(np.sqrt(max(motion**2 - g**2, 0.0)))
            N, B, K = seg.terms[c] if seg is not None else (np.nan, np.nan, np.nan)
            k_se, k_up = seg.k_errors[c] if seg is not None and seg.k_errors else (np.nan, np.nan)
            channels.append(
                ChannelNoise(
                    channel=ch, unit=unit, std=std, white_density=N, bias_instability=B,
                    random_walk=K, quantum=self.levels[c].quantum() if any_static else None,
                    saturated=int(self.saturated[c]), sigma_motion=motion, model_error=model_err,
                    grid_std=g, random_walk_stderr=k_se, random_walk_upper=k_up,
                )
            )  # fmt: skip
        return LayoutNoise(
            channels=tuple(channels),
            static_s=float(int(np.count_nonzero(self.plan.static)) * self.dt),
            segment=self.plan.longest,
            taus=seg.taus if seg is not None else np.array([]),
            adev=seg.adev if seg is not None else np.zeros((0, m)),
            psd_f=seg.psd_f if seg is not None else np.array([]),
            psd=seg.psd if seg is not None else np.zeros((0, m)),
            rate_hz=self.rate,
            samples="own" if self.own else "grid",
        )


STUDY_CHUNK = 1 << 16  # grid rows a layout study takes at a time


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
    sensor's own samples over a static range of the grid (None: the grid's residual). One
    run of :class:`LayoutStudy`, a chunk of rows at a time."""
    if speed.ndim == 2:
        speed = joint_speed(speed)
    plan = study_plan(layout.valid, speed < v_threshold, event_mask, dt, min_static_s, all_static)
    samples = own(*plan.longest) if own is not None and plan.longest is not None else None
    acc = LayoutStudy(layout, plan, ranges, dt, samples.rate_hz if samples is not None else None)
    M = layout.res.shape[0]
    for second in (False, True):
        for lo in range(0, M, STUDY_CHUNK):
            hi = min(lo + STUDY_CHUNK, M)
            acc.add_grid(lo, layout.res[lo:hi], layout.meas[lo:hi])
        if samples is not None:
            acc.add_own(samples.meas, samples.res)
        if not second:
            acc.centre()
    return acc.result()
