"""The first pass of a log read in time blocks: every stream's stamps and which samples carry
values, and from them what the whole-log alignment decides once for the log (its grid, the
streams' timing and gaps, the acceleration's window), by ``ftaudit.align``'s own functions
on the whole log's stamps (two int64 arrays per stream: 0.46 GB for eight hours at 1 kHz,
held only during this pass)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import align, antialias
from ftaudit.config import AlignmentConfig, TimeSource
from ftaudit.errors import InputError
from ftaudit.records import Finding, JointStream, WrenchStream
from ftaudit.streamed.samples import Ends

# a block's margin must hold this multiple of the spread of the header stamps about log time
MARGIN_FACTOR = 2.0


@dataclass(frozen=True)
class StreamSurvey:
    """One stream's stamps, judged over the whole log: its timing (rate, counts, gaps), the
    time source used, its first and last usable stamps (ns), the largest distance of a header
    stamp from log time plus the median offset between them (ns; 0 on log time), and the
    findings its stamps give (``align``'s, in its order)."""

    timing: align.StreamTiming
    source: TimeSource
    first_ns: int
    last_ns: int
    skew_ns: int
    spread_ns: int
    findings: tuple[Finding, ...]

    @property
    def period_ns(self) -> int:
        return max(1, round(1e9 / self.timing.rate_hz))


@dataclass(frozen=True)
class JointSurvey:
    """The joint stream's survey and the grid it gives: ``rows`` samples from ``t0_ns`` every
    ``period_ns``; whether velocities and efforts are logged (``align``'s rules over the whole
    stream), the acceleration's window (samples) and every row's validity (``align``'s: inside
    an interval of the stream no longer than a gap, half a window from any other; (rows,)
    bool)."""

    stream: StreamSurvey
    t0_ns: int
    period_ns: int
    rows: int
    has_v: bool
    has_tau: bool
    accel_window: int
    valid: np.ndarray

    def times(self, r0: int, r1: int) -> np.ndarray:
        """The grid times of rows r0..r1-1 (int64 ns)."""
        return np.asarray(self.t0_ns + np.arange(r0, r1, dtype=np.int64) * self.period_ns)


class _Collected:
    """One stream's stamps and per-row flags, block by block."""

    def __init__(self) -> None:
        self.log: list[np.ndarray] = []
        self.header: list[np.ndarray] = []
        self.flags: list[np.ndarray] = []

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = tuple(np.concatenate(x) if x else np.zeros(0) for x in (self.log, self.header))
        flags = np.concatenate(self.flags) if self.flags else np.zeros((0, 3), dtype=bool)
        self.log, self.header, self.flags = [], [], []
        return out[0].astype(np.int64), out[1].astype(np.int64), flags


class Surveyor:
    """Takes each block's own samples of the joint stream (model columns ``idx``) and the
    wrench stream, and judges them once every block was given (:meth:`joints`,
    :meth:`wrench`)."""

    def __init__(self, idx: np.ndarray, cfg: AlignmentConfig) -> None:
        self.idx, self.cfg = idx, cfg
        self._joints, self._wrench = _Collected(), _Collected()
        self._finite = np.zeros((3, idx.size), dtype=np.int64)  # finite values per column
        self._joint_samples = 0
        self._wrench_stamped = True
        self.joint_ends: Ends[JointStream] = Ends()
        self.wrench_ends: Ends[WrenchStream] = Ends()

    def add(self, js: JointStream | None, ws: WrenchStream | None) -> None:
        """A block's own samples (every block's, in order; None: none of that stream)."""
        self.joint_ends.add(js)
        self.wrench_ends.add(ws)
        if js is not None:
            self._add_joints(js)
        if ws is not None:
            self._wrench_stamped = self._wrench_stamped and ws.stamped
            self._wrench.log.append(ws.log_ns)
            self._wrench.header.append(ws.header_ns)
            self._wrench.flags.append(np.isfinite(ws.wrench).all(axis=1)[:, None])

    def _add_joints(self, js: JointStream) -> None:
        idx = self.idx
        fin = [np.isfinite(x[:, idx]) for x in (js.position, js.velocity, js.effort)]
        for k, f in enumerate(fin):
            self._finite[k] += f.sum(axis=0)
        self._joint_samples += len(js)
        self._joints.log.append(js.log_ns)
        self._joints.header.append(js.header_ns)
        # per row: position, velocity, effort all finite
        self._joints.flags.append(np.column_stack([f.all(axis=1) for f in fin]))

    def joints(self, topic: str) -> JointSurvey:
        """The joint stream's survey (``align.align_joints``'s stamps, grid and window)."""
        n, cfg = max(self._joint_samples, 1), self.cfg
        fv = self._finite[1]
        has_v = bool(np.all(fv > 0)) and fv.sum() / (n * self.idx.size) > 0.5
        has_tau = bool(self._finite[2].any())
        log_ns, header_ns, flags = self._joints.arrays()
        bad = ~flags[:, 0]
        if has_v:
            bad |= ~flags[:, 1]
        if has_tau:
            bad |= ~flags[:, 2]
        del flags
        s, ts = _survey(topic, log_ns, header_ns, cfg.time_source, bad, cfg, None)
        del log_ns, header_ns, bad
        period = s.period_ns
        first, last = s.first_ns, s.last_ns
        rows = int((last - first) // period) + 1
        if rows > align.MAX_GRID_FACTOR * s.timing.count and rows > align.MAX_GRID_SAMPLES:
            align.grid_times(topic, np.array([first, last]), period)  # its error
        window = align.acceleration_window(topic, period, rows, cfg)
        valid = grid_valid(ts, first, period, rows, cfg.gap_factor * period, window // 2)
        return JointSurvey(s, first, period, rows, has_v, has_tau, window, valid)

    def wrench(self, topic: str, grid: JointSurvey) -> StreamSurvey:
        """The wrench stream's survey, its gaps relative to the joint grid's start."""
        log_ns, header_ns, flags = self._wrench.arrays()
        source = self.cfg.time_source if self._wrench_stamped else TimeSource.LOG
        s, _ = _survey(topic, log_ns, header_ns, source, ~flags[:, 0], self.cfg, grid.t0_ns)
        if antialias.needs_lowpass(s.timing.rate_hz, 1e9 / grid.period_ns):
            raise InputError(
                f"{topic} at {s.timing.rate_hz:.4g} Hz is faster than the joint grid "
                f"({1e9 / grid.period_ns:.4g} Hz): its low-pass filter is not made in time "
                "blocks; analyse the log whole"
            )
        return s


def _survey(
    topic: str,
    log_ns: np.ndarray,
    header_ns: np.ndarray,
    source: TimeSource,
    bad: np.ndarray,
    cfg: AlignmentConfig,
    gaps_from_ns: int | None,
) -> tuple[StreamSurvey, np.ndarray]:
    """``align``'s stamp analysis of a whole stream, with its gaps (relative to the stream's
    own first stamp, or ``gaps_from_ns``) and how far its header stamps stray from log time;
    and its usable stamps in time order."""
    stamps, findings = align.analyse_stamps(topic, log_ns, header_ns, source, bad)
    order, ts, timing = stamps.order, stamps.t_ns, stamps.timing
    if order.size > 1 and not np.all(np.diff(order) > 0):
        raise InputError(
            f"{topic}: its {timing.time_source.value} stamps are not in the order the log "
            "recorded the messages; it is not analysed in time blocks (analyse the log whole, "
            'or set [alignment] time_source = "log")'
        )
    period = 1e9 / timing.rate_hz
    t0 = int(ts[0]) if gaps_from_ns is None else gaps_from_ns
    gaps = align.stream_gaps(topic, ts, period, cfg.gap_factor, t0)
    findings += align.gap_findings(topic, gaps, cfg.gap_factor)
    skew, spread = 0, 0
    if timing.time_source is TimeSource.HEADER:
        d = header_ns - log_ns
        skew = int(np.median(d))
        spread = int(np.max(np.abs(d - skew))) if d.size else 0
    survey = StreamSurvey(
        align.with_gaps(timing, gaps), timing.time_source, int(ts[0]), int(ts[-1]), skew,
        spread, tuple(findings),
    )  # fmt: skip
    return survey, ts


VALID_CHUNK = 1 << 20  # grid rows judged at a time


def grid_valid(
    ts: np.ndarray, t0: int, period: int, rows: int, max_dt: float, half: int
) -> np.ndarray:
    """``align.align_joints``'s validity of the grid's rows (``align.interval_valid`` of the
    stamps ts, then ``align.erode`` by ``half``), a chunk of rows at a time with ``half`` rows
    either side (neither needs the rows beyond: the same booleans)."""
    out = np.empty(rows, dtype=bool)
    for c0 in range(0, rows, VALID_CHUNK):
        c1 = min(c0 + VALID_CHUNK, rows)
        lo, hi = max(c0 - half, 0), min(c1 + half, rows)
        t = t0 + np.arange(lo, hi, dtype=np.int64) * period
        part = align.erode(align.interval_valid(ts, t, max_dt), half)
        out[c0:c1] = part[c0 - lo : c0 - lo + c1 - c0]
    return out
