"""The rows of a boolean mask picked by their rank among its True rows, a chunk of the mask at
a time: ``np.flatnonzero(where)[ranks]`` without the index array of every True row (8 bytes a
row: 0.23 GB for eight hours at 1 kHz)."""

from __future__ import annotations

import numpy as np

CHUNK = 1 << 20  # rows of the mask read at a time


def true_at(where: np.ndarray, ranks: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """``np.flatnonzero(where)[ranks]`` for rising ranks below the count of True rows."""
    out: list[np.ndarray] = []
    seen = 0  # True rows before the chunk
    for c0 in range(0, where.size, chunk):
        idx = np.flatnonzero(where[c0 : c0 + chunk])
        i0, i1 = np.searchsorted(ranks, [seen, seen + idx.size])
        out.append(idx[ranks[i0:i1] - seen] + c0)
        seen += idx.size
        if i1 == ranks.size:
            break
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)
