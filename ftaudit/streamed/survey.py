"""The first pass of a log read in time blocks: every stream's stamps and which samples carry
values, and from them what the whole-log alignment decides once for the log (its grid, the
streams' timing and gaps, the acceleration's window, the grid rows' validity), with the same
rules and numbers as ``ftaudit.align`` (``analyse_stamps``, ``align_joints``).

The stamps are held compactly while the blocks pass: per sample the steps of its log time and
its header-minus-log offset against the first sample's (4 bytes each where they fit, as at a
steady rate they do: 8 otherwise) and its values' flags (1 byte): 9 bytes a sample, 0.26 GB per
stream for eight hours at 1 kHz. The whole log's arrays are then walked a chunk of samples at
a time. A stream whose stamps are not in the order the log recorded its messages is refused
(the whole-log analysis re-sorts it).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ftaudit import align, antialias
from ftaudit.config import AlignmentConfig, TimeSource
from ftaudit.errors import AnalysisError, NotInBlocks
from ftaudit.records import Finding, JointStream, WrenchStream
from ftaudit.streamed.samples import Ends

CHUNK = 1 << 20  # samples (and grid rows) walked at a time
POSITION, VELOCITY, EFFORT = 1, 2, 4  # a sample's flags: which of its values are finite


@dataclass(frozen=True)
class StreamSurvey:
    """One stream's stamps, judged over the whole log: its timing (rate, counts, gaps), the
    time source used, its first and last usable stamps (ns), the median offset of its header
    stamps from log time and the largest distance of one from that median (ns; 0 on log
    time), and the findings its stamps give (``align``'s, in its order)."""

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


def _compact(x: np.ndarray) -> np.ndarray:
    """x (int64) as int32 where every value fits, else as it is."""
    info = np.iinfo(np.int32)
    if x.size == 0 or (int(x.min()) >= info.min and int(x.max()) <= info.max):
        return x.astype(np.int32)
    return x


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    if not parts:
        return np.zeros(0, dtype=np.int32)
    wide = any(p.dtype == np.int64 for p in parts)
    return np.concatenate([p.astype(np.int64) if wide else p for p in parts])


def median_of(x: np.ndarray, offset: int = 0) -> float:
    """``float(np.median(x + offset))`` for integers x (int32 or int64), without making x +
    offset: the same middle values, the same float64 mean of the two."""
    n = x.size
    if n == 0:
        return math.nan
    if n % 2:
        return float(offset + int(np.partition(x, n // 2)[n // 2]))
    part = np.partition(x, [n // 2 - 1, n // 2])
    a, b = offset + int(part[n // 2 - 1]), offset + int(part[n // 2])
    return float(np.mean(np.array([a, b], dtype=np.int64)))


class _Stamps:
    """One stream's stamps block by block: its first log time, the steps of its log times,
    the header-minus-log offsets against the first sample's, and the values' flags."""

    def __init__(self) -> None:
        self.first_log: int | None = None
        self.last_log = 0
        self.d0 = 0
        self.steps: list[np.ndarray] = []
        self.d: list[np.ndarray] = []
        self.flags: list[np.ndarray] = []
        self.header_nonzero = False
        self.count = 0

    def add(self, log_ns: np.ndarray, header_ns: np.ndarray, flags: np.ndarray) -> None:
        if log_ns.size == 0:
            return
        self.header_nonzero = self.header_nonzero or bool(np.any(header_ns))
        if self.first_log is None:
            self.first_log, self.d0 = int(log_ns[0]), int(header_ns[0]) - int(log_ns[0])
            steps = np.diff(log_ns)
        else:
            steps = np.diff(log_ns, prepend=self.last_log)
        self.last_log = int(log_ns[-1])
        self.steps.append(_compact(steps))
        self.d.append(_compact(header_ns - log_ns - self.d0))
        self.flags.append(flags.astype(np.uint8))
        self.count += log_ns.size


@dataclass(frozen=True)
class _Held:
    """A stream's stamps once every block was given: log-time steps (n - 1), offsets (n),
    flags (n), the first log time and header offset, and the time source used."""

    steps: np.ndarray
    d: np.ndarray
    flags: np.ndarray
    first_log: int
    d0: int
    header: bool

    def chunks(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """(start, used stamps, offsets) of consecutive chunks of samples."""
        n = self.flags.size
        t = self.first_log
        for c0 in range(0, n, CHUNK):
            c1 = min(c0 + CHUNK, n)
            log = np.empty(c1 - c0, dtype=np.int64)
            log[0] = t
            np.cumsum(self.steps[c0 : c1 - 1], dtype=np.int64, out=log[1:])
            log[1:] += t
            if c1 < n:
                t = int(log[-1]) + int(self.steps[c1 - 1])
            d = self.d[c0:c1].astype(np.int64)
            yield c0, (log + self.d0 + d if self.header else log), d

    def kept(self, bad: np.ndarray) -> tuple[np.ndarray, int, int]:
        """``align.analyse_stamps``'s samples kept (not a repeat of the stamp before, not
        ``bad``), and the counts of out-of-order and duplicate stamps."""
        n = self.flags.size
        keep = np.ones(n, dtype=bool)
        out_of_order = 0
        for c0 in range(0, n - 1, CHUNK):
            c1 = min(c0 + CHUNK, n - 1)
            step: np.ndarray = self.steps[c0:c1].astype(np.int64)
            if self.header:
                step = step + np.diff(self.d[c0 : c1 + 1].astype(np.int64))
            out_of_order += int(np.count_nonzero(step < 0))
            keep[c0 + 1 : c1 + 1] = step != 0
        duplicates = int(n - np.count_nonzero(keep))
        keep &= ~bad
        return keep, out_of_order, duplicates


class Surveyor:
    """Takes each block's own samples of the joint stream (model columns ``idx``) and the
    wrench stream, and judges them once every block was given (:meth:`joints`,
    :meth:`wrench`)."""

    def __init__(self, idx: np.ndarray, cfg: AlignmentConfig) -> None:
        self.idx, self.cfg = idx, cfg
        self._joints, self._wrench = _Stamps(), _Stamps()
        self._finite = np.zeros((3, idx.size), dtype=np.int64)  # finite values per column
        self._wrench_stamped = True
        self.joint_ends: Ends[JointStream] = Ends()
        self.wrench_ends: Ends[WrenchStream] = Ends()

    def add(self, js: JointStream | None, ws: WrenchStream | None) -> None:
        """A block's own samples (every block's, in order; None: none of that stream)."""
        self.joint_ends.add(js)
        self.wrench_ends.add(ws)
        if js is not None:
            idx = self.idx
            fin = [np.isfinite(x[:, idx]) for x in (js.position, js.velocity, js.effort)]
            flags = np.zeros(len(js), dtype=np.uint8)
            for k, (f, bit) in enumerate(zip(fin, (POSITION, VELOCITY, EFFORT), strict=True)):
                self._finite[k] += f.sum(axis=0)
                flags |= np.where(f.all(axis=1), bit, 0).astype(np.uint8)
            self._joints.add(js.log_ns, js.header_ns, flags)
        if ws is not None:
            self._wrench_stamped = self._wrench_stamped and ws.stamped
            flags = np.isfinite(ws.wrench).all(axis=1).astype(np.uint8) * POSITION
            self._wrench.add(ws.log_ns, ws.header_ns, flags)

    def joints(self, topic: str) -> JointSurvey:
        """The joint stream's survey (``align.align_joints``'s stamps, grid and window)."""
        cfg, st = self.cfg, self._joints
        n = max(st.count, 1)
        fv = self._finite[1]
        has_v = bool(np.all(fv > 0)) and fv.sum() / (n * self.idx.size) > 0.5
        has_tau = bool(self._finite[2].any())
        wanted = POSITION | (VELOCITY if has_v else 0) | (EFFORT if has_tau else 0)
        held, findings = _held(topic, st, cfg.time_source)
        self._joints = _Stamps()
        bad = (held.flags & wanted) != wanted
        s, keep = _judge(topic, held, bad, cfg, None, findings)
        period, first, last = s.period_ns, s.first_ns, s.last_ns
        rows = int((last - first) // period) + 1
        if rows > align.MAX_GRID_FACTOR * s.timing.count and rows > align.MAX_GRID_SAMPLES:
            align.grid_times(topic, np.array([first, last]), period)  # its error
        window = align.acceleration_window(topic, period, rows, cfg)
        raw = _interval_valid(held, keep, first, period, rows, cfg.gap_factor * period)
        valid = eroded(raw, window // 2)
        return JointSurvey(s, first, period, rows, has_v, has_tau, window, valid)

    def wrench(self, topic: str, grid: JointSurvey) -> StreamSurvey:
        """The wrench stream's survey, its gaps relative to the joint grid's start; the samples
        it keeps (``align.analyse_stamps``'s: (n,) bool, in recorded order) are
        ``wrench_keep``."""
        source = self.cfg.time_source if self._wrench_stamped else TimeSource.LOG
        held, findings = _held(topic, self._wrench, source)
        self._wrench = _Stamps()
        bad = held.flags == 0
        s, keep = _judge(topic, held, bad, self.cfg, grid.t0_ns, findings)
        self.wrench_keep = keep
        if antialias.needs_lowpass(s.timing.rate_hz, 1e9 / grid.period_ns):
            raise NotInBlocks(
                f"{topic} at {s.timing.rate_hz:.4g} Hz is faster than the joint grid "
                f"({1e9 / grid.period_ns:.4g} Hz): its low-pass filter is not made in time "
                "blocks; analyse the log whole"
            )
        return s


def _held(topic: str, st: _Stamps, source: TimeSource) -> tuple[_Held, list[Finding]]:
    """The stream's stamps joined, and the time source used (``align.analyse_stamps``'s rule:
    header stamps unless they are all zero)."""
    findings: list[Finding] = []
    header = source is TimeSource.HEADER
    if header and not st.header_nonzero:
        findings.append(align.no_header_finding(topic))
        header = False
    if st.first_log is None:
        raise AnalysisError(f"stream '{topic}' has no samples; need at least 2")
    held = _Held(
        _joined(st.steps), _joined(st.d), np.concatenate(st.flags), st.first_log, st.d0, header
    )
    return held, findings


def _judge(
    topic: str,
    held: _Held,
    bad: np.ndarray,
    cfg: AlignmentConfig,
    gaps_from_ns: int | None,
    findings: list[Finding],
) -> tuple[StreamSurvey, np.ndarray]:
    """``align.analyse_stamps`` and its gaps (relative to the stream's own first usable stamp,
    or ``gaps_from_ns``), from the held stamps; the samples kept."""
    n = held.flags.size
    keep, out_of_order, duplicates = held.kept(bad)
    if out_of_order:
        raise NotInBlocks(
            f"{topic}: {out_of_order} of its {'header' if held.header else 'log'} stamps come "
            "before the one the log recorded first; it is not analysed in time blocks (analyse "
            'the log whole, or set [alignment] time_source = "log")'
        )
    kept = int(np.count_nonzero(keep))
    if kept < 2:
        raise AnalysisError(
            f"stream '{topic}' has {kept} usable sample(s) after removing duplicates and NaN; "
            "need at least 2"
        )
    # the kept stamps' steps, for the median period; the first and last kept stamps
    steps: list[np.ndarray] = []
    prev: int | None = None
    first = last = 0
    for c0, t, _ in held.chunks():
        tk = t[keep[c0 : c0 + t.size]]
        if tk.size == 0:
            continue
        if prev is None:
            first = int(tk[0])
        steps.append(_compact(np.diff(tk) if prev is None else np.diff(tk, prepend=prev)))
        prev = last = int(tk[-1])
    dt = _joined(steps)
    del steps
    period = median_of(dt)
    del dt
    jumps, gaps = 0, list[align.Gap]()
    t0 = first if gaps_from_ns is None else gaps_from_ns
    prev_t: int | None = None
    prev_d = 0
    for c0, t, d in held.chunks():
        k = keep[c0 : c0 + t.size]
        tk, dk = t[k], d[k]
        if tk.size == 0:
            continue
        if prev_t is not None:
            tk, dk = np.concatenate([[prev_t], tk]), np.concatenate([[prev_d], dk])
        if held.header:
            jumps += int(np.count_nonzero(np.abs(np.diff(dk)) > 10 * period))
        gaps += align.stream_gaps(topic, tk, period, cfg.gap_factor, t0)
        prev_t, prev_d = int(tk[-1]), int(dk[-1])
    skew_f = median_of(held.d, held.d0)
    timing = align.StreamTiming(
        topic=topic,
        count=n,
        time_source=TimeSource.HEADER if held.header else TimeSource.LOG,
        rate_hz=1e9 / period,
        duplicates=duplicates,
        out_of_order=0,
        jumps=jumps,
        nan_samples=int(np.count_nonzero(bad)),
        gaps=(),
        header_minus_log_s=skew_f * 1e-9,
    )
    findings += align.stamp_findings(timing)
    gaps_t = tuple(gaps)
    findings += align.gap_findings(topic, gaps_t, cfg.gap_factor)
    skew = spread = 0
    if held.header:
        skew = round(skew_f)
        lo, hi = held.d0 + int(held.d.min()), held.d0 + int(held.d.max())
        spread = max(abs(lo - skew), abs(hi - skew))
    survey = StreamSurvey(
        align.with_gaps(timing, gaps_t), timing.time_source, first, last, skew, spread,
        tuple(findings),
    )  # fmt: skip
    return survey, keep


def _interval_valid(
    held: _Held, keep: np.ndarray, t0: int, period: int, rows: int, max_dt: float
) -> np.ndarray:
    """``align.interval_valid`` of the kept stamps at the grid's rows, a chunk of stamps at a
    time (with the chunk before's last): each row judged by the last chunk whose stamps span
    it (a row at a chunk's last stamp by the next, which holds the interval after it)."""
    out = np.zeros(rows, dtype=bool)
    prev: np.ndarray | None = None
    for c0, t, _ in held.chunks():
        tk = t[keep[c0 : c0 + t.size]]
        if prev is not None:
            tk = np.concatenate([prev, tk])
        if tk.size < 2:
            prev = tk[-1:] if tk.size else prev
            continue
        r0 = max(0, -((t0 - int(tk[0])) // period))  # the first row at or after tk[0]
        r1 = min(rows, (int(tk[-1]) - t0) // period + 1)
        if r1 > r0:
            grid = t0 + np.arange(r0, r1, dtype=np.int64) * period
            out[r0:r1] = align.interval_valid(tk, grid, max_dt)
        prev = tk[-1:]
    return out


def eroded(valid: np.ndarray, half: int) -> np.ndarray:
    """``align.erode(valid, half)`` a chunk of rows at a time with ``half`` rows either side
    (the same booleans without the whole length's index arrays)."""
    rows = valid.size
    out = np.empty(rows, dtype=bool)
    for c0 in range(0, rows, CHUNK):
        c1 = min(c0 + CHUNK, rows)
        lo, hi = max(c0 - half, 0), min(c1 + half, rows)
        part = align.erode(valid[lo:hi], half)
        out[c0:c1] = part[c0 - lo : c0 - lo + c1 - c0]
    return out
