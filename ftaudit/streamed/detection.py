"""The detection passes of a log in time blocks (``detect.analyse_events``'s passes): the
front end's blocks spilled to a scratch folder (``streamed.spill``), and every pass made of
the parts that give the whole log's numbers block by block: the noise estimate and filter
parameters, the filter with its sums rescaled and spilled, the window covariance, the
whitening along the pose for each part, the alarms a part at a time, the grouping and held
contacts on the rows read back about each event. What is held whole: a byte a sample for each
layout's validity, the event mask and the samples seen, and the local scales (8 bytes a
channel per 0.1 s)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import overload

import numpy as np

from ftaudit import kalman, kernels, masks, model, momentum, whitening
from ftaudit.config import DetectionConfig, FilterConfig
from ftaudit.detect import analysis as whole_detection
from ftaudit.detect import glr
from ftaudit.detect.confirm import event_mask, frozen_segment_stands, mostly
from ftaudit.detect.consistency import consistency_of, nis_of_blocks
from ftaudit.detect.describe import describe_event
from ftaudit.detect.filter_noise import NOISE_BLOCK_S, NoiseAccumulator, ParamsGather, noise_from
from ftaudit.detect.load import load_ranks, static_load_at
from ftaudit.detect.records import (
    Consistency,
    Detection,
    Event,
    Extent,
    LayoutFilter,
    Noise,
    StaticLoad,
    Thresholds,
)
from ftaudit.detect.timing import finalise_extents
from ftaudit.residuals import Layout, Residuals
from ftaudit.streamed.spill import Spill, SpilledRows
from ftaudit.whitening import WindowCovariance

PART = 1 << 16  # samples of the sums the alarms' kernel is given at a time
Group = tuple[int, int, list[Detection]]
COUNT_STEP = 1 << 16  # rows between the valid counts kept


@dataclass(frozen=True)
class Blocks:
    """The front end's blocks in a spill (``streamed.front.spill_blocks``): the blocks' rows
    (lo, hi), the layouts' names, channels and units, the log's length, and the grid's first
    time and period (ns)."""

    spill: Spill
    rows: list[tuple[int, int]]
    layouts: dict[str, Layout]
    samples: int
    t0_ns: int
    period_ns: int

    def column(self, key: str, lo: int, hi: int) -> np.ndarray:
        return self.spill.rows(key, lo, hi)


class GridTimes:
    """The grid's times (int64 ns) as if they were its array: ``t[k]``, ``t[a:b]``,
    ``t[rows]`` (an index array), ``t.size``, ``len(t)``, made for the rows asked for."""

    ndim = 1
    dtype = np.dtype(np.int64)

    def __init__(self, t0_ns: int, period_ns: int, rows: int) -> None:
        self.t0, self.period, self.size = t0_ns, period_ns, rows
        self.shape = (rows,)

    def __len__(self) -> int:
        return self.size

    @overload
    def __getitem__(self, k: int | np.integer) -> np.int64: ...

    @overload
    def __getitem__(self, k: slice | np.ndarray) -> np.ndarray: ...

    def __getitem__(self, k: int | np.integer | slice | np.ndarray) -> np.int64 | np.ndarray:
        if isinstance(k, slice):
            a, b, step = k.indices(self.size)
            return self._at(np.arange(a, b, step, dtype=np.int64))
        if isinstance(k, np.ndarray):
            ix = np.asarray(k, dtype=np.int64)
            ix = np.where(ix < 0, ix + self.size, ix)
            if ix.size and (ix.min() < 0 or ix.max() >= self.size):
                raise IndexError(f"grid rows out of 0..{self.size - 1}")
            return self._at(ix)
        j = int(k) + (self.size if k < 0 else 0)
        if not 0 <= j < self.size:
            raise IndexError(f"grid row {k} of {self.size}")
        return np.int64(self.t0 + j * self.period)

    def _at(self, rows: np.ndarray) -> np.ndarray:
        out: np.ndarray = rows * np.int64(self.period) + np.int64(self.t0)
        return out


@dataclass(frozen=True)
class PassResult:
    """The passes' outcome: the event mask, the number of passes, whether they converged, the
    reported filter's consistency per layout, the events' extents as timed (with their
    detections) and described, the persistent load, the reported filters (outputs made again
    from rows read back), the thresholds and the whitening along the pose the covariance's
    local whiteners come from (None: none), and the last pass's noise, filter parameters,
    covariance (without its local whiteners), groups, local scales and statistic (largest
    T_w / alarm level per sample and detector, read from the spill)."""

    mask: np.ndarray
    passes: int
    converged: bool
    consistency: dict[str, Consistency]
    extents: list[tuple[Extent, list[Detection]]]
    events: tuple[Event, ...]
    static_load: StaticLoad | None
    filters: dict[str, LayoutFilter]
    thresholds: Thresholds
    pose_whitening: whitening.PoseWhitening | None
    noise: dict[str, Noise]
    params: dict[str, kalman.FilterParams]
    cov: WindowCovariance
    groups: list[Group]
    scales: dict[str, tuple[int, np.ndarray]]
    statistic: dict[str, SpilledRows]  # the last pass's, per detector (spilled)


class _Stage:
    """``detect.analysis._stage`` made from the spilled blocks."""

    def __init__(
        self, b: Blocks, dt: float, fcfg: FilterConfig, dcfg: DetectionConfig, lag: int,
        robot: model.RobotModel, accel_filter: np.ndarray,
    ) -> None:  # fmt: skip
        M = b.samples
        half = lag // 2
        self.names = list(b.layouts)
        self.valid = {}
        for name in self.names:
            v = np.concatenate([b.column(f"tested.{name}.valid", lo, hi) for lo, hi in b.rows])
            if half > 0 and v.size > 2 * half:  # _without_ends
                v[:half] = False
                v[-half:] = False
            self.valid[name] = v
        self.dof = {name: len(b.layouts[name].channels) for name in self.names}
        if len(self.names) > 1:
            self.dof["fused"] = sum(self.dof.values())
        self.quiet_all = np.ones(M, dtype=bool)
        for v in self.valid.values():
            self.quiet_all &= v
        self._prefixes()
        self.scales = {}
        for name in self.names:
            acc = whitening.LocalScaleAccumulator(self.dof[name], M, lag, dt)
            for lo, hi in b.rows:
                acc.add(b.column(f"tested.{name}.raw", lo, hi), self.valid[name][lo:hi])
            self.scales[name] = acc.result()
        self.th = glr.thresholds(self.dof, 1.0 / dt, dcfg.windows_s, dcfg)
        self.mute = self._silenced(b)
        self.margin = round(dcfg.margin_s / dt)
        self.lag, self.dt, self.fcfg, self.M = lag, dt, fcfg, M
        rows = whitening.pose_rows(M, dt)
        q_mid = []
        for lo, hi in b.rows:
            i0, i1 = np.searchsorted(rows, [lo, hi])
            q_mid.append(b.column("q", lo, hi)[rows[i0:i1] - lo])
        inertial = functools.partial(whole_detection.layout_inertial, robot, self.names, False)
        n = max(1, round(whitening.POSE_BLOCK_S / dt))
        self.pose = whitening.pose_inertia_of(inertial, np.concatenate(q_mid), n, accel_filter)

    def _silenced(self, b: Blocks) -> set[str]:
        """``detect.analysis.silenced``: the layouts whose every channel holds one value."""
        dead = set()
        for name in self.names:
            first: np.ndarray | None = None
            changed = False
            for lo, hi in b.rows:
                v = self.valid[name][lo:hi]
                meas = b.column(f"tested.{name}.meas", lo, hi)
                if first is None and v.any():
                    first = meas[int(np.argmax(v))]
                if first is not None and np.any((meas != first).any(axis=1) & v):
                    changed = True
                    break
            if first is not None and not changed:
                dead.add(name)
        return dead | ({"fused"} if dead and "fused" in self.dof else set())

    def counts(self, lo: int, hi: int) -> np.ndarray:
        """The detectors' cumulative valid counts at rows lo..hi (``_valid_counts``'s)."""
        out = np.empty((len(self._detector_valid), hi - lo + 1),
                       dtype=np.int32 if self.M < 2**31 else np.int64)  # fmt: skip
        for r, v, prefix in zip(out, self._detector_valid, self._prefix, strict=True):
            c = lo // COUNT_STEP
            r[0] = prefix[c] + np.count_nonzero(v[c * COUNT_STEP : lo])
            np.cumsum(v[lo:hi], out=r[1:])
            r[1:] += r[0]
        return out

    def _prefixes(self) -> None:
        """Each detector's valid samples and their counts before every COUNT_STEP-th row."""
        rows = [self.valid[n] for n in self.names]
        if "fused" in self.dof:
            rows.append(self.valid["joints"] & self.valid["base"])
        self._detector_valid = rows
        self._prefix = []
        for v in rows:
            steps = np.arange(0, v.size, COUNT_STEP)
            per = np.add.reduceat(v, steps, dtype=np.int64) if v.size else np.zeros(0, np.int64)
            self._prefix.append(np.concatenate([[0], np.cumsum(per)]).astype(np.int64))


