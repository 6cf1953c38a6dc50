"""The events' reported extents, timed on the momentum residual, which needs no accelerations
(``ftaudit.momentum``, ``ftaudit.detect.extents``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ftaudit.detect import extents
from ftaudit.detect.records import Detection, Extent, Integrated, Thresholds, Timing
from ftaudit.numerics import chi2_isf

TIMING_PAD_S = 0.35  # s of momentum residual either side of a detector's extent
TIMING_SEARCH_S = 0.03  # s around a detector's event searched for contact on the momentum
TIMING_BLOCK_S = 0.005  # s: blocks of the partition of the momentum residual
TIMING_BLOCKS = 2000  # at most this many blocks per event (longer events: longer blocks)
TIMING_REACH_S = 5.0  # s: how far past a detector's event a held contact is followed


def finalise_extents(
    groups: list[tuple[int, int, list[Detection]]],
    integrated: Integrated | None,
    residuals: Sequence[np.ndarray],
    th: Thresholds,
    mask: np.ndarray,
    gap: int,
    dt: float,
    change_points: bool = True,
) -> list[tuple[Extent, list[Detection]]]:
    """The events as reported, timed on the momentum residual where it can be made.

    Within each detector's event (and TIMING_SEARCH_S around it) the momentum residual, less
    its bias (its slope outside the events), is partitioned into quiet and contact stretches
    at the detectors' own per-test false-alarm probability (``extents.contact_segments``).
    Each stretch is an event; its onset and release are the change points near its ends
    (``extents.onset``, ``extents.release``). The smoothing window of the accelerations makes
    the detector's change points early at the onset and late at the release, and a large
    impact's acceleration transient after the release kept the detector's event open.
    A contact that is still on where the search ends is followed into the next detector's
    event (:func:`_followed`): a held contact whose force the detector's bias took up is seen
    by the detector only at its onset and its release, the momentum residual (no bias of its
    own) throughout. A detector's event of several clusters of detections is timed per
    cluster (:func:`_clusters`). The groups are timed in order, each with the samples of the
    extents before it not quiet.

    An event in which the momentum residual sees no contact stands with the detector's
    extent, unless the impulse of the acceleration residual over it contradicts the momentum
    residual's (``extents.contradiction`` above the same level): then the event is the
    acceleration estimate's error, not a contact, and is left out. Events whose extents
    overlap are then one event (their union). The momentum residual's noise comes from the
    samples outside ``mask`` (the events with their margin). ``residuals``: the layouts'
    acceleration residuals (as measured), in the momentum residual's channel order. Without
    ``integrated`` the detector's extents stand. Without ``change_points`` the contact
    stretches stand as they are, to the partition's blocks (what a detection pass's mask
    needs, at a fraction of the cost).
    """
    timed: list[tuple[Extent, list[Detection]]] = []
    busy = mask.copy()
    M = mask.size
    split = round(TIMING_PAD_S / dt)
    ordered = sorted((c for g in groups for c in _clusters(*g, split)), key=lambda g: g[0])
    search = (
        None
        if integrated is None
        else _Search(integrated, residuals, th, busy, gap, dt, change_points)
    )
    for i, (s, e, group) in enumerate(ordered):
        after = (ordered[i + 1][0], ordered[i + 1][1]) if i + 1 < len(ordered) else None
        found = (
            [(Extent(s, e), group)] if search is None else _timed_group(s, e, group, search, after)
        )
        for ext, _ in found:
            busy[max(0, ext.start - gap) : min(M, ext.end + gap + 1)] = True
        timed += found
    timed.sort(key=lambda x: x[0].start)
    out: list[tuple[Extent, list[Detection]]] = []
    for ext, group in timed:
        if out and ext.start <= out[-1][0].end:
            prev, members = out[-1]
            last = ext if ext.end > prev.end else prev
            timing = Timing.MOMENTUM if Timing.MOMENTUM in (prev.timing, ext.timing) else None
            merged = replace(
                prev,
                end=last.end,
                end_uncertainty=last.end_uncertainty,
                timing=timing or Timing.INNOVATIONS,
            )
            new = [d for d in group if all(d is not x for x in members)]
            out[-1] = (merged, members + new)
        else:
            out.append((ext, group))
    return out


def _clusters(
    s: int, e: int, group: list[Detection], split: int
) -> list[tuple[int, int, list[Detection]]]:
    """A detector's event s..e as the clusters of its detections more than ``split`` rows
    apart, leaving out the detections that bridge clusters (a long window that summed several
    weak contacts); one cluster: the event as it is. The momentum residual's bias is a line
    fitted before the stretch searched, which the sensor's drift bends over seconds: searched
    over an event of several contacts and the quiet stretches between, that drift is seen as
    contact and the contacts are lost."""
    bridging: set[int] = set()  # id() of the bridging detections
    for d in sorted(group, key=lambda x: x.end - x.start, reverse=True):
        others = [
            x
            for x in group
            if x is not d and id(x) not in bridging and x.start <= d.end and x.end >= d.start
        ]
        if len(_spans(others, split)) > 1:
            bridging.add(id(d))
    spans = _spans([x for x in group if id(x) not in bridging], split)
    out = []
    for a, b in spans:
        a, b = max(a, s), min(b, e)
        if a <= b and len(spans) > 1:
            out.append((a, b, [x for x in group if x.start <= b and x.end >= a]))
    return out or [(s, e, group)]


def _spans(dets: list[Detection], split: int) -> list[tuple[int, int]]:
    """The union of the detections' extents, joined where less than ``split`` rows apart."""
    out: list[list[int]] = []
    for d in sorted(dets, key=lambda x: x.start):
        if out and d.start <= out[-1][1] + split:
            out[-1][1] = max(out[-1][1], d.end)
        else:
            out.append([d.start, d.end])
    return [(a, b) for a, b in out]


