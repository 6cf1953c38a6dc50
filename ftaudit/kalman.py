"""Residual Kalman filter: external effect, sensor bias and bias drift per channel.

Every channel ``c`` of the residual (docs/method.md §4; channel unit ``u``: N, N m or Nm) is
filtered on its own with the state ``x = [e, b, d]``: ``e`` the external effect (contact) [u],
``b`` the sensor bias [u], ``d`` the bias drift rate [u/s]. The measurement is ``z_k = e + b + v``,
``v ~ N(0, R)``. Sample period ``dt`` [s].

Predict (k > 0; at k = 0, ``x = [0, b0, 0]``, ``P = diag(0, p0_b, p0_d)`` and no predict)::

    x <- F x,   P <- F P F^T + Q,      F = [[1, 0, 0],
                                            [0, 1, dt],
                                            [0, 0, 1]]

    Q_bb = q_b dt + q_d dt^3 / 3,   Q_bd = Q_db = q_d dt^2 / 2,   Q_dd = q_d dt,
    Q_ee = q_e dt while an event is active, else 0;  all other entries 0.

``Q_bb, Q_bd, Q_dd`` are the exact discretisation of a bias driven by white noise of intensity
``q_b`` [u^2/s] plus an integrated drift rate driven by white noise of intensity ``q_d``
[u^2/s^3]; ``q_e`` [u^2/s] lets the external effect wander while a contact lasts.

Mode rules (applied after the predict, before the update):

- no event at k: ``x_e = 0`` and row and column 0 of ``P`` are 0. Outside a contact there is
  nothing external to estimate, and ``e`` and ``b`` are not separable from one sensor at one
  pose (docs/method.md §5): they separate only by time scale and contact-free intervals.
  Pinning ``e`` says that every contact-free sample is information about the bias alone.
- event starts at k (k = 0 or no event at k-1): ``x_e = 0``, ``P_ee = p0_e``,
  ``P_eb = P_ed = 0``.

Quiet innovation, recorded at every sample before any update (predicted ``b``, ``P``)::

    nu_q = z_k - x_b,   S_q = P_bb + R

Update (skipped, ``nu = S = NaN``, when the sample is not valid or ``z_k`` is not finite), Joseph
form as in filterpy, ``K = P H^T / S``, ``P <- (I - K H) P (I - K H)^T + K R K^T``:

- no event: ``H = [1, 1, 0]``, measurement variance ``R``. With ``e`` pinned this is the
  ``(b, d)`` update with ``h = [1, 0]``: ``nu = z - x_b``, ``S = P_bb + R``,
  ``k_b = P_bb / S``, ``k_d = P_bd / S``, ``x_b += k_b nu``, ``x_d += k_d nu`` and::

      P_bb <- (1 - k_b)^2 P_bb + k_b^2 R
      P_bd <- (1 - k_b) (P_bd - k_d P_bb) + k_b k_d R
      P_dd <- P_dd - 2 k_d P_bd + k_d^2 (P_bb + R)

- event: ``H = [1, 0, 0]`` on the measurement ``z - x_b`` with variance ``R' = R + P_bb``
  (predicted ``x_b``, ``P_bb``): ``nu = z - x_b - x_e``, ``S = P_ee + R'``, ``K = P_ee / S``,
  ``x_e += K nu``, ``P_ee <- (1 - K)^2 P_ee + K^2 R'``. Because ``P_eb = P_ed = 0`` the gain on
  ``b`` and ``d`` is exactly zero: the bias is frozen during an event and moves only by the
  predict (``b_k = b_{k-1} + dt d_{k-1}``, ``d`` constant) while its variance grows. Otherwise a
  slowly building clamp would be absorbed as "drift" and never seen (docs/method.md §5).

Since ``e`` never correlates with ``(b, d)``, the fast path carries ``(x_e, P_ee)`` and
``(x_b, x_d, P_bb, P_bd, P_dd)`` as scalars and evaluates the formulas above; it equals the filterpy
reference (:func:`run_filter_reference`) to rounding (tested to 1e-9 relative).

:func:`run_filter` keeps all eleven outputs of every sample (11 M m float64: 4 GB for an hour of
13 channels at 1 kHz). :func:`track_filter` runs the same kernel and keeps only what detection
needs, the cumulative sums of the normalised quiet innovation, and the filter state every
CHECKPOINT samples: :meth:`FilterTrack.outputs` re-runs the kernel from the checkpoint before a
stretch and gives any outputs of it, identical to the full run's (same code, same state).

filterpy is imported here and nowhere else in ftaudit; numba through ``ftaudit.kernels``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from ftaudit import kernels
from ftaudit.errors import AnalysisError

__all__ = [
    "FilterParams",
    "FilterRun",
    "FilterStream",
    "FilterTrack",
    "OutputWindow",
    "RowTrack",
    "run_filter",
    "run_filter_reference",
    "track_filter",
]

CHECKPOINT = 4096  # samples between the states a FilterTrack keeps


@dataclass(frozen=True)
class FilterParams:
    """Per-channel filter parameters, each a ``(m,)`` float64 array (``u`` = channel unit).

    R     measurement noise variance of the residual [u^2], > 0
    q_b   bias random-walk intensity [u^2/s], >= 0
    q_d   drift-rate random-walk intensity [u^2/s^3], >= 0
    q_e   external-effect random-walk intensity during events [u^2/s], >= 0
    p0_b  initial bias variance [u^2], >= 0
    p0_d  initial drift-rate variance [u^2/s^2], >= 0
    p0_e  variance of ``e`` at the start of each event [u^2], >= 0
    b0    initial bias estimate [u]
    """

    R: np.ndarray
    q_b: np.ndarray
    q_d: np.ndarray
    q_e: np.ndarray
    p0_b: np.ndarray
    p0_d: np.ndarray
    p0_e: np.ndarray
    b0: np.ndarray


@dataclass(frozen=True)
class FilterRun:
    """Filter outputs, each ``(M, m)`` float64 (sample x channel, ``u`` = channel unit).

    e, b, d                 posterior external effect [u], bias [u], drift rate [u/s]
    var_e, var_b, var_d     their posterior variances [u^2], [u^2], [u^2/s^2]
    cov_bd                  posterior covariance of b and d [u^2/s]
    nu_q, S_q               quiet innovation ``z - b`` (predicted b) [u] and its variance [u^2]
    nu, S                   innovation of the update and its variance; NaN where no update
    """

    e: np.ndarray
    b: np.ndarray
    d: np.ndarray
    var_e: np.ndarray
    var_b: np.ndarray
    var_d: np.ndarray
    cov_bd: np.ndarray
    nu_q: np.ndarray
    S_q: np.ndarray
    nu: np.ndarray
    S: np.ndarray


_OUTPUTS = tuple(f.name for f in fields(FilterRun))
_PARAMS = tuple(f.name for f in fields(FilterParams))


def _validated(
    z: np.ndarray, event: np.ndarray, valid: np.ndarray, dt: float, params: FilterParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, dict[str, np.ndarray]]:
    """Check shapes and values; return C-contiguous float64/bool copies-or-views."""
    z = np.asarray(z)
    if z.ndim != 2:
        raise AnalysisError(
            f"filter input z must be 2-D (samples, channels); found shape {z.shape}; "
            "pass one column per residual channel"
        )
    if not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
        raise AnalysisError(f"filter input z must be numeric; found dtype {z.dtype}")
    M, m = z.shape
    masks = {}
    for name, arr in (("event", event), ("valid", valid)):
        a = np.asarray(arr)
        if a.shape != (M,):
            raise AnalysisError(
                f"filter mask {name!r} must have shape ({M},) to match z {z.shape}; found {a.shape}"
            )
        if a.dtype != np.bool_:
            raise AnalysisError(
                f"filter mask {name!r} must be a bool array; found dtype {a.dtype}; "
                "convert it with an explicit comparison"
            )
        masks[name] = np.ascontiguousarray(a)
    dt_f = float(dt)
    if not (np.isfinite(dt_f) and dt_f > 0.0):
        raise AnalysisError(f"filter sample period dt must be a finite number > 0 s; found {dt}")
    p: dict[str, np.ndarray] = {}
    for name in _PARAMS:
        a = np.asarray(getattr(params, name), dtype=np.float64)
        if a.shape != (m,):
            raise AnalysisError(
                f"filter parameter {name!r} must have shape ({m},), one value per channel of z "
                f"{z.shape}; found {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise AnalysisError(f"filter parameter {name!r} must be finite; found {a.tolist()}")
        if name == "R" and np.any(a <= 0.0):
            bad = np.flatnonzero(a <= 0.0).tolist()
            raise AnalysisError(
                f"filter parameter 'R' must be > 0 (measurement variance); channels {bad} are "
                f"{a[bad].tolist()}; estimate R from a contact-free interval"
            )
        if name != "b0" and name != "R" and np.any(a < 0.0):
            bad = np.flatnonzero(a < 0.0).tolist()
            raise AnalysisError(
                f"filter parameter {name!r} must be >= 0 (a variance or intensity); channels "
                f"{bad} are {a[bad].tolist()}"
            )
        p[name] = np.ascontiguousarray(a)
    zf = np.ascontiguousarray(z, dtype=np.float64)
    return zf, masks["event"], masks["valid"], dt_f, p


def _as_run(out: np.ndarray) -> FilterRun:
    return FilterRun(**{name: out[i] for i, name in enumerate(_OUTPUTS)})


_STATE = ("e", "b", "d", "var_e", "var_b", "pbd", "var_d")  # rows of a kernel state (7, m)


def _initial_state(p: dict[str, np.ndarray]) -> np.ndarray:
    """The state before sample 0: ``x = [0, b0, 0]``, ``P = diag(0, p0_b, p0_d)``."""
    m = p["b0"].size
    state = np.zeros((len(_STATE), m))
    state[1] = p["b0"]
    state[4] = p["p0_b"]
    state[6] = p["p0_d"]
    return state


def _slots(names: Sequence[str]) -> np.ndarray:
    unknown = sorted(set(names) - set(_OUTPUTS))
    if unknown:
        raise AnalysisError(f"unknown filter output(s) {unknown}; outputs are {list(_OUTPUTS)}")
    slots = np.full(len(_OUTPUTS), -1, dtype=np.int64)
    for i, name in enumerate(names):
        slots[_OUTPUTS.index(name)] = i
    return slots


_NO_ROWS = np.empty((0, 0))


def _run(
    zf: np.ndarray,
    ev: np.ndarray,
    va: np.ndarray,
    dt: float,
    p: dict[str, np.ndarray],
    state: np.ndarray,
    k0: int,
    k1: int,
    names: Sequence[str],
    cum: np.ndarray | None = None,
    checkpoints: np.ndarray | None = None,
    blocks: tuple[int, np.ndarray, np.ndarray] | None = None,
    k_first: int = 0,
    prev_event: bool = False,
) -> np.ndarray:
    """Run the kernel over k0..k1-1 from ``state`` (updated in place); outputs ``names``
    (``k_first``, ``prev_event``: the kernel's, for a stretch of the log)."""
    m = zf.shape[1]
    out = np.empty((len(names), k1 - k0, m), dtype=np.float64)
    bn, bsum, bfull = (
        blocks if blocks is not None else (1, np.empty((2, 0, m)), np.empty((2, 0), bool))
    )
    if k1 > k0 and m:
        kernels.filter_steps(
            zf, ev, va, dt, p["R"], p["q_b"], p["q_d"], p["q_e"], p["p0_e"], state, k0, k1,
            out, _slots(names),
            _NO_ROWS.reshape(0, m) if cum is None else cum,
            np.empty((0, len(_STATE), m)) if checkpoints is None else checkpoints,
            CHECKPOINT, bn, bsum, bfull, k_first, prev_event,
        )  # fmt: skip
    return out


def run_filter(
    z: np.ndarray, event: np.ndarray, valid: np.ndarray, dt: float, params: FilterParams
) -> FilterRun:
    """Filter residuals ``z`` (M, m) [u] with the e/b/d model of the module docstring (fast path).

    ``event`` (M,) bool marks samples where a collision event is active, ``valid`` (M,) bool
    samples that may update the filter, ``dt`` the sample period [s]. Compiled with numba
    (``cache=True``): the first call of a fresh install compiles (about a second), later processes
    load the cached machine code.
    """
    zf, ev, va, dt_f, p = _validated(z, event, valid, dt, params)
    out = _run(zf, ev, va, dt_f, p, _initial_state(p), 0, zf.shape[0], _OUTPUTS)
    return _as_run(out)


class _Rows:
    """Every output of some samples, from a run's ``outputs`` (``FilterTrack``, ``RowTrack``)."""

    @property
    def samples(self) -> int:
        raise NotImplementedError

    def outputs(
        self, names: Sequence[str], start: int = 0, stop: int | None = None
    ) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def rows(self, start: int, stop: int) -> FilterRun:
        """Every output of samples start..stop-1 (as :func:`run_filter`'s rows)."""
        return FilterRun(**self.outputs(_OUTPUTS, start, stop))

    def last(self) -> FilterRun:
        """Every output of the last sample, (1, m) each (empty when there are no samples)."""
        M = self.samples
        return self.rows(max(M - 1, 0), M)


@dataclass(frozen=True)
class FilterTrack(_Rows):
    """A filter run kept compact (module docstring): the validated inputs (by reference), the
    state every CHECKPOINT samples, and optionally the cumulative sums of the normalised quiet
    innovation.

    z (M, m) [u], event and valid (M,) bool, dt [s], params: as given to :func:`track_filter`.
    checkpoints: (ceil(M / CHECKPOINT), 7, m), the state before samples 0, CHECKPOINT, ...
    cum: (M + 1, m) ``cum[k] = sum_{i < k} w_i``, ``w = nu_q / sqrt(S_q)`` (0 where the sample
    is not valid or w is not finite), or None when not asked for.
    block, blocks, block_full: with ``block`` n > 0, the sums of the update's normalised
    innovations ``nu / sqrt(S)`` over the M // n whole blocks of n samples, (2, M // n, m), and
    whether each block is whole, (2, M // n) bool: row 0 over the valid samples outside events
    whose innovations are all finite (the others count 0), row 1 with events counted in (the
    kernel's ``blocks``; what the NIS check needs, ftaudit.detect).
    """

    z: np.ndarray
    event: np.ndarray
    valid: np.ndarray
    dt: float
    params: FilterParams
    checkpoints: np.ndarray
    cum: np.ndarray | None
    block: int = 0
    blocks: np.ndarray | None = None
    block_full: np.ndarray | None = None

    @property
    def samples(self) -> int:
        return int(self.z.shape[0])

    def outputs(
        self, names: Sequence[str], start: int = 0, stop: int | None = None
    ) -> dict[str, np.ndarray]:
        """Outputs ``names`` (FilterRun's fields) of samples start..stop-1, each (stop - start,
        m) float64, equal to those of :func:`run_filter` on the same inputs."""
        M = self.samples
        stop = M if stop is None else stop
        if not 0 <= start <= stop <= M:
            raise AnalysisError(f"filter rows {start}..{stop} outside 0..{M}")
        p = {name: getattr(self.params, name) for name in _PARAMS}
        if start == stop:
            return {n: np.empty((0, self.z.shape[1])) for n in names}
        i = start // CHECKPOINT
        state = self.checkpoints[i].copy()
        k0 = i * CHECKPOINT
        out = _run(self.z, self.event, self.valid, self.dt, p, state, k0, stop, names)
        return {n: out[j, start - k0 :] for j, n in enumerate(names)}


class OutputWindow:
    """Outputs ``names`` of a FilterTrack over stretches asked for mostly in time order: made at
    least ``span`` samples at a time and kept until a stretch outside them is asked for (many
    short segments of one region cost one recomputation, not one each)."""

    def __init__(
        self, track: FilterTrack, names: Sequence[str], span: int = 4 * CHECKPOINT
    ) -> None:
        self.track, self.names, self.span = track, tuple(names), span
        self._start = self._stop = 0
        self._out: dict[str, np.ndarray] = {}

    @property
    def samples(self) -> int:
        return self.track.samples

    def get(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """The outputs of samples start..stop-1, as :meth:`FilterTrack.outputs` gives them."""
        if not (self._start <= start and stop <= self._stop):
            self._start = start
            self._stop = max(stop, min(start + self.span, self.track.samples))
            self._out = self.track.outputs(self.names, self._start, self._stop)
        a, b = start - self._start, stop - self._start
        return {name: x[a:b] for name, x in self._out.items()}


def track_filter(
    z: np.ndarray,
    event: np.ndarray,
    valid: np.ndarray,
    dt: float,
    params: FilterParams,
    *,
    cumulative: bool = False,
    block: int = 0,
) -> FilterTrack:
    """Run :func:`run_filter`'s filter and keep a :class:`FilterTrack` instead of every output
    (with ``cumulative``, the cumulative sums of the normalised quiet innovation, (M + 1, m);
    with ``block`` n > 0, the block sums of the update's normalised innovations).
    The validated arrays are kept by reference: do not change z, event or valid afterwards."""
    zf, ev, va, dt_f, p = _validated(z, event, valid, dt, params)
    M, m = zf.shape
    cum = np.empty((M + 1, m)) if cumulative else None
    if cum is not None:
        cum[0] = 0.0
    checkpoints = np.empty((-(-M // CHECKPOINT), len(_STATE), m))
    blocks = None
    if block > 0:
        blocks = (block, np.empty((2, M // block, m)), np.empty((2, M // block), dtype=bool))
    _run(zf, ev, va, dt_f, p, _initial_state(p), 0, M, (), cum, checkpoints, blocks)
    kept = FilterParams(**{name: p[name] for name in _PARAMS})
    if blocks is None:
        return FilterTrack(zf, ev, va, dt_f, kept, checkpoints, cum)
    return FilterTrack(zf, ev, va, dt_f, kept, checkpoints, cum, block, blocks[1], blocks[2])


@dataclass(frozen=True)
class StreamStep:
    """One stretch of a :class:`FilterStream`: the outputs asked for (each (n, m)), the
    cumulative sums of the normalised quiet innovation (n + 1, m; row 0 the sums before the
    stretch) or None, and the NIS block sums of the log's whole blocks that ended in the
    stretch, (2, nb, m) with (2, nb) whether each is whole (FilterTrack's ``blocks`` and
    ``block_full``), from the log's block ``first_block``."""

    outputs: dict[str, np.ndarray]
    cum: np.ndarray | None
    first_block: int
    blocks: np.ndarray
    block_full: np.ndarray


class FilterStream:
    """The filter run over consecutive stretches of one log (time blocks), its state, sums and
    unfinished NIS block carried from one to the next: the numbers of one run over the whole
    log (:func:`run_filter`'s outputs, :func:`track_filter`'s sums), for a log of ``rows``
    samples of which a stretch at a time is in memory. With ``checkpoints``, the state before
    every CHECKPOINT-th sample is kept (``self.checkpoints``, :class:`RowTrack`'s)."""

    def __init__(
        self,
        dt: float,
        params: FilterParams,
        rows: int,
        names: Sequence[str] = (),
        *,
        cumulative: bool = False,
        block: int = 0,
        checkpoints: bool = False,
    ) -> None:
        self.dt, self.params, self.rows, self.names = dt, params, rows, tuple(names)
        self.cumulative, self.block = cumulative, block
        self.k_first = 0
        self.prev_event = False
        self._state: np.ndarray | None = None
        self._cum: np.ndarray | None = None
        self._partial: tuple[np.ndarray, np.ndarray] | None = None  # a block begun before
        # the state before every CHECKPOINT-th sample, as track_filter keeps it
        self.checkpoints: np.ndarray | None = (
            np.empty((-(-rows // CHECKPOINT), len(_STATE), len(params.R))) if checkpoints else None
        )

    def run(self, z: np.ndarray, event: np.ndarray, valid: np.ndarray) -> StreamStep:
        """The log's next stretch: z (n, m), event and valid (n,) bool."""
        zf, ev, va, dt, p = _validated(z, event, valid, self.dt, self.params)
        n, m = zf.shape
        if self.k_first + n > self.rows:
            raise AnalysisError(
                f"filter stretch of {n} samples from {self.k_first} runs past the log's {self.rows}"
            )
        if self._state is None:
            self._state = _initial_state(p)
        cum = None
        if self.cumulative:
            cum = np.empty((n + 1, m))
            cum[0] = 0.0 if self._cum is None else self._cum
        k0, bn = self.k_first, max(self.block, 1)
        b_first = k0 // bn
        nb_log = self.rows // bn if self.block > 0 else 0
        b_last = min((k0 + n - 1) // bn, nb_log - 1) if n else b_first - 1
        nb = max(0, b_last - b_first + 1)
        bsum, bfull = np.zeros((2, nb, m)), np.zeros((2, nb), dtype=bool)
        if nb and self._partial is not None and k0 % bn:
            bsum[:, 0], bfull[:, 0] = self._partial
        blocks = (bn, bsum, bfull) if self.block > 0 else None
        ck = None
        if self.checkpoints is not None:
            c0 = -(-k0 // CHECKPOINT)  # the first checkpoint at or after k0
            ck = self.checkpoints[c0 : -(-(k0 + n) // CHECKPOINT)]
        out = _run(zf, ev, va, dt, p, self._state, 0, n, self.names, cum, ck, blocks, k0,
                   self.prev_event)  # fmt: skip
        end = k0 + n
        done = max(0, min(nb, end // bn - b_first))  # the blocks whose last sample came
        self._partial = (bsum[:, done].copy(), bfull[:, done].copy()) if done < nb else None
        if cum is not None:
            self._cum = cum[-1].copy()
        if n:
            self.prev_event = bool(ev[-1])
        self.k_first = end
        outputs = {name: out[i] for i, name in enumerate(self.names)}
        return StreamStep(outputs, cum, b_first, bsum[:, :done], bfull[:, :done])


class RowTrack(_Rows):
    """A filter run kept as :class:`FilterTrack` keeps one (its checkpoints), whose inputs are
    read by rows when outputs are asked for (``z_rows(lo, hi)``, ``valid_rows(lo, hi)``; the
    event mask (M,) held): a log not held whole. :meth:`outputs` are FilterTrack's."""

    def __init__(
        self,
        z_rows: Callable[[int, int], np.ndarray],
        valid_rows: Callable[[int, int], np.ndarray],
        event: np.ndarray,
        dt: float,
        params: FilterParams,
        checkpoints: np.ndarray,
    ) -> None:
        self.z_rows, self.valid_rows, self.event = z_rows, valid_rows, event
        self.dt, self.params, self.checkpoints = dt, params, checkpoints

    @property
    def samples(self) -> int:
        return int(self.event.shape[0])

    def outputs(
        self, names: Sequence[str], start: int = 0, stop: int | None = None
    ) -> dict[str, np.ndarray]:
        """Outputs ``names`` of samples start..stop-1, run from the checkpoint before start."""
        M = self.samples
        stop = M if stop is None else stop
        if not 0 <= start <= stop <= M:
            raise AnalysisError(f"filter rows {start}..{stop} outside 0..{M}")
        m = len(self.params.R)
        if start == stop:
            return {n: np.empty((0, m)) for n in names}
        i = start // CHECKPOINT
        k0 = i * CHECKPOINT
        ev = np.ascontiguousarray(self.event[k0:stop])
        zf, ev, va, dt, p = _validated(self.z_rows(k0, stop), ev, self.valid_rows(k0, stop),
                                       self.dt, self.params)  # fmt: skip
        state = self.checkpoints[i].copy()
        prev = bool(self.event[k0 - 1]) if k0 else False
        out = _run(zf, ev, va, dt, p, state, 0, stop - k0, names, None, None, None, k0, prev)
        return {n: out[j, start - k0 :] for j, n in enumerate(names)}


def run_filter_reference(
    z: np.ndarray, event: np.ndarray, valid: np.ndarray, dt: float, params: FilterParams
) -> FilterRun:
    """Same filter as :func:`run_filter`, one filterpy ``KalmanFilter`` per channel (slow loop;
    filterpy imported here, when the reference runs: it imports scipy.stats, 0.4 s)."""
    from filterpy.kalman import KalmanFilter

    zf, ev, va, dt_f, p = _validated(z, event, valid, dt, params)
    M, m = zf.shape
    out = np.empty((len(_OUTPUTS), M, m), dtype=np.float64)
    F = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, dt_f], [0.0, 0.0, 1.0]])
    H_quiet = np.array([[1.0, 1.0, 0.0]])
    H_event = np.array([[1.0, 0.0, 0.0]])
    for c in range(m):
        R = float(p["R"][c])
        q_b, q_d, q_e = float(p["q_b"][c]), float(p["q_d"][c]), float(p["q_e"][c])
        Q_quiet = np.zeros((3, 3))
        Q_quiet[1, 1] = q_b * dt_f + q_d * dt_f**3 / 3.0
        Q_quiet[1, 2] = Q_quiet[2, 1] = q_d * dt_f**2 / 2.0
        Q_quiet[2, 2] = q_d * dt_f
        Q_event = Q_quiet.copy()
        Q_event[0, 0] = q_e * dt_f
        kf = KalmanFilter(dim_x=3, dim_z=1)
        for k in range(M):
            if k == 0:
                kf.x = np.array([[0.0], [float(p["b0"][c])], [0.0]])
                kf.P = np.diag([0.0, float(p["p0_b"][c]), float(p["p0_d"][c])])
            else:
                kf.predict(F=F, Q=Q_event if ev[k] else Q_quiet)
            if not ev[k] or k == 0 or not ev[k - 1]:
                kf.x[0, 0] = 0.0
                kf.P[0, :] = 0.0
                kf.P[:, 0] = 0.0
                if ev[k]:
                    kf.P[0, 0] = float(p["p0_e"][c])
            zk = float(zf[k, c])
            xb = float(kf.x[1, 0])
            out[7, k, c] = zk - xb
            out[8, k, c] = kf.P[1, 1] + R
            if not va[k] or not np.isfinite(zk):
                out[9, k, c] = out[10, k, c] = np.nan
            else:
                if ev[k]:
                    kf.update(np.array([[zk - xb]]), R=R + float(kf.P[1, 1]), H=H_event)
                else:
                    kf.update(np.array([[zk]]), R=R, H=H_quiet)
                out[9, k, c] = kf.y[0, 0]
                out[10, k, c] = kf.S[0, 0]
            out[0:3, k, c] = kf.x[:, 0]
            out[3, k, c] = kf.P[0, 0]
            out[4, k, c] = kf.P[1, 1]
            out[5, k, c] = kf.P[2, 2]
            out[6, k, c] = kf.P[1, 2]
    return _as_run(out)
