"""A persistent external load at the EE, fitted jointly with the sensor biases over the
contact-free samples; separable from the biases only by pose change. Reported, not subtracted."""

from __future__ import annotations

import numpy as np

from ftaudit import dynamics, kernels, model
from ftaudit.detect.filter_noise import mad_sigma
from ftaudit.detect.records import STATIC_LOAD_MAX_WEIGHTS, STATIC_LOAD_MIN_VARIATION, StaticLoad
from ftaudit.numerics import chi2_isf, chi2_ppf
from ftaudit.records import Finding, Severity
from ftaudit.residuals import Layout

STATIC_LOAD_SAMPLES = 2000  # samples of the persistent-load fit
STATIC_LOAD_ALPHA = 1e-6  # false-alarm probability of declaring a persistent load
G0 = 9.80665  # m/s^2


def _unit_load_effects(
    robot: model.RobotModel, q: np.ndarray, names: list[str]
) -> dict[str, np.ndarray]:
    """Residual per unit EE wrench component: {layout: (n, m, 6)} (docs/method.md §3.4 with unit F):
    ``-J^T`` for the joint torques, the transport into the sensor frame for the base."""
    J, p = dynamics.point_jacobians(robot, q, robot.ee_frame, np.zeros(3))
    effects = {
        "joints": -np.transpose(J, (0, 2, 1)),
        "base": dynamics.wrench_transport(p, robot.sensor_pose),
    }
    return {name: effects[name] for name in names}


