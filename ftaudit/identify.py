"""Payload identification from the residuals (issue 8, payload mode; DOMAIN.md sections 2-4).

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
   definite (negative mass, triangle inequalities violated), the fit is redone over log-Cholesky
   parameters (every value physically consistent; Rucker and Wensing 2022) with scipy's
   ``least_squares``.
4. Cross-validation: the samples are cut into FOLDS contiguous time blocks; each is predicted
   from a fit on the others, and the held-out residual RMS per channel is given before (offsets
   only) and after (offsets and the payload), beside the channel's noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import least_squares

from ftaudit import dynamics
from ftaudit.errors import AnalysisError

if TYPE_CHECKING:
    from ftaudit.pipeline import Analysis

PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
MAX_SAMPLES = 4000
TRIM_SIGMA = 5.0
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


@dataclass(frozen=True)
class _Rows:
    """The stacked, weighted system of the chosen samples: A x = b, x = [pi, offsets]."""

    Y: np.ndarray  # (K, C, 10) weighted regressor per sample and channel
    r: np.ndarray  # (K, C) weighted residual
    w: np.ndarray  # (C,) weights 1 / sigma (of the first log; each log's rows use its own)
    log: np.ndarray  # (K,) which log a sample comes from (each log has its own offsets)
    n_logs: int


def _rows(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...],
    max_samples: int,
    known: np.ndarray | None = None,
) -> _Rows:
    Ys, rs, logs = [], [], []
    w0 = None
    per_log = max(50, max_samples // len(analyses))
    for i, a in enumerate(analyses):
        res = a.residuals
        valid = np.ones(res.t_ns.size, dtype=bool)
        for name in layouts:
            lay = getattr(res, name)
            if lay is None:
                raise AnalysisError(
                    f"identify: log {a.inputs[0].path if a.inputs else i} has no {name} "
                    "sensors; choose the layouts all logs have"
                )
            valid &= lay.valid & np.isfinite(lay.res).all(axis=1)
        idx = np.flatnonzero(valid)
        if idx.size < 50:
            raise AnalysisError(f"identify: only {idx.size} valid samples; need a longer motion")
        idx = idx[np.linspace(0, idx.size - 1, min(idx.size, per_log)).astype(int)]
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
        if w0 is None:
            w0 = np.concatenate(wl)
    assert w0 is not None
    return _Rows(
        Y=np.concatenate(Ys), r=np.concatenate(rs), w=w0, log=np.concatenate(logs),
        n_logs=len(analyses),
    )  # fmt: skip


@dataclass(frozen=True)
class _Normal:
    """Normal equations of the payload after the offsets are projected out (each log and
    channel centred): ``|A_c pi - b_c|^2 = pi^T G pi - 2 g^T pi + bb``; n rows."""

    G: np.ndarray
    g: np.ndarray
    bb: float
    n: int
    mean_Y: np.ndarray  # (L, C, 10) per log and channel
    mean_r: np.ndarray  # (L, C)


def _normal(rows: _Rows, keep: np.ndarray) -> _Normal:
    C = rows.r.shape[1]
    mean_Y = np.zeros((rows.n_logs, C, 10))
    mean_r = np.zeros((rows.n_logs, C))
    G = np.zeros((10, 10))
    g = np.zeros(10)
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
    """Least squares over log-Cholesky parameters, from a nearby physically consistent start."""
    m0 = max(float(pi_lin[0]), 0.05)
    c0 = np.clip(pi_lin[1:4] / m0, -1.0, 1.0)
    # start: the linear mass and COM with a small solid sphere's inertia, fitted in theta
    start = dynamics.dynamic_parameters(m0, c0, np.eye(3) * 0.4 * m0 * 0.05**2)

    def fit_theta(theta: np.ndarray) -> np.ndarray:
        d: np.ndarray = dynamics.inertia_from_log_cholesky(theta)[0] - start
        return d

    theta0 = least_squares(fit_theta, np.zeros(10), method="lm").x
    M, y, _ = _whitened(ne)

    def fun(theta: np.ndarray) -> np.ndarray:
        return np.asarray(M @ dynamics.inertia_from_log_cholesky(theta)[0] - y)

    def jac(theta: np.ndarray) -> np.ndarray:
        return np.asarray(M @ dynamics.inertia_from_log_cholesky(theta)[1])

    theta = least_squares(fun, theta0, jac=jac, method="trf", max_nfev=500).x
    return dynamics.inertia_from_log_cholesky(theta)[0]


def _fit(rows: _Rows, keep: np.ndarray) -> tuple[np.ndarray, str, _Normal]:
    """pi (10,), the method, and the normal equations of the samples ``keep``."""
    ne = _normal(rows, keep)
    pi = _linear(ne)
    if dynamics.physically_consistent(pi):
        return pi, "weighted linear least squares", ne
    return _consistent_fit(ne, pi), "log-Cholesky least squares (physical consistency)", ne


def _offsets(ne: _Normal, pi: np.ndarray) -> np.ndarray:
    """(L, C) offsets, weighted units: the mean residual the payload does not explain."""
    return np.asarray(ne.mean_r - ne.mean_Y @ pi)


def identify_payload(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MAX_SAMPLES,
    known: np.ndarray | None = None,
) -> PayloadEstimate:
    """The EE payload from one or more analysed logs of the same robot (module docstring).

    ``known``: dynamic parameters (10,), joint frame, of a payload the analyses' model already
    carries (a second pass after re-aligning with the first estimate); the estimate is then
    the whole payload, not the correction.
    """
    if not analyses:
        raise AnalysisError("identify: no log given")
    a = analyses[0]
    if layouts is None:
        layouts = tuple(
            n
            for n in ("joints", "base")
            if all(getattr(x.residuals, n) is not None for x in analyses)
        )
    if not layouts:
        raise AnalysisError("identify: the logs share no sensor layout")
    rows = _rows(analyses, layouts, max_samples, known)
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
    mass, com, inertia = dynamics.payload_in_ee_frame(a.robot, pi)
    com_std = np.sqrt(std[1:4] ** 2 + (com * std[0]) ** 2) / max(abs(mass), 1e-9)
    off = _offsets(ne, pi)[0]
    offsets: dict[str, np.ndarray] = {}  # of the first log, channel units
    start = 0
    for name in layouts:
        m = len(getattr(a.residuals, name).channels)
        offsets[name] = off[start : start + m] / rows.w[start : start + m]
        start += m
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
        checks=_cross_validate(a, rows, keep, layouts),
    )


def _cross_validate(
    a: Analysis, rows: _Rows, keep: np.ndarray, layouts: tuple[str, ...]
) -> tuple[ChannelCheck, ...]:
    """Held-out residual RMS per channel over FOLDS contiguous blocks (module docstring)."""
    K, C = rows.r.shape
    fold = np.minimum((np.arange(K) * FOLDS) // max(K, 1), FOLDS - 1)
    before = np.zeros(C)
    after = np.zeros(C)
    count = 0
    for f in range(FOLDS):
        train, test = keep & (fold != f), keep & (fold == f)
        if train.sum() < 20 or not test.any():
            continue
        pi, _, ne = _fit(rows, train)
        r = rows.r[test]
        before += np.sum((r - ne.mean_r[rows.log[test]]) ** 2, axis=0)  # offsets alone
        pred = np.einsum("kcp,p->kc", rows.Y[test], pi) + _offsets(ne, pi)[rows.log[test]]
        after += np.sum((r - pred) ** 2, axis=0)
        count += int(test.sum())
    if count == 0:
        return ()
    checks = []
    c = 0
    for name in layouts:
        lay = getattr(a.residuals, name)
        sigma = a.events.filters[name].noise.sigma
        for k, (ch, unit) in enumerate(zip(lay.channels, lay.units, strict=True)):
            w = rows.w[c]
            checks.append(
                ChannelCheck(
                    channel=ch,
                    unit=unit,
                    noise=float(sigma[k]),
                    before=float(np.sqrt(before[c] / count) / w),
                    after=float(np.sqrt(after[c] / count) / w),
                )
            )
            c += 1
    return tuple(checks)


def estimate_dict(p: PayloadEstimate) -> dict[str, Any]:
    """The estimate for identify.json (units in the keys; None where not identifiable)."""

    def fl(x: np.ndarray) -> list[float | None]:
        return [float(v) if np.isfinite(v) else None for v in np.ravel(x)]

    return {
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
        "condition_number": p.condition if np.isfinite(p.condition) else None,
        "unidentifiable": list(p.unidentifiable),
        "offsets": {k: fl(v) for k, v in p.offsets.items()},
        "cross_validation": [
            {
                "channel": c.channel,
                "unit": c.unit,
                "noise": c.noise,
                "heldout_rms_before": c.before,
                "heldout_rms_after": c.after,
            }
            for c in p.checks
        ],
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
