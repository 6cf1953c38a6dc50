"""Long series decimated for the figures: the samples cut into as many equal buckets as the
plot has pixels across, each bucket kept as its minimum and maximum (2 points), so that a spike
of one sample survives; the invalid samples as NaN (a gap in the line)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ftaudit import kernels
from ftaudit.report.svg import plot_width

PLOT_POINTS = plot_width()  # buckets of a full-width plot: one per pixel across it


PLOT_CHUNK = 1 << 17  # samples of a series made at a time for decimation


class Times(Protocol):
    """A time axis the figures index (an array, or :class:`Seconds`)."""

    @property
    def size(self) -> int: ...

    def __getitem__(self, idx: Any) -> Any: ...


class Seconds:
    """The grid's times in s from its first sample, ``(t_ns[k] - t_ns[0]) * 1e-9``, made for
    the samples asked for (``t[k]``, ``t[a:b]``, ``t[rows]``): a long log's axis is never made
    whole. ``t_ns``: the grid's times (an array, or rows made as they are asked for)."""

    def __init__(self, t_ns: Any) -> None:
        self.t_ns = t_ns
        self.size = int(t_ns.size)

    def __getitem__(self, idx: Any) -> Any:
        return (self.t_ns[idx] - self.t_ns[0]) * 1e-9


def decimate_minmax(
    t: np.ndarray, y: np.ndarray, buckets: int = PLOT_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the min and max of each of ``buckets`` equal slices (2 points per slice)."""
    n = t.size
    if n <= 2 * buckets:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    tm = t[edges[:-1]]
    tt = np.repeat(tm, 2)
    yy = np.column_stack([lo, hi]).ravel()
    return tt, yy


def decimate_columns(
    t: Times,
    rows: Callable[[int, int], np.ndarray | list[np.ndarray]],
    valid: np.ndarray | None = None,
    buckets: int = PLOT_POINTS,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decimate_minmax` of every column of a long (n, m) series that ``rows(a, b)``
    makes a slice at a time (rows a..b-1, whole buckets of about PLOT_CHUNK samples; a view
    costs nothing; or a list of such slices, whose columns follow each other), with the samples
    where ``valid`` is False as NaN: the same points (``kernels.bucket_minmax``), without a
    masked copy or the series of the whole log in memory. Returns tt (2 buckets,) and
    yy (2 buckets, m), or t and the (masked) series when short."""
    n = t.size
    ok = np.ones(n, dtype=bool) if valid is None else np.ascontiguousarray(valid, dtype=bool)

    def parts(a: int, b: int) -> list[np.ndarray]:
        y = rows(a, b)
        return [np.asarray(p, dtype=np.float64) for p in (y if isinstance(y, list) else [y])]

    if n <= 2 * buckets:
        return np.asarray(t[0:n]), _masked(np.hstack(parts(0, n)), ok)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    step = max(1, buckets * PLOT_CHUNK // n)
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    for i in range(0, buckets, step):
        j = min(i + step, buckets)
        a, b = int(edges[i]), int(edges[j])
        ys = parts(a, b)
        m = sum(y.shape[1] for y in ys)
        lo.append(np.empty((j - i, m)))
        hi.append(np.empty((j - i, m)))
        c = 0
        for y in ys:
            w = y.shape[1]
            kernels.bucket_minmax(y, ok[a:b], edges[i : j + 1] - a, lo[-1][:, c : c + w],
                                  hi[-1][:, c : c + w])  # fmt: skip
            c += w
    tt = np.repeat(t[edges[:-1]], 2)
    yy = np.stack([np.concatenate(lo), np.concatenate(hi)], axis=1).reshape(2 * buckets, -1)
    return tt, yy


def row_slices(x: np.ndarray) -> Callable[[int, int], np.ndarray]:
    """``rows(a, b)`` of an array in memory: its rows a..b-1 as a view."""
    return lambda a, b: x[a:b]


def _masked(y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return np.where(valid if y.ndim == 1 else valid[:, None], y, np.nan)
