"""How a contact force is drawn, in the report's pictures and in results.mcap's markers alike:
an arrow into the contact point, its length proportional to the force up to a cap."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

ARROW_M_PER_N = 0.002  # the arrow's length per newton of force ...
ARROW_MAX_M = 0.4  # ... up to this


def arrow_tail(point: Sequence[float], force: Sequence[float]) -> np.ndarray:
    """Where the arrow of ``force`` (N) that ends at ``point`` (m) starts, (3,) m in the same
    frame: ``ARROW_M_PER_N`` per newton back along the force, at most ``ARROW_MAX_M``; the
    point itself for a zero force."""
    p, F = np.asarray(point, dtype=float), np.asarray(force, dtype=float)
    size = float(np.linalg.norm(F))
    if size == 0.0:
        return p.copy()
    tail: np.ndarray = p - min(ARROW_M_PER_N * size, ARROW_MAX_M) * F / size
    return tail
