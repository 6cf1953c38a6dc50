"""Observability and detectability along the trajectory.

Joint side: a force f at a point p on link k reaches the joint torque sensors as
``tau = -J_v(p)^T f`` (J_v the point's linear Jacobian, joints 1..k). Its singular values
(units: m, torque per force) say how well each force direction is seen; the right singular
vector of the smallest is the blind direction. Near a singular pose (stretched elbow, aligned
wrist axes) or on a proximal link it falls towards 0 and a contact along it is invisible,
whatever the threshold. Base side: the transport of a force into the sensor frame,
``[R; R [p]x + [r]x R]`` (6 x 3), contains the rotation R, so its smallest singular value is at
least 1: no kinematic blind direction.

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

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from ftaudit import detect, dynamics, model
from ftaudit.detectability import bias_time_constant, force_detectability, window_terms
from ftaudit.verdicts import NOT_ASSESSABLE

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
MAX_POSES = 2000  # poses evaluated along the log (evenly spaced)
BLIND_SIGMA_M = 0.02  # a joint-side singular value below this (m) is a blind direction
STRUCTURAL_SHARE = 0.9  # blind for this share of the motion: a structural blind point


@dataclass(frozen=True)
class Observability:
    """Joint-side observability along the trajectory at the sampled poses.

    idx: (P,) grid sample indices; links: contact points (the middle of each link's segment, and
    the EE), named by their link frame; points: (L, 3) their local coordinates (m);
    sigma_min: (P, L) smallest singular value of J_v^T per point (m); blind_dir: (P, L, 3) its
    force direction (F_0); base_sigma_min: (P,) smallest singular value of the base transport at
    the EE (dimensionless, >= 1).
    """

    idx: np.ndarray
    links: tuple[str, ...]
    points: np.ndarray
    sigma_min: np.ndarray
    blind_dir: np.ndarray
    base_sigma_min: np.ndarray


@dataclass(frozen=True)
class BlindInterval:
    """A stretch where a point is (nearly) blind to the joint sensors along some direction."""

    link: str
    t_start_s: float
    t_end_s: float
    sigma_min_m: float  # the smallest singular value in the stretch
    direction: tuple[float, float, float]  # blind force direction there (F_0)
    q: tuple[float, ...]  # joint values at the worst pose (rad)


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


def _sample(M: int) -> np.ndarray:
    return np.unique(np.linspace(0, max(M - 1, 0), min(M, MAX_POSES)).astype(int))


def force_transport(p: np.ndarray, sensor_pose: np.ndarray) -> np.ndarray:
    """(P, 6, 3): base reading (sensor frame) per newton of a force at p (F_0), eq. (6)."""
    return dynamics.wrench_transport(p, sensor_pose)[:, :, :3]


def observability(robot: model.RobotModel, q: np.ndarray) -> Observability:
    """Singular values of the joint-side map of a force at each link's middle and at the EE."""
    idx = _sample(q.shape[0])
    mids = model.link_midpoints(robot)
    links = (*(name for name, _ in mids), robot.ee_frame)
    points = np.vstack([*(pt for _, pt in mids), np.zeros(3)])
    P = idx.size
    smin = np.empty((P, len(links)))
    blind = np.empty((P, len(links), 3))
    base_min = np.ones(P)
    for j, (link, point) in enumerate(zip(links, points, strict=True)):
        J, p = dynamics.point_jacobians(robot, q[idx], link, point)
        Jt = np.transpose(J[:, :3, :], (0, 2, 1))  # (P, dof, 3): tau = -Jt f
        _, s, Vt = np.linalg.svd(Jt, full_matrices=False)
        smin[:, j] = s[:, -1]
        blind[:, j] = Vt[:, -1, :]
        if j == len(links) - 1:
            base_min = np.linalg.svd(force_transport(p, robot.sensor_pose), compute_uv=False)[:, -1]
    return Observability(idx, links, points, smin, blind, base_min)


def structurally_blind(obs: Observability, threshold_m: float = BLIND_SIGMA_M) -> list[str]:
    """Points blind to some direction for most of the motion (STRUCTURAL_SHARE): proximal links
    whose few joints cannot see every force, not poses that pass near a singularity."""
    low = obs.sigma_min < threshold_m
    return [link for j, link in enumerate(obs.links) if low[:, j].mean() >= STRUCTURAL_SHARE]