def _timing_window(
    s: int,
    e: int,
    integrated: Integrated,
    residuals: Sequence[np.ndarray],
    mask: np.ndarray,
    dt: float,
) -> tuple[int, np.ndarray, np.ndarray] | None:
    """The first row lo, the momentum residual less its bias ``Rd`` and its difference ``D``
    from the acceleration residual's held integral (rows lo.., the channels finite in both),
    around samples s..e; None where the momentum residual cannot be made or no sample around
    the event is outside ``mask``. ``D`` keeps its slope: the two integrate the same readings,
    so the sensor's bias cancels in it, and what slope it has is the acceleration estimate's
    error, which a line fitted before the event would carry over the event wrongly."""
    M = mask.size
    pad = round(TIMING_PAD_S / dt)
    lo, hi = max(0, s - pad), min(M - 1, e + pad)
    R = integrated(lo, hi)
    if R is None:
        return None
    res = np.hstack([r[lo : hi + 1] for r in residuals])
    if R.shape != res.shape:
        return None
    Ia = np.zeros(res.shape)
    np.cumsum(res[:-1] * dt, axis=0, out=Ia[1:])
    ok = np.isfinite(R).all(axis=0) & np.isfinite(Ia).all(axis=0)
    quiet = ~mask[lo : hi + 1]
    if not ok.any() or quiet.sum() < extents.MIN_NOISE_ROWS:
        return None
    rows = s - lo, e - lo
    return lo, _debiased(R[:, ok], quiet, *rows), R[:, ok] - Ia[:, ok]


def _debiased(R: np.ndarray, quiet: np.ndarray, start: int, end: int) -> np.ndarray:
    """R (L, m) less the line of its bias: the slope of R over the ``quiet`` rows before row
    ``start`` where there are MIN_NOISE_ROWS of them (a contact that outlasts the detector's
    event is not quiet after it, and its ramp would pull the slope and hide its own onset);
    otherwise over all the quiet rows, with their own level after row ``end`` (the event's
    impulse between) where quiet rows lie there."""
    t = np.arange(R.shape[0], dtype=float)
    before = quiet & (t < start)
    if before.sum() >= extents.MIN_NOISE_ROWS:
        quiet = before
    cols = [np.ones_like(t), t]
    after = t > end
    if (quiet & after).any() and (quiet & ~after).any():
        cols.append(after.astype(float))
    X = np.column_stack(cols)
    coef = np.linalg.lstsq(X[quiet], R[quiet], rcond=None)[0]
    out: np.ndarray = R - np.outer(t, coef[1])
    return out


@dataclass(frozen=True)
class _Search:
    """What every search for contact on the momentum residual reads: the residual, the layouts'
    acceleration residuals, the thresholds, the samples not quiet, the gap and the period."""

    integrated: Integrated
    residuals: Sequence[np.ndarray]
    th: Thresholds
    mask: np.ndarray
    gap: int
    dt: float
    change_points: bool = True


