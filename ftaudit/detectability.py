"""The smallest force a detector sees: the noncentrality a detection probability needs, the
filter's bias time constant and the window terms of a sustained force, and the minimum
detectable force of a layout (docs/method.md).

Minimum detectable force (the worst direction) from the same GLR as the detector
(ftaudit.detect): residual per newton H, white noise sigma per channel (as the filter sees it),
the bias filter's absorption of a step (time constant tau_b), the alarm level gamma of each
window and the detection probability P_D:
``F_min = min_w sqrt(lambda0(gamma_w, m, P_D) / (n_w lambda_min(I)))`` with the information
``I = sum_c a_c^2 h_c h_c^T / sigma_c^2``, over the windows no longer than the assumed contact
duration ``window_s``, where h_c is row c of H and ``a_c = tau_c / T (1 - exp(-T / tau_c))``,
T = n_w dt; with the detector's measured window covariance and local noise scale, the
normalised shift is whitened by the window's ``W_n`` before the information is formed
(:func:`worst_direction_mdf`).

ISO/TS 15066:2016 Table A.2 gives permissible forces per body region; a layout meets a region's
limit at a pose when its minimum detectable force there is below it.
"""

from __future__ import annotations

import functools
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field

import numpy as np

from ftaudit import detect, dynamics, model
from ftaudit.numerics import brentq, ncx2_sf
from ftaudit.observability import force_transport, sample_poses
from ftaudit.verdicts import NOT_ASSESSABLE


@functools.lru_cache(maxsize=256)
def noncentrality(gamma: float, m: int, p_detect: float) -> float:
    """lambda0: the noncentrality at which P(chi2_m(lambda) > gamma) = p_detect (cached: the
    same few thresholds are asked for at every pose and noise level)."""

    def f(lam: float) -> float:
        return ncx2_sf(gamma, m, lam) - p_detect

    hi = 1.0
    while f(hi) < 0:
        hi *= 2
    return brentq(f, 0.0 if f(1e-12) < 0 else 1e-12, hi)


def bias_time_constant(R: np.ndarray, q_b: np.ndarray, dt: float) -> np.ndarray:
    """Time constant (s) with which the steady-state bias filter absorbs a step, per channel.

    For a random walk of intensity q_b seen in white noise of variance R the steady-state gain
    is ``K = (-q dt + sqrt(q^2 dt^2 + 4 q dt R)) / (2 R)`` (scalar Riccati fixed point); a step
    decays from the innovation as ``(1 - K)^k``, i.e. with ``tau = -dt / ln(1 - K)``.
    """
    qd = np.asarray(q_b * dt, dtype=float)
    # the same root as 2 q dt / (q dt + sqrt(...)): in [0, 1] without cancellation
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(qd > 0, 2 * qd / (qd + np.sqrt(qd**2 + 4 * qd * R)), 0.0)
        return np.where(K > 0, -dt / np.log1p(-np.minimum(K, 1.0)), np.inf)


def window_terms(
    windows: tuple[int, ...],
    gamma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    m: int,
    p_detect: float,
    duration_s: float,
) -> Iterator[tuple[int, np.ndarray, float]]:
    """For each window (n samples) not longer than the contact: n, the bias absorption factor
    per channel ``a_c = tau_c / T (1 - exp(-T / tau_c))`` (T = n dt; 1 without absorption), and
    lambda0, the noncentrality that reaches p_detect at that window's alarm level."""
    for i, n in enumerate(windows):
        T = n * dt
        if T > duration_s + 1e-12:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(np.isfinite(tau_b), tau_b / T * -np.expm1(-T / tau_b), 1.0)
        yield n, a, noncentrality(float(gamma[i]), m, p_detect)