def blind_intervals(
    obs: Observability, t_s: np.ndarray, q: np.ndarray, threshold_m: float = BLIND_SIGMA_M
) -> list[BlindInterval]:
    """Stretches where a point's smallest joint-side singular value falls below threshold_m
    (points that are structurally blind are left to :func:`structurally_blind`)."""
    out = []
    structural = set(structurally_blind(obs, threshold_m))
    for j, link in enumerate(obs.links):
        if link in structural:
            continue
        for a, b in detect.runs(obs.sigma_min[:, j] < threshold_m):
            k = a + int(np.argmin(obs.sigma_min[a : b + 1, j]))
            i = obs.idx[k]
            out.append(
                BlindInterval(
                    link=link,
                    t_start_s=float(t_s[obs.idx[a]]),
                    t_end_s=float(t_s[obs.idx[b]]),
                    sigma_min_m=float(obs.sigma_min[k, j]),
                    direction=tuple(float(x) for x in obs.blind_dir[k, j]),  # type: ignore[arg-type]
                    q=tuple(float(x) for x in q[i]),
                )
            )
    return out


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
    A H)^T (W_n A H)``: the covariance it tests with.
    """
    best = np.full(H.shape[0], np.inf)
    m = sigma.shape[-1]
    terms = window_terms(windows, gamma, tau_b, dt, m, p_detect, duration_s)
    for n, a, lam0 in terms:
        Hn = H * np.broadcast_to(a / sigma, (H.shape[0], m))[:, :, None]
        if whiten is not None:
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
    if ev.scale is None or name not in ev.scale:
        return sigma
    n, rho = ev.scale[name]
    return np.asarray(sigma[None, :] * rho[np.minimum(idx // n, rho.shape[0] - 1)])


def _whiteners(ev: detect.EventAnalysis, name: str) -> np.ndarray | None:
    """The whiteners of the layout's window sums the detector tested with (None: white)."""
    cov = ev.window_cov
    if cov is None or name not in cov.whiten or cov.windows != ev.thresholds.windows:
        return None
    return cov.whiten[name]


def detectability(
    robot: model.RobotModel,
    q: np.ndarray,
    ev: detect.EventAnalysis,
    dt: float,
    window_s: float,
    p_detect: float,
) -> Detectability:
    """Minimum detectable force per layout along the trajectory, with the filter's noise."""
    idx = _sample(q.shape[0])
    th = ev.thresholds
    terms = {}
    wh = {name: _whiteners(ev, name) for name in ev.filters}
    for name, f in ev.filters.items():
        sigma = f.noise.sigma
        tau = bias_time_constant(sigma**2, f.noise.bias_rw**2, dt)
        terms[name] = (_local_sigma(ev, name, idx, sigma), tau, th.on[name])

    def worst(H: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            name: worst_direction_mdf(
                H[name], s, tau, dt, th.windows, g, p_detect, window_s, wh[name]
            )
            for name, (s, tau, g) in terms.items()
        }

    H = _ee_maps(robot, q, idx)
    axes = {
        name: {
            axis: force_detectability(
                H[name][:, :, i], s, tau, dt, th.windows, g, p_detect, window_s, wh[name]
            )
            for i, axis in enumerate("xyz")
        }
        for name, (s, tau, g) in terms.items()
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


# ------------------------------------------------------------------------------------------
# detectability versus noise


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
    wh = _whiteners(ev, layout)  # the innovations' correlation kept as measured at every scale
    if static_std is not None and np.all(np.isfinite(static_std)):
        s_sensor = np.minimum(static_std, sigma)
        split = "sensor part from the static segments' spread"
    else:
        s_sensor = sigma.copy()
        split = "no static segment: all residual noise counted as sensor noise"
    s_model = np.sqrt(np.maximum(sigma**2 - s_sensor**2, 0.0))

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


def per_sample(values: np.ndarray, idx: np.ndarray, M: int) -> np.ndarray:
    """Values at the sampled poses ``idx`` (rising) spread to all M samples: the nearest sampled
    pose, the earlier one on a tie. Sample j takes pose i up to the midpoint
    ``(idx[i] + idx[i + 1]) // 2``, so each value is repeated over its run of samples (the same
    array as :func:`per_sample_reference`, tested)."""
    if idx.size == 0:
        return np.full(M, np.nan)
    ends = np.clip((idx[:-1] + idx[1:]) // 2, -1, M - 1)  # the last sample of each pose but one
    counts = np.diff(np.concatenate(([-1], ends, [M - 1])))
    return np.repeat(values[: idx.size], counts)


def per_sample_reference(values: np.ndarray, idx: np.ndarray, M: int) -> np.ndarray:
    """:func:`per_sample` written plainly: each sample's nearest pose by a search."""
    if idx.size == 0:
        return np.full(M, np.nan)
    k = np.searchsorted(idx, np.arange(M))
    k = np.clip(k, 1, idx.size - 1) if idx.size > 1 else np.zeros(M, dtype=int)
    if idx.size > 1:
        left = idx[k - 1]
        k = np.where(np.arange(M) - left <= idx[k] - np.arange(M), k - 1, k)
    return np.asarray(values[k])


def summarise(x: np.ndarray) -> dict[str, float | None]:
    """min, median, p95, max of finite values (None when none; inf counted in p95/max)."""
    if x.size == 0:
        return {"min": None, "median": None, "p95": None, "max": None}

    def val(v: float) -> float | None:
        return float(v) if np.isfinite(v) else None

    # nearest-rank percentiles: interpolating towards an infinite value is meaningless
    return {
        "min": val(np.min(x)),
        "median": val(np.percentile(x, 50, method="nearest")),
        "p95": val(np.percentile(x, 95, method="higher")),
        "max": val(np.max(x)),
    }
