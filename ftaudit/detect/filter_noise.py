"""The detection filter's noise model, estimated from the residual itself.

- measurement noise ``sigma^2 = n AVAR(n)`` at n = 10 ms of samples: the robust overlapping Allan
  variance of block means (below) times the block length. For white noise it equals the sample
  variance; for noise correlated over a few samples (a sensor's internal low-pass filter, or the
  interpolation that compensates a sub-sample F/T clock offset) it is the long-run variance,
  which is what the detector's window sums see (first differences would underestimate it);
- bias random walk ``q_b``: from the overlapping Allan variance of block means over T = 0.5 ..
  30 s (blocks needing four per log), taken robustly (``AVAR = (1.4826 MAD(diff of means))^2 / 2``
  over contact-free samples): a random walk of intensity q gives ``AVAR(T) = q T / 3`` and white
  noise ``sigma^2 / n``, so ``q_b(T) = 3 (AVAR(T) - sigma^2 / n) / T``; the largest over T is kept
  (drift that the bias does not track makes long windows alarm, and slow model error is better
  tracked as bias than claimed as contact), floored at ``(1e-3 sigma)^2 / s``;
- drift-rate random walk ``q_d = q_b / drift_time_s^2``; external effect during events: the
  random-walk intensity that gives the e-estimate a time constant ``ext_time_constant_s``.
"""

from __future__ import annotations

import numpy as np

from ftaudit import kalman, kernels, masks
from ftaudit.config import FilterConfig, LayoutNoiseConfig
from ftaudit.detect.records import Noise

BLOCKS_S = (0.5, 1.0, 2.0, 5.0, 10.0, 30.0)
NOISE_BLOCK_S = 0.01  # block length of the long-run noise estimate and of the NIS check
ALLAN_GROUP = 4  # channels whose Allan increments are made in one read of the residuals


def mad_sigma(x: np.ndarray, reference: bool = False) -> float:
    """1.4826 times the median absolute deviation of the finite values (NaN when none); the
    medians by ``kernels.median`` (np.median's values; ``reference``: np.median)."""
    finite = np.isfinite(x)
    if not finite.all():
        x = x[finite]
    if x.size == 0:
        return float("nan")
    if reference:
        return float(1.4826 * np.median(np.abs(x - np.median(x))))
    return float(1.4826 * kernels.median(x, kernels.median(x)))


