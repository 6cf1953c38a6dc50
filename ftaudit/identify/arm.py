"""Full mode of identification: the identifiable (base) inertial parameters of every moving
body.

Every sensor channel is linear in the bodies' dynamic parameters pi (10 per body, joint frame,
pinocchio's order): ``y_k = W_k pi + o + v_k`` with y the measured reading (the residual plus
the analysis model's own prediction, ``W pi_model``), W the stacked regressor
(dynamics.body_regressor) weighted by 1 / sigma_c, o the offsets (projected out as in payload
mode). W has dependent columns whatever the motion (link 1 turns about a fixed axis, a joint
sees only the bodies beyond it, ...): a QR decomposition with column pivoting of W at random
states gives r independent columns B and ``W pi = W_B beta``, ``beta = T pi`` the base
parameters (each an independent parameter plus a fixed combination of the dependent ones;
Gautier 1990, the numerical method). A log then excites a direction of beta when its standard
error there is below the parameters' typical magnitude (EXCITED_STD, column-scaled); the
others stay at the nominal model's value and are named in a warning. The estimate closest to
the nominal model (column-scaled) with those base parameters is the linear one; if a body is
then not physically consistent, the bodies are refitted under the constraint that every body's
pseudo-inertia is positive definite (positive mass, the inertia's triangle inequalities): a
convex problem (the data term on the excited base parameters, a weak pull REGULARISATION
toward the linear estimate elsewhere), solved to its one minimum by a log-det barrier method
(_consistent_minimum), so the result does not depend on where the search started or on
rounding (a log-Cholesky search stopped short of a body on the boundary did, from run to run).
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
from ftaudit.identify.heldout import (
    FOLDS,
    checks_list,
    held_out,
    heldout_no_better,
    segments_list,
)
from ftaudit.identify.lstsq import (
    CONSISTENT_METHOD,
    REGULARISATION,
    TRIM_SIGMA,
    NormalEquations,
    consistent_minimum,
    fitted_offsets,
    normal_cost,
    normal_equations,
    offsets_by_layout,
    shared_layouts,
)
from ftaudit.identify.records import (
    PARAMETERS,
    BaseParameter,
    ChannelCheck,
    HeldOut,
    ModelEstimate,
    Segments,
)
from ftaudit.identify.samples import Rows, motion_samples, sample_seconds

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis

MODEL_MAX_SAMPLES = 20000  # full mode: every sample of a 20 s log (the inertia needs them)


STRUCTURE_STATES = 300


STRUCTURE_TOL = 1e-7  # |R_ii| / |R_00| of the pivoted QR below which a column is dependent


EXCITED_STD = 1.0  # a base direction is excited when its std error < this (column-scaled units)


BODY_SCALE = np.array([1.0, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])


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
    """The base parameters of a robot seen by these layouts (module docstring): pivoted QR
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
) -> tuple[Rows, np.ndarray]:
    """Weighted rows of the full regressor and the measured readings; and (K,) grid indices."""
    from ftaudit import model as _model

    Ys, rs, logs, ts, idxs = [], [], [], [], []
    w0 = None
    for i, a, idx, (q, v, acc) in motion_samples(analyses, layouts, max_samples, contact_free,
                                                 segments):  # fmt: skip
        res = a.residuals
        sigma = {n: a.events.filters[n].noise.sigma for n in layouts}
        W = _weighted_regressor(a.robot, q, v, acc, layouts, sigma)
        pi_model = _model.body_parameters(a.robot).ravel()
        r = np.hstack([getattr(res, n).res[idx] / sigma[n] for n in layouts]) + W @ pi_model
        if "base" in layouts:
            W, r = _without_clock_error(a, idx, layouts, sigma, W, r)
        Ys.append(W)
        rs.append(r)
        logs.append(np.full(idx.size, i))
        ts.append(sample_seconds(a, idx))
        idxs.append(idx)
        if w0 is None:
            w0 = np.concatenate([1.0 / sigma[n] for n in layouts])
    assert w0 is not None
    rows = Rows(Y=np.concatenate(Ys), r=np.concatenate(rs), w=w0, log=np.concatenate(logs),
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
    ne: NormalEquations
    lam: np.ndarray  # (r,) eigenvalues of the column-scaled normal matrix
    V: np.ndarray  # (r, r) its eigenvectors
    excited: np.ndarray  # (r,) bool, per eigen-direction


def _solve(
    rows: Rows,
    keep: np.ndarray,
    st: _Structure,
    pi_nom: np.ndarray,
    consistent: bool = True,
) -> _Solved:
    """Linear estimate of the excited base parameters (the rest at nominal), the closest model
    to the nominal one with them, and the refit under physical consistency if a body is not
    physical."""
    ne = normal_equations(rows, keep)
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
    pi = S * consistent_minimum(H, g, start / S, S)
    return _Solved(st.T @ pi, pi, CONSISTENT_METHOD, ne, lam, V, excited)


def identify_model(
    analyses: Sequence[Analysis],
    layouts: tuple[str, ...] | None = None,
    max_samples: int = MODEL_MAX_SAMPLES,
    nominal: np.ndarray | None = None,
    contact_free: bool = True,
    segments: Segments = None,
) -> ModelEstimate:
    """The base inertial parameters and a physically consistent model of the whole arm from
    one or more analysed logs of the same robot (module docstring; arguments: _estimate).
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

    layouts = shared_layouts(analyses, layouts)
    a = analyses[0]
    pi_nom = (_model.body_parameters(a.robot) if nominal is None else np.asarray(nominal)).ravel()
    sigma = {n: a.events.filters[n].noise.sigma for n in layouts}
    st = structure(a.robot, layouts, sigma)
    rows, _ = _model_rows(analyses, layouts, max_samples, contact_free, segments)
    rows = replace(rows, Y=np.ascontiguousarray(rows.Y[:, :, st.B]))
    K, C = rows.r.shape
    keep = np.ones(K, dtype=bool)
    lin = _solve(rows, keep, st, pi_nom, consistent=False)  # outliers: from the linear fit
    e = rows.r - rows.Y @ lin.beta - fitted_offsets(lin.ne, lin.beta)[rows.log]
    keep = np.abs(e).max(axis=1) <= TRIM_SIGMA * max(float(np.std(e)), 1e-12)
    trimmed = int(K - keep.sum())
    sol = _solve(rows, keep, st, pi_nom)
    r = st.B.size
    dof_fit = max(sol.ne.n - r - rows.n_logs * C, 1)
    s2 = max(normal_cost(sol.ne, sol.beta), 0.0) / dof_fit
    base, condition = _base_parameters(st, sol, s2, _scale(a.robot.dof)[st.B], pi_nom)
    unidentifiable = tuple(st.names[j] for j in range(st.T.shape[1]) if not st.T[:, j].any())
    not_excited = tuple(p.name for p in base if not p.excited)
    checks, heldout = _cross_validate_model(a, rows, keep, layouts, st, pi_nom)
    whole = _whole_log(analyses, layouts, max_samples, st, pi_nom, sol.beta)
    warnings = _warnings(not_excited, r, condition, checks)
    off = fitted_offsets(sol.ne, sol.beta)[0]
    offsets = offsets_by_layout(a, layouts, off, rows.w)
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


def _base_parameters(
    st: _Structure, sol: _Solved, s2: float, SB: np.ndarray, pi_nom: np.ndarray
) -> tuple[tuple[BaseParameter, ...], float]:
    """Each base parameter with its standard error (``s2`` the weighted residual variance,
    ``SB`` the base columns' scales; infinite where a weakly excited direction reaches it) and
    nominal value, and the regressor's condition number."""
    r = st.B.size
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
    return tuple(base), condition


def _warnings(
    not_excited: tuple[str, ...], r: int, condition: float, checks: tuple[ChannelCheck, ...]
) -> list[str]:
    """The estimate's warnings: combinations the logs do not excite, and channels whose
    held-out residual the identified model leaves far above the noise."""
    warnings = []
    if not_excited:
        warnings.append(
            f"the logs do not excite {len(not_excited)} of the {r} identifiable parameter "
            f"combinations ({', '.join(not_excited)}; condition {condition:.3g}): they keep the "
            "given model's values; move every joint through more poses, speeds and accelerations"
        )
    far = [c for c in checks if c.noise > 0 and c.after > UNEXPLAINED_NOISE * c.noise]
    if far:
        c = max(far, key=lambda c: c.after / c.noise)
        warnings.append(
            f"the identified model leaves held-out residuals above {UNEXPLAINED_NOISE:g}x the "
            f"noise on {len(far)} channel(s) (up to {c.after / c.noise:.3g}x on {c.channel}): "
            "rigid-body inertias do not explain these readings (friction, elasticity, a wrong "
            "kinematic model or sensor mapping?)"
        )
    return warnings


def _whole_log(
    analyses: Sequence[Analysis], layouts: tuple[str, ...], max_samples: int, st: _Structure,
    pi_nom: np.ndarray, beta: np.ndarray,
) -> tuple[ChannelCheck, ...]:  # fmt: skip
    """Residual RMS per channel over every valid sample (events included, each model with its
    own offsets): before = the nominal model, after = the identified base parameters."""
    rows, _ = _model_rows(analyses, layouts, max_samples, contact_free=False)
    rows = replace(rows, Y=np.ascontiguousarray(rows.Y[:, :, st.B]))
    ne = normal_equations(rows, np.ones(rows.r.shape[0], dtype=bool))
    beta_nom = st.T @ pi_nom
    eb = rows.r - rows.Y @ beta_nom - fitted_offsets(ne, beta_nom)[rows.log]
    ea = rows.r - rows.Y @ beta - fitted_offsets(ne, beta)[rows.log]
    every = np.arange(rows.r.shape[0])
    checks, _ = held_out(analyses[0], rows, layouts, [every], [eb], [ea])
    return checks


def _cross_validate_model(
    a: Analysis, rows: Rows, keep: np.ndarray, layouts: tuple[str, ...], st: _Structure,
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
        eb.append(r - Y @ beta_nom - fitted_offsets(sol.ne, beta_nom)[lg])
        ea.append(r - Y @ sol.beta - fitted_offsets(sol.ne, sol.beta)[lg])
    return held_out(a, rows, layouts, tests, eb, ea)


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
    worse = heldout_no_better(m.checks, m.samples, "the given one", record)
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
        "segments_s": segments_list(m.segments),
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
