"""The collectors' rows as a rolling window, for a time-block read (``ftaudit.ingest.blocks``).

One ``columns.Collectors`` takes every message of the read, once, as it would for ``load_log``
(so its counts, frames and findings are the whole log's); its rows are the samples read and not
yet dropped, in the order they were fed. ``window`` copies out the streams of a log-time range,
sorted by log time with a stable sort (equal log times keep their feeding order, as the
collectors' own ``finish`` sorts); ``drop_before`` removes the rows that no later block needs,
in place, so that the arrays stay the size of a block and its margins, and the read ahead.
"""

from __future__ import annotations

import numpy as np

from ftaudit.ingest.columns import Collectors, JointCollector
from ftaudit.records import ExternalEstimate, JointStream, WrenchStream

Streams = tuple[dict[str, JointStream], dict[str, WrenchStream], dict[str, ExternalEstimate]]


def _rows(log_ns: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Indices of the rows with log time in [lo, hi), in stable log-time order."""
    rows = np.flatnonzero((log_ns >= lo) & (log_ns < hi))
    t = log_ns[rows]
    if t.size > 1 and bool(np.any(t[1:] < t[:-1])):
        rows = rows[np.argsort(t, kind="stable")]
    return rows


def _joints(c: JointCollector, rows: np.ndarray) -> JointStream:
    n = c.n
    position, velocity, effort = (d[:n][rows] for d in c.data)
    return JointStream(
        c.topic, tuple(c.columns), c.log_ns[:n][rows], c.header_ns[:n][rows], position, velocity,
        effort,
    )  # fmt: skip


def window(collectors: Collectors, lo: int, hi: int) -> Streams:
    """Copies of the joint, wrench and estimate streams of the rows with log time (ns) in
    [lo, hi); joint names are those seen so far (the whole log's unless they change)."""
    joints, wrenches, estimates = {}, {}, {}
    for topic, jc in collectors.joints.items():
        rows = _rows(jc.log_ns[: jc.n], lo, hi)
        joints[topic] = _joints(jc, rows)
        if (ec := collectors.estimates.get(topic)) is not None:
            estimates[topic] = ExternalEstimate(
                topic, ec.source.vendor, ec.msgtype, ec.names or (), ec.names_from,
                joints[topic].log_ns, joints[topic].header_ns, ec.tau_ext[: jc.n][rows],
                ec.wrench[: jc.n][rows],
            )  # fmt: skip
    for topic, wc in collectors.wrenches.items():
        n = wc.n
        rows = _rows(wc.log_ns[:n], lo, hi)
        wrenches[topic] = WrenchStream(
            topic, next(iter(wc.frames), ""), wc.log_ns[:n][rows], wc.header_ns[:n][rows],
            wc.wrench[:n][rows], wc.stamped,
        )  # fmt: skip
    return joints, wrenches, estimates


def _compact(n: int, keep: np.ndarray, arrays: list[np.ndarray], blank: list[np.ndarray]) -> int:
    """Move the kept rows of each array to its front; the rows freed in ``blank`` become NaN
    again (a collector leaves a value it does not get as the NaN it was made with)."""
    m = int(keep.sum())
    for a in (*arrays, *blank):
        a[:m] = a[:n][keep]
    for a in blank:
        a[m:n] = np.nan
    return m


def drop_before(collectors: Collectors, lo: int) -> None:
    """Drop the rows with log time (ns) before ``lo``, in place."""
    for topic, jc in collectors.joints.items():
        keep = jc.log_ns[: jc.n] >= lo
        if bool(keep.all()):
            continue
        blank = list(jc.data)
        if (ec := collectors.estimates.get(topic)) is not None:
            blank += [ec.tau_ext, ec.wrench]
        jc.n = _compact(jc.n, keep, [jc.log_ns, jc.header_ns], blank)
    for wc in collectors.wrenches.values():
        keep = wc.log_ns[: wc.n] >= lo
        if not bool(keep.all()):
            wc.n = _compact(wc.n, keep, [wc.log_ns, wc.header_ns, wc.wrench], [])


def sizes(collectors: Collectors) -> dict[int, int]:
    """The row count of each collector (by ``id``), to find the rows a read adds."""
    return {id(c): c.n for c in (*collectors.joints.values(), *collectors.wrenches.values())}


def earliest_added(collectors: Collectors, before: dict[int, int]) -> int | None:
    """The earliest log time (ns) among the rows added since ``sizes`` gave ``before``."""
    found = [
        int(c.log_ns[before.get(id(c), 0) : c.n].min())
        for c in (*collectors.joints.values(), *collectors.wrenches.values())
        if c.n > before.get(id(c), 0)
    ]
    return min(found, default=None)


__all__ = ["drop_before", "earliest_added", "sizes", "window"]
