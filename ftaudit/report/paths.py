"""SVG path data from pixel coordinates, written in bulk (numpy; no Python per point): each run
of finite points one subpath (a NaN breaks the line), its first point absolute and the others
relative, at 0.1 px. A polyline is first reduced to the points that drawing it at 1 px needs:
of each run of points within one pixel column its first, last, lowest and highest (M4, Jugel et
al., VLDB 2014); a band to its lower and upper envelope per column."""

from __future__ import annotations

import numpy as np

LIMIT_PX = 1e5  # coordinates are clipped to +-LIMIT_PX before writing (6 integer digits)


def _numbers(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Characters (n, 10) and which of them to keep that write the integers ``t`` (tenths of a
    pixel, |t| < 10^7) as decimals each followed by a space: '-12.3 ', '7 ' (no '.0')."""
    a = np.abs(t)
    whole, tenth = np.divmod(a, 10)
    chars = np.empty((t.size, 10), dtype=np.uint8)
    keep = np.ones((t.size, 10), dtype=bool)
    chars[:, 0] = ord("-")
    keep[:, 0] = t < 0
    for j in range(6):  # the integer part's digits, most significant first
        p = 10 ** (5 - j)
        chars[:, 1 + j] = 48 + (whole // p) % 10
        if j < 5:
            keep[:, 1 + j] = whole >= p
    chars[:, 7] = ord(".")
    chars[:, 8] = 48 + tenth
    keep[:, 7] = keep[:, 8] = tenth != 0
    chars[:, 9] = ord(" ")
    return chars, keep


def _tenths(v: np.ndarray) -> np.ndarray:
    return np.asarray(np.rint(np.clip(v, -LIMIT_PX, LIMIT_PX) * 10).astype(np.int64))


def _letters(n: int, at: np.ndarray, letter: str) -> tuple[np.ndarray, np.ndarray]:
    chars = np.full((n, 1), ord(letter), dtype=np.uint8)
    keep = np.zeros((n, 1), dtype=bool)
    keep[at, 0] = True
    return chars, keep


def _write(parts: list[tuple[np.ndarray, np.ndarray]]) -> str:
    chars = np.hstack([c for c, _ in parts])
    keep = np.hstack([k for _, k in parts])
    return str(chars[keep].tobytes().decode("ascii").rstrip())


def _runs(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite points' indices, and which of them starts a run (follows a NaN or is first)."""
    idx = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    start = np.ones(idx.size, dtype=bool)
    start[1:] = idx[1:] != idx[:-1] + 1
    return idx, start


def _columns(x: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Where each group of consecutive points in one pixel column (and one run) begins."""
    col = np.floor(x)
    first = start.copy()
    first[1:] |= col[1:] != col[:-1]
    return np.flatnonzero(first)


def m4(x: np.ndarray, y: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Which of the finite points (x, y) (``start``: the first of each run) a polyline drawn
    at 1 px needs: the first, last, lowest and highest of each group in one pixel column."""
    n = x.size
    g = _columns(x, start)
    if 4 * g.size >= n:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[g] = True
    gid = np.cumsum(keep) - 1
    keep[np.append(g[1:], n) - 1] = True
    for fold in (np.minimum, np.maximum):
        at = np.flatnonzero(y == fold.reduceat(y, g)[gid])
        keep[at[np.unique(gid[at], return_index=True)[1]]] = True
    return np.flatnonzero(keep)


def path_data(x: np.ndarray, y: np.ndarray, reduce: bool = True) -> str:
    """Path data of the polyline through the pixels (x, y): 'M x y l dx dy dx dy ...' for each
    run of finite points (``reduce``: the points :func:`m4` keeps); the relative steps are
    differences of the rounded points, so every point lands on its own 0.1 px."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    idx, start = _runs(x, y)
    if idx.size == 0:
        return ""
    if reduce:
        kept = m4(x[idx], y[idx], start)
        idx, start = idx[kept], start[kept]
    xi, yi = _tenths(x[idx]), _tenths(y[idx])
    dx, dy = np.diff(xi, prepend=0), np.diff(yi, prepend=0)
    dx[start], dy[start] = xi[start], yi[start]
    second = np.flatnonzero(start[:-1] & ~start[1:]) + 1
    n = idx.size
    return _write([_letters(n, start, "M"), _letters(n, second, "l"), _numbers(dx), _numbers(dy)])


def dot_data(x: np.ndarray, y: np.ndarray, cell: float = 1.0) -> str:
    """Path data of a dot at each finite pixel (x, y), one per square ``cell`` px wide (its
    centre), in order of the cells: the first 'M x y h0', each other 'm dx dy h0' from the one
    before (a zero-length segment, which a round cap draws as a dot of the stroke's width)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    at = np.column_stack([np.rint(x[ok] / cell), np.rint(y[ok] / cell)]) * cell
    cells = np.unique(_tenths(at), axis=0)
    n = cells.shape[0]
    if n == 0:
        return ""
    steps = np.diff(cells, axis=0, prepend=np.zeros((1, 2), dtype=np.int64))
    first = np.zeros(n, dtype=bool)
    first[0] = True
    h0 = (np.tile(np.frombuffer(b"h0 ", dtype=np.uint8), (n, 1)), np.ones((n, 3), dtype=bool))
    return _write([_letters(n, first, "M"), _letters(n, ~first, "m"),
                   _numbers(steps[:, 0]), _numbers(steps[:, 1]), h0])  # fmt: skip


def band_data(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Path data of the area between the pixels lo and hi over x: a closed subpath per run of
    finite samples, along the lowest ``lo`` of each pixel column and back along the highest
    ``hi`` (in pixels: y grows down, so the band's upper edge is the smaller y)."""
    x, lo, hi = (np.asarray(v, dtype=np.float64) for v in (x, lo, hi))
    idx, start = _runs(x, np.where(np.isfinite(hi), lo, np.nan))
    if idx.size == 0:
        return ""
    g = _columns(x[idx], start)
    xs = x[idx][g]
    edge_lo = np.fmax.reduceat(lo[idx], g)  # the larger pixel y: the lower edge
    edge_hi = np.fmin.reduceat(hi[idx], g)
    runs = np.split(np.arange(g.size), np.flatnonzero(start[g])[1:])
    d = []
    for r in runs:
        px = np.concatenate([xs[r], xs[r][::-1]])
        py = np.concatenate([edge_lo[r], edge_hi[r][::-1]])
        d.append(path_data(px, py, reduce=False) + "Z")
    return "".join(d)
