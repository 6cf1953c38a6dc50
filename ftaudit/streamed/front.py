"""The analysis's front end in time blocks: the joint grid, the expected wrenches, the base
wrench on the grid and the residuals of each block, with the velocities' lag and the F/T clock
offset fitted on the whole log, in passes over its blocks (``ftaudit.streamed``).

Pass 1 surveys the stamps (``survey``). Pass 2 makes every block's rows and gathers, at the
rows the whole-log fits use (``velocity_lag.fit_rows``, ``align.offset_rows``: evenly
strided over the log's valid rows), what those fits need: the lag is fitted on them; so is
the offset when no lag is applied (otherwise pass 3 gathers its rows again with the
acceleration shifted by the lag). The last pass (:meth:`FrontEnd.blocks`) yields each block's
rows with both applied. Memory: a block with its margins, and the fits' rows (at most 200 000
for the lag, 50 000 windows of the offset's lags for the offset).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ftaudit import align, dynamics, noise, residuals, sources, velocity_lag
from ftaudit.config import CellConfig, TimeSource, check_joint_map
from ftaudit.dynamics import Expected
from ftaudit.errors import MarginTooShort, NotInBlocks
from ftaudit.findings import lag_finding, offset_finding
from ftaudit.ingest import LogBlocks
from ftaudit.records import Finding, JointStream, Log, WrenchStream
from ftaudit.residuals import Layout
from ftaudit.streamed.blockgrid import BlockRows, joint_rows, shift_rows, wrench_at
from ftaudit.streamed.spill import Spill
from ftaudit.streamed.survey import JointSurvey, StreamSurvey, Surveyor

HALO_EXTRA = 8  # rows beyond half the acceleration's window: the lag's shift and a slope's


@dataclass(frozen=True)
class FrontBlock:
    """One block's own grid rows ``lo..hi-1`` (every row is one block's): the grid rows
    (``rows``: times, q, v, a with the lag applied, tau), the largest joint speed (rad/s), the
    expected wrenches, the base wrench on the grid with its validity (None without a base
    sensor), the residual layouts (``residuals.compute_residuals``'s) and the layouts the
    detector tests (``residuals.at_acceleration_bandwidth``'s)."""

    number: int
    rows: BlockRows
    speed: np.ndarray
    expected: Expected
    wrench: np.ndarray | None
    wrench_valid: np.ndarray | None
    layouts: dict[str, Layout]
    tested: dict[str, Layout]


def _own_rows(
    sv: JointSurvey, start_ns: int, end_ns: int, first: bool, last: bool
) -> tuple[int, int]:
    """The grid rows a block owns: those whose time lies in its log-time range moved by the
    joint stream's median header-minus-log offset (the first block from row 0, the last to the
    end)."""

    def row(t: int) -> int:
        return int(min(max(-((sv.t0_ns - t - sv.stream.skew_ns) // sv.period_ns), 0), sv.rows))

    return 0 if first else row(start_ns), sv.rows if last else row(end_ns)


class FrontEnd:
    """A log opened for the front end in time blocks (``front_end``): its survey, robot, the
    fitted lag and offset, the findings so far, and :meth:`blocks`."""

    def __init__(
        self, path: Path, cfg: CellConfig, block_s: float, margin_s: float,
        say: Callable[[str], None] | None = None,
    ) -> None:  # fmt: skip
        self.path, self.cfg = Path(path), cfg
        self.block_s, self.margin_s = block_s, margin_s
        self.say = say or (lambda _msg: None)
        self.findings: list[Finding] = []
        first = self._open()
        try:
            self._streams(next(iter(first)).log)
        finally:
            first.close()
        self.say("surveying the stamps")
        self._survey()
        self.say("fitting the velocities' lag and F/T offset")
        self._fit()

    def _open(self, topics: list[str] | None = None) -> LogBlocks:
        return LogBlocks(self.path, block_s=self.block_s, margin_s=self.margin_s, topics=topics)

    def _streams(self, log: Log) -> None:
        """The streams, the robot and the model's columns, from the first block's log."""
        cfg = self.cfg
        js, ws = sources.select_streams(log, cfg)
        check_joint_map(cfg, js.names, f"{js.topic} in {self.path}")
        self.joint_topic = js.topic
        self.base_topic = ws.topic if ws is not None else None
        self.base_frame = ws.frame_id if ws is not None else None
        robot, idx, js, _, f = sources.robot_for(cfg, log, js)
        self.robot, self.idx, self.joint_names = robot, idx, js.names
        self.findings += f

    def _block_streams(self, log: Log) -> tuple[JointStream | None, WrenchStream | None]:
        js = log.joints.get(self.joint_topic)
        if js is not None and js.names != self.joint_names:
            js = replace(js, names=self.joint_names)
        ws = log.wrenches.get(self.base_topic) if self.base_topic else None
        if ws is not None:
            b = self.cfg.base
            ws = replace(
                ws, wrench=align.corrected(ws.wrench, b.sign, b.scale, "[sensors.base]", 6)
            )
        return js, ws

    def _topics(self) -> list[str]:
        return [self.joint_topic] + ([self.base_topic] if self.base_topic else [])

    def _survey(self) -> None:
        """Pass 1: the stamps."""
        acfg = self.cfg.alignment
        surveyor = Surveyor(self.idx, acfg)
        read: tuple[Finding, ...] = ()
        estimates: set[str] = set()
        with self._open(self._topics()) as blocks:
            self.index = blocks.index
            for block in blocks:
                js, ws = self._block_streams(block.own())
                surveyor.add(js, ws)
                read = block.log.findings  # the last block's: the whole read's
                estimates.update(t for t, e in block.log.estimates.items() if e.log_ns.size)
        self.estimate_topics = tuple(sorted(estimates))  # the robot's own estimate's
        self.read_findings = tuple(self.index.findings) + tuple(read)
        self.ends = (surveyor.joint_ends, surveyor.wrench_ends)
        self.joints = surveyor.joints(self.joint_topic)
        self.findings += self.joints.stream.findings
        self.ft: StreamSurvey | None = None
        if self.base_topic is not None:
            self.ft = surveyor.wrench(self.base_topic, self.joints)
            self.ft_keep = surveyor.wrench_keep
        if not self.joints.has_v:
            self.findings.append(align.velocity_finding(self.joint_topic))
        self._check_margin()

    def layouts(self) -> dict[str, Layout]:
        """The layouts the blocks carry, by name, with their channels and units (no rows)."""
        out = {}
        empty, flags = np.zeros((0, 0)), np.zeros(0, dtype=bool)
        if self.joints.has_tau:
            names = self.robot.joint_names
            out["joints"] = Layout(names, ("N m",) * len(names), empty, empty, flags)
        if self.ft is not None:
            out["base"] = Layout(residuals.BASE_CHANNELS, residuals.BASE_UNITS, empty, empty,
                                 flags)  # fmt: skip
        return out

    @property
    def halo(self) -> int:
        """Rows either side of a block's own made with it."""
        return self.joints.accel_window // 2 + HALO_EXTRA

    @property
    def max_lag(self) -> int:
        return round(self.cfg.alignment.max_clock_offset_s * 1e9 / self.joints.period_ns)

    def _check_margin(self) -> None:
        sv, ft = self.joints, self.ft
        period = sv.period_ns
        need = sv.stream.spread_ns + (self.halo + self.max_lag + 2) * period
        need += math.ceil(self.cfg.alignment.gap_factor * period) * 2
        if ft is not None:
            need += abs(sv.stream.skew_ns - ft.skew_ns) + ft.spread_ns
            need += round(self.cfg.alignment.max_clock_offset_s * 1e9)
        if need > round(self.margin_s * 1e9):
            raise MarginTooShort(
                f"{self.path.name}: time blocks need margins of at least {need * 1e-9:.3g} s "
                f"here (the header stamps stray up to {sv.stream.spread_ns * 1e-9:.3g} s from log "
                f"time), {self.margin_s:g} s given; give a longer margin"
            )

    def _rows(
        self, log: Log, number: int, count: int, start_ns: int, end_ns: int
    ) -> tuple[BlockRows, tuple[int, int], WrenchStream | None] | None:
        """The block's rows with their halo, its own rows, and its wrench samples."""
        sv = self.joints
        r0, r1 = _own_rows(sv, start_ns, end_ns, number == 0, number == count - 1)
        if r0 >= r1:
            return None
        js, ws = self._block_streams(log)
        joint_ends, wrench_ends = self.ends
        js = joint_ends.around(number, js)
        ws = wrench_ends.around(number, ws) if self.base_topic is not None else None
        assert js is not None  # the survey found samples
        lo, hi = max(r0 - self.halo, 0), min(r1 + self.halo, sv.rows)
        rows = joint_rows(js, self.idx, sv, lo, hi, self.cfg.alignment)
        return rows, (r0, r1), ws

    def _passes(self) -> Iterator[tuple[BlockRows, tuple[int, int], WrenchStream | None, int]]:
        with self._open(self._topics()) as blocks:
            for block in blocks:
                got = self._rows(
                    block.log, block.number, blocks.count, block.start_ns, block.end_ns
                )
                if got is not None:
                    yield (*got, block.number)

    def _expected(self, rows: BlockRows, lag_s: float) -> Expected:
        if lag_s != 0.0:
            shift_rows(rows.a, rows.lo, self.joints.rows, lag_s, self.joints.period_ns * 1e-9)
        return dynamics.expected_wrenches(self.robot, rows.q, rows.v, rows.a)

    def _fit(self) -> None:
        """Passes 2 (and 3): the velocities' lag and the F/T clock offset."""
        acfg, sv = self.cfg.alignment, self.joints
        period_s = sv.period_ns * 1e-9
        fit_lag = sv.has_tau and acfg.velocity_lag_s is None
        if not sv.has_tau and self.base_topic is not None and acfg.velocity_lag_s is None:
            raise NotInBlocks(
                f"{self.joint_topic} carries no efforts: the velocities' lag would be fitted on "
                "the base wrench, which is not done in time blocks; analyse the log whole, or "
                "set [alignment] velocity_lag_s"
            )
        fixed_lag = acfg.velocity_lag_s if acfg.velocity_lag_s is not None else 0.0
        want_offset = self.ft is not None and acfg.clock_offset_s is None
        lag_sel, lag_stride = velocity_lag.fit_rows(sv.valid) if fit_lag else (None, 1)
        off_sel, off_stride = align.offset_rows(sv.valid, 200_000, True)
        gather_lag = _LagGather(lag_sel) if lag_sel is not None and lag_sel.size >= 10 else None
        gather_off = _OffsetGather(self, off_sel) if want_offset else None
        for rows, own, ws, _ in self._passes():
            expected = self._expected(rows, fixed_lag)
            if gather_lag is not None:
                gather_lag.add(self, rows, own, expected)
            if gather_off is not None:
                gather_off.add(rows, own, expected, ws)
        if fit_lag:
            if gather_lag is None:
                lag = align.ClockOffset(None, 0.0, "not observable (too few samples)", None, False)
            else:
                lag = velocity_lag.estimate_from_rows(
                    gather_lag.rows(), lag_stride, sv.accel_window, period_s
                )
        elif sv.has_tau:
            lag = align.ClockOffset(None, fixed_lag, "fixed by configuration")
        else:
            lag = None
        self.lag = lag
        self.lag_s = lag.applied_s if lag is not None else 0.0
        self.findings += lag_finding(lag, period_s)
        self.offset: align.ClockOffset | None = None
        if self.ft is None:
            return
        if not want_offset:
            self.offset = align.ClockOffset(
                None, acfg.clock_offset_s or 0.0, "fixed by configuration"
            )
        else:
            assert gather_off is not None
            if self.lag_s != fixed_lag:
                self.say("fitting the F/T offset with the lag applied")
                gather_off = _OffsetGather(self, off_sel)
                for rows, own, ws, _ in self._passes():
                    gather_off.add(rows, own, self._expected(rows, self.lag_s), ws)
            term = _lag_error(lag, sv.period_ns)
            pb = gather_off.problem(off_stride, term)
            fit = align.solve_clock_offset(pb, sv.period_ns, sv.accel_window)
            self.offset, unobservable = align.applied_offset(fit, period_s)
            if unobservable is not None:
                self.findings.append(unobservable)
        self.findings += self.ft.findings
        self.findings += offset_finding(self.offset, sv.stream.timing.rate_hz)

    def blocks(self) -> Iterator[FrontBlock]:
        """The last pass: each block's own rows with the lag and offset applied."""
        for rows, (r0, r1), ws, number in self._passes():
            expected = self._expected(rows, self.lag_s)
            wrench, wvalid = self._wrench(rows, ws)
            layouts = _layouts(rows, expected, self.robot.joint_names, wrench, wvalid)
            tested = self._tested(layouts)
            a, b = r0 - rows.lo, r1 - rows.lo
            tau = None if rows.tau is None else rows.tau[a:b]
            own = BlockRows(
                r0, r1, rows.t_ns[a:b], rows.q[a:b], rows.v[a:b], rows.a[a:b], tau, rows.valid[a:b]
            )
            yield FrontBlock(
                number, own, noise.joint_speed(own.v),
                Expected(expected.tau[a:b], expected.base[a:b]),
                None if wrench is None else wrench[a:b], None if wvalid is None else wvalid[a:b],
                {name: _layout_rows(lay, a, b) for name, lay in layouts.items()},
                {name: _layout_rows(lay, a, b) for name, lay in tested.items()},
            )  # fmt: skip

    def wrench_samples(self, t0_ns: int, t1_ns: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``align.wrench_samples`` of one span: the F/T stream's usable samples (duplicates
        and NaN rows out) whose joint-clock time lies in t0_ns..t1_ns (inclusive), read again
        block by block: each block's (joint-clock times (n,) int64, wrenches (n, 6)), as the
        cell file corrects them."""
        assert self.ft is not None and self.base_topic is not None
        off_ns = round(self.offset.applied_s * 1e9) if self.offset is not None else 0
        header = self.ft.source is TimeSource.HEADER
        at = 0
        with self._open([self.base_topic]) as blocks:
            for block in blocks:
                _, ws = self._block_streams(block.own())
                if ws is None or len(ws) == 0:
                    continue
                keep = self.ft_keep[at : at + len(ws)]
                at += len(ws)
                t = (ws.header_ns if header else ws.log_ns)[keep] - off_ns
                inside = (t >= t0_ns) & (t <= t1_ns)
                if inside.any():
                    w = np.asarray(ws.wrench[keep][inside], dtype=np.float64)
                    yield t[inside], w

    def _wrench(
        self, rows: BlockRows, ws: WrenchStream | None
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The base wrench on the block's rows (at the F/T clock's times) and its validity."""
        if self.ft is None:
            return None, None
        n = rows.hi - rows.lo
        if ws is None or len(ws) == 0:
            return np.full((n, 6), np.nan), np.zeros(n, dtype=bool)
        off_ns = round(self.offset.applied_s * 1e9) if self.offset is not None else 0
        return wrench_at(ws, self.ft, rows.t_ns + off_ns, self.cfg.alignment)

    def _tested(self, layouts: dict[str, Layout]) -> dict[str, Layout]:
        """``residuals.at_acceleration_bandwidth``'s layouts of the block's rows: exact on the
        rows half the acceleration's window inside the block (or at the grid's ends)."""
        sv = self.joints
        w, dt = sv.accel_window, sv.period_ns * 1e-9
        deriv = 1 if sv.has_v else 2
        polyorder = self.cfg.alignment.accel_polyorder
        out = {}
        for name, lay in layouts.items():
            r = align.at_acceleration_bandwidth(lay.meas, w, polyorder, deriv, dt)
            np.subtract(r, lay.meas, out=r)
            np.add(r, lay.res, out=r)
            valid = lay.valid if name == "joints" else align.erode(lay.valid, w // 2)
            out[name] = Layout(lay.channels, lay.units, lay.meas, r, valid, raw=lay.res)
        return out


def spill_blocks(
    blocks: Iterator[FrontBlock], spill: Spill, keys: Collection[str] | None = None
) -> list[tuple[int, int, int]]:
    """Write every block's arrays to ``spill`` (a column per array; only ``keys`` when
    given, e.g. DETECTION_KEYS); the blocks' numbers and rows (lo, hi), which
    :func:`spilled_block` reads back."""
    out = []
    for b in blocks:
        r = b.rows
        arrays: dict[str, np.ndarray | None] = {
            "q": r.q, "v": r.v, "a": r.a, "tau": r.tau, "valid": r.valid, "speed": b.speed,
            "expected.tau": b.expected.tau, "expected.base": b.expected.base,
            "wrench": b.wrench, "wrench_valid": b.wrench_valid,
        }  # fmt: skip
        for kind in ("layouts", "tested"):
            for name, lay in getattr(b, kind).items():
                arrays |= {f"{kind}.{name}.{f}": getattr(lay, f) for f in ("meas", "res", "raw")}
                arrays[f"{kind}.{name}.valid"] = lay.valid
        for key, x in arrays.items():
            if x is not None and (keys is None or key in keys):
                spill.append(key, x)
        out.append((b.number, r.lo, r.hi))
    return out


DETECTION_KEYS = frozenset(
    ["q", "v", "speed", "wrench_valid"]
    + [f"tested.{n}.{f}" for n in ("joints", "base") for f in ("res", "raw", "valid", "meas")]
    + [f"layouts.{n}.{f}" for n in ("joints", "base") for f in ("res", "valid")]
)  # what the detection passes, the model fits and the sanity checks read back


def spilled_block(
    spill: Spill, number: int, lo: int, hi: int, sv: JointSurvey, layouts: dict[str, Layout]
) -> FrontBlock:
    """Block ``number`` (rows lo..hi-1) as :func:`spill_blocks` wrote it; ``layouts`` any
    block's layouts (their names, channels and units)."""

    def get(key: str) -> np.ndarray | None:
        return spill.rows(key, lo, hi) if key in spill.columns else None

    def arr(key: str) -> np.ndarray:
        x = get(key)
        assert x is not None
        return x

    rows = BlockRows(lo, hi, sv.times(lo, hi), arr("q"), arr("v"), arr("a"), get("tau"),
                     arr("valid"))  # fmt: skip
    made: dict[str, dict[str, Layout]] = {"layouts": {}, "tested": {}}
    for kind, out in made.items():
        for name, lay in layouts.items():
            key = f"{kind}.{name}"
            if f"{key}.meas" in spill.columns:
                out[name] = Layout(lay.channels, lay.units, arr(f"{key}.meas"), arr(f"{key}.res"),
                                   arr(f"{key}.valid"), get(f"{key}.raw"))  # fmt: skip
    return FrontBlock(number, rows, arr("speed"), Expected(arr("expected.tau"),
                      arr("expected.base")), get("wrench"), get("wrench_valid"), made["layouts"],
                      made["tested"])  # fmt: skip


def _layout_rows(lay: Layout, a: int, b: int) -> Layout:
    raw = None if lay.raw is None else lay.raw[a:b]
    return Layout(lay.channels, lay.units, lay.meas[a:b], lay.res[a:b], lay.valid[a:b], raw)


def _layouts(
    rows: BlockRows,
    expected: Expected,
    names: tuple[str, ...],
    wrench: np.ndarray | None,
    wvalid: np.ndarray | None,
) -> dict[str, Layout]:
    out = {}
    if rows.tau is not None:
        out["joints"] = Layout.from_prediction(
            names, ("N m",) * len(names), rows.tau, expected.tau.copy(), rows.valid, overwrite=True
        )
    if wrench is not None and wvalid is not None:
        out["base"] = Layout.from_prediction(
            residuals.BASE_CHANNELS, residuals.BASE_UNITS, wrench, expected.base.copy(),
            rows.valid & wvalid, overwrite=True,
        )  # fmt: skip
    return out


def _lag_error(lag: align.ClockOffset | None, period_ns: int) -> float | None:
    """``velocity_lag.offset_term``'s error (periods) of the lag the prediction was made with."""
    if lag is None or lag.estimated_s is None or lag.stderr_s is None:
        return None
    error_s = lag.stderr_s if lag.applied_s != 0.0 else math.hypot(lag.estimated_s, lag.stderr_s)
    return error_s / (period_ns * 1e-9)


class _LagGather:
    """The velocities' lag fit's rows (``velocity_lag.lag_rows``), block by block."""

    def __init__(self, sel: np.ndarray) -> None:
        self.sel = sel
        self.parts: list[velocity_lag.LagRows] = []

    def add(self, fe: FrontEnd, rows: BlockRows, own: tuple[int, int], expected: Expected) -> None:
        i0, i1 = np.searchsorted(self.sel, own)
        if i1 <= i0:
            return
        local = self.sel[i0:i1] - rows.lo
        assert rows.tau is not None
        robot, q = fe.robot, rows.q

        def inertia_times(r: np.ndarray, x: np.ndarray) -> np.ndarray:
            return velocity_lag.inertial(robot, q[r], x).tau

        self.parts.append(
            velocity_lag.lag_rows(rows.tau, expected.tau, rows.a, inertia_times, local)
        )

    def rows(self) -> velocity_lag.LagRows:
        return velocity_lag.LagRows(
            *(
                np.concatenate([getattr(p, f) for p in self.parts])
                for f in velocity_lag.LagRows._fields
            )
        )


class _OffsetGather:
    """The F/T clock offset fit's data (``align.OffsetProblem``), block by block: at each of
    its rows the prediction, its slope, the EE position, the base's inertial slope, and the
    F/T readings at every lag searched: a window of rows per row where the rows lie further
    apart than a window (a long log), else the block's rows they span, once."""

    def __init__(self, fe: FrontEnd, sel: np.ndarray) -> None:
        self.fe, self.sel = fe, sel
        self.pred: list[np.ndarray] = []
        self.dp: list[np.ndarray] = []
        self.ee: list[np.ndarray] = []
        self.slope: list[np.ndarray] = []
        self.meas: list[np.ndarray] = []
        self.at: list[np.ndarray] = []  # where each row's window starts in the readings

    def add(
        self, rows: BlockRows, own: tuple[int, int], expected: Expected, ws: WrenchStream | None
    ) -> None:
        fe, sv = self.fe, self.fe.joints
        i0, i1 = np.searchsorted(self.sel, own)
        if i1 <= i0:
            return
        sel = self.sel[i0:i1]
        local = sel - rows.lo
        M = sv.rows
        base = expected.base
        self.pred.append(base[local])
        k = np.clip(sel, 1, M - 2) - rows.lo
        self.dp.append((base[k + 1] - base[k - 1]) / 2)
        self.ee.append(
            dynamics.frame_positions(fe.robot, rows.q[local], fe.robot.ee_frame, compiled=True)
        )
        x = (rows.a[k + 1] - rows.a[k - 1]) / 2
        self.slope.append(velocity_lag.inertial(fe.robot, rows.q[k], x).base)
        # the readings at every lag of every row: on the grid rows they span (sorted times,
        # as the interpolation needs), then each row's window of them
        L = fe.max_lag
        first = int(sel[0]) - L
        t = sv.t0_ns + np.arange(first, int(sel[-1]) + L + 1, dtype=np.int64) * sv.period_ns
        assert fe.ft is not None
        if ws is None or len(ws) == 0:
            spanned = np.zeros((t.size, 6))
        else:
            spanned = wrench_at(ws, fe.ft, t, fe.cfg.alignment)[0]
        held = sum(m.shape[0] for m in self.meas)
        if len(sel) * (2 * L + 1) >= spanned.shape[0]:  # the windows overlap: the span, once
            self.at.append(held + sel - sel[0])
            self.meas.append(spanned)
        else:
            self.at.append(held + np.arange(len(sel), dtype=np.int64) * (2 * L + 1))
            windows = (sel - sel[0])[:, None] + np.arange(2 * L + 1)[None, :]
            self.meas.append(spanned[windows.ravel()])

    def problem(self, stride: int, lag_error: float | None) -> align.OffsetProblem:
        fe, sv, ft = self.fe, self.fe.joints, self.fe.ft
        assert ft is not None
        L = fe.max_lag
        t = sv.t0_ns + self.sel.astype(np.int64) * sv.period_ns
        lo, hi = t - L * sv.period_ns, t + L * sv.period_ns
        core = (lo >= ft.first_ns) & (lo <= ft.last_ns) & (hi >= ft.first_ns) & (hi <= ft.last_ns)
        align.check_offset_core(
            core, L, sv.rows, (sv.rows - 1) * sv.period_ns * 1e-9, ft.timing.count,
            (ft.last_ns - ft.first_ns) * 1e-9,
        )  # fmt: skip
        A = dynamics.wrench_transport(np.concatenate(self.ee), fe.robot.sensor_pose)
        slope = None if lag_error is None else (np.concatenate(self.slope), lag_error)
        return align.OffsetProblem(
            np.concatenate(self.at), np.concatenate(self.pred), np.concatenate(self.dp),
            np.concatenate(self.meas), core, A, *align.offset_lags(L, sv.period_ns, stride), slope,
        )  # fmt: skip


def front_end(
    path: Path, cfg: CellConfig, *, block_s: float = 60.0, margin_s: float = 1.0,
    say: Callable[[str], None] | None = None,
) -> FrontEnd:  # fmt: skip
    """The log at ``path`` opened for the front end in time blocks of ``block_s`` seconds
    with ``margin_s`` on each side; its surveys and fits are made on opening (``say`` is told
    each pass as it starts)."""
    return FrontEnd(path, cfg, block_s, margin_s, say)