def _allan_rows(cv: np.ndarray, n: int, M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The block ends k (every ``kernels.allan_step``-th sample) of the overlapping Allan
    variance of block means of n samples with both blocks at least 90 % valid, and the two
    blocks' valid counts; None when there are too few."""
    if n < 1 or M < 4 * n:
        return None
    step = kernels.allan_step(n, M)
    k = np.arange(n, M - n + 1, step)
    # cv[k] - cv[k - n] and cv[k + n] - cv[k], as strided slices rather than gathers
    here = cv[n : M - n + 1 : step]
    cnt_a, cnt_b = here - cv[: M - 2 * n + 1 : step], cv[2 * n :: step] - here
    full = (cnt_a >= 0.9 * n) & (cnt_b >= 0.9 * n)
    if full.sum() < 8:
        return None
    if not full.all():
        k, cnt_a, cnt_b = k[full], cnt_a[full], cnt_b[full]
    return k, cnt_a, cnt_b


def _rows_count(cv: np.ndarray, n: int, M: int) -> int:
    rows = _allan_rows(cv, n, M)
    return 0 if rows is None else int(rows[0].size)


def _allan_reference(C: np.ndarray, cv: np.ndarray, n: int, M: int) -> np.ndarray | None:
    """Robust overlapping Allan variance of block means of n samples, per channel, from the
    masked cumulative sums C (M + 1, m) and valid counts cv, with numpy."""
    rows = _allan_rows(cv, n, M)
    if rows is None:
        return None
    k, cnt_a, cnt_b = rows
    cnt_a, cnt_b = cnt_a[:, None], cnt_b[:, None]
    inc = (C[k + n] - C[k]) / cnt_b - (C[k] - C[k - n]) / cnt_a
    sigma = np.array([mad_sigma(inc[:, c], True) for c in range(C.shape[1])])
    return np.asarray(sigma**2 / 2, dtype=float)


def _allan_variances(
    z: np.ndarray, ok: np.ndarray, cv: np.ndarray, ns: list[int], reference: bool = False
) -> dict[int, np.ndarray | None]:
    """:func:`_allan_reference` for each block length in ``ns``: the reference makes the sums of
    every channel at once; the fast path makes the increments of every block length for
    ALLAN_GROUP channels at a time in one compiled read of the residuals, keeping only the sums
    of the last two blocks (``kernels.allan_group_increments``: an hour's sums of a layout are
    0.2 GB, its 10 ms increments 29 MB per channel), the same numbers: each channel's sums are
    its own. Four channels at a time: an hour's noise estimate of a layout took 0.75 s with the
    sums made two channels at a time, 0.6 s so."""
    M, m = z.shape
    if reference:
        zero = np.where(ok[:, None], z, 0.0)
        C = np.zeros((M + 1, m))
        np.cumsum(zero, axis=0, out=C[1:])
        return {n: _allan_reference(C, cv, n, M) for n in ns}
    # one buffer for a group's increments of every block length, reused for every group
    lengths = [n for n in dict.fromkeys(ns) if n >= 1 and M >= 4 * n]
    caps = np.array([(M - 2 * n) // kernels.allan_step(n, M) + 1 for n in lengths], dtype=np.int64)
    group = min(ALLAN_GROUP, m)
    out = np.empty(group * int(caps.sum()))
    sig: dict[int, list[float]] = {n: [] for n in lengths}
    enough = dict.fromkeys(lengths, True)
    for c0 in range(0, m, group) if lengths else ():
        c1 = min(c0 + group, m)
        counts = kernels.allan_group_increments(
            z, ok, c0, c1, np.array(lengths, dtype=np.int64), out, caps
        )
        off = 0
        for i, n in enumerate(lengths):
            for c in range(c1 - c0) if enough[n] else ():
                count = int(counts[i])
                enough[n] = count >= 8  # the same for every channel (the counts are shared)
                if enough[n]:
                    start = off + c * int(caps[i])
                    sig[n].append(mad_sigma(out[start : start + count]))
            off += (c1 - c0) * int(caps[i])
    return {n: np.array(sig[n]) ** 2 / 2 if enough.get(n) else None for n in ns}


def estimate_noise(
    z: np.ndarray, valid: np.ndarray, dt: float, reference: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement-noise sigma (long-run) and bias random-walk intensity sqrt(q_b) per channel
    (``reference``: the sums and medians with numpy)."""
    sigma, bias_rw, _ = _estimate_noise(z, valid, dt, reference)
    return sigma, bias_rw


def _estimate_noise(
    z: np.ndarray, valid: np.ndarray, dt: float, reference: bool = False
) -> tuple[np.ndarray, np.ndarray, tuple[bool, bool]]:
    """:func:`estimate_noise`, and whether the samples measured the white noise and the random
    walk (else they are the placeholder 1e-9 and the floor)."""
    M, m = z.shape
    if not reference:
        z = np.ascontiguousarray(z, dtype=np.float64)
    ok = valid & (np.isfinite(z).all(axis=1) if reference else kernels.finite_rows(z))
    cv = np.zeros(M + 1)
    np.cumsum(ok, out=cv[1:])
    n0 = max(2, round(NOISE_BLOCK_S / dt))
    if reference:
        count = _rows_count(cv, n0, M)
    else:
        count = kernels.allan_count(cv, n0) if M >= 4 * n0 else 0
    if count < 8:
        n0 = 1  # too short for 10 ms blocks: sample to sample
    blocks = [round(block_s / dt) for block_s in BLOCKS_S]
    avar = _allan_variances(z, ok, cv, list(dict.fromkeys([n0, *blocks])), reference)
    return _from_allan(avar, n0, blocks, m)


def _from_allan(
    avar: dict[int, np.ndarray | None], n0: int, blocks: list[int], m: int
) -> tuple[np.ndarray, np.ndarray, tuple[bool, bool]]:
    """:func:`_estimate_noise` from the Allan variances of block lengths n0 and ``blocks``."""
    avar0 = avar[n0]
    sigma = np.full(m, 1e-9) if avar0 is None else np.sqrt(n0 * avar0)
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1e-9)
    q_b = (1e-3 * sigma) ** 2
    measured = False
    for block_s, n in zip(BLOCKS_S, blocks, strict=True):
        a = avar[n]
        if a is None or n < 2:
            continue
        measured = True
        est = 3 * (a - sigma**2 / n) / block_s
        q_b = np.fmax(q_b, np.where(np.isfinite(est), est, 0.0))
    return sigma, np.sqrt(q_b), (avar0 is not None, measured)


class ParamsGather:
    """:func:`filter_params`'s rows of a log given block after block: its first valid second
    and its evenly strided valid rows, picked by the log's validity ``valid`` (M,) bool (held
    whole: a byte a sample), a chunk of it at a time."""

    def __init__(self, valid: np.ndarray, dt: float) -> None:
        count = int(np.count_nonzero(valid))
        first = np.arange(min(count, max(1, round(1.0 / dt))))
        every = np.arange(0, count, max(1, count // SPREAD_ROWS))
        self.first_rows = masks.true_at(valid, first, CHUNK)
        self.sub_rows = masks.true_at(valid, every, CHUNK)
        self.first: list[np.ndarray] = []
        self.sub: list[np.ndarray] = []

    def add(self, z: np.ndarray, lo: int) -> None:
        """The log's rows lo.. (z (n, m))."""
        hi = lo + z.shape[0]
        for rows, held in ((self.first_rows, self.first), (self.sub_rows, self.sub)):
            i0, i1 = np.searchsorted(rows, [lo, hi])
            if i1 > i0:
                held.append(z[rows[i0:i1] - lo])

    def params(self, m: int, dt: float, noise: Noise, fcfg: FilterConfig) -> kalman.FilterParams:
        """:func:`filter_params` of the whole log."""
        first = np.concatenate(self.first) if self.first else np.zeros((0, m))
        sub = np.concatenate(self.sub) if self.sub else np.zeros((0, m))
        return params_from(first, sub, dt, noise, fcfg)


CHUNK = masks.CHUNK  # rows of the validity walked at a time


class NoiseAccumulator:
    """:func:`_estimate_noise` of a log of ``rows`` samples given block after block (each
    block's residual as measured and the samples that may be used): the Allan increments of
    every block length made with the sums carried from block to block
    (``kernels.allan_stream``), at most ``kernels.ALLAN_CAP`` of each per channel whatever the
    log's length, so that the estimate is the whole log's (the 10 ms blocks' and the
    sample-to-sample increments both made; the count of the first chooses, as there)."""

    def __init__(self, m: int, rows: int, dt: float) -> None:
        self.m, self.rows, self.dt = m, rows, dt
        self.k = 0
        self.n10 = max(2, round(NOISE_BLOCK_S / dt))
        self.blocks = [round(block_s / dt) for block_s in BLOCKS_S]
        wanted = dict.fromkeys([self.n10, 1, *self.blocks])
        self.lengths = np.array([n for n in wanted if n >= 1 and rows >= 4 * n], dtype=np.int64)
        self.caps = np.array(
            [(rows - 2 * n) // kernels.allan_step(int(n), rows) + 1 for n in self.lengths],
            dtype=np.int64,
        )
        self.groups = [(c0, min(c0 + ALLAN_GROUP, m)) for c0 in range(0, m, ALLAN_GROUP)]
        self.out = [np.empty((c1 - c0) * int(self.caps.sum())) for c0, c1 in self.groups]
        self.state = [
            kernels.allan_state(self.lengths, c1 - c0, rows, self.caps) for c0, c1 in self.groups
        ]

    def add(self, z: np.ndarray, valid: np.ndarray) -> None:
        """The log's next rows: z (n, m), valid (n,) bool."""
        z = np.ascontiguousarray(z, dtype=np.float64)
        ok = valid & kernels.finite_rows(z)
        if self.lengths.size:
            for (c0, c1), out, st in zip(self.groups, self.out, self.state, strict=True):
                kernels.allan_stream(z, ok, self.k, self.rows, c0, c1, self.lengths, out,
                                     self.caps, *st)  # fmt: skip
        self.k += z.shape[0]

    def result(self) -> tuple[np.ndarray, np.ndarray, tuple[bool, bool]]:
        """:func:`_estimate_noise`'s sigma, sqrt(q_b) and what the samples measured."""
        lengths = [int(n) for n in self.lengths]
        counts = self.state[0][5] if self.groups else np.zeros(len(lengths), dtype=np.int64)
        count = {n: int(counts[i]) for i, n in enumerate(lengths)}
        n0 = self.n10 if count.get(self.n10, 0) >= 8 else 1
        avar: dict[int, np.ndarray | None] = {}
        for n in dict.fromkeys([n0, *self.blocks]):
            if count.get(n, 0) < 8:
                avar[n] = None
                continue
            i = lengths.index(n)
            sig = []
            for (c0, c1), out in zip(self.groups, self.out, strict=True):
                off = (c1 - c0) * int(self.caps[:i].sum())
                for c in range(c1 - c0):
                    start = off + c * int(self.caps[i])
                    sig.append(mad_sigma(out[start : start + count[n]]))
            avar[n] = np.array(sig) ** 2 / 2
        return _from_allan(avar, n0, self.blocks, self.m)


def _override(est: np.ndarray, given: tuple[float, ...] | None, what: str) -> np.ndarray:
    if given is None:
        return est
    if len(given) == 1:
        return np.full(est.shape, given[0])
    if len(given) != est.size:
        from ftaudit.errors import ConfigError

        raise ConfigError(f"[filter] {what} has {len(given)} values; the layout has {est.size}")
    return np.asarray(given, dtype=float)


def noise_model(
    z: np.ndarray,
    valid: np.ndarray,
    dt: float,
    given: LayoutNoiseConfig,
    fcfg: FilterConfig,
    reference: bool = False,
    previous: Noise | None = None,
) -> Noise:
    """The layout's noise: estimated from the log, each part overridable by the cell file.
    Where the samples ``valid`` are too broken up for any block length of the random walk's
    estimate (a log mostly in contact, or events masked every few tenths of a second), the
    ``previous`` estimate stands rather than the floor: a bias held at the floor cannot follow
    the slow model error that every other estimate allowed for, and would make the whole log
    one event; so does the white noise where they cannot measure it."""
    return noise_from(_estimate_noise(z, valid, dt, reference), given, fcfg, previous)


def noise_from(
    estimate: tuple[np.ndarray, np.ndarray, tuple[bool, bool]],
    given: LayoutNoiseConfig,
    fcfg: FilterConfig,
    previous: Noise | None = None,
) -> Noise:
    """:func:`noise_model` from the log's estimate (sigma, sqrt(q_b) and what the samples
    measured: ``_estimate_noise``'s, or a ``NoiseAccumulator``'s)."""
    sigma, bias_rw, (white, walk) = estimate
    if previous is not None:
        sigma = sigma if white else previous.sigma
        bias_rw = bias_rw if walk and white else previous.bias_rw
    sigma = _override(sigma, given.noise_std, "noise_std")
    bias_rw = _override(bias_rw, given.bias_rw, "bias_rw")
    drift_rw = _override(bias_rw / fcfg.drift_time_s, given.drift_rw, "drift_rw")
    src = {
        k: ("cell file" if getattr(given, k) is not None else "log")
        for k in ("noise_std", "bias_rw", "drift_rw")
    }
    return Noise(sigma=sigma, bias_rw=bias_rw, drift_rw=drift_rw, source=src)


def filter_params(
    z: np.ndarray, valid: np.ndarray, dt: float, noise: Noise, fcfg: FilterConfig
) -> kalman.FilterParams:
    """Kalman parameters from the noise model; b0 is the median of the first valid second.
    The e-filter during events: steady-state gain K = dt / tau for a random walk seen in white
    noise of variance R needs q_e dt / R = K^2 / (1 - K)."""
    rows = np.flatnonzero(valid)
    first = z[rows[: max(1, round(1.0 / dt))]]
    sub = z[rows[:: max(1, rows.size // SPREAD_ROWS)]]  # a rough scale is all p0_e needs
    return params_from(first, sub, dt, noise, fcfg)


SPREAD_ROWS = 20_000  # valid samples, evenly strided, of the spread that sets p0_e


def params_from(
    first: np.ndarray, sub: np.ndarray, dt: float, noise: Noise, fcfg: FilterConfig
) -> kalman.FilterParams:
    """:func:`filter_params` from the residual's first valid second (its rows, ``first``) and
    its evenly strided valid rows (``sub``)."""
    R = noise.sigma**2
    q_b = noise.bias_rw**2
    q_d = noise.drift_rw**2
    K = min(dt / fcfg.ext_time_constant_s, 0.99)
    q_e = R * K**2 / (1 - K) / dt
    b0 = np.median(first, axis=0) if first.size else np.zeros(sub.shape[1])
    n0 = max(first.shape[0], 1)
    p0_b = np.pi / 2 * R / n0 + q_b * 1.0
    p0_d = (3 * noise.sigma / fcfg.drift_time_s) ** 2 + q_d * 1.0
    spread = np.array([mad_sigma(sub[:, c]) for c in range(sub.shape[1])])
    p0_e = (10 * np.fmax(spread, noise.sigma)) ** 2
    return kalman.FilterParams(
        R=R, q_b=q_b, q_d=q_d, q_e=q_e, p0_b=p0_b, p0_d=p0_d, p0_e=p0_e, b0=b0
    )


# ------------------------------------------------------------------------------------------
# detection
