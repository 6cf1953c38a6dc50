"""Multi-scale GLR detection on the filter's innovations, and the grouping of its alarms.

Detection runs offline, in passes (until at most 1 % of the event samples change): filter with
the current event mask (bias frozen inside),
test the quiet innovation ``nu_q = z - b_pred`` (normalised by its variance ``S_q``) with a
multi-scale GLR for a mean shift on the window sums ``S`` of ``nu_q / sqrt(S_q)`` over the
window of w samples ending at k (divided by the noise's local scale), ``T_w(k) = |W_n S|^2 / n``
with n the window's valid samples and ``W_n`` the whitener of the window sums' covariance
measured on the contact-free innovations (``ftaudit.whitening``; the identity for white unit
innovations, when ``T_w = sum_c S_c^2 / n``), chi-square with m degrees of freedom under no
contact. Every sample, every window and every
detector (joints, base, and both fused) is one test; the per-test false-alarm probability is the
budget divided by their number per hour (a union bound: the false-alarm rate stays below
``false_alarms_per_hour`` whatever the overlap of the windows). An event starts where the
maximum-likelihood change point before the first alarm lies and ends at the change point after
the statistic falls back below its ``release_probability`` quantile (hysteresis). The new mask
is filtered again until it no longer changes.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ftaudit import kalman, kernels
from ftaudit.config import DetectionConfig
from ftaudit.detect.records import Detection, Thresholds
from ftaudit.numerics import chi2_isf, chi2_ppf
from ftaudit.threads import ordered_map
from ftaudit.whitening import WindowCovariance

DETECT_SPLIT = 100_000  # samples from which detection runs in two halves on two threads
PART_THREADS = 2  # threads of the detection a part at a time


def thresholds(
    dof: dict[str, int], rate_hz: float, windows_s: tuple[float, ...], cfg: DetectionConfig
) -> Thresholds:
    """Alarm levels from the false-alarm budget (union bound over samples, windows, detectors)."""
    windows = tuple(sorted({max(1, round(w * rate_hz)) for w in windows_s}))
    tests_per_hour = 3600.0 * rate_hz * len(windows) * len(dof)
    alpha = cfg.false_alarms_per_hour / tests_per_hour
    on = {d: np.full(len(windows), chi2_isf(alpha, m)) for d, m in dof.items()}
    off = {d: np.full(len(windows), chi2_ppf(cfg.release_probability, m)) for d, m in dof.items()}
    return Thresholds(windows=windows, alpha=alpha, dof=dict(dof), on=on, off=off)


def normalised_innovations(run: kalman.FilterRun, valid: np.ndarray) -> np.ndarray:
    """nu_q / sqrt(S_q), 0 where the sample is not valid (the plain reference of the sums that
    ``kalman.track_filter(..., cumulative=True)`` accumulates)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = run.nu_q / np.sqrt(run.S_q)
    return np.where(valid[:, None] & np.isfinite(w), w, 0.0)