def force_detectability(
    H_dir: np.ndarray,
    sigma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    windows: tuple[int, ...],
    gamma: np.ndarray,
    p_detect: float,
    duration_s: float,
    whiten: np.ndarray | None = None,
) -> np.ndarray:
    """Smallest constant force (N) in a given direction that a detector sees with p_detect.

    H_dir: (N, m) residual per newton (``H u``); sigma: (m,) white noise, or (N, m) per sample
    (the noise's local scale); tau_b: (m,) bias time constant (s). A step of force F lasting at
    least the window leaves in the quiet innovation ``F (H u)_c exp(-t / tau_c)`` (the bias
    filter absorbs it), whose window mean over n samples is attenuated by
    ``a_c = tau_c / T (1 - exp(-T / tau_c))``, T = n dt. The GLR's noncentrality is
    ``n F^2 sum_c (a_c (H u)_c / sigma_c)^2``; detection needs ``lambda0(gamma_w, m, P_D)``.
    The result is the minimum over the windows not longer than the contact. (N,) N, inf where
    the direction is unseen. With ``whiten`` (W, m, m), the whiteners W_n of the window sums'
    covariance that the detector tests with (:class:`WindowCovariance`), the noncentrality is
    ``n F^2 |W_n (a H u / sigma)|^2`` (correlated innovations; the identity gives the above);
    (N, W, m, m): each sample's own (the covariance along the pose).
    """
    best = np.full(H_dir.shape[0], np.inf)
    m = sigma.shape[-1]
    for n, a, lam0 in window_terms(windows, gamma, tau_b, dt, m, p_detect, duration_s):
        mu = a * H_dir / sigma
        if whiten is not None and whiten.ndim == 4:
            mu = np.einsum("nij,nj->ni", whiten[:, windows.index(n)], mu)
        elif whiten is not None:
            mu = mu @ whiten[windows.index(n)].T
        g = n * np.sum(mu**2, axis=1)
        with np.errstate(divide="ignore"):
            f = np.where(g > 0, np.sqrt(lam0 / np.maximum(g, 1e-300)), np.inf)
        best = np.minimum(best, f)
    return best


ISO_TS_15066: tuple[tuple[str, float, float | None], ...] = (
    # region, quasi-static limit (N), transient limit (N; None: no transient contact allowed)
    ("skull/forehead", 130.0, None),
    ("face", 65.0, None),
    ("neck", 150.0, 300.0),
    ("back/shoulders", 210.0, 420.0),
    ("chest", 140.0, 280.0),
    ("abdomen", 110.0, 220.0),
    ("pelvis", 180.0, 360.0),
    ("upper arm/elbow", 150.0, 300.0),
    ("lower arm/wrist", 160.0, 320.0),
    ("hand/fingers", 140.0, 280.0),
    ("thigh/knee", 220.0, 440.0),
    ("lower leg", 130.0, 260.0),
)


@dataclass(frozen=True)
class Detectability:
    """Minimum detectable force per layout at the sampled poses: at the EE in the worst
    direction (``mdf``) and along each world axis (``ee_axes``), and at the middle of each link
    in its worst direction (``links``). N; inf where a direction is blind."""

    idx: np.ndarray
    mdf: dict[str, np.ndarray]  # layout -> (P,)
    window_s: float
    detection_probability: float
    ee_axes: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # layout->axis->(P,)
    links: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # link->layout->(P,)


