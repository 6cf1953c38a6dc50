"""The pose studies' fast paths: the minimum detectable forces along the motion and their
sweep over the noise, from the contact points' Jacobians made once per analysis
(``observability.PoseMaps``) and the information of every noise setting at once
(``ftaudit.information``). ``ftaudit.detectability`` holds their references; the results
are the same to rounding (the sweep's required factor: the same bisection, each step's p95
from the fast evaluation).
"""

from __future__ import annotations

import numpy as np

from ftaudit import detect
from ftaudit.detectability import (
    SWEEP_FACTORS,
    Detectability,
    NoiseSweep,
    _local_scale,
    _whiteners,
    bias_time_constant,
    force_detectability,
    noise_split,
    window_terms,
)
from ftaudit.information import scaled, weights, worst_direction_mdfs
from ftaudit.observability import PoseMaps

BISECTION = (-6.0, 6.0, 20)  # the bracket of log(factor), halved 20 times: 1e-5 relative


def _layout_map(maps: PoseMaps, point: int, layout: str) -> np.ndarray:
    """(P, m, 3): the layout's residual per newton of a force at the point."""
    return maps.joint_map(point) if layout == "joints" else maps.base_map(point)


def _terms(
    ev: detect.EventAnalysis, layout: str, tau: np.ndarray, dt: float, p_detect: float,
    duration_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`detectability.window_terms` of the settings' bias time constants tau (S, m): the
    windows' samples n (W,), their indices into the thresholds' windows, the absorption a
    (S, W, m) and lambda0 (W,)."""
    th = ev.thresholds
    m = tau.shape[-1]
    terms = list(window_terms(th.windows, th.on[layout], tau, dt, m, p_detect, duration_s))
    n = np.array([t[0] for t in terms], dtype=float)
    used = np.array([th.windows.index(t[0]) for t in terms], dtype=np.int64)
    a = np.stack([t[1] for t in terms], axis=1) if terms else np.empty((tau.shape[0], 0, m))
    return n, used, a, np.array([t[2] for t in terms], dtype=float)


def minimum_detectable_forces(
    ev: detect.EventAnalysis,
    dt: float,
    window_s: float,
    p_detect: float,
    maps: PoseMaps,
) -> Detectability:
    """``detectability.minimum_detectable_forces`` from the maps: every point's worst
    direction through :func:`information.worst_direction_mdfs`."""
    idx = maps.idx
    th = ev.thresholds
    mdf: dict[str, np.ndarray] = {}
    axes: dict[str, dict[str, np.ndarray]] = {}
    links: dict[str, dict[str, np.ndarray]] = {link: {} for link in maps.links[:-1]}
    for name, f in ev.filters.items():
        sigma = f.noise.sigma
        tau = bias_time_constant(sigma**2, f.noise.bias_rw**2, dt)
        rho, wh = _local_scale(ev, name, idx), _whiteners(ev, name, idx)
        n, used, a, lam0 = _terms(ev, name, tau[None, :], dt, p_detect, window_s)
        pairs = weights(sigma.size, wh, used)
        for point, link in enumerate(maps.links):
            H = _layout_map(maps, point, name)
            worst = worst_direction_mdfs(scaled(H, rho), pairs, a / sigma, n, lam0)[0]
            if point < len(maps.links) - 1:
                links[link][name] = worst
                continue
            mdf[name] = worst
            local = sigma if rho is None else sigma[None, :] * rho
            axes[name] = {
                axis: force_detectability(
                    H[:, :, i], local, tau, dt, th.windows, th.on[name], p_detect, window_s, wh
                )
                for i, axis in enumerate("xyz")
            }
    return Detectability(
        idx=idx,
        mdf=mdf,
        window_s=window_s,
        detection_probability=p_detect,
        ee_axes=axes,
        links=links,
    )


def _stats(F: np.ndarray) -> np.ndarray:
    """(S, 2): the median and p95 of each row of F (S, P) (``detectability._stats``)."""
    return np.stack(
        [
            np.percentile(F, 50, axis=1, method="nearest"),
            np.percentile(F, 95, axis=1, method="higher"),
        ],
        axis=1,
    )


def noise_sweep(
    det: Detectability,
    ev: detect.EventAnalysis,
    layout: str,
    static_std: np.ndarray | None,
    dt: float,
    target_N: float,
    target_source: str,
    maps: PoseMaps,
) -> NoiseSweep:
    """``detectability.noise_sweep`` from the maps: the sweep's settings (the factors of both
    curves, the floor and the bisection's upper end) in one batch, then the bisection for the
    required factor, step by step as the reference takes it."""
    f = ev.filters[layout]
    sigma, rw = f.noise.sigma, f.noise.bias_rw
    s_sensor, s_model, split = noise_split(sigma, static_std)
    E = scaled(_layout_map(maps, -1, layout), _local_scale(ev, layout, det.idx))
    used = _terms(ev, layout, sigma[None, :], dt, det.detection_probability, det.window_s)[1]
    # the innovations' correlation as measured, at every scale
    pairs = weights(sigma.size, _whiteners(ev, layout, det.idx), used)

    def stats(k_sensor: list[float], k_model: list[float]) -> np.ndarray:
        ks, km = np.array(k_sensor)[:, None], np.array(k_model)[:, None]
        sig = np.sqrt((ks * s_sensor) ** 2 + (km * s_model) ** 2)
        sig = np.maximum(sig, 1e-12 * sigma)
        tau = bias_time_constant(sig**2, (ks * rw) ** 2, dt)
        n, _, a, lam0 = _terms(ev, layout, tau, dt, det.detection_probability, det.window_s)
        return _stats(worst_direction_mdfs(E, pairs, a / sig[:, None, :], n, lam0))

    k = len(SWEEP_FACTORS)
    ones = [1.0] * k
    lo, hi, halvings = BISECTION
    swept = stats([*SWEEP_FACTORS, *ones, 0.0, float(np.exp(hi))], [*ones, *SWEEP_FACTORS, 1, 1])
    floor = float(swept[2 * k, 1]) if np.any(s_model > 0) else 0.0
    required: float | None = None
    if floor < target_N:
        # the p95 grows monotonically with the sensor factor: bisect on log(k)
        if swept[2 * k + 1, 1] <= target_N:
            required = float(np.exp(hi))
        else:
            for _ in range(halvings):
                mid = (lo + hi) / 2
                if stats([float(np.exp(mid))], [1.0])[0, 1] <= target_N:
                    lo = mid
                else:
                    hi = mid
            required = float(np.exp(lo))
    return NoiseSweep(
        factors=SWEEP_FACTORS,
        sensor_median=swept[:k, 0],
        sensor_p95=swept[:k, 1],
        model_median=swept[k : 2 * k, 0],
        model_p95=swept[k : 2 * k, 1],
        sigma_sensor=s_sensor,
        sigma_model=s_model,
        split=split,
        target_N=target_N,
        target_source=target_source,
        floor_N=floor,
        required_factor=required,
    )