class _SpilledSums:
    """The alarms' kernel's view of a pass's rescaled sums in the spill (glr.PartSums)."""

    def __init__(self, st: _Stage, spill: Spill, key: str, cov: WindowCovariance,
                 pw: whitening.PoseWhitening | None) -> None:  # fmt: skip
        self.st, self.spill, self.key, self.cov, self.pw = st, spill, key, cov, pw
        self.names = list(st.dof)
        self.windows = np.array(st.th.windows, dtype=np.int64)
        ma = st.dof[st.names[0]]
        mb = st.dof[st.names[1]] if len(st.names) > 1 else 0
        self.ma, self.mb = ma, mb
        groups = st.names
        self.use = np.array(
            [[n in (groups[0], "fused"), len(groups) > 1 and n in (groups[1], "fused")]
             for n in self.names]
        )  # fmt: skip
        self.on = np.array([st.th.on[n] for n in self.names], dtype=float)
        self.off = np.array([st.th.off[n] for n in self.names], dtype=float)
        self.local = pw is not None
        self.per = st.pose.n if pw is not None else 1 << 62
        if pw is None:
            self._W = glr.group_whiteners(cov, self.names, self.use, ma, mb)

    @property
    def samples(self) -> int:
        return self.st.M

    def alarms(
        self, a: int, b: int, k0: int, k1: int, t_max: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        Ca = self.spill.rows(f"{self.key}.{self.st.names[0]}", a, b + 1)
        Cb = (
            self.spill.rows(f"{self.key}.{self.st.names[1]}", a, b + 1)
            if len(self.st.names) > 1
            else np.empty((b - a + 1, 0))
        )
        cvs = self.st.counts(a, b)
        if self.pw is None:
            Wab, Wb, per = self._W
        else:
            b0, b1 = a // self.per, min(b // self.per + 1, self.pw.blocks)
            table = self.pw.whiteners(b0, b1)
            Wab, Wb = glr.group_tables(table, self.names, self.use, self.ma, self.mb,
                                       len(self.cov.windows))  # fmt: skip
            per = self.per
        Ca, Cb = np.ascontiguousarray(Ca), np.ascontiguousarray(Cb)
        return glr.part_alarms(Ca, Cb, cvs, self.use, self.windows, self.on, self.off, Wab, Wb,
                               per, k0, k1, t_max)  # fmt: skip


def detection_passes(
    b: Blocks,
    robot: model.RobotModel,
    dt: float,
    fcfg: FilterConfig,
    dcfg: DetectionConfig,
    lag: int,
    accel_filter: np.ndarray,
    integrated: Callable[[int, int], np.ndarray | None] | None,
    part: int = PART,
    say: Callable[[str], None] | None = None,
) -> PassResult:
    """``detect.analyse_events``'s passes on the spilled blocks: the event mask they settle on
    and the last pass's noise, parameters, covariance and groups, as the whole log's; ``say``
    is told each pass as it starts."""
    say = say or (lambda _msg: None)
    st = _Stage(b, dt, fcfg, dcfg, lag, robot, accel_filter)
    M, dt = b.samples, st.dt
    cov = whitening.white(st.dof, st.th.windows)
    mask = np.zeros(M, dtype=bool)
    seen = np.zeros(M, dtype=bool)
    noise: dict[str, Noise] = {}
    pw: whitening.PoseWhitening | None = None
    passes, converged = 0, False
    for attempt in range(1, dcfg.passes + 1):
        passes = attempt
        say(f"detection pass {attempt} (of at most {dcfg.passes})")
        p = _one_pass(b, st, mask, cov, pw, attempt > 1, noise, seen, part, attempt)
        noise, params, cov, pw, groups = p.noise, p.params, p.cov, p.pw, p.groups
        statistic = p.statistic
        if attempt > 1:
            for gs, ge, _ in groups:
                if not mostly(mask, gs, ge):
                    seen[gs : ge + 1] = True
        new_mask = _held(b, st, groups, integrated, event_mask(groups, M, st.margin))
        changed = int(np.count_nonzero(new_mask != mask))
        mask = new_mask
        converged = changed <= whole_detection.CONVERGED_FRACTION * max(int(mask.sum()), 1)
        if converged:
            break
    say("the reported filter and the events")
    consistency, filters = _reported(b, st, mask, noise, params)
    measured = [SpilledRows(b.spill, f"tested.{n}.raw") for n in st.names]
    timed = finalise_extents(groups, integrated, measured, st.th, mask, st.margin, dt)  # type: ignore[arg-type]
    q, t = SpilledRows(b.spill, "q"), GridTimes(b.t0_ns, b.period_ns, M)
    described = tuple(
        describe_event(x, g, filters, robot, q, t, b.t0_ns, st.th, M)  # type: ignore[arg-type]
        for x, g in timed
    )
    load = _static_load(b, st, robot, mask)
    return PassResult(mask, passes, converged, consistency, timed, described, load, filters,
                      st.th, pw, noise, params, cov, groups, st.scales, statistic)  # fmt: skip


def _reported(
    b: Blocks, st: _Stage, mask: np.ndarray, noise: dict[str, Noise],
    params: dict[str, kalman.FilterParams],
) -> tuple[dict[str, Consistency], dict[str, LayoutFilter]]:  # fmt: skip
    """The reported filter run on the residual as measured with the reported mask, block by
    block with its NIS block sums and checkpoints: each layout's consistency
    (``filter_consistency``) and its filter, whose outputs are made again from the checkpoints
    and the rows read back (``kalman.RowTrack``)."""
    n = max(1, round(NOISE_BLOCK_S / st.dt))
    out, filters = {}, {}
    for name in st.names:  # one layout at a time: each holds its NIS block sums
        stream = kalman.FilterStream(st.dt, params[name], b.samples, (), block=n, checkpoints=True)
        # the NIS block sums (2, M // n, m: 0.3 GB for 8 hours of 7 channels) filled in place
        blocks = np.empty((2, b.samples // n, st.dof[name]))
        whole = np.empty((2, b.samples // n), dtype=bool)
        at = 0
        for lo, hi in b.rows:
            step = stream.run(b.column(f"tested.{name}.raw", lo, hi), mask[lo:hi],
                              st.valid[name][lo:hi])  # fmt: skip
            k = step.blocks.shape[1]
            blocks[:, at : at + k] = step.blocks
            whole[:, at : at + k] = step.block_full
            at += k
        assert at == blocks.shape[1], (at, blocks.shape)
        out[name] = consistency_of(functools.partial(_nis, blocks, whole, n), st.dof[name])
        assert stream.checkpoints is not None
        raw = functools.partial(b.spill.rows, f"tested.{name}.raw")
        track = kalman.RowTrack(raw, _rows_of(st.valid[name]), mask, st.dt, params[name],
                                stream.checkpoints)  # fmt: skip
        lay = b.layouts[name]
        layout = Layout(lay.channels, lay.units, SpilledRows(b.spill, f"tested.{name}.meas"),  # type: ignore[arg-type]
                        SpilledRows(b.spill, f"tested.{name}.raw"), st.valid[name])  # type: ignore[arg-type]  # fmt: skip
        filters[name] = LayoutFilter(name, layout, noise[name], params[name], track)  # type: ignore[arg-type]
    return out, filters


def _static_load(
    b: Blocks, st: _Stage, robot: model.RobotModel, mask: np.ndarray
) -> StaticLoad | None:
    """``detect.static_load`` of the reported layouts over the contact-free samples: its
    samples picked from the log's (a chunk of the mask at a time) and gathered block by block."""
    ok = ~mask
    for name in st.names:
        ok &= st.valid[name]
        for lo, hi in b.rows:
            raw = np.ascontiguousarray(b.column(f"tested.{name}.raw", lo, hi))
            ok[lo:hi] &= kernels.finite_rows(raw)
    count = int(np.count_nonzero(ok))
    if count < 50:
        return None
    idx = masks.true_at(ok, load_ranks(count), COUNT_STEP)
    q: list[np.ndarray] = []
    res: dict[str, list[np.ndarray]] = {n: [] for n in st.names}
    for lo, hi in b.rows:
        i0, i1 = np.searchsorted(idx, [lo, hi])
        if i1 > i0:
            rows = idx[i0:i1] - lo
            q.append(b.column("q", lo, hi)[rows])
            for n in st.names:
                res[n].append(b.column(f"tested.{n}.raw", lo, hi)[rows])
    k = idx.size
    layouts = {}
    for n in st.names:
        lay, r = b.layouts[n], np.concatenate(res[n])
        layouts[n] = Layout(lay.channels, lay.units, np.zeros((k, 0)), r, np.ones(k, dtype=bool))
    return static_load_at(layouts, robot, np.concatenate(q), np.arange(k))


def _rows_of(x: np.ndarray) -> Callable[[int, int], np.ndarray]:
    def rows(lo: int, hi: int) -> np.ndarray:
        return x[lo:hi]

    return rows


def _nis(blocks: np.ndarray, whole: np.ndarray, n: int, contact_free: bool) -> np.ndarray:
    row = 0 if contact_free else 1
    return nis_of_blocks(blocks[row], whole[row], n)


def _one_pass(
    b: Blocks, st: _Stage, mask: np.ndarray, cov: WindowCovariance,
    pw: whitening.PoseWhitening | None, measure: bool, previous: dict[str, Noise],
    seen: np.ndarray, part: int, attempt: int,
) -> _Pass:  # fmt: skip
    """``detect.analysis._detection_pass`` on the spilled blocks (``cov`` and ``pw``: the last
    pass's covariance and whitening along the pose)."""
    M, dt = b.samples, st.dt
    quiet_now = st.quiet_all & ~mask
    key = f"sums{attempt}"

    def noise_of(name: str) -> tuple[Noise, kalman.FilterParams]:
        ok = st.valid[name] & ~mask
        acc = NoiseAccumulator(st.dof[name], M, dt)
        gather = ParamsGather(ok, dt)
        for lo, hi in b.rows:
            acc.add(b.column(f"tested.{name}.raw", lo, hi), ok[lo:hi])
            gather.add(b.column(f"tested.{name}.res", lo, hi), lo)
        given = getattr(st.fcfg, name)
        made = noise_from(acc.result(), given, st.fcfg, previous.get(name))
        return made, gather.params(st.dof[name], dt, made, st.fcfg)

    def filtered(name: str) -> np.ndarray:
        """The layout's filter run over the blocks, its rescaled sums spilled; its
        checkpoints."""
        stream = kalman.FilterStream(dt, params[name], M, (), cumulative=True, checkpoints=True)
        n_s, rho = st.scales[name]
        before = np.zeros(st.dof[name])
        b.spill.append(f"{key}.{name}", before[None])
        for lo, hi in b.rows:
            z = b.column(f"tested.{name}.res", lo, hi)
            step = stream.run(z, mask[lo:hi], st.valid[name][lo:hi])
            assert step.cum is not None
            out = np.empty_like(step.cum)
            kernels.rescale_cumulative_from(step.cum, n_s, rho, out, lo, before)
            before = out[-1].copy()
            b.spill.append(f"{key}.{name}", out[1:])
        assert stream.checkpoints is not None
        return stream.checkpoints

    with ThreadPoolExecutor(max(1, len(st.names))) as pool:  # the layouts side by side
        estimated = dict(zip(st.names, pool.map(noise_of, st.names), strict=True))
        noise = {n: m[0] for n, m in estimated.items()}
        params = {n: m[1] for n, m in estimated.items()}
        checkpoints = dict(zip(st.names, pool.map(filtered, st.names), strict=True))
    widths = [st.dof[n] for n in st.names]
    gather_cov = whitening.CovarianceGather(M, widths)
    if measure and whole_detection.covariance_measurable(quiet_now, st.lag):
        for lo, hi in b.rows:
            parts = [b.spill.rows(f"{key}.{n}", lo, hi + 1) for n in st.names]
            gather_cov.add(lo, parts, quiet_now[lo:hi])
        gamma, blocks, dropped = gather_cov.autocovariance(st.lag)
        dets = whole_detection.detector_channels(st.dof)
        cov = whitening.window_covariances(gamma, st.lag, st.th.windows, dets, blocks, dropped)
        # along the pose, with this pass's filter variances and quiet samples (a pass that
        # does not measure the covariance keeps the last one's, whiteners and all)
        S = np.concatenate([params[n].R for n in st.names])
        scales = [st.scales[n] for n in st.names]
        made = whitening.pose_whitening(cov, st.pose, S, scales, quiet_now, dets)
        pw = made if made is not None and made.changes() else None
    sums = _SpilledSums(st, b.spill, key, cov, pw)
    stat = [f"statistic{attempt}.{d}" for d in sums.names]

    def keep_statistic(part_max: np.ndarray) -> None:
        for d, key in enumerate(stat):
            b.spill.append(key, part_max[d])

    alarms, peaks, _ = glr.alarms_in_parts(sums, part, maxima=False, sink=keep_statistic)
    b.spill.drop([k for k in b.spill.columns if k.startswith(f"statistic{attempt - 1}.")])
    C = _lazy_sums(st, b.spill, key)
    found = glr.detections_of(sums, C, st.th, alarms, peaks)  # type: ignore[arg-type]
    found = [d for d in found if d.detector not in st.mute]
    quiet = {n: _quiet(b, st, n, mask, params[n], checkpoints[n]) for n in st.names}
    keep = functools.partial(frozen_segment_stands, mask, quiet, params, st.th, seen=seen)
    groups = glr.group_events(found, C, st.th, st.margin, keep)
    b.spill.drop([f"{key}.{n}" for n in st.names])
    spilled = {d: SpilledRows(b.spill, k) for d, k in zip(sums.names, stat, strict=True)}
    return _Pass(noise, params, cov, pw, groups, spilled)


@dataclass(frozen=True)
class _Pass:
    noise: dict[str, Noise]
    params: dict[str, kalman.FilterParams]
    cov: WindowCovariance  # its whiteners along the pose are pw's, made per part
    pw: whitening.PoseWhitening | None
    groups: list[Group]
    statistic: dict[str, SpilledRows]  # per detector, largest T_w / alarm level per sample


def _quiet(
    b: Blocks, st: _Stage, name: str, mask: np.ndarray, params: kalman.FilterParams,
    checkpoints: np.ndarray,
) -> kalman.OutputWindow:  # fmt: skip
    """The pass's quiet innovations of a layout, made again about each segment asked for."""
    z_rows = functools.partial(b.spill.rows, f"tested.{name}.res")
    track = kalman.RowTrack(z_rows, _rows_of(st.valid[name]), mask, st.dt, params, checkpoints)
    return kalman.OutputWindow(track, ("nu_q", "S_q"))  # type: ignore[arg-type]


def _lazy_sums(st: _Stage, spill: Spill, key: str) -> dict[str, glr.Cumulative]:
    C = {
        n: glr.Cumulative((SpilledRows(spill, f"{key}.{n}"),), np.zeros(0))  # type: ignore[arg-type]
        for n in st.names
    }
    if "fused" in st.dof:
        C["fused"] = glr.Cumulative(tuple(C[n].parts[0] for n in st.names), np.zeros(0))
    return C


def _held(
    b: Blocks, st: _Stage, groups: list[Group],
    integrated: Callable[[int, int], np.ndarray | None] | None, mask: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """``detect.analysis._held_contacts`` on rows read back."""
    if integrated is None or not groups:
        return mask
    out = mask.copy()
    measured = [SpilledRows(b.spill, f"tested.{n}.raw") for n in st.names]
    found = finalise_extents(groups, integrated, measured, st.th, mask, st.margin, st.dt, False)  # type: ignore[arg-type]
    for ext, _ in found:
        out[max(0, ext.start - st.margin) : min(out.size, ext.end + st.margin + 1)] = True
    return out


def momentum_rows(
    b: Blocks, robot: model.RobotModel, dt: float, v_logged: bool
) -> Callable[[int, int], np.ndarray | None]:
    """``momentum.window_residuals`` of the spilled q, v and readings."""
    q = SpilledRows(b.spill, "q")
    v = SpilledRows(b.spill, "v") if v_logged else None
    lays = {
        n: replace(lay, meas=SpilledRows(b.spill, f"tested.{n}.meas"))  # type: ignore[arg-type]
        for n, lay in b.layouts.items()
    }
    res = Residuals(np.zeros(0, dtype=np.int64), lays.get("joints"), lays.get("base"))
    return momentum.window_residuals(robot, q, v, res, dt)  # type: ignore[arg-type]


__all__ = ["Blocks", "PassResult", "detection_passes", "momentum_rows"]