def cumulative(w: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative sums (M+1, m) of the normalised innovations and (M+1,) of the valid count."""
    C = np.zeros((w.shape[0] + 1, w.shape[1]))
    np.cumsum(w, axis=0, out=C[1:])
    return C, valid_count(valid)


def valid_count(valid: np.ndarray) -> np.ndarray:
    """Cumulative count (M+1,) float64 of the valid samples."""
    cv = np.zeros(valid.shape[0] + 1)
    np.cumsum(valid, out=cv[1:])
    return cv


@dataclass(frozen=True)
class Cumulative:
    """One detector's cumulative sums of normalised innovations, (M+1, m) as indexed, kept as its
    layouts' own (M+1, m_i) arrays side by side (the fused detector's are the joint and base
    sums, not a copy of them); cv (M+1,): the cumulative count of its valid samples."""

    parts: tuple[np.ndarray, ...]
    cv: np.ndarray

    def __getitem__(self, idx: Any) -> np.ndarray:
        if len(self.parts) == 1:
            return np.asarray(self.parts[0][idx])
        return np.concatenate([p[idx] for p in self.parts], axis=-1)


def window_statistic(
    C: np.ndarray, cv: np.ndarray, n: int, whiten: np.ndarray | None = None, per: int = 0
) -> np.ndarray:
    """GLR of a mean shift over the window of n samples ending at each k: chi-square(m) under H0.

    ``T(k) = |W S(k)|^2 / n_valid``, S the window sum of the normalised innovations (from the
    cumulative sums) and W the window's whitener (:class:`WindowCovariance`; the identity for
    white innovations; (B, m, m) with ``per``: the whitener of the block of ``per`` samples that
    holds the window's middle sample); 0 where fewer than half the window is valid.
    """
    M = C.shape[0] - 1
    s = np.empty((M, C.shape[1]))
    cnt = np.empty(M)
    head = min(n - 1, M)
    s[:head] = C[1 : head + 1] - C[0]
    cnt[:head] = cv[1 : head + 1] - cv[0]
    if M >= n:
        np.subtract(C[n:], C[:-n], out=s[n - 1 :])
        np.subtract(cv[n:], cv[:-n], out=cnt[n - 1 :])
    if whiten is not None and whiten.ndim == 3:
        k = np.arange(M)
        lo = np.where(k >= n - 1, k + 1 - n, 0)
        block = np.minimum((lo + k) // 2 // per, whiten.shape[0] - 1)
        for b, (r0, r1) in enumerate(_spans(block, whiten.shape[0])):
            s[r0:r1] = s[r0:r1] @ whiten[b].T
    elif whiten is not None:
        s = s @ whiten.T
    with np.errstate(invalid="ignore", divide="ignore"):
        T = np.einsum("ij,ij->i", s, s) / cnt
    return np.where(cnt >= max(1, n // 2), T, 0.0)


def _spans(block: np.ndarray, nb: int) -> list[tuple[int, int]]:
    """The row range of each block index 0..nb-1 in the non-decreasing ``block``."""
    edges = np.searchsorted(block, np.arange(nb + 1))
    return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges of the True runs of a boolean array."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


Sums = np.ndarray | Cumulative


def _change_start(C: Sums, lo: int, k: int) -> int:
    """Maximum-likelihood start tau in [lo, k] of a mean shift lasting to k (GLR on cumsums)."""
    tau = np.arange(lo, k + 1)
    s = C[k + 1] - C[tau]
    L = np.sum(s**2, axis=1) / (k + 1 - tau)
    return int(tau[np.argmax(L)])


def _change_end(C: Sums, start: int, lo: int, hi: int) -> int:
    """Maximum-likelihood end tau in [lo, hi] of a mean shift that began at start."""
    tau = np.arange(max(lo, start), hi + 1)
    s = C[tau + 1] - C[start]
    L = np.sum(s**2, axis=1) / (tau + 1 - start)
    return int(tau[np.argmax(L)])


def group_whiteners(
    cov: WindowCovariance | None, names: list[str], use: np.ndarray, ma: int, mb: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """The kernel's whiteners (blocks, windows, m, m): of both groups stacked (the detector that
    uses both, else the one that uses group a) and of group b alone, and the block length
    (samples); none without a covariance. The whiteners along the log where the covariance has
    them, else its one per window as a single block."""
    if cov is None:
        return kernels.NO_WHITENING, kernels.NO_WHITENING, 1
    if cov.local is not None:
        table, per = cov.local, cov.local_block
    else:  # one block over the whole log
        table, per = {k: v[None] for k, v in cov.whiten.items()}, 1 << 62
    Wab, Wb = group_tables(table, names, use, ma, mb, len(cov.windows))
    return Wab, Wb, per


def group_tables(
    table: dict[str, np.ndarray], names: list[str], use: np.ndarray, ma: int, mb: int, W: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`group_whiteners`'s two tables from the detectors' whiteners (blocks, W, m, m)."""
    both = [n for n, u in zip(names, use, strict=True) if u[0] and u[1]]
    only_a = [n for n, u in zip(names, use, strict=True) if u[0] and not u[1]]
    only_b = [n for n, u in zip(names, use, strict=True) if u[1] and not u[0]]
    lead = both or only_a
    nb = next(iter(table.values())).shape[0] if table else 1
    Wab = table[lead[0]] if lead else np.zeros((nb, W, ma + mb, ma + mb))
    Wb = table[only_b[0]] if only_b else np.zeros((nb, W, mb, mb))
    if both and only_a:
        assert np.array_equal(table[only_a[0]], Wab[:, :, :ma, :ma])
    return np.ascontiguousarray(Wab), np.ascontiguousarray(Wb)


