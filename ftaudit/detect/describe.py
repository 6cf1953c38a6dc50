"""What each event was: the responding channels, the peak residual, the force that explains
the joint torques at the EE, the base wrench's line of action, the link hint, and where it
touched the robot (``ftaudit.contact``)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ftaudit import dynamics, model
from ftaudit.contact.locate import FINE_M, ContactEstimate, locate
from ftaudit.contact.surfaces import link_surfaces
from ftaudit.detect.records import Detection, Event, Extent, LayoutFilter, Thresholds, Timing
from ftaudit.numerics import chi2_sf
from ftaudit.records import Finding

SIGNIFICANT_Z = 5.0  # a channel responds to an event when its mean innovation is this many sigma


def _responding(seg: dict[str, np.ndarray]) -> np.ndarray:
    """z-score of each channel's mean quiet innovation over the event (``seg``: the filter's
    outputs over it)."""
    nu = seg["nu_q"]
    S = seg["S_q"]
    ok = np.isfinite(nu) & np.isfinite(S)
    num = np.where(ok, nu, 0.0).sum(axis=0)
    den = np.sqrt(np.where(ok, S, 0.0).sum(axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.abs(num) / den, 0.0)


def _peak_residual(f: LayoutFilter, seg: dict[str, np.ndarray]) -> dict[str, Any]:
    nu = np.abs(np.nan_to_num(seg["nu_q"]))
    k, c = np.unravel_index(int(np.argmax(nu)), nu.shape)
    return {
        "channel": f.layout.channels[c],
        "value": float(seg["nu_q"][k, c]),
        "unit": f.layout.units[c],
    }


def significant_lstsq(A: np.ndarray, b: np.ndarray, z: float = 3.0) -> np.ndarray:
    """Least squares keeping only the singular directions the data determine.

    ``A x = b`` with b normalised to unit noise: with ``A = U S V^T`` the coefficient along
    ``v_i`` is ``(u_i . b) / s_i`` and its noise is ``1 / s_i``; a direction whose projection
    ``|u_i . b|`` is below z is noise (near a singular pose, a direction the joints hardly see)
    and is left out (minimum-norm estimate), instead of being amplified by ``1 / s_i``.
    """
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    c = U.T @ b
    keep = (np.abs(c) > z) & (S > 0)
    return np.asarray(Vt[keep].T @ (c[keep] / S[keep]))


def _joint_force(
    f: LayoutFilter,
    robot: model.RobotModel,
    q: np.ndarray,
    s: int,
    e: int,
    z: np.ndarray,
    ext_seg: np.ndarray,
) -> tuple[float | None, str | None]:
    """Peak contact force (N) from the joint torques, and the link it most likely acts on.

    Candidate contact points are the origins of the links from the most distal responding joint
    (z-score above SIGNIFICANT_Z) out to the EE. For each, the force that best explains the
    external torques ``tau_ext = -J_v^T f`` (least squares, i.e. the pseudo-inverse) leaves a
    misfit over all joints, normalised by each joint's noise; the candidate with the smallest
    misfit over the event wins (a force through a joint's axis leaves that joint silent, so the
    most distal responding joint alone can point to the wrong link).
    """
    resp = np.flatnonzero(z > SIGNIFICANT_Z)
    if resp.size == 0:
        return None, None
    links = [*model.link_frames(robot)[int(resp.max()) :], robot.ee_frame]
    idx = np.unique(np.linspace(s, e, min(e - s + 1, 100)).astype(int))
    ext = ext_seg[idx - s]
    sigma = f.noise.sigma
    best: tuple[float, float, str] | None = None
    for link in dict.fromkeys(links):
        J, _ = dynamics.point_jacobians(robot, q[idx], link, np.zeros(3))
        Jt = np.transpose(J[:, :3, :], (0, 2, 1))  # (n, dof, 3)
        misfit = 0.0
        peak = 0.0
        for i in range(idx.size):
            A = Jt[i] / sigma[:, None]
            b = -ext[i] / sigma
            force = significant_lstsq(A, b)
            misfit += float(np.sum((A @ force - b) ** 2))
            peak = max(peak, float(np.linalg.norm(force)))
        if best is None or misfit < best[0]:
            best = (misfit, peak, link)
    assert best is not None
    return best[1], best[2]


def _base_line(
    ext: np.ndarray, robot: model.RobotModel, q: np.ndarray, s: int
) -> tuple[float, dict[str, Any]]:
    """Peak force (N) and the line of action of the estimated base wrench ``ext`` (the filter's
    external effect over the event, which starts at sample s), in F_0."""
    norms = np.linalg.norm(ext[:, :3], axis=1)
    k = int(np.argmax(norms))
    fb, mub = ext[k, :3], ext[k, 3:]
    T = robot.sensor_pose
    R, r = T[:3, :3], T[:3, 3]
    f0 = R.T @ fb
    mu0 = R.T @ (mub - np.cross(r, fb))  # moment about the F_0 origin
    info: dict[str, Any] = {"force_N": f0.tolist()}
    nf = float(np.linalg.norm(f0))
    if nf > 0:
        p0 = np.cross(f0, mu0) / nf**2  # point of the line closest to the F_0 origin
        u = f0 / nf
        info.update(point_m=p0.tolist(), direction=u.tolist(), free_moment_Nm=float(mu0 @ u))
        links = model.link_frames(robot)
        dist = []
        for link in links:
            p = dynamics.frame_positions(robot, q[s + k : s + k + 1], link)[0]
            d = p - p0
            dist.append(float(np.linalg.norm(d - (d @ u) * u)))
        j = int(np.argmin(dist))
        info.update(nearest_link=links[j], distance_m=dist[j])
    return float(norms[k]), info


def describe_event(
    extent: Extent,
    group: list[Detection],
    filters: dict[str, LayoutFilter],
    robot: model.RobotModel,
    q: np.ndarray,
    t_ns: np.ndarray,
    t0: int,
    th: Thresholds,
    M: int,
) -> Event:
    s, e = extent.start, extent.end
    detectors = tuple(sorted({d.detector for d in group}))
    layouts = tuple(x for x in ("joints", "base") if x in detectors) or ("fused",)
    by_layout: dict[str, float] = {}
    residual: dict[str, dict[str, Any]] = {}
    detail: dict[str, Any] = {}
    hint = None
    seg = {name: f.run.outputs(("e", "nu_q", "S_q"), s, e + 1) for name, f in filters.items()}
    if "joints" in filters:
        fj = filters["joints"]
        z = _responding(seg["joints"])
        force, link = _joint_force(fj, robot, q, s, e, z, seg["joints"]["e"])
        residual["joints"] = _peak_residual(fj, seg["joints"])
        if force is not None:
            by_layout["joints"] = force
            detail["joints"] = {"contact_link": link}
            hint = link
    if "base" in filters:
        fb = filters["base"]
        force_b, info = _base_line(seg["base"]["e"], robot, q, s)
        by_layout["base"] = force_b
        residual["base"] = _peak_residual(fb, seg["base"])
        detail["base"] = info
        if hint is None:
            hint = info.get("nearest_link")
    contact = {name: _at_strongest(est, q, t_ns, t0, s)
               for name, est in _contact(filters, seg, robot, q, s, e).items()}  # fmt: skip
    peak = by_layout.get("base", by_layout.get("joints"))
    ratio = max(d.peak_T / th.on[d.detector][th.windows.index(d.window)] for d in group)
    best = max(group, key=lambda d: d.peak_T / th.on[d.detector][th.windows.index(d.window)])
    tests = M * len(th.windows) * len(th.dof)
    p = float(min(1.0, chi2_sf(best.peak_T, th.dof[best.detector]) * tests))
    # a momentum change point is the first (last) sample with contact: the contact began
    # (ended) within the period before (after) it, reported at that period's middle
    half = 0.5 * (_seconds(1.0, t_ns) or 0.0) if extent.timing is Timing.MOMENTUM else 0.0
    return Event(
        start=s,
        end=e,
        t_start_s=float(t_ns[s] - t0) * 1e-9 - half,
        t_end_s=float(t_ns[e] - t0) * 1e-9 + half,
        layouts=layouts,
        detectors=detectors,
        peak_force_N=peak,
        peak_force_by_layout=by_layout,
        peak_residual=residual,
        link_hint=hint,
        link_hint_detail=detail,
        peak_T_ratio=float(ratio),
        false_alarm_probability=p,
        start_uncertainty_s=_seconds(extent.start_uncertainty, t_ns),
        end_uncertainty_s=_seconds(extent.end_uncertainty, t_ns),
        timing=extent.timing,
        contact=contact,
    )


def surface_findings(robot: model.RobotModel, events: tuple[Event, ...]) -> list[Finding]:
    """What the links' surfaces lack (capsules in place of missing meshes), when an event was
    placed on them."""
    if not any(e.contact for e in events):
        return []
    return list(link_surfaces(robot).findings)


def _contact(
    filters: dict[str, LayoutFilter], seg: dict[str, dict[str, np.ndarray]],
    robot: model.RobotModel, q: np.ndarray, s: int, e: int,
) -> dict[str, ContactEstimate]:  # fmt: skip
    """Where the event touched the robot, per layout and fused (``ftaudit.contact``), from the
    filters' estimated external effect over the event."""
    surfaces, fine = link_surfaces(robot), link_surfaces(robot, FINE_M)
    residual = {name: seg[name]["e"] for name in filters}
    sigma = {name: f.noise.sigma for name, f in filters.items()}
    q_seg = np.asarray(q[s : e + 1])
    return locate(robot, surfaces.links, q_seg, residual, sigma, fine=fine.links)


def _at_strongest(
    est: ContactEstimate, q: np.ndarray, t_ns: np.ndarray, t0: int, s: int
) -> ContactEstimate:
    """The estimate with the time (s from the log's start) and the joint positions (rad) of its
    strongest sample, the event's sample s being the first one it used."""
    if est.strongest is None:
        return est
    k = s + est.strongest
    at_s = float(t_ns[k] - t0) * 1e-9
    return replace(est, at_s=at_s, q_rad=tuple(float(v) for v in np.asarray(q[k])))


def _seconds(samples: float | None, t_ns: np.ndarray) -> float | None:
    """A number of samples of the grid in s (None stays None)."""
    if samples is None or t_ns.size < 2:
        return None
    return float(samples) * float(t_ns[1] - t_ns[0]) * 1e-9


# ------------------------------------------------------------------------------------------
# the smallest force a detector sees
