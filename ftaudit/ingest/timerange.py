"""A time range of a read log: the samples between two instants in seconds from its first
message (log time, the recorder's clock), for ``analyze --start/--end``; and between two log
times in ns, for the blocks of a time-block read."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ftaudit.errors import ConfigError
from ftaudit.records import ExternalEstimate, JointStream, Log, WrenchStream


def within(log: Log, start_s: float | None, end_s: float | None) -> Log:
    """The log's joint and wrench samples whose log time lies in ``[t0 + start_s, t0 + end_s]``
    (``t0`` the first message's log time; None: the log's own start or end), its index's span
    that range; the robot descriptions are kept whenever they were sent. ConfigError when the
    range is empty or outside the log."""
    t0, t1 = log.index.t0_ns, log.index.t1_ns
    if (start_s is None and end_s is None) or t0 is None or t1 is None:
        return log
    length = (t1 - t0) * 1e-9
    a = 0.0 if start_s is None else start_s
    b = length if end_s is None else end_s
    where = f"in s from the first message of {log.index.path} ({length:.3f} s long)"
    if not (0.0 <= a < length):
        raise ConfigError(f"--start {a:g} is outside 0 .. {length:.3f} s {where}; give a start "
                          "inside the log")  # fmt: skip
    if not b > a:
        raise ConfigError(f"--end {b:g} is not after --start {a:g} ({where}); give an end after "
                          "the start")  # fmt: skip
    if b > length + 1e-9:
        raise ConfigError(f"--end {b:g} is past the log's end {where}; give an end of at most "
                          f"{length:.3f}, or leave --end out")  # fmt: skip
    lo, hi = t0 + round(a * 1e9), min(t1, t0 + round(b * 1e9))
    joints = {k: _joints(s, lo, hi) for k, s in log.joints.items()}
    wrenches = {k: _wrenches(s, lo, hi) for k, s in log.wrenches.items()}
    return replace(log, index=replace(log.index, t0_ns=lo, t1_ns=hi, range_s=(a, b)),
                   joints=joints, wrenches=wrenches)  # fmt: skip


def between(log: Log, lo_ns: int, hi_ns: int) -> Log:
    """The log's joint, wrench and estimate samples whose log time (ns) lies in [lo_ns, hi_ns),
    half-open (views of its arrays when the stamps are sorted); index, robot descriptions and
    findings kept."""
    last = hi_ns - 1  # integer ns: [lo, hi) is [lo, hi - 1]
    joints = {k: _joints(s, lo_ns, last) for k, s in log.joints.items()}
    wrenches = {k: _wrenches(s, lo_ns, last) for k, s in log.wrenches.items()}
    estimates = {k: _estimates(s, lo_ns, last) for k, s in log.estimates.items()}
    return replace(log, joints=joints, wrenches=wrenches, estimates=estimates)


def _rows(log_ns: np.ndarray, lo: int, hi: int) -> slice | np.ndarray:
    """The rows with log time in [lo, hi]: a slice when the stamps are sorted (the usual case,
    no copy), else a mask."""
    if log_ns.size < 2 or bool(np.all(log_ns[1:] >= log_ns[:-1])):
        i = int(np.searchsorted(log_ns, lo, side="left"))
        return slice(i, int(np.searchsorted(log_ns, hi, side="right")))
    return (log_ns >= lo) & (log_ns <= hi)


def _joints(s: JointStream, lo: int, hi: int) -> JointStream:
    k = _rows(s.log_ns, lo, hi)
    return replace(s, log_ns=s.log_ns[k], header_ns=s.header_ns[k], position=s.position[k],
                   velocity=s.velocity[k], effort=s.effort[k])  # fmt: skip


def _wrenches(s: WrenchStream, lo: int, hi: int) -> WrenchStream:
    k = _rows(s.log_ns, lo, hi)
    return replace(s, log_ns=s.log_ns[k], header_ns=s.header_ns[k], wrench=s.wrench[k])


def _estimates(s: ExternalEstimate, lo: int, hi: int) -> ExternalEstimate:
    k = _rows(s.log_ns, lo, hi)
    return replace(s, log_ns=s.log_ns[k], header_ns=s.header_ns[k], tau_ext=s.tau_ext[k],
                   wrench=s.wrench[k])  # fmt: skip