def _load_regressor(
    layouts: dict[str, Layout], robot: model.RobotModel, q: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The stacked regressor X (n, nb, nb + 6) of one bias per channel and the EE wrench, and
    the residuals z (n, nb), at the samples idx of every layout."""
    names = list(layouts)
    effects = _unit_load_effects(robot, q[idx], names)
    n = idx.size
    nb = sum(len(layouts[k].channels) for k in names)
    blocks_X, blocks_z = [], []
    col = 0
    for name in names:
        m = len(layouts[name].channels)
        bias_cols = np.zeros((n, m, nb))
        bias_cols[:, np.arange(m), col + np.arange(m)] = 1.0
        blocks_X.append(np.concatenate([bias_cols, effects[name]], axis=2))
        blocks_z.append(layouts[name].res[idx])
        col += m
    return np.concatenate(blocks_X, axis=1), np.concatenate(blocks_z, axis=1)


def _trimmed_fit(X: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Trimmed weighted least squares of z on X: (theta, channel weights, rows used), or None
    when fewer than 50 rows stay. Contacts the mask missed are sparse outliers, a persistent
    load is everywhere; weights from each channel's robust post-fit scatter (MAD), rows whose
    weighted residual exceeds the 99.9 % chi-square level left out, four rounds."""
    n, nb = z.shape
    w = np.ones(nb)
    use = np.ones(n, dtype=bool)
    limit = chi2_ppf(0.999, nb)
    for _ in range(4):
        Xw = (X[use] * w[None, :, None]).reshape(int(use.sum()) * nb, -1)
        theta, *_ = np.linalg.lstsq(Xw, (z[use] * w).ravel(), rcond=None)
        r = z - np.einsum("knp,p->kn", X, theta)
        w = 1.0 / np.maximum([mad_sigma(r[use, c]) for c in range(nb)], 1e-12)
        use = np.sum((r * w) ** 2, axis=1) < limit
        if use.sum() < 50:
            return None
    Xw = (X[use] * w[None, :, None]).reshape(int(use.sum()) * nb, -1)
    theta, *_ = np.linalg.lstsq(Xw, (z[use] * w).ravel(), rcond=None)
    return theta, w, use


def static_load(
    layouts: dict[str, Layout], robot: model.RobotModel, q: np.ndarray, quiet: np.ndarray
) -> StaticLoad | None:
    """Fit ``z_c(t) = b_c + (A(q_t) F)_c`` over contact-free samples, all layouts at once.

    A bias does not change with the pose; the residual of a persistent EE wrench F does
    (``A = -J_ee^T`` for the joint torques, the transport into the sensor frame for the base),
    so pose changes make both observable, and only they. Trimmed weighted
    least squares (:func:`_trimmed_fit`) on at most STATIC_LOAD_SAMPLES evenly spaced samples;
    the covariance is widened by the lag-1 autocorrelation rho of the post-fit residual
    (``n / n_eff = (1 + rho) / (1 - rho)``), since drift and model error make neighbouring
    samples alike. The information about F with the biases profiled out (the Schur complement
    S of the weighted normal matrix) against the information without them (G_FF) gives, by the
    generalised eigenproblem ``S u = lambda G_FF u``, the share lambda of each direction's effect
    that changes with the pose: 0 at a single pose, where a wrench and the biases are one.
    Only directions with lambda >= STATIC_LOAD_MIN_VARIATION are estimated and tested.
    """
    ok = quiet.copy()
    for lay in layouts.values():
        ok &= lay.valid
        ok &= kernels.finite_rows(np.ascontiguousarray(lay.res, dtype=np.float64))
    count = int(np.count_nonzero(ok))
    if count < 50:
        return None
    idx = np.flatnonzero(ok)[load_ranks(count)]
    return static_load_at(layouts, robot, q, idx)


def load_ranks(count: int) -> np.ndarray:
    """Which of ``count`` contact-free samples the fit takes (their ranks): at most
    STATIC_LOAD_SAMPLES, evenly spaced."""
    return np.unique(np.linspace(0, count - 1, STATIC_LOAD_SAMPLES).astype(int))


def static_load_at(
    layouts: dict[str, Layout], robot: model.RobotModel, q: np.ndarray, idx: np.ndarray
) -> StaticLoad | None:
    """:func:`static_load` on the samples idx (however they were gathered)."""
    X, z = _load_regressor(layouts, robot, q, idx)
    fitted = _trimmed_fit(X, z)
    if fitted is None:
        return None
    theta, w, use = fitted
    n, nb = int(use.sum()), z.shape[1]
    Xw = (X[use] * w[None, :, None]).reshape(n * nb, -1)
    r = (z[use] - np.einsum("knp,p->kn", X[use], theta)) * w
    rho = float(np.clip(np.mean(r[1:] * r[:-1]) / max(np.mean(r**2), 1e-300), 0.0, 0.99))
    G = Xw.T @ Xw
    Gbb, GbF, GFF = G[:nb, :nb], G[:nb, nb:], G[nb:, nb:]
    S = GFF - GbF.T @ np.linalg.solve(Gbb, GbF)
    # whiten by G_FF = L L^T: M = L^-1 S L^-T has the shares lambda as eigenvalues
    g, U = np.linalg.eigh((GFF + GFF.T) / 2)
    keep = g > 1e-12 * max(float(g.max()), 1e-300)
    Linv = (U[:, keep] / np.sqrt(g[keep])).T  # (k, 6): L^-1 on the range of G_FF
    lam, W = np.linalg.eigh(Linv @ ((S + S.T) / 2) @ Linv.T)
    variation = np.zeros(6)
    variation[6 - lam.size :] = np.clip(lam, 0.0, 1.0)
    ident = lam >= STATIC_LOAD_MIN_VARIATION
    B = Linv.T @ W[:, ident]  # (6, dof): directions in F; B^T S B = diag(lam)
    widen = (1 - rho) / (1 + rho)
    Lt = (U[:, keep] * np.sqrt(g[keep])).T  # L^T on the range: Lt @ B = W[:, ident]
    c = W[:, ident].T @ (Lt @ theta[-6:])  # F's coordinates along B, each with information lam
    F = B @ c  # the identifiable part of the wrench
    info_c = lam[ident] * widen
    stat = float(np.sum(info_c * c**2))
    dof = int(ident.sum())
    gamma = float(chi2_isf(STATIC_LOAD_ALPHA, dof)) if dof else float("inf")
    covF = (B / np.maximum(info_c, 1e-300)) @ B.T
    weight = float(sum(i.mass for i in robot.pin_model.inertias[1:])) * G0
    return StaticLoad(F, covF, stat, gamma, stat > gamma, n, variation, weight)


def load_findings(load: StaticLoad | None) -> list[Finding]:
    """The persistent load when it is reported; else why the log cannot tell one."""
    if load is None:
        return [
            Finding(
                "filter.static_load_unidentifiable",
                Severity.INFO,
                "a persistent EE load is not identifiable from this log: fewer than 50 "
                "contact-free samples fit one load and one bias per channel",
            )
        ]
    f = load.wrench[:3]
    if not load.identifiable:
        return [
            Finding(
                "filter.static_load_unidentifiable",
                Severity.INFO,
                "a persistent EE load is not identifiable from this log: the poses visited change "
                f"its effect on the residuals by at most {100 * float(load.variation.max()):.2g} "
                f"% (at one pose a load and the sensor biases are one); record motion through "
                "several poses to tell an unmodelled payload",
            )
        ]
    if not load.plausible and load.significant:
        return [
            Finding(
                "filter.static_load_implausible",
                Severity.INFO,
                f"a persistent EE load is not identifiable from this log: the fit gives |f| "
                f"{np.linalg.norm(f):.3g} N, more than {STATIC_LOAD_MAX_WEIGHTS:g} x the arm's "
                f"own weight ({load.weight_N:.0f} N; an arm's rated payload is below it): model "
                "error or sensor drift rather than a load",
            )
        ]
    if not load.reported:
        return []
    sd = np.sqrt(np.diag(load.cov)[:3])
    return [
        Finding(
            "filter.static_load",
            Severity.WARNING,
            f"a persistent external load acts at the EE: force [{f[0]:.2f}, {f[1]:.2f}, "
            f"{f[2]:.2f}] N (+- [{sd[0]:.2f}, {sd[1]:.2f}, {sd[2]:.2f}]), |f| "
            f"{np.linalg.norm(f):.2f} N, seen through pose changes (chi2 {load.chi2:.0f} > "
            f"{load.threshold:.0f}); an unmodelled payload? the filter's bias then carries its "
            "pose-dependent part as drift; add it to [robot.payload] and analyse again",
        )
    ]
