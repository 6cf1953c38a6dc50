"""Identification from the residuals: an EE payload (payload
mode, this docstring) or every link's inertial parameters (full mode, the section "Full mode"
below: base parameters, excitation, physical consistency, cross-validation).

A load rigidly on the end effector adds to the expected joint torques and base wrench a term that
is linear in its 10 dynamic parameters ``pi = [m, m c, I_o]`` (in the frame of the EE's parent
joint, pinocchio's order): ``r_k = Y_k pi + o + v_k``, with ``r`` the residual (measured minus
the model without the load) of each sensor channel, ``Y_k`` the regressor at sample k
(``dynamics.payload_regressor``), ``o`` a constant sensor offset per channel and ``v`` noise of
standard deviation ``sigma_c`` (the filter's long-run noise of that channel). The rows are
weighted by ``1 / sigma_c``, the joint and base layouts stacked.

1. Weighted linear least squares for ``[pi, o]`` on the valid samples (evenly subsampled to at
   most ``max_samples`` grid samples; samples whose weighted residual exceeds TRIM_SIGMA after a
   first fit are dropped once: contacts and glitches). Standard errors from
   ``s^2 (A^T A)^-1``, s the weighted residual's spread.
2. Excitation: the condition number of the column-scaled stacked regressor, and the parameters
   that the data cannot tell apart (right singular vectors of singular values below
   ``IDENTIFIABLE_TOL`` times the largest; e.g. a static log sees only gravity: no inertia).
3. Physical consistency: if the linear estimate has a pseudo-inertia that is not positive
   definite (negative mass, triangle inequalities violated), the fit is redone over the
   consistent bodies (a convex problem: positive definite pseudo-inertia; the barrier method of
   ``_consistent_minimum``, section "Full mode" below).
4. Cross-validation: the samples are cut into FOLDS contiguous time blocks; each is predicted
   from a fit on the others, and the held-out residual RMS per channel is given before (offsets
   only) and after (offsets and the payload), beside the channel's noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit import dynamics
from ftaudit.config import RobotConfig
from ftaudit.errors import AnalysisError, ConfigError

if TYPE_CHECKING:
    from ftaudit.pipeline import Analysis

PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
MAX_SAMPLES = 4000
MODEL_MAX_SAMPLES = 20000  # full mode: every sample of a 20 s log (the inertia needs them)
TRIM_SIGMA = 5.0
NO_LOAD_SIGMA = 3.0  # a payload mass below this many standard errors is no load
IDENTIFIABLE_TOL = 1e-6
FOLDS = 5
# typical magnitudes of the parameters (kg, kg m, kg m^2) for column scaling
_SCALE = np.array([1.0, 0.05, 0.05, 0.05, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class ChannelCheck:
    """Held-out residual RMS of one channel (channel unit), before and after the payload."""

    channel: str
    unit: str
    noise: float
    before: float
    after: float


@dataclass(frozen=True)
class PayloadEstimate:
    """An identified EE payload: mass (kg), COM (m, EE frame), inertia about the COM (kg m^2,
    EE axes), the dynamic parameters in the joint frame with their standard errors, the sensor
    offsets, the excitation check and the cross-validation."""

    mass: float
    mass_std: float
    com: np.ndarray
    com_std: np.ndarray
    inertia: np.ndarray
    pi: np.ndarray
    pi_std: np.ndarray
    method: str
    layouts: tuple[str, ...]
    samples: int
    trimmed: int
    condition: float
    unidentifiable: tuple[str, ...]
    offsets: dict[str, np.ndarray]
    checks: tuple[ChannelCheck, ...]
    segments: Segments = None
    heldout: HeldOut | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Rows:
    """The stacked, weighted system of the chosen samples: A x = b, x = [pi, offsets]."""

    Y: np.ndarray  # (K, C, P) weighted regressor per sample and channel (P = 10 in payload mode)
    r: np.ndarray  # (K, C) weighted residual
    w: np.ndarray  # (C,) weights 1 / sigma (of the first log; each log's rows use its own)
    log: np.ndarray  # (K,) which log a sample comes from (each log has its own offsets)
    n_logs: int
    t_s: np.ndarray  # (K,) time of each sample, s from its log's first grid sample


@dataclass(frozen=True)
class HeldOut:
    """The cross-validation's held-out samples: residuals before/after of every channel in
    units of that channel's noise (each log's own), at their times (s from their log's start)."""

    t_s: np.ndarray  # (N,)
    log: np.ndarray  # (N,)
    before: np.ndarray  # (N, C)
    after: np.ndarray  # (N, C)


Segments = tuple[tuple[float, float], ...] | None
"""Time ranges [start, end) in seconds from a log's first grid sample (the report's time axis),
the same for every log; None: no ranges given."""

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


def _selected_samples(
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


def _rows(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...],
    max_samples: int,
    known: np.ndarray | None = None,
    segments: Segments = None,
    contact_free: bool = False,
) -> _Rows:
    Ys, rs, logs, ts = [], [], [], []
    w0 = None
    per_log = max(MIN_SAMPLES, max_samples // len(analyses))
    for i, a in enumerate(analyses):
        res = a.residuals
        idx = _selected_samples(a, i, layouts, per_log, contact_free, segments)
        v, acc = a.grid.v, a.grid.a
        if v is None or acc is None:
            raise ValueError("identify needs the analyses' velocities: analyze(keep_motion=True)")
        Y_tau, Y_base = dynamics.payload_regressor(a.robot, a.grid.q[idx], v[idx], acc[idx])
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
        ts.append(_seconds(a, idx))
        if w0 is None:
            w0 = np.concatenate(wl)
    assert w0 is not None
    return _Rows(
        Y=np.concatenate(Ys), r=np.concatenate(rs), w=w0, log=np.concatenate(logs),
        n_logs=len(analyses), t_s=np.concatenate(ts),
    )  # fmt: skip


def _seconds(a: Analysis, idx: np.ndarray) -> np.ndarray:
    t = a.residuals.t_ns
    return np.asarray((t[idx] - t[0]) * 1e-9, dtype=float)


@dataclass(frozen=True)
class _Normal:
    """Normal equations of the payload after the offsets are projected out (each log and
    channel centred): ``|A_c pi - b_c|^2 = pi^T G pi - 2 g^T pi + bb``; n rows."""

    G: np.ndarray
    g: np.ndarray
    bb: float
    n: int
    mean_Y: np.ndarray  # (L, C, P) per log and channel
    mean_r: np.ndarray  # (L, C)


def _normal(rows: _Rows, keep: np.ndarray) -> _Normal:
    C, P = rows.r.shape[1], rows.Y.shape[2]
    mean_Y = np.zeros((rows.n_logs, C, P))
    mean_r = np.zeros((rows.n_logs, C))
    G = np.zeros((P, P))
    g = np.zeros(P)
    bb = 0.0
    for i in range(rows.n_logs):
        sel = keep & (rows.log == i)
        if not sel.any():
            continue
        Y, r = rows.Y[sel], rows.r[sel]
        mean_Y[i], mean_r[i] = Y.mean(axis=0), r.mean(axis=0)
        Yc, rc = Y - mean_Y[i], r - mean_r[i]
        G += np.einsum("kcp,kcq->pq", Yc, Yc)
        g += np.einsum("kcp,kc->p", Yc, rc)
        bb += float(np.sum(rc**2))
    return _Normal(G, g, bb, int(keep.sum()) * C, mean_Y, mean_r)


def _cost(ne: _Normal, pi: np.ndarray) -> float:
    return float(pi @ ne.G @ pi - 2 * ne.g @ pi + ne.bb)


def _whitened(ne: _Normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, y with ``|M pi - y|^2 = cost(pi) - const`` on the identifiable subspace, and the
    singular values of the column-scaled system (for the condition number)."""
    Gs = ne.G * np.outer(_SCALE, _SCALE)
    s, V = np.linalg.eigh(Gs)
    s = np.clip(s, 0.0, None)
    ok = s > IDENTIFIABLE_TOL**2 * s.max() if s.max() > 0 else np.zeros(10, dtype=bool)
    M = (np.sqrt(s[ok])[:, None] * V[:, ok].T) / _SCALE  # acts on pi (unscaled)
    y = (V[:, ok].T @ (ne.g * _SCALE)) / np.sqrt(s[ok])
    return M, y, np.sqrt(s[::-1])


def _linear(ne: _Normal) -> np.ndarray:
    M, y, _ = _whitened(ne)
    pi, *_ = np.linalg.lstsq(M * _SCALE, y, rcond=None)
    return np.asarray(pi * _SCALE)


def _consistent_fit(ne: _Normal, pi_lin: np.ndarray) -> np.ndarray:
    """The least-squares payload among physically consistent bodies (the convex problem of
    _consistent_minimum), with a weak pull toward a nearby consistent body for the directions
    the data leave free: the linear mass and COM with a small solid sphere's inertia."""
    m0 = max(float(pi_lin[0]), 0.05)
    c0 = np.clip(pi_lin[1:4] / m0, -1.0, 1.0)
    start = dynamics.dynamic_parameters(m0, c0, np.eye(3) * 0.4 * m0 * 0.05**2) / _SCALE
    H = 2.0 * ne.G * np.outer(_SCALE, _SCALE) + REGULARISATION**2 * np.eye(10)
    g = 2.0 * ne.g * _SCALE + REGULARISATION**2 * start
    return np.asarray(_SCALE * _consistent_minimum(H, g, start, _SCALE))


def _fit(rows: _Rows, keep: np.ndarray) -> tuple[np.ndarray, str, _Normal]:
    """pi (10,), the method, and the normal equations of the samples ``keep``."""
    ne = _normal(rows, keep)
    pi = _linear(ne)
    if dynamics.physically_consistent(pi):
        return pi, "weighted linear least squares", ne
    return _consistent_fit(ne, pi), CONSISTENT_METHOD, ne


def _shared_layouts(
    analyses: Sequence[Analysis], layouts: tuple[str, ...] | None
) -> tuple[str, ...]:
    """The layouts to identify from: those given, else those every log has."""
    if not analyses:
        raise AnalysisError("identify: no log given")
    if layouts is None:
        layouts = tuple(
            n
            for n in ("joints", "base")
            if all(getattr(x.residuals, n) is not None for x in analyses)
        )
    if not layouts:
        raise AnalysisError("identify: the logs share no sensor layout")
    return layouts


def _offsets_by_layout(
    a: Analysis, layouts: tuple[str, ...], off: np.ndarray, w: np.ndarray
) -> dict[str, np.ndarray]:
    """The first log's offsets (weighted units, layouts stacked) per layout, channel units."""
    offsets: dict[str, np.ndarray] = {}
    start = 0
    for name in layouts:
        m = len(getattr(a.residuals, name).channels)
        offsets[name] = off[start : start + m] / w[start : start + m]
        start += m
    return offsets


def _offsets(ne: _Normal, pi: np.ndarray) -> np.ndarray:
    """(L, C) offsets, weighted units: the mean residual the payload does not explain."""
    return np.asarray(ne.mean_r - ne.mean_Y @ pi)


def identify_payload(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MAX_SAMPLES,
    known: np.ndarray | None = None,
    segments: Segments = None,
    contact_free: bool = False,
) -> PayloadEstimate:
    """The EE payload from one or more analysed logs (arguments: _estimate_payload); a system
    singular to rounding is an AnalysisError, not numpy's LinAlgError."""
    try:
        return _estimate_payload(analyses, layouts, max_samples, known, segments, contact_free)
    except np.linalg.LinAlgError as err:
        raise AnalysisError(
            f"identify --payload: the logs' regressor is singular ({err}); record a motion that "
            "moves the load through several poses and accelerations"
        ) from err


def _estimate_payload(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MAX_SAMPLES,
    known: np.ndarray | None = None,
    segments: Segments = None,
    contact_free: bool = False,
) -> PayloadEstimate:
    """The EE payload from one or more analysed logs of the same robot (module docstring).

    ``known``: dynamic parameters (10,), joint frame, of a payload the analyses' model already
    carries (a second pass after re-aligning with the first estimate); the estimate is then
    the whole payload, not the correction. ``segments``: use only samples in these time ranges;
    else ``contact_free``: only samples outside the filter's events (whose model must then
    already carry the load, or the load's own residual raises events).
    """
    layouts = _shared_layouts(analyses, layouts)
    a = analyses[0]
    rows = _rows(analyses, layouts, max_samples, known, segments, contact_free)
    K, C = rows.r.shape
    keep = np.ones(K, dtype=bool)
    pi, method, ne = _fit(rows, keep)
    e = rows.r - np.einsum("kcp,p->kc", rows.Y, pi) - _offsets(ne, pi)[rows.log]
    keep = np.abs(e).max(axis=1) <= TRIM_SIGMA * max(float(np.std(e)), 1e-12)
    trimmed = int(K - keep.sum())
    if trimmed:
        pi, method, ne = _fit(rows, keep)
    dof = max(ne.n - 10 - rows.n_logs * C, 1)
    s2 = max(_cost(ne, pi), 0.0) / dof
    _, _, sv = _whitened(ne)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    Gs = ne.G * np.outer(_SCALE, _SCALE)
    w, V = np.linalg.eigh(Gs)
    null = V[:, w <= IDENTIFIABLE_TOL**2 * max(w.max(), 1e-300)].T
    weak = tuple(PARAMETERS[i] for i in range(10) if null.size and np.abs(null[:, i]).max() > 0.1)
    inv = np.where(w > IDENTIFIABLE_TOL**2 * max(w.max(), 1e-300), 1.0 / np.maximum(w, 1e-300), 0)
    std = np.sqrt(s2 * np.einsum("ij,j,ij->i", V, inv, V)) * _SCALE
    for name in weak:
        std[PARAMETERS.index(name)] = np.inf
    checks, heldout = _cross_validate(a, rows, keep, layouts)
    mass, com, inertia = dynamics.payload_in_ee_frame(a.robot, pi)
    warnings = []
    if weak:
        warnings.append(
            f"the logs do not excite {', '.join(weak)} (condition {condition:.3g}); those values "
            "are not identified: move the load through more poses and accelerations"
        )
    if np.isfinite(std[0]) and mass < NO_LOAD_SIGMA * std[0]:
        warnings.append(
            f"the payload mass {mass:.3g} kg is within {NO_LOAD_SIGMA:g} standard errors "
            f"({std[0]:.2g} kg) of zero: the logs show no load; its COM and inertia mean nothing"
        )
    com_std = np.sqrt(std[1:4] ** 2 + (com * std[0]) ** 2) / max(abs(mass), 1e-9)
    off = _offsets(ne, pi)[0]
    offsets = _offsets_by_layout(a, layouts, off, rows.w)
    return PayloadEstimate(
        mass=mass,
        mass_std=float(std[0]),
        com=com,
        com_std=com_std,
        inertia=inertia,
        pi=pi,
        pi_std=std,
        method=method,
        layouts=layouts,
        samples=int(keep.sum()),
        trimmed=trimmed,
        condition=condition,
        unidentifiable=weak,
        offsets=offsets,
        checks=checks,
        segments=segments,
        heldout=heldout,
        warnings=tuple(warnings),
    )


def _cross_validate(
    a: Analysis, rows: _Rows, keep: np.ndarray, layouts: tuple[str, ...]
) -> tuple[tuple[ChannelCheck, ...], HeldOut | None]:
    """Held-out residuals over FOLDS contiguous blocks (module docstring): before = offsets
    alone, after = offsets and the payload, both fitted on the other blocks."""
    K = rows.r.shape[0]
    fold = np.minimum((np.arange(K) * FOLDS) // max(K, 1), FOLDS - 1)
    tests, eb, ea = [], [], []
    for f in range(FOLDS):
        train, test = keep & (fold != f), keep & (fold == f)
        if train.sum() < 20 or not test.any():
            continue
        pi, _, ne = _fit(rows, train)
        r = rows.r[test]
        pred = np.einsum("kcp,p->kc", rows.Y[test], pi) + _offsets(ne, pi)[rows.log[test]]
        tests.append(np.flatnonzero(test))
        eb.append(r - ne.mean_r[rows.log[test]])
        ea.append(r - pred)
    return _held_out(a, rows, layouts, tests, eb, ea)


def _held_out(
    a: Analysis, rows: _Rows, layouts: tuple[str, ...], tests: list[np.ndarray],
    before: list[np.ndarray], after: list[np.ndarray],
) -> tuple[tuple[ChannelCheck, ...], HeldOut | None]:  # fmt: skip
    """Per channel RMS (channel units, the first log's weights) of the folds' held-out weighted
    residuals, and the residuals themselves."""
    if not tests:
        return (), None
    idx = np.concatenate(tests)
    eb, ea = np.concatenate(before), np.concatenate(after)
    rms_b = np.sqrt(np.mean(eb**2, axis=0)) / rows.w
    rms_a = np.sqrt(np.mean(ea**2, axis=0)) / rows.w
    checks = []
    c = 0
    for name in layouts:
        lay = getattr(a.residuals, name)
        sigma = a.events.filters[name].noise.sigma
        for k, (ch, unit) in enumerate(zip(lay.channels, lay.units, strict=True)):
            checks.append(ChannelCheck(ch, unit, float(sigma[k]), float(rms_b[c]),
                                       float(rms_a[c])))  # fmt: skip
            c += 1
    return tuple(checks), HeldOut(rows.t_s[idx], rows.log[idx], eb, ea)


def checks_list(checks: Sequence[ChannelCheck]) -> list[dict[str, Any]]:
    """The cross-validation for identify.json and summary.json (channel units)."""
    return [
        {
            "channel": c.channel,
            "unit": c.unit,
            "noise": c.noise,
            "heldout_rms_before": c.before,
            "heldout_rms_after": c.after,
        }
        for c in checks
    ]


def _segments_list(segments: Segments) -> list[list[float]] | None:
    return [[s, e] for s, e in segments] if segments else None


def estimate_dict(p: PayloadEstimate) -> dict[str, Any]:
    """The estimate for identify.json (units in the keys; None where not identifiable)."""

    def fl(x: np.ndarray) -> list[float | None]:
        return [float(v) if np.isfinite(v) else None for v in np.ravel(x)]

    return {
        "mode": "payload",
        "mass_kg": p.mass,
        "mass_std_kg": p.mass_std if np.isfinite(p.mass_std) else None,
        "com_m": fl(p.com),
        "com_std_m": fl(p.com_std),
        "inertia_kgm2": [fl(row) for row in p.inertia],
        "dynamic_parameters": {
            "names": list(PARAMETERS),
            "frame": "EE's parent joint",
            "value": fl(p.pi),
            "std": fl(p.pi_std),
        },
        "method": p.method,
        "layouts": list(p.layouts),
        "samples": p.samples,
        "trimmed": p.trimmed,
        "segments_s": _segments_list(p.segments),
        "condition_number": p.condition if np.isfinite(p.condition) else None,
        "unidentifiable": list(p.unidentifiable),
        "warnings": list(p.warnings),
        "offsets": {k: fl(v) for k, v in p.offsets.items()},
        "cross_validation": checks_list(p.checks),
        "folds": FOLDS,
    }


def known_parameters(robot: Any, p: PayloadEstimate) -> np.ndarray:
    """Dynamic parameters (10,), joint frame, of an estimate as the model now carries it."""
    return dynamics.payload_parameters(robot, p.mass, p.com, p.inertia)


def inertia_six(p: PayloadEstimate) -> tuple[float, float, float, float, float, float]:
    """The inertia about the COM as the cell file writes it: ixx, iyy, izz, ixy, ixz, iyz."""
    J = p.inertia
    return (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])


def cell_fragment(p: PayloadEstimate) -> str:
    """A cell-file fragment ([robot.payload]) with the identified payload."""
    inertia = ", ".join(f"{v:.6g}" for v in inertia_six(p))
    com = ", ".join(f"{v:.6g}" for v in p.com)
    return (
        "# identified by ftaudit identify --payload "
        f"({p.method}; {p.samples} samples, layouts {'+'.join(p.layouts)})\n"
        "[robot.payload]\n"
        f"mass = {p.mass:.6g}  # kg, standard error {p.mass_std:.2g}\n"
        f"com = [{com}]  # m, EE frame\n"
        f"inertia = [{inertia}]  # kg m^2 about the COM: ixx, iyy, izz, ixy, ixz, iyz\n"
    )


# ------------------------------------------------------------------------------------------
# Full mode: the identifiable (base) inertial parameters of every moving body
#
# Every sensor channel is linear in the bodies' dynamic parameters pi (10 per body, joint frame,
# pinocchio's order): ``y_k = W_k pi + o + v_k`` with y the measured reading (the residual plus
# the analysis model's own prediction, ``W pi_model``), W the stacked regressor
# (dynamics.body_regressor) weighted by 1 / sigma_c, o the offsets (projected out as in payload
# mode). W has dependent columns whatever the motion (link 1 turns about a fixed axis, a joint
# sees only the bodies beyond it, ...): a QR decomposition with column pivoting of W at random
# states gives r independent columns B and ``W pi = W_B beta``, ``beta = T pi`` the base
# parameters (each an independent parameter plus a fixed combination of the dependent ones;
# Gautier 1990, the numerical method). A log then excites a direction of beta when its standard
# error there is below the parameters' typical magnitude (EXCITED_STD, column-scaled); the
# others stay at the nominal model's value and are named in a warning. The estimate closest to
# the nominal model (column-scaled) with those base parameters is the linear one; if a body is
# then not physically consistent, the bodies are refitted under the constraint that every body's
# pseudo-inertia is positive definite (positive mass, the inertia's triangle inequalities): a
# convex problem (the data term on the excited base parameters, a weak pull REGULARISATION
# toward the linear estimate elsewhere), solved to its one minimum by a log-det barrier method
# (_consistent_minimum), so the result does not depend on where the search started or on
# rounding (a log-Cholesky search stopped short of a body on the boundary did, from run to run).

STRUCTURE_STATES = 300
STRUCTURE_TOL = 1e-7  # |R_ii| / |R_00| of the pivoted QR below which a column is dependent
EXCITED_STD = 1.0  # a base direction is excited when its std error < this (column-scaled units)
REGULARISATION = 1e-2
BODY_SCALE = np.array([1.0, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class BaseParameter:
    """One identifiable combination: ``name`` (an independent parameter, 'link.param') plus
    ``sum(coefficient * parameter)`` of the dependent ones it lumps; value and standard error
    (inf when the logs do not excite it), the nominal model's value; units of ``name``."""

    name: str
    combination: tuple[tuple[str, float], ...]
    value: float
    std: float
    nominal: float
    excited: bool


@dataclass(frozen=True)
class ModelEstimate:
    """An identified arm: per body dynamic parameters (dof, 10) of the physically consistent
    model to write (one of the models with the identified base parameters, the closest to the
    nominal one), the base parameters, the excitation check and the cross-validation."""

    links: tuple[str, ...]
    pi: np.ndarray
    pi_nominal: np.ndarray
    base: tuple[BaseParameter, ...]
    method: str
    layouts: tuple[str, ...]
    samples: int
    trimmed: int
    contact_free: bool
    condition: float
    not_excited: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    offsets: dict[str, np.ndarray]
    checks: tuple[ChannelCheck, ...]
    warnings: tuple[str, ...]
    segments: Segments = None
    heldout: HeldOut | None = None
    whole_log: tuple[ChannelCheck, ...] = ()  # every valid sample, events included


@dataclass(frozen=True)
class _Structure:
    """beta = T pi: B the independent columns, T (r, P) with T[:, B] = I."""

    B: np.ndarray
    T: np.ndarray
    names: tuple[str, ...]  # of the P parameters


def _scale(dof: int) -> np.ndarray:
    return np.tile(BODY_SCALE, dof)


def _weighted_regressor(
    robot: Any, q: np.ndarray, v: np.ndarray, a: np.ndarray, layouts: tuple[str, ...],
    sigma: dict[str, np.ndarray],
) -> np.ndarray:  # fmt: skip
    """(K, C, P) regressor of the layouts' channels, each divided by its sigma."""
    Y_tau, Y_base = dynamics.body_regressor(robot, q, v, a)
    parts = [(Y_tau if n == "joints" else Y_base) / sigma[n][None, :, None] for n in layouts]
    return np.concatenate(parts, axis=1)


def structure(
    robot: Any, layouts: tuple[str, ...], sigma: dict[str, np.ndarray], seed: int = 0
) -> _Structure:
    """The base parameters of a robot seen by these layouts (module section above): pivoted QR
    of the offset-free weighted regressor at STRUCTURE_STATES random states (q uniform within
    the limits, v and a standard normal)."""
    from scipy.linalg import qr

    from ftaudit import model as _model

    rng = np.random.default_rng(seed)
    lo, hi = _model.position_limits(robot)
    lo = np.where(np.isfinite(lo), np.maximum(lo, -np.pi), -np.pi)
    hi = np.where(np.isfinite(hi), np.minimum(hi, np.pi), np.pi)
    n, dof = STRUCTURE_STATES, robot.dof
    q = rng.uniform(lo, hi, (n, dof))
    W = _weighted_regressor(robot, q, rng.normal(size=(n, dof)), rng.normal(size=(n, dof)),
                            layouts, sigma)  # fmt: skip
    W = W - W.mean(axis=0)  # the offsets' columns projected out
    S = _scale(dof)
    Ws = W.reshape(-1, 10 * dof) * S
    _, R, perm = qr(Ws, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > STRUCTURE_TOL * d[0]))
    B, D = perm[:r], perm[r:]
    Ts = np.zeros((r, 10 * dof))
    Ts[:, B] = np.eye(r)
    if D.size:
        Ts[:, D] = np.linalg.solve(R[:r, :r], R[:r, r:])
    T = Ts * S[B][:, None] / S[None, :]  # beta (units of the independent parameter) = T pi
    T[np.abs(T) < 1e-10] = 0.0
    links = _model.body_links(robot)
    names = tuple(f"{link}.{p}" for link in links for p in PARAMETERS)
    order = np.argsort(B)  # base parameters in body order
    return _Structure(B=B[order], T=T[order], names=names)


def _model_rows(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...],
    max_samples: int,
    contact_free: bool,
    segments: Segments = None,
) -> tuple[_Rows, np.ndarray]:
    """Weighted rows of the full regressor and the measured readings; and (K,) grid indices."""
    from ftaudit import model as _model

    Ys, rs, logs, ts, idxs = [], [], [], [], []
    w0 = None
    per_log = max(MIN_SAMPLES, max_samples // len(analyses))
    for i, a in enumerate(analyses):
        res = a.residuals
        idx = _selected_samples(a, i, layouts, per_log, contact_free, segments)
        v, acc = a.grid.v, a.grid.a
        if v is None or acc is None:
            raise ValueError("identify needs the analyses' velocities: analyze(keep_motion=True)")
        sigma = {n: a.events.filters[n].noise.sigma for n in layouts}
        W = _weighted_regressor(a.robot, a.grid.q[idx], v[idx], acc[idx], layouts, sigma)
        pi_model = _model.body_parameters(a.robot).ravel()
        r = np.hstack([getattr(res, n).res[idx] / sigma[n] for n in layouts]) + W @ pi_model
        if "base" in layouts:
            W, r = _without_clock_error(a, idx, layouts, sigma, W, r)
        Ys.append(W)
        rs.append(r)
        logs.append(np.full(idx.size, i))
        ts.append(_seconds(a, idx))
        idxs.append(idx)
        if w0 is None:
            w0 = np.concatenate([1.0 / sigma[n] for n in layouts])
    assert w0 is not None
    rows = _Rows(Y=np.concatenate(Ys), r=np.concatenate(rs), w=w0, log=np.concatenate(logs),
                 n_logs=len(analyses), t_s=np.concatenate(ts))  # fmt: skip
    return rows, np.concatenate(idxs)


CLOCK_WINDOW_S = 0.1  # Savitzky-Golay window of the base readings' time derivative


def _without_clock_error(
    a: Analysis, idx: np.ndarray, layouts: tuple[str, ...], sigma: dict[str, np.ndarray],
    W: np.ndarray, r: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """W and r with the direction of an F/T clock error projected out (Frisch-Waugh).

    A wrong model pulls the F/T clock-offset estimate (tens of ms against a true 2 ms), and a
    clock error eps adds ``eps dy/dt`` to the base readings: a regressor column of its own,
    one per log, made from the measured readings (Savitzky-Golay derivative along the grid,
    CLOCK_WINDOW_S), centred per channel so that it commutes with the offsets' centring. The
    next analysis re-estimates the offset with the identified model."""
    from scipy.signal import savgol_filter

    v, acc = a.grid.v, a.grid.a
    assert v is not None and acc is not None and a.residuals.base is not None
    y = a.residuals.base.res + dynamics.expected_wrenches(a.robot, a.grid.q, v, acc).base
    dt = a.grid.period_ns * 1e-9
    n = round(CLOCK_WINDOW_S / dt) | 1
    if y.shape[0] <= n:
        return W, r
    dy = savgol_filter(np.nan_to_num(y), n, 2, deriv=1, delta=dt, axis=0)
    u = np.zeros_like(r)
    start = sum(
        len(getattr(a.residuals, name).channels) for name in layouts[: layouts.index("base")]
    )
    u[:, start : start + 6] = dy[idx] / sigma["base"]
    u -= u.mean(axis=0)
    uu = float(np.sum(u * u))
    if uu <= 0:
        return W, r
    W = W - u[:, :, None] * (np.einsum("kc,kcp->p", u, W) / uu)[None, None, :]
    r = r - u * (float(np.sum(u * r)) / uu)
    return W, r


@dataclass(frozen=True)
class _Solved:
    beta: np.ndarray  # (r,) base parameters of the written (consistent) model
    pi: np.ndarray  # (P,)
    method: str
    ne: _Normal
    lam: np.ndarray  # (r,) eigenvalues of the column-scaled normal matrix
    V: np.ndarray  # (r, r) its eigenvectors
    excited: np.ndarray  # (r,) bool, per eigen-direction


def _solve(
    rows: _Rows,
    keep: np.ndarray,
    st: _Structure,
    pi_nom: np.ndarray,
    consistent: bool = True,
) -> _Solved:
    """Linear estimate of the excited base parameters (the rest at nominal), the closest model
    to the nominal one with them, and the refit under physical consistency if a body is not
    physical."""
    ne = _normal(rows, keep)
    SB = _scale(pi_nom.size // 10)[st.B]
    Gs = ne.G * np.outer(SB, SB)
    lam, V = np.linalg.eigh(Gs)
    lam = np.clip(lam, 0.0, None)
    excited = lam > 1.0 / EXCITED_STD**2
    beta_nom_s = (st.T @ pi_nom) / SB
    gs = ne.g * SB
    Vo = V[:, excited]
    z = (Vo.T @ (gs - Gs @ beta_nom_s)) / lam[excited]
    beta_s = beta_nom_s + Vo @ z
    S = _scale(pi_nom.size // 10)
    Ts = st.T * S[None, :] / SB[:, None]  # beta_s = Ts pi_s
    corr = Ts.T @ np.linalg.solve(Ts @ Ts.T, beta_s - beta_nom_s)
    pi_lin = pi_nom + S * corr
    bodies = pi_lin.reshape(-1, 10)
    if not consistent or all(dynamics.physically_consistent(b) for b in bodies):
        return _Solved(st.T @ pi_lin, pi_lin, "weighted linear least squares", ne, lam, V, excited)
    L = np.sqrt(lam[excited])[:, None] * Vo.T  # |L (beta_s - beta_lin_s)|^2: the data cost
    A = L @ Ts  # data cost |A x - L beta_s|^2 over x = pi / S, plus the pull toward pi_lin
    H = A.T @ A + REGULARISATION**2 * np.eye(S.size)
    g = A.T @ (L @ beta_s) + REGULARISATION**2 * (pi_lin / S)
    start = np.concatenate([
        b if dynamics.physically_consistent(b) else pi_nom.reshape(-1, 10)[k]
        for k, b in enumerate(bodies)
    ])  # fmt: skip
    pi = S * _consistent_minimum(H, g, start / S, S)
    return _Solved(st.T @ pi, pi, CONSISTENT_METHOD, ne, lam, V, excited)


CONSISTENT_METHOD = "least squares under physical consistency (log-det barrier, Newton)"
NEWTON_STEPS = 100  # at most, per barrier weight
BARRIER_GAP = 1e-6  # duality gap at the end of the barrier method (cost units: chi^2 / 2)
_LENGTH = np.diag([10.0, 10.0, 10.0, 1.0])  # pseudo-inertias in 0.1 m units (entries ~ mass)


_INTERIOR = 1e-13  # smallest / largest eigenvalue of a pseudo-inertia inside the barrier


def _newton_step(
    x: np.ndarray, t: float, H: np.ndarray, g: np.ndarray, P: np.ndarray, Bx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton step, gradient and data gradient of ``t (0.5 x^T H x - g^T x) - log det P(x)``;
    LinAlgError when P or the Hessian is singular to rounding."""
    W = np.einsum("kab,kjbc->kjac", np.linalg.inv(P), Bx)  # P^-1 B_j
    gq = H @ x - g
    grad = t * gq - np.einsum("kjaa->kj", W).ravel()
    hess = t * H
    for k in range(P.shape[0]):
        hess[10 * k : 10 * k + 10, 10 * k : 10 * k + 10] += np.einsum("iab,jba->ij", W[k], W[k])
    dx = -np.linalg.solve(hess, grad)
    if not np.all(np.isfinite(dx)):
        raise np.linalg.LinAlgError("Newton step not finite")
    return dx, grad, gq


def _consistent_minimum(H: np.ndarray, g: np.ndarray, x0: np.ndarray, S: np.ndarray) -> np.ndarray:
    """argmin 0.5 x^T H x - g^T x over bodies with positive definite pseudo-inertias, x the
    dynamic parameters (10 per body) divided by S: the constraint is convex (linear matrix
    inequalities; Wensing et al. 2017), so a log-det barrier method reaches the one minimum
    (Boyd & Vandenberghe, ch. 11) from any consistent start; a body the data push onto the
    boundary stays inside it by the barrier's margin (at BARRIER_GAP)."""
    n_b = x0.size // 10
    basis = np.einsum("ab,jbc,cd->jad", _LENGTH, dynamics.PSEUDO_INERTIA_BASIS, _LENGTH)
    Bx = basis[None, :, :, :] * S.reshape(n_b, 10)[:, :, None, None]  # (n_b, 10, 4, 4)
    x = np.array(x0, dtype=float)
    for k in range(n_b):  # a degenerate or inconsistent start body moved inside: P + d 1
        P = np.einsum("j,jab->ab", x[10 * k : 10 * k + 10], Bx[k])
        ev = np.linalg.eigvalsh(P)
        if ev.min() <= 1e-9 * max(ev.max(), 1e-12):
            shift = np.linalg.lstsq(Bx[k].reshape(10, 16).T, np.eye(4).ravel(), rcond=None)[0]
            x[10 * k : 10 * k + 10] += (max(-ev.min(), 0.0) + 1e-6 * max(ev.max(), 1.0)) * shift

    def pseudo(x: np.ndarray) -> np.ndarray:
        return np.asarray(np.einsum("kj,kjab->kab", x.reshape(n_b, 10), Bx))

    def barrier(x: np.ndarray) -> float:
        P = pseudo(x)
        if not np.all(np.isfinite(P)):
            return np.inf
        ev = np.linalg.eigvalsh(P)
        if np.any(ev[:, 0] <= _INTERIOR * np.abs(ev[:, -1])):
            return np.inf  # outside, or singular to rounding (no finite Newton step there)
        return float(-np.log(ev).sum())

    t = 1.0
    degree = 4.0 * n_b
    while True:
        for _ in range(NEWTON_STEPS):  # Newton on t q(x) + barrier(x)
            try:
                dx, grad, gq = _newton_step(x, t, H, g, pseudo(x), Bx)
            except np.linalg.LinAlgError:
                return x  # the last point inside: consistent, the best one reached
            decrement = float(-grad @ dx)
            if decrement <= 1e-10:
                break
            b0, lin, quad = barrier(x), float(gq @ dx), float(dx @ H @ dx)
            step = 1.0  # backtracking (Armijo); the quadratic's change exact, not a difference
            while step >= 1e-12:
                change = t * (step * lin + 0.5 * step**2 * quad) + barrier(x + step * dx) - b0
                if change <= -0.25 * step * decrement:
                    break
                step *= 0.5
            if step < 1e-12:
                break  # no decrease left at this precision
            x = x + step * dx
        if degree / t <= BARRIER_GAP:
            return x
        t *= 10.0


def identify_model(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MODEL_MAX_SAMPLES,
    nominal: np.ndarray | None = None,
    contact_free: bool = True,
    segments: Segments = None,
) -> ModelEstimate:
    """The base inertial parameters and a physically consistent model of the whole arm from
    one or more analysed logs of the same robot (section comment above; arguments: _estimate).
    A system singular to rounding is an AnalysisError, not numpy's LinAlgError."""
    try:
        return _estimate(analyses, layouts, max_samples, nominal, contact_free, segments)
    except np.linalg.LinAlgError as err:
        raise AnalysisError(
            f"identify: the logs' regressor is singular ({err}): they do not excite the model's "
            "parameters; record a motion that moves every joint through its range at several "
            "speeds and accelerations"
        ) from err


def _estimate(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MODEL_MAX_SAMPLES,
    nominal: np.ndarray | None = None,
    contact_free: bool = True,
    segments: Segments = None,
) -> ModelEstimate:
    """identify_model's estimate.

    ``nominal`` (dof, 10): the model the result is compared with and falls back to where the
    logs do not excite it (default: the analyses' model). ``contact_free``: use only samples
    outside the filter's event mask. ``segments``: use only samples in these time ranges
    (instead of the event mask).
    """
    from ftaudit import model as _model

    layouts = _shared_layouts(analyses, layouts)
    a = analyses[0]
    pi_nom = (_model.body_parameters(a.robot) if nominal is None else np.asarray(nominal)).ravel()
    sigma = {n: a.events.filters[n].noise.sigma for n in layouts}
    st = structure(a.robot, layouts, sigma)
    rows, _ = _model_rows(analyses, layouts, max_samples, contact_free, segments)
    rows = replace(rows, Y=np.ascontiguousarray(rows.Y[:, :, st.B]))
    K, C = rows.r.shape
    keep = np.ones(K, dtype=bool)
    lin = _solve(rows, keep, st, pi_nom, consistent=False)  # outliers: from the linear fit
    e = rows.r - rows.Y @ lin.beta - _offsets(lin.ne, lin.beta)[rows.log]
    keep = np.abs(e).max(axis=1) <= TRIM_SIGMA * max(float(np.std(e)), 1e-12)
    trimmed = int(K - keep.sum())
    sol = _solve(rows, keep, st, pi_nom)
    r = st.B.size
    dof_fit = max(sol.ne.n - r - rows.n_logs * C, 1)
    s2 = max(_cost(sol.ne, sol.beta), 0.0) / dof_fit
    SB = _scale(a.robot.dof)[st.B]
    lam, V, ex = sol.lam, sol.V, sol.excited
    condition = float(np.sqrt(lam.max() / lam.min())) if lam.min() > 0 else float("inf")
    inv = np.where(ex, 1.0 / np.maximum(lam, 1e-300), 0.0)
    std = np.sqrt(s2 * np.einsum("ij,j,ij->i", V, inv, V)) * SB
    weak_dirs = V[:, ~ex]
    weak = np.zeros(r, dtype=bool)
    if weak_dirs.size:
        weak = np.abs(weak_dirs).max(axis=1) > 0.1
    std[weak] = np.inf
    beta_nom = st.T @ pi_nom
    base = []
    for i in range(r):
        b = int(st.B[i])
        combo = tuple((st.names[j], float(st.T[i, j])) for j in np.flatnonzero(st.T[i]) if j != b)
        base.append(BaseParameter(st.names[b], combo, float(sol.beta[i]), float(std[i]),
                                  float(beta_nom[i]), not bool(weak[i])))  # fmt: skip
    unidentifiable = tuple(st.names[j] for j in range(st.T.shape[1]) if not st.T[:, j].any())
    not_excited = tuple(p.name for p in base if not p.excited)
    warnings = []
    if not_excited:
        warnings.append(
            f"the logs do not excite {len(not_excited)} of the {r} identifiable parameter "
            f"combinations ({', '.join(not_excited)}; condition {condition:.3g}): they keep the "
            "given model's values; move every joint through more poses, speeds and accelerations"
        )
    checks, heldout = _cross_validate_model(a, rows, keep, layouts, st, pi_nom)
    whole = _whole_log(analyses, layouts, max_samples, st, pi_nom, sol.beta)
    far = [c for c in checks if c.noise > 0 and c.after > UNEXPLAINED_NOISE * c.noise]
    if far:
        c = max(far, key=lambda c: c.after / c.noise)
        warnings.append(
            f"the identified model leaves held-out residuals above {UNEXPLAINED_NOISE:g}x the "
            f"noise on {len(far)} channel(s) (up to {c.after / c.noise:.3g}x on {c.channel}): "
            "rigid-body inertias do not explain these readings (friction, elasticity, a wrong "
            "kinematic model or sensor mapping?)"
        )
    off = _offsets(sol.ne, sol.beta)[0]
    offsets = _offsets_by_layout(a, layouts, off, rows.w)
    return ModelEstimate(
        links=_model.body_links(a.robot),
        pi=sol.pi.reshape(-1, 10),
        pi_nominal=pi_nom.reshape(-1, 10),
        base=tuple(base),
        method=sol.method,
        layouts=layouts,
        samples=int(keep.sum()),
        trimmed=trimmed,
        contact_free=contact_free,
        condition=condition,
        not_excited=not_excited,
        unidentifiable=unidentifiable,
        offsets=offsets,
        checks=checks,
        warnings=tuple(warnings),
        segments=segments,
        heldout=heldout,
        whole_log=whole,
    )


def _whole_log(
    analyses: Sequence[Analysis], layouts: tuple[str, ...], max_samples: int, st: _Structure,
    pi_nom: np.ndarray, beta: np.ndarray,
) -> tuple[ChannelCheck, ...]:  # fmt: skip
    """Residual RMS per channel over every valid sample (events included, each model with its
    own offsets): before = the nominal model, after = the identified base parameters."""
    rows, _ = _model_rows(analyses, layouts, max_samples, contact_free=False)
    rows = replace(rows, Y=np.ascontiguousarray(rows.Y[:, :, st.B]))
    ne = _normal(rows, np.ones(rows.r.shape[0], dtype=bool))
    beta_nom = st.T @ pi_nom
    eb = rows.r - rows.Y @ beta_nom - _offsets(ne, beta_nom)[rows.log]
    ea = rows.r - rows.Y @ beta - _offsets(ne, beta)[rows.log]
    every = np.arange(rows.r.shape[0])
    checks, _ = _held_out(analyses[0], rows, layouts, [every], [eb], [ea])
    return checks


def _cross_validate_model(
    a: Analysis, rows: _Rows, keep: np.ndarray, layouts: tuple[str, ...], st: _Structure,
    pi_nom: np.ndarray,
) -> tuple[tuple[ChannelCheck, ...], HeldOut | None]:  # fmt: skip
    """Held-out residuals over FOLDS contiguous blocks: before = the nominal model with offsets
    fitted on the other blocks, after = the model identified on them (the same method)."""
    K = rows.r.shape[0]
    fold = np.minimum((np.arange(K) * FOLDS) // max(K, 1), FOLDS - 1)
    beta_nom = st.T @ pi_nom
    tests, eb, ea = [], [], []
    for f in range(FOLDS):
        train, test = keep & (fold != f), keep & (fold == f)
        if train.sum() < 20 or not test.any():
            continue
        sol = _solve(rows, train, st, pi_nom)
        r, Y, lg = rows.r[test], rows.Y[test], rows.log[test]
        tests.append(np.flatnonzero(test))
        eb.append(r - Y @ beta_nom - _offsets(sol.ne, beta_nom)[lg])
        ea.append(r - Y @ sol.beta - _offsets(sol.ne, sol.beta)[lg])
    return _held_out(a, rows, layouts, tests, eb, ea)


UNEXPLAINED_NOISE = 3.0  # held-out RMS / noise above which the model is said not to explain
MIN_EXCITED_SHARE = 0.25  # of the identifiable combinations, for a model to be written
WORSE_TOLERANCE = 1.1  # a channel's whole-log RMS may not rise above this times the given one's


def refusal(m: ModelEstimate) -> str | None:
    """Why the estimate must not be written (one line: what was found, what motion to record),
    or None: the logs excite at least MIN_EXCITED_SHARE of the combinations, the held-out fit
    (sum over channels of (RMS / noise)^2) improves on the given model's, and no channel's
    residual over the whole log rises above WORSE_TOLERANCE times the given model's (and by
    more than its noise)."""
    n, excited = len(m.base), len(m.base) - len(m.not_excited)
    record = (
        "record a motion that moves every joint through its range at several speeds and "
        "accelerations"
    )
    if n == 0 or excited < MIN_EXCITED_SHARE * n:
        names = ", ".join(m.not_excited)
        return (
            f"the logs excite {excited} of the {n} identifiable parameter combinations (condition "
            f"{m.condition:.3g}; at least {MIN_EXCITED_SHARE:.0%} needed); not excited: {names}; "
            f"{record}"
        )
    worse = _heldout_no_better(m.checks, m.samples, "the given one", record)
    if worse:
        return worse
    for c in m.whole_log:
        if c.after > WORSE_TOLERANCE * c.before and c.after - c.before > c.noise:
            return (
                f"the identified model raises {c.channel}'s residual RMS over the whole log from "
                f"{c.before:.4g} to {c.after:.4g} {c.unit} (noise {c.noise:.2g}): it fits only "
                f"the samples it was given; {record}"
            )
    return None


# a payload's held-out fit the same to rounding: at rest its weight is constant, and the fit's
# RMS is about each channel's mean, so it neither helps nor hurts there
HELDOUT_SAME = 1e-6


def _heldout_no_better(
    checks: Sequence[ChannelCheck], samples: int, given: str, record: str, same_ok: bool = False
) -> str | None:
    """Why the held-out fit (sum over channels of (RMS / noise)^2) is no better than before
    (``same_ok``: the same fit to rounding is accepted)."""
    if not checks:
        return f"too few samples for the cross-validation ({samples}); {record}"
    before = sum((c.before / c.noise) ** 2 for c in checks if c.noise > 0)
    after = sum((c.after / c.noise) ** 2 for c in checks if c.noise > 0)
    if after < before or (same_ok and after <= before * (1 + HELDOUT_SAME)):
        return None
    return (
        f"the identified model does not predict the held-out samples better than {given} (sum "
        f"of (RMS / noise)^2 over the channels {before:.4g} -> {after:.4g}); keep {given}, or "
        f"{record}"
    )


def payload_refusal(p: PayloadEstimate) -> str | None:
    """Why the payload estimate must not be written (one line), or None: its mass is excited
    and the held-out fit improves on the model without it (or stays the same to rounding: at
    rest)."""
    record = "record a motion that moves the load through several poses and accelerations"
    if "m" in p.unidentifiable:
        return (
            f"the logs do not excite the payload's mass (condition {p.condition:.3g}; not "
            f"excited: {', '.join(p.unidentifiable)}); {record}"
        )
    return _heldout_no_better(
        p.checks, p.samples, "the model without a payload", record, same_ok=True
    )


def model_dict(m: ModelEstimate) -> dict[str, Any]:
    """The full-mode estimate for identify.json (units: kg, kg m, kg m^2; None = not identified)."""

    def num(x: float) -> float | None:
        return float(x) if np.isfinite(x) else None

    bodies = []
    for link, p, p0 in zip(m.links, m.pi, m.pi_nominal, strict=True):
        mass, com, inertia = dynamics.body_from_parameters(p)
        bodies.append({
            "link": link,
            "mass_kg": mass,
            "com_m": com.tolist(),
            "inertia_about_com_kgm2": inertia.tolist(),
            "dynamic_parameters": p.tolist(),
            "nominal_dynamic_parameters": p0.tolist(),
        })  # fmt: skip
    return {
        "mode": "model",
        "method": m.method,
        "layouts": list(m.layouts),
        "samples": m.samples,
        "trimmed": m.trimmed,
        "contact_free_samples_only": m.contact_free,
        "segments_s": _segments_list(m.segments),
        "condition_number": num(m.condition),
        "parameter_order": list(PARAMETERS),
        "parameter_frame": "each body's joint frame (= its URDF link frame), I about the origin",
        "base_parameters": [
            {
                "name": b.name,
                "plus": [{"parameter": n, "coefficient": c} for n, c in b.combination],
                "value": b.value,
                "std": num(b.std),
                "nominal": b.nominal,
                "excited": b.excited,
            }
            for b in m.base
        ],
        "not_excited": list(m.not_excited),
        "unidentifiable": list(m.unidentifiable),
        "bodies": bodies,
        "offsets": {k: [float(x) for x in v] for k, v in m.offsets.items()},
        "cross_validation": checks_list(m.checks),
        "folds": FOLDS,
        "whole_log": checks_list(m.whole_log),
        "warnings": list(m.warnings),
    }


def model_note(m: ModelEstimate, inputs: Sequence[str]) -> str:
    """The comment at the top of the identified URDF: how it was made, what it is not."""
    return (
        f"Link inertias identified by ftaudit identify from {', '.join(inputs)}\n"
        f"({m.method}; layouts {'+'.join(m.layouts)}; {m.samples} contact-free samples; "
        f"{len(m.base)} identifiable parameter combinations, {len(m.not_excited)} of them not "
        "excited by the logs and kept at the given model's values).\n"
        "Only the base parameter combinations are identified: each body here is one physically "
        "consistent choice among those with the same combinations (the closest to the given "
        "model), not a measurement of that link alone. identify.json lists the combinations."
    )


def model_fragment(m: ModelEstimate, urdf_name: str, ee_frame: str) -> str:
    """A cell-file fragment ([robot]) pointing at the identified URDF (path relative to it)."""
    return (
        f"# identified by ftaudit identify ({m.method}; {m.samples} samples, layouts "
        f"{'+'.join(m.layouts)}); any payload is inside the URDF's last body\n"
        "[robot]\n"
        f'urdf = "{urdf_name}"\n'
        f'ee_frame = "{ee_frame}"\n'
    )


def robot_from_fragment(given: RobotConfig, fragment: RobotConfig, where: Path) -> RobotConfig:
    """The robot configuration of ``analyze --model``: the model source of a model.toml (what
    model_fragment wrote: an identified URDF; or a built-in name or DH table put there by hand)
    replaces the given one, with the fragment's payload (none: an identified URDF holds it); the
    EE frame, locked joints and joint map given are kept."""
    if fragment.name is None and fragment.urdf is None and fragment.dh is None:
        raise ConfigError(
            f"{where} names no robot model ([robot] urdf, name or dh); write it again with "
            "'ftaudit identify', or give a model there"
        )
    return replace(
        given,
        name=fragment.name,
        urdf=fragment.urdf,
        dh=fragment.dh,
        from_log=False,
        payload=fragment.payload,
        ee_frame=given.ee_frame or fragment.ee_frame,
    )