def worst_direction_mdf(
    H: np.ndarray,
    sigma: np.ndarray,
    tau_b: np.ndarray,
    dt: float,
    windows: tuple[int, ...],
    gamma: np.ndarray,
    p_detect: float,
    duration_s: float,
    whiten: np.ndarray | None = None,
) -> np.ndarray:
    """Minimum detectable force (N) in the worst direction: (P, m, 3) H -> (P,).

    The detector's GLR noncentrality for a force F along unit u is ``n F^2 u^T I u`` with the
    information ``I = sum_c a_c^2 h_c h_c^T / sigma_c^2`` (see the module docstring); the worst u
    is the eigenvector of the smallest eigenvalue of I, inf where I is singular (a blind
    direction). sigma: (m,), or (P, m) per pose (the noise's local scale). With ``whiten`` (W,
    m, m), the detector's whiteners of its window sums (``detect.WindowCovariance``), ``I = (W_n
    A H)^T (W_n A H)``: the covariance it tests with; (P, W, m, m): each pose's own.
    """
    best = np.full(H.shape[0], np.inf)
    m = sigma.shape[-1]
    terms = window_terms(windows, gamma, tau_b, dt, m, p_detect, duration_s)
    for n, a, lam0 in terms:
        Hn = H * np.broadcast_to(a / sigma, (H.shape[0], m))[:, :, None]
        if whiten is not None and whiten.ndim == 4:
            Hn = np.einsum("kij,kjc->kic", whiten[:, windows.index(n)], Hn)
        elif whiten is not None:
            Hn = np.einsum("ij,kjc->kic", whiten[windows.index(n)], Hn)
        lam = np.linalg.eigvalsh(np.einsum("kmi,kmj->kij", Hn, Hn) * n)
        ev, scale = lam[:, 0], lam[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(ev > 1e-12 * scale, np.sqrt(lam0 / np.maximum(ev, 1e-300)), np.inf)
        best = np.minimum(best, f)
    return best


def _maps(
    robot: model.RobotModel, q: np.ndarray, idx: np.ndarray, frame: str, point: np.ndarray
) -> dict[str, np.ndarray]:
    """Residual per newton of a force at ``point`` on ``frame``, (P, m, 3) per layout."""
    J, p = dynamics.point_jacobians(robot, q[idx], frame, point)
    return {
        "joints": -np.transpose(J[:, :3, :], (0, 2, 1)),
        "base": force_transport(p, robot.sensor_pose),
    }


def _ee_maps(robot: model.RobotModel, q: np.ndarray, idx: np.ndarray) -> dict[str, np.ndarray]:
    return _maps(robot, q, idx, robot.ee_frame, np.zeros(3))


def _local_sigma(
    ev: detect.EventAnalysis, name: str, idx: np.ndarray, sigma: np.ndarray
) -> np.ndarray:
    """The noise the detector divided the innovations by at the samples idx: sigma times the
    local scale (detect.EventAnalysis.scale), (P, m); sigma itself without one."""
    rho = _local_scale(ev, name, idx)
    return sigma if rho is None else np.asarray(sigma[None, :] * rho)


def _local_scale(ev: detect.EventAnalysis, name: str, idx: np.ndarray) -> np.ndarray | None:
    """The detector's local noise scale (P, m) at the samples idx; None without one."""
    if ev.scale is None or name not in ev.scale:
        return None
    n, rho = ev.scale[name]
    return np.asarray(rho[np.minimum(idx // n, rho.shape[0] - 1)])


def _whiteners(ev: detect.EventAnalysis, name: str, idx: np.ndarray) -> np.ndarray | None:
    """The whiteners of the layout's window sums the detector tested with at the samples idx:
    (P, W, m, m) along the pose where it has them, else the log's (W, m, m); None: white."""
    cov = ev.window_cov
    if cov is None or name not in cov.whiten or cov.windows != ev.thresholds.windows:
        return None
    if cov.local is not None and name in cov.local and cov.local_block > 0:
        local = cov.local[name]
        return np.asarray(local[np.minimum(idx // cov.local_block, local.shape[0] - 1)])
    return cov.whiten[name]


def directed_mdf(
    ev: detect.EventAnalysis,
    name: str,
    H_dir: np.ndarray,
    idx: np.ndarray,
    dt: float,
    p_detect: float,
    duration_s: float,
) -> np.ndarray:
    """The detector ``name``'s minimum detectable force (N) along one direction at the samples
    idx, ``H_dir`` (P, m) its residual per newton there: the filter's noise at its local scale,
    its bias time constant, and the whiteners it tested each sample's windows with
    (:func:`force_detectability`)."""
    local, tau, wh = _tested(ev, name, idx, dt)
    th = ev.thresholds
    return force_detectability(
        H_dir, local, tau, dt, th.windows, th.on[name], p_detect, duration_s, wh
    )


def _tested(
    ev: detect.EventAnalysis, name: str, idx: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """What the detector ``name`` tested the samples idx with: the filter's noise at its local
    scale (P, m), its bias time constant (m,) and its whiteners (:func:`_whiteners`)."""
    f = ev.filters[name]
    sigma = f.noise.sigma
    tau = bias_time_constant(sigma**2, f.noise.bias_rw**2, dt)
    return _local_sigma(ev, name, idx, sigma), tau, _whiteners(ev, name, idx)


def minimum_detectable_forces(
    robot: model.RobotModel,
    q: np.ndarray,
    ev: detect.EventAnalysis,
    dt: float,
    window_s: float,
    p_detect: float,
) -> Detectability:
    """Minimum detectable force per layout along the trajectory, with the filter's noise."""
    idx = sample_poses(q.shape[0])
    th = ev.thresholds
    terms = {name: _tested(ev, name, idx, dt) for name in ev.filters}

    def worst(H: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            name: worst_direction_mdf(
                H[name], s, tau, dt, th.windows, th.on[name], p_detect, window_s, wh
            )
            for name, (s, tau, wh) in terms.items()
        }

    H = _ee_maps(robot, q, idx)
    axes = {
        name: {
            axis: force_detectability(
                H[name][:, :, i], s, tau, dt, th.windows, th.on[name], p_detect, window_s, wh
            )
            for i, axis in enumerate("xyz")
        }
        for name, (s, tau, wh) in terms.items()
    }
    links = {
        link: worst(_maps(robot, q, idx, link, pt)) for link, pt in model.link_midpoints(robot)
    }
    return Detectability(
        idx=idx,
        mdf=worst(H),
        window_s=window_s,
        detection_probability=p_detect,
        ee_axes=axes,
        links=links,
    )


SWEEP_FACTORS = tuple(float(x) for x in np.geomspace(0.1, 10.0, 21))
TARGET_STATISTIC = "p95"  # the target minimum detectable force is met by the 95th percentile


@dataclass(frozen=True)
class NoiseSweep:
    """The minimum detectable EE force (worst direction, median and p95 over the motion, N) of
    one layout when its sensor noise, or its model error, is scaled by each factor.

    The filter's white noise per channel is split into a sensor part (the static segments'
    standard deviation, capped at the total) and a model/acceleration part (the rest, in
    quadrature): ``sigma(k_s, k_m)^2 = (k_s sigma_sensor)^2 + (k_m sigma_model)^2``. Scaling the
    sensor also scales its bias random walk (a better sensor drifts less). Without a static
    segment the whole residual noise counts as sensor noise (``split`` says which).
    ``required_factor``: the sensor-noise factor at which the p95 reaches ``target_N`` (None when
    the model error alone keeps it above: ``floor_N`` is the p95 with a noiseless sensor).
    """

    factors: tuple[float, ...]
    sensor_median: np.ndarray
    sensor_p95: np.ndarray
    model_median: np.ndarray
    model_p95: np.ndarray
    sigma_sensor: np.ndarray  # (m,) channel units
    sigma_model: np.ndarray
    split: str
    target_N: float
    target_source: str
    floor_N: float
    required_factor: float | None


def _stats(x: np.ndarray) -> tuple[float, float]:
    return (
        float(np.percentile(x, 50, method="nearest")),
        float(np.percentile(x, 95, method="higher")),
    )


def noise_split(
    sigma: np.ndarray, static_std: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, str]:
    """The filter's white noise sigma (m,) split into a sensor part (the static segments'
    spread ``static_std``, capped at sigma; all of sigma without one) and a model part (the rest
    in quadrature), and which split it is (:class:`NoiseSweep`)."""
    if static_std is not None and np.all(np.isfinite(static_std)):
        s_sensor = np.minimum(static_std, sigma)
        split = "sensor part from the static segments' spread"
    else:
        s_sensor = sigma.copy()
        split = "no static segment: all residual noise counted as sensor noise"
    return s_sensor, np.sqrt(np.maximum(sigma**2 - s_sensor**2, 0.0)), split


def sweep_target(target_mdf_N: float | None) -> tuple[float, str]:
    """The noise sweep's target force (N) and where it comes from: the cell file's, else the
    lowest ISO/TS 15066 quasi-static limit."""
    if target_mdf_N is not None:
        return target_mdf_N, "cell file"
    return min(limit for _, limit, _ in ISO_TS_15066), "lowest ISO/TS 15066 quasi-static limit"


def noise_sweep(
    robot: model.RobotModel,
    q: np.ndarray,
    det: Detectability,
    ev: detect.EventAnalysis,
    layout: str,
    static_std: np.ndarray | None,
    dt: float,
    target_N: float,
    target_source: str,
) -> NoiseSweep:
    """Detectability versus sensor noise and model error for one layout (see NoiseSweep)."""
    H = _ee_maps(robot, q, det.idx)[layout]
    f = ev.filters[layout]
    th = ev.thresholds
    sigma, rw = f.noise.sigma, f.noise.bias_rw
    wh = _whiteners(ev, layout, det.idx)  # the innovations' correlation as measured, every scale
    s_sensor, s_model, split = noise_split(sigma, static_std)

    def mdf(k_sensor: float, k_model: float) -> np.ndarray:
        sig = np.sqrt((k_sensor * s_sensor) ** 2 + (k_model * s_model) ** 2)
        sig = np.maximum(sig, 1e-12 * sigma)
        tau = bias_time_constant(sig**2, (k_sensor * rw) ** 2, dt)
        local = _local_sigma(ev, layout, det.idx, sig)
        return worst_direction_mdf(
            H, local, tau, dt, th.windows, th.on[layout], det.detection_probability,
            det.window_s, wh,
        )  # fmt: skip

    sensor = np.array([_stats(mdf(k, 1.0)) for k in SWEEP_FACTORS])
    model_ = np.array([_stats(mdf(1.0, k)) for k in SWEEP_FACTORS])
    floor = _stats(mdf(0.0, 1.0))[1] if np.any(s_model > 0) else 0.0
    required: float | None = None
    if floor < target_N:
        # the p95 grows monotonically with the sensor factor: bisect on log(k)
        lo, hi = -6.0, 6.0
        if _stats(mdf(np.exp(hi), 1.0))[1] <= target_N:
            required = float(np.exp(hi))
        else:
            for _ in range(20):  # exp(12 / 2^20): 1e-5 relative
                mid = (lo + hi) / 2
                if _stats(mdf(float(np.exp(mid)), 1.0))[1] <= target_N:
                    lo = mid
                else:
                    hi = mid
            required = float(np.exp(lo))
    return NoiseSweep(
        factors=SWEEP_FACTORS,
        sensor_median=sensor[:, 0],
        sensor_p95=sensor[:, 1],
        model_median=model_[:, 0],
        model_p95=model_[:, 1],
        sigma_sensor=s_sensor,
        sigma_model=s_model,
        split=split,
        target_N=target_N,
        target_source=target_source,
        floor_N=floor,
        required_factor=required,
    )


def iso_table(det: Detectability, withheld: Collection[str] = ()) -> list[dict[str, object]]:
    """Per body region, limit kind and layout: the share of the motion in which the minimum
    detectable EE force is below the ISO/TS 15066 limit, and a verdict ("not assessable" for the
    ``withheld`` layouts, whose share is kept but not concluded from)."""
    rows: list[dict[str, object]] = []
    for region, quasi, transient in ISO_TS_15066:
        for kind, limit in (("quasi-static", quasi), ("transient", transient)):
            for layout, mdf in det.mdf.items():
                if limit is None:
                    rows.append(
                        {"region": region, "kind": kind, "limit_N": None, "layout": layout,
                         "share_met": None, "verdict": "no transient contact allowed"}
                    )  # fmt: skip
                    continue
                share = float(np.mean(mdf <= limit)) if mdf.size else 0.0
                verdict = (
                    NOT_ASSESSABLE if layout in withheld
                    else "met throughout" if share == 1.0 else "never met" if share == 0.0
                    else f"met in {np.floor(1000 * share) / 10:.1f} % of the motion"
                )  # fmt: skip
                rows.append(
                    {"region": region, "kind": kind, "limit_N": limit, "layout": layout,
                     "share_met": share, "verdict": verdict}
                )  # fmt: skip
    return rows