def _timed_group(
    s: int,
    e: int,
    group: list[Detection],
    search: _Search,
    release: tuple[int, int] | None,
) -> list[tuple[Extent, list[Detection]]]:
    """One detector's event as the events the momentum residual sees in it; a contact still on
    at its end followed into the next event, ``release`` (see :func:`finalise_extents`)."""
    st = _contact_stretches(search, s, e)
    if st is None:
        return [(Extent(s, e), group)]
    if st.open_end and release is not None:
        st = _followed(search, st, s, e, release)
    # what the search found past the detector's event, unless a contact it followed there
    segs = [(a, b) for a, b in st.segs if a <= st.first_end]
    Rd, lo, a0 = st.Rd, st.lo, st.a0
    gap, dt, mask = search.gap, search.dt, search.mask
    if not segs:
        chi, dof = extents.contradiction(st.D, s - lo, e - lo, ~mask[lo : lo + Rd.shape[0]])
        if chi > float(chi2_isf(search.th.alpha, dof)):
            return []
        return [(Extent(s, e), group)]
    out = []
    for sa, sb in segs:
        if search.change_points:
            on = extents.onset(Rd, sa + a0, dt)
            off = extents.release(Rd, sb + a0, on.index, dt)
            start, stop = on.index + lo, max(off.index, on.index) + lo
            ext = Extent(start, stop, on.uncertainty, off.uncertainty, Timing.MOMENTUM)
        else:
            start, stop = sa + a0 + lo, sb + a0 + lo
            ext = Extent(start, stop, timing=Timing.MOMENTUM)
        members = [x for x in group if start - gap <= (x.start + x.end) // 2 <= stop + gap]
        out.append((ext, members or group))
    return out


def _followed(
    search: _Search, st: _Stretches, s: int, e: int, release: tuple[int, int]
) -> _Stretches:
    """The stretches of a search widened (TIMING_PAD_S at a time, up to TIMING_REACH_S past the
    event and to the ``release`` event's end) until the contact open at the end of ``st``
    closes; they stand where it closes within the release event (the detector saw its
    release there), else ``st`` does: a contact the momentum residual follows to nowhere in
    particular is its bias's error (a model error that varies with the pose), not a force."""
    dt, gap = search.dt, search.gap
    pad, rows = round(TIMING_PAD_S / dt), round(TIMING_SEARCH_S / dt)
    reach = min(e + round(TIMING_REACH_S / dt), release[1], search.mask.size - 1 - rows)
    end = e
    wide: _Stretches | None = st
    while wide is not None and wide.open_end and end < reach:
        end = min(end + pad, reach)
        wide = _contact_stretches(search, s, end)
        if wide is not None:
            wide = wide._replace(first_end=st.lo + st.first_end - wide.lo + st.a0 - wide.a0)
    if wide is None or wide.open_end:
        return st
    ends = [wide.lo + wide.a0 + b for a, b in wide.segs if a <= wide.first_end]
    if ends and release[0] - gap <= ends[-1] <= release[1] + gap:
        return wide
    return st


class _Stretches(NamedTuple):
    """A search for contact on the momentum residual: the timing window's first row ``lo``,
    ``Rd`` and ``D`` (:func:`_timing_window`), the first searched row ``a0`` (of the window),
    the contact stretches (rows from a0), the last searched row of the detector's own event
    (from a0) and whether the last stretch runs to the search's end."""

    lo: int
    Rd: np.ndarray
    D: np.ndarray
    a0: int
    segs: list[tuple[int, int]]
    first_end: int
    open_end: bool


def _contact_stretches(search: _Search, s: int, e: int) -> _Stretches | None:
    """The contact stretches within TIMING_SEARCH_S of samples s..e (:class:`_Stretches`);
    None where the momentum residual or its noise cannot be had."""
    th, mask, gap, dt = search.th, search.mask, search.gap, search.dt
    win = _timing_window(s, e, search.integrated, search.residuals, mask, dt)
    if win is None:
        return None
    lo, Rd, D = win
    L = Rd.shape[0]
    rows = round(TIMING_SEARCH_S / dt)
    a0, b0 = max(0, s - lo - rows), min(L - 1, e - lo + rows)
    quiet = ~mask[lo : lo + L]
    found = extents.noise(Rd, quiet)
    if found is None or b0 - a0 < 2:
        return None
    s_w, s_r = found
    # at most TIMING_BLOCKS blocks: the partition's cost grows with their square
    block = max(1, round(TIMING_BLOCK_S / dt), -(-(b0 - a0 + 1) // TIMING_BLOCKS))
    level = extents.level(Rd, quiet, s_w, s_r, block, th.alpha)
    segs = extents.contact_segments(Rd[a0 : b0 + 1], s_w, s_r, level, block, gap)
    open_end = bool(segs) and segs[-1][1] >= b0 - a0 - block
    return _Stretches(lo, Rd, D, a0, segs, b0 - a0, open_end)
