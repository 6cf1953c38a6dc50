"""Compiled array kernels (numba) for the stages' fast paths, one module per stage (``align``,
``dynamics``, ``kinematics``, ``filter``, ``noise``, ``detect``, ``observability``,
``detectability``, and ``stats`` that several share); numba is imported in this package
only.

Each kernel does one pass over samples with no temporaries of the log's length, and each has a
plain reference in its stage (numpy or SciPy) that the tests compare it with. Where the reference
is a numpy or SciPy routine whose arithmetic is known, the kernel repeats it operation for
operation, in the same order, so that the results are identical, not merely close:

- :func:`interp_span` is ``np.interp`` per column (numpy's slope form
  ``slope * (x - x_j) + y_j``, the exact value at a knot, the edge values outside);
- :func:`column_moments` gives the sums of ``np.mean`` / ``np.std`` over axis 0 of a C array,
  which numpy accumulates row by row.

Kernels are compiled on first use and cached on disk (``cache=True``); they release the GIL
(``nogil=True``), so that the stages can run two of them at once on two threads.
"""

from __future__ import annotations

import numpy as np

from ftaudit.kernels._jit import cache_is_cold, njit
from ftaudit.kernels.align import (
    correlate_columns,
    correlation_symmetry,
    interp_span,
    interval_valid,
    lag_sums,
)
from ftaudit.kernels.detect import (
    NO_WHITENING,
    block_second_differences,
    masked_cumsum,
    partition_costs,
    rescale_cumulative,
    rescale_cumulative_from,
    second_difference_sums,
    whitened_window_alarms,
)
from ftaudit.kernels.detectability import smallest_eigenvalues, worst_direction_forces
from ftaudit.kernels.dynamics import P_AXIS, PX, PY, PZ, R_AXIS, RX, RY, RZ, rnea_chain, to_sensor
from ftaudit.kernels.filter import filter_steps
from ftaudit.kernels.kinematics import point_jacobians
from ftaudit.kernels.noise import (
    ALLAN_CAP,
    allan_count,
    allan_group_increments,
    allan_increments,
    allan_state,
    allan_step,
    allan_stream,
    finite_rows,
    overlapping_allan_sums,
)
from ftaudit.kernels.observability import smallest_singular
from ftaudit.kernels.stats import (
    bucket_minmax,
    centred_sums,
    channel_runs,
    channel_runs_state,
    channel_runs_step,
    column_moments,
    columns,
    difference_columns,
    filter_bands,
    median,
    moment_sums,
)

__all__ = [
    "ALLAN_CAP",
    "NO_WHITENING",
    "PX",
    "PY",
    "PZ",
    "P_AXIS",
    "RX",
    "RY",
    "RZ",
    "R_AXIS",
    "allan_count",
    "allan_group_increments",
    "allan_increments",
    "allan_state",
    "allan_step",
    "allan_stream",
    "block_second_differences",
    "bucket_minmax",
    "cache_is_cold",
    "centred_sums",
    "channel_runs",
    "channel_runs_state",
    "channel_runs_step",
    "column_moments",
    "columns",
    "correlate_columns",
    "correlation_symmetry",
    "difference_columns",
    "filter_bands",
    "filter_steps",
    "finite_rows",
    "interp_span",
    "interval_valid",
    "lag_sums",
    "masked_cumsum",
    "median",
    "moment_sums",
    "njit",
    "overlapping_allan_sums",
    "partition_costs",
    "point_jacobians",
    "rescale_cumulative",
    "rescale_cumulative_from",
    "rnea_chain",
    "second_difference_sums",
    "smallest_eigenvalues",
    "smallest_singular",
    "to_sensor",
    "warm_up",
    "whitened_window_alarms",
    "worst_direction_forces",
]


def warm_up() -> None:
    """Initialise numba and load one kernel from its cache (numba's compiler set-up is the first
    compiled call's cost), and the pose studies' kernels, whose loads would otherwise fall on
    their stage; the pipeline calls this on the read stage's spare thread."""
    stamps = np.zeros(2, dtype=np.int64)
    interval_valid(stamps, stamps, 1.0)
    # one revolute joint (its own root) and a point on it; a 3 x 3 map
    root, z, R = np.array([-1]), np.array([[0.0, 0.0, 1.0]]), np.eye(3)[None]
    first = np.zeros(1, dtype=np.int64)
    p, J = np.zeros((1, 1, 3)), np.zeros((1, 1, 6, 1))
    point_jacobians(root, first + RZ, z, first, R, z, np.zeros((1, 1)), first, z, J, p)
    smallest_singular(R, np.empty(1), np.empty((1, 3)))
    pairs = np.arange(3)
    ones = np.ones((1, 1, 3))
    worst_direction_forces(R, pairs, pairs, ones, ones, np.ones(1), np.empty((1, 1)))