@dataclass(frozen=True)
class _Scan:
    """The alarm kernel's inputs for a set of detectors (``detect``)."""

    names: list[str]
    Ca: np.ndarray
    Cb: np.ndarray
    cvs: np.ndarray
    use: np.ndarray
    windows: np.ndarray
    on: np.ndarray
    off: np.ndarray
    Wab: np.ndarray
    Wb: np.ndarray
    per: int

    @property
    def samples(self) -> int:
        return int(self.Ca.shape[0] - 1)

    @property
    def local(self) -> bool:
        """Whether the whiteners change along the log (blocks of ``per`` samples)."""
        return bool(self.Wab.shape[0] > 1)

    def alarms(
        self, a: int, b: int, k0: int, k1: int, t_max: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The kernel over the sums' rows a..b (samples a..b-1) for the samples k0..k1-1 of
        them (indices from a), its maxima into t_max (D, b - a); the runs' samples from a. The
        whiteners' blocks are the log's when a is a multiple of their block length."""
        Ca, Cb, cvs = self.rows(a, b)
        Wab, Wb, per = self.whiteners(a, b)
        return part_alarms(Ca, Cb, cvs, self.use, self.windows, self.on, self.off, Wab, Wb, per,
                           k0, k1, t_max)  # fmt: skip

    def rows(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows a..b of both groups' sums and the detectors' valid counts."""
        return self.Ca[a : b + 1], self.Cb[a : b + 1], self.cvs[:, a : b + 1]

    def whiteners(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, int]:
        """The whiteners from the block that holds sample a (every block for a = 0)."""
        if a and self.Wab.shape[0] > 1:
            return self.Wab[a // self.per :], self.Wb[a // self.per :], self.per
        return self.Wab, self.Wb, self.per


def part_alarms(
    Ca: np.ndarray, Cb: np.ndarray, cvs: np.ndarray, use: np.ndarray, windows: np.ndarray,
    on: np.ndarray, off: np.ndarray, Wab: np.ndarray, Wb: np.ndarray, per: int, k0: int,
    k1: int, t_max: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``kernels.whitened_window_alarms`` with buffers large enough for its runs."""
    cap = 4096
    while True:
        alarms, peaks = np.empty((cap, 5), dtype=np.int64), np.empty(cap)
        count = kernels.whitened_window_alarms(
            Ca, Cb, cvs, use, windows, on, off, t_max, alarms, peaks, k0, k1, Wab, Wb, per
        )
        if count <= cap:
            return alarms[:count], peaks[:count]
        cap = count  # the maxima come out the same when run again


def _scan_inputs(C: dict[str, Cumulative], th: Thresholds, cov: WindowCovariance | None) -> _Scan:
    names = list(C)
    groups: list[np.ndarray] = []
    for name in names:
        for part in C[name].parts:
            if not any(part is g for g in groups):
                groups.append(part)
    if len(groups) > 2:
        raise ValueError("the detectors combine more than two layouts")
    M = C[names[0]].cv.shape[0] - 1
    Ca = groups[0]
    Cb = groups[1] if len(groups) > 1 else np.empty((M + 1, 0))
    use = np.array([[any(p is g for p in C[n].parts) for g in (Ca, Cb)] for n in names])
    base = C[names[0]].cv.base
    if (
        isinstance(base, np.ndarray)
        and base.shape == (len(names), M + 1)
        and all(C[n].cv.ctypes.data == base[i].ctypes.data for i, n in enumerate(names))
    ):
        cvs = base  # the counts are rows of one array already (analyse_events makes them so)
    else:
        cvs = np.stack([C[n].cv for n in names])
    on = np.array([th.on[n] for n in names], dtype=float)
    off = np.array([th.off[n] for n in names], dtype=float)
    windows = np.array(th.windows, dtype=np.int64)
    Wab, Wb, per = group_whiteners(cov, names, use, Ca.shape[1], Cb.shape[1])
    return _Scan(names, Ca, Cb, cvs, use, windows, on, off, Wab, Wb, per)


def detections_of(
    sc: _Scan, C: dict[str, Cumulative], th: Thresholds, alarms: np.ndarray, peaks: np.ndarray
) -> list[Detection]:
    """The kernel's runs as detections, each from its change points (in the runs' order)."""
    order = np.lexsort((alarms[:, 2], alarms[:, 1], alarms[:, 0]))
    found: list[Detection] = []
    for i in order:
        d, w, k1, k2, first = (int(x) for x in alarms[i])
        n = th.windows[w]
        start = _change_start(C[sc.names[d]], max(0, k1 - n + 1), first)
        end = _change_end(C[sc.names[d]], start, max(start, k2 - n + 1), k2)
        found.append(Detection(sc.names[d], start, end, float(peaks[i]), n))
    return found


def detect(
    C: dict[str, Cumulative], th: Thresholds, cov: WindowCovariance | None = None
) -> tuple[list[Detection], dict[str, np.ndarray]]:
    """Events seen by each detector (from its cumulative sums), and its largest statistic over
    windows per sample (relative to the alarm level).

    One compiled pass over the samples for every detector and window
    (``kernels.whitened_window_alarms``, the samples in two halves on two threads): the
    detectors share
    their layouts' sums (the fused detector adds the joint and base terms), and the statistic
    is never stored, only its maximum and the runs above the release level that hold an alarm.
    With ``cov``, every window sum is tested with its own covariance (its whiteners).
    :func:`detect_reference` is the plain numpy form of one detector; :func:`detect_in_parts`
    the same numbers from the sums a part at a time.
    """
    if not C:
        return [], {}
    sc = _scan_inputs(C, th, cov)
    M = sc.samples
    t_max = np.empty((len(sc.names), M))
    # the samples in two halves on two threads (the kernel releases the GIL; a run open where
    # the halves meet is the first half's), each writing its own part of the maxima
    parts = [(0, M)] if M < DETECT_SPLIT else [(0, M // 2), (M // 2, M)]
    with ThreadPoolExecutor(len(parts)) as pool:
        found_parts = list(pool.map(lambda r: sc.alarms(0, M, r[0], r[1], t_max), parts))
    alarms = np.concatenate([p[0] for p in found_parts])
    peaks = np.concatenate([p[1] for p in found_parts])
    found = detections_of(sc, C, th, alarms, peaks)
    return found, {name: t_max[d] for d, name in enumerate(sc.names)}


def detect_in_parts(
    C: dict[str, Cumulative], th: Thresholds, cov: WindowCovariance | None, part: int
) -> tuple[list[Detection], dict[str, np.ndarray]]:
    """:func:`detect`'s numbers with the kernel given the sums ``part`` samples at a time
    (with the longest window's rows before each, from a multiple of the whiteners' blocks, and
    rows after it until every run open at its end has closed): what a log read in blocks
    needs of its sums about each part."""
    if not C:
        return [], {}
    sc = _scan_inputs(C, th, cov)
    alarms, peaks, t_max = alarms_in_parts(sc, part)
    assert t_max is not None
    found = detections_of(sc, C, th, alarms, peaks)
    return found, {name: t_max[d] for d, name in enumerate(sc.names)}


class PartSums(Protocol):
    """Where :func:`alarms_in_parts` reads a part's sums and whiteners (``_Scan``'s
    ``rows`` and ``whiteners``): the detectors' names, groups used, windows and levels."""

    names: list[str]
    windows: np.ndarray

    @property
    def samples(self) -> int: ...

    def alarms(
        self, a: int, b: int, k0: int, k1: int, t_max: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...

    @property
    def per(self) -> int: ...

    @property
    def local(self) -> bool: ...


def alarms_in_parts(
    sc: _Scan | PartSums,
    part: int,
    maxima: bool = True,
    sink: Callable[[np.ndarray], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The kernel's runs, peaks and maxima (D, M) of the sums ``part`` samples at a time: with
    the longest window's rows before each part (from a multiple of the whiteners' blocks) and
    rows after it until every run open at its end has closed. Without ``maxima`` the maxima
    are not kept (None: a long log's are 8 bytes a sample and detector); ``sink`` is given
    each part's maxima (D, rows) in turn."""
    M, D = sc.samples, len(sc.names)
    wmax = int(sc.windows.max()) if sc.windows.size else 1
    t_max = np.empty((D, M)) if maxima else None

    def one(s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = min(s + part, M)
        a = max(0, s - wmax - 1)
        if sc.local:
            a -= a % sc.per
        extra = part
        while True:
            b = min(e + extra, M)
            local = np.empty((D, b - a))
            alarms, peaks = sc.alarms(a, b, s - a, e - a, local)
            if b == M or not np.any(alarms[:, 3] == b - a - 1):
                break
            extra *= 2  # a run still open where the rows end: more rows after the part
        alarms[:, 2:] += a
        return alarms, peaks, local[:, s - a : e - a]

    alarms_all, peaks_all = [], []
    # the parts on two threads (the kernel releases the GIL), taken in order
    for s, (alarms, peaks, part_max) in zip(
        range(0, M, part), ordered_map(one, range(0, M, part), PART_THREADS), strict=True
    ):
        if t_max is not None:
            t_max[:, s : s + part_max.shape[1]] = part_max
        if sink is not None:
            sink(part_max)
        alarms_all.append(alarms)
        peaks_all.append(peaks)
    alarms = np.concatenate(alarms_all) if alarms_all else np.zeros((0, 5), dtype=np.int64)
    peaks = np.concatenate(peaks_all) if peaks_all else np.zeros(0)
    return alarms, peaks, t_max


def detect_reference(
    name: str, C: np.ndarray, cv: np.ndarray, th: Thresholds, cov: WindowCovariance | None = None
) -> tuple[list[Detection], np.ndarray]:
    """:func:`detect` written plainly: the window statistic of every sample, then each run above
    the release level in a Python loop."""
    M = C.shape[0] - 1
    found: list[Detection] = []
    t_max = np.zeros(M)
    for i, n in enumerate(th.windows):
        if cov is None:
            T = window_statistic(C, cv, n)
        elif cov.local is not None:
            T = window_statistic(C, cv, n, cov.local[name][:, i], cov.local_block)
        else:
            T = window_statistic(C, cv, n, cov.whiten[name][i])
        np.maximum(t_max, T / th.on[name][i], out=t_max)
        on = T > th.on[name][i]
        if not on.any():
            continue
        for k1, k2 in runs(T > th.off[name][i]):
            alarms = np.flatnonzero(on[k1 : k2 + 1])
            if alarms.size == 0:
                continue
            first = k1 + int(alarms[0])
            start = _change_start(C, max(0, k1 - n + 1), first)
            end = _change_end(C, start, max(start, k2 - n + 1), k2)
            found.append(Detection(name, start, end, float(T[k1 : k2 + 1].max()), n))
    return found, t_max


def partition(
    C: Sums, lo: int, hi: int, beta: float, reference: bool = False
) -> list[tuple[int, int]]:
    """Optimal partition of [lo, hi] into quiet and mean-shift segments.

    Dynamic programming (Jackson et al. 2005, "optimal partitioning") on the cumulative
    normalised innovations: a quiet segment costs 0, a shifted one ``beta - GLR`` (the GLR of its
    mean shift, chi-square(m) under no contact), so a shift is declared only where its GLR beats
    the alarm level ``beta``, and two contacts with a quiet stretch between them stay two. It runs
    on blocks (at most 2000 per region); the boundaries are then refined to the sample by the
    maximum-likelihood change points around each block edge. Returns the shifted segments.
    The recursion runs compiled (``kernels.partition_costs``); ``reference=True`` runs it with
    numpy, one block at a time.
    """
    n = hi - lo + 1
    bs = max(1, -(-n // 2000))
    edges = np.r_[np.arange(lo, hi + 1, bs), hi + 1]
    Cb = np.ascontiguousarray(C[edges])
    nb = edges.size - 1
    if reference:
        F = np.zeros(nb + 1)
        prev = np.zeros(nb + 1, dtype=np.int64)
        shift = np.zeros(nb + 1, dtype=bool)
        for t in range(1, nb + 1):
            d = Cb[t] - Cb[:t]
            L = np.sum(d**2, axis=1) / (edges[t] - edges[:t])
            cost = F[:t] + np.minimum(0.0, beta - L)
            j = int(np.argmin(cost))
            F[t], prev[t], shift[t] = cost[j], j, beta - L[j] < 0
    else:
        F, prev, shift = kernels.partition_costs(Cb, edges.astype(np.int64), float(beta))
    segs: list[tuple[int, int]] = []
    t = nb
    while t > 0:
        j = int(prev[t])
        if shift[t]:
            segs.append((int(edges[j]), int(edges[t]) - 1))
        t = j
    segs.reverse()
    out = []
    for s0, e0 in segs:
        s1 = _change_start(C, max(lo, s0 - bs), min(e0, s0 + bs)) if bs > 1 else s0
        e1 = _change_end(C, s1, max(s1, e0 - bs), min(hi, e0 + bs)) if bs > 1 else e0
        out.append((s1, e1))
    return out


def group_events(
    detections: list[Detection],
    C: dict[str, Cumulative] | dict[str, np.ndarray],
    th: Thresholds,
    gap: int,
    keep: Callable[[int, int], bool] | None = None,
    reference: bool = False,
) -> list[tuple[int, int, list[Detection]]]:
    """Events from detections: overlapping detections (any window, any detector) form a region;
    within it, the optimal partition of the cumulative normalised innovations of the region's
    most significant detector gives the segments (so a long window that saw two contacts does
    not join them, and short windows that fire on noise inside a weak contact do not split it);
    segments closer than ``gap`` are one event (a ramp is several mean-shift segments back to
    back).
    Every detection whose centre lies in an event is attributed to it. ``keep(s, e)``, when
    given, decides whether a segment stands before segments are joined."""
    regions: list[list[Detection]] = []
    for d in sorted(detections, key=lambda d: d.start):
        if regions and d.start <= max(x.end for x in regions[-1]) + gap:
            regions[-1].append(d)
        else:
            regions.append([d])
    out: list[tuple[int, int, list[Detection]]] = []
    for region in regions:

        def significance(d: Detection) -> float:
            return d.peak_T / float(th.on[d.detector][th.windows.index(d.window)])

        lead = max(region, key=significance)
        lo = min(d.start for d in region)
        hi = max(d.end for d in region)
        gamma = float(th.on[lead.detector][0])
        segs = partition(C[lead.detector], lo, hi, gamma, reference)
        segs = segs or [(lead.start, lead.end)]
        if keep is not None:
            segs = [(s, e) for s, e in segs if keep(s, e)]
        # a contact whose force varies is several mean-shift segments back to back: one event
        joined: list[list[int]] = []
        for s, e in segs:
            if joined and s <= joined[-1][1] + gap:
                joined[-1][1] = e
            else:
                joined.append([s, e])
        for s, e in joined:
            members = [x for x in region if s - gap <= (x.start + x.end) // 2 <= e + gap]
            out.append((s, e, members or [lead]))
    return out
