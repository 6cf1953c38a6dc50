"""Payload mode of identification: an EE payload's 10 inertial parameters from the residuals
(the whole arm's are ``ftaudit.identify.arm``'s).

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
   ``lstsq.consistent_minimum``).
4. Cross-validation: the samples are cut into FOLDS contiguous time blocks; each is predicted
   from a fit on the others, and the held-out residual RMS per channel is given before (offsets
   only) and after (offsets and the payload), beside the channel's noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit import dynamics
from ftaudit.errors import AnalysisError
from ftaudit.identify.heldout import (
    FOLDS,
    checks_list,
    held_out,
    heldout_no_better,
    segments_list,
)
from ftaudit.identify.lstsq import (
    IDENTIFIABLE_TOL,
    PAYLOAD_SCALE,
    TRIM_SIGMA,
    fit_rows,
    fitted_offsets,
    normal_cost,
    offsets_by_layout,
    shared_layouts,
    whitened_system,
)
from ftaudit.identify.records import (
    PARAMETERS,
    ChannelCheck,
    HeldOut,
    PayloadEstimate,
    Segments,
)
from ftaudit.identify.samples import MAX_SAMPLES, Rows, payload_rows

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis

NO_LOAD_SIGMA = 3.0  # a payload mass below this many standard errors is no load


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
    layouts = shared_layouts(analyses, layouts)
    a = analyses[0]
    rows = payload_rows(analyses, layouts, max_samples, known, segments, contact_free)
    K, C = rows.r.shape
    keep = np.ones(K, dtype=bool)
    pi, method, ne = fit_rows(rows, keep)
    e = rows.r - np.einsum("kcp,p->kc", rows.Y, pi) - fitted_offsets(ne, pi)[rows.log]
    keep = np.abs(e).max(axis=1) <= TRIM_SIGMA * max(float(np.std(e)), 1e-12)
    trimmed = int(K - keep.sum())
    if trimmed:
        pi, method, ne = fit_rows(rows, keep)
    dof = max(ne.n - 10 - rows.n_logs * C, 1)
    s2 = max(normal_cost(ne, pi), 0.0) / dof
    _, _, sv = whitened_system(ne)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    Gs = ne.G * np.outer(PAYLOAD_SCALE, PAYLOAD_SCALE)
    w, V = np.linalg.eigh(Gs)
    null = V[:, w <= IDENTIFIABLE_TOL**2 * max(w.max(), 1e-300)].T
    weak = tuple(PARAMETERS[i] for i in range(10) if null.size and np.abs(null[:, i]).max() > 0.1)
    inv = np.where(w > IDENTIFIABLE_TOL**2 * max(w.max(), 1e-300), 1.0 / np.maximum(w, 1e-300), 0)
    std = np.sqrt(s2 * np.einsum("ij,j,ij->i", V, inv, V)) * PAYLOAD_SCALE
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
    off = fitted_offsets(ne, pi)[0]
    offsets = offsets_by_layout(a, layouts, off, rows.w)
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
    a: Analysis, rows: Rows, keep: np.ndarray, layouts: tuple[str, ...]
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
        pi, _, ne = fit_rows(rows, train)
        r = rows.r[test]
        pred = np.einsum("kcp,p->kc", rows.Y[test], pi) + fitted_offsets(ne, pi)[rows.log[test]]
        tests.append(np.flatnonzero(test))
        eb.append(r - ne.mean_r[rows.log[test]])
        ea.append(r - pred)
    return held_out(a, rows, layouts, tests, eb, ea)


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
        "segments_s": segments_list(p.segments),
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
    return heldout_no_better(
        p.checks, p.samples, "the model without a payload", record, same_ok=True
    )
