"""Which samples identification fits: the segments a user gives, the contact-free samples of
each log, evenly subsampled, and their payload regressor rows."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaudit import dynamics
from ftaudit.errors import AnalysisError
from ftaudit.identify.records import Segments

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis

MAX_SAMPLES = 4000


@dataclass(frozen=True)
class Rows:
    """The stacked, weighted system of the chosen samples: A x = b, x = [pi, offsets]."""

    Y: np.ndarray  # (K, C, P) weighted regressor per sample and channel (P = 10 in payload mode)
    r: np.ndarray  # (K, C) weighted residual
    w: np.ndarray  # (C,) weights 1 / sigma (of the first log; each log's rows use its own)
    log: np.ndarray  # (K,) which log a sample comes from (each log has its own offsets)
    n_logs: int
    t_s: np.ndarray  # (K,) time of each sample, s from its log's first grid sample


MIN_SAMPLES = 50


def parse_segment(text: str) -> tuple[float, float]:
    """'START:END' in seconds (END > START >= 0) as a pair; ValueError with the reason."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"segment '{text}' is not START:END (seconds, e.g. 2.5:18)")
    try:
        start, end = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"segment '{text}': START and END must be numbers of seconds") from None
    if not (np.isfinite(start) and np.isfinite(end) and 0.0 <= start < end):
        raise ValueError(f"segment '{text}': need 0 <= START < END")
    return start, end


def selected_samples(
    a: Analysis,
    i: int,
    layouts: tuple[str, ...],
    per_log: int,
    contact_free: bool,
    segments: Segments,
) -> np.ndarray:
    """Grid indices of log i that identification uses: valid in every layout; inside the given
    segments, else (contact_free) outside the filter's events; evenly subsampled to per_log."""
    res = a.residuals
    where = a.inputs[0].path if a.inputs else f"log {i}"
    valid = np.ones(res.t_ns.size, dtype=bool)
    for name in layouts:
        lay = getattr(res, name)
        if lay is None:
            raise AnalysisError(
                f"identify: {where} has no {name} sensors; choose the layouts all logs have"
            )
        valid &= lay.valid & np.isfinite(lay.res).all(axis=1)
    if segments:
        t_s = (res.t_ns - res.t_ns[0]) * 1e-9 if res.t_ns.size else np.zeros(0)
        inside = np.zeros(t_s.size, dtype=bool)
        for start, end in segments:
            inside |= (t_s >= start) & (t_s < end)
        valid &= inside
        what = "valid samples in the segments " + ", ".join(f"{s:g}-{e:g} s" for s, e in segments)
        hint = f"give longer segments within the log (0-{t_s[-1] if t_s.size else 0:.1f} s)"
    elif contact_free:
        valid &= ~a.events.mask
        what, hint = "valid contact-free samples", "need a longer contact-free motion"
    else:
        what, hint = "valid samples", "need a longer motion"
    idx = np.flatnonzero(valid)
    if idx.size < MIN_SAMPLES:
        raise AnalysisError(f"identify: only {idx.size} {what} of {where}; {hint}")
    return np.asarray(idx[np.linspace(0, idx.size - 1, min(idx.size, per_log)).astype(int)])


EVENT_SHARE_MAX = 0.5  # events over more of a log than this are model error, not contacts


def events_are_contacts(analyses: Sequence[Analysis]) -> bool:
    """True when no log's filter events cover more than EVENT_SHARE_MAX of it: the events can
    be left out as contacts (an unknown payload's residual can raise events everywhere)."""
    return all(
        float(a.events.mask.mean()) <= EVENT_SHARE_MAX for a in analyses if a.events.mask.size
    )


def payload_rows(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...],
    max_samples: int,
    known: np.ndarray | None = None,
    segments: Segments = None,
    contact_free: bool = False,
) -> Rows:
    Ys, rs, logs, ts = [], [], [], []
    w0 = None
    for i, a, idx, (q, v, acc) in motion_samples(analyses, layouts, max_samples, contact_free,
                                                 segments):  # fmt: skip
        res = a.residuals
        Y_tau, Y_base = dynamics.payload_regressor(a.robot, q, v, acc)
        Yl, rl, wl = [], [], []
        for name in layouts:
            sigma = a.events.filters[name].noise.sigma
            Y = Y_tau if name == "joints" else Y_base
            r = getattr(res, name).res[idx]
            if known is not None:  # the model already carries this payload: estimate the total
                r = r + Y @ known
            Yl.append(Y / sigma[None, :, None])
            rl.append(r / sigma)
            wl.append(1.0 / sigma)
        Ys.append(np.concatenate(Yl, axis=1))
        rs.append(np.hstack(rl))
        logs.append(np.full(idx.size, i))
        ts.append(sample_seconds(a, idx))
        if w0 is None:
            w0 = np.concatenate(wl)
    assert w0 is not None
    return Rows(
        Y=np.concatenate(Ys), r=np.concatenate(rs), w=w0, log=np.concatenate(logs),
        n_logs=len(analyses), t_s=np.concatenate(ts),
    )  # fmt: skip


def motion_samples(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...],
    max_samples: int,
    contact_free: bool,
    segments: Segments,
) -> Iterator[tuple[int, Analysis, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Each log's index, analysis, selected grid rows (``selected_samples``, at most
    ``max_samples`` over all the logs) and its q, v, a there (ValueError when the analyses kept
    no velocities)."""
    per_log = max(MIN_SAMPLES, max_samples // len(analyses))
    for i, a in enumerate(analyses):
        idx = selected_samples(a, i, layouts, per_log, contact_free, segments)
        v, acc = a.grid.v, a.grid.a
        if v is None or acc is None:
            raise ValueError("identify needs the analyses' velocities: analyze(keep_motion=True)")
        yield i, a, idx, (a.grid.q[idx], v[idx], acc[idx])


def sample_seconds(a: Analysis, idx: np.ndarray) -> np.ndarray:
    t = a.residuals.t_ns
    return np.asarray((t[idx] - t[0]) * 1e-9, dtype=float)
