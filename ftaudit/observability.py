"""Observability and detectability along the trajectory.

Joint side: a force f at a point p on link k reaches the joint torque sensors as
``tau = -J_v(p)^T f`` (J_v the point's linear Jacobian, joints 1..k). Its singular values
(units: m, torque per force) say how well each force direction is seen; the right singular
vector of the smallest is the blind direction. Near a singular pose (stretched elbow, aligned
wrist axes) or on a proximal link it falls towards 0 and a contact along it is invisible,
whatever the threshold. Base side: the transport of a force into the sensor frame,
``[R; R [p]x + [r]x R]`` (6 x 3), contains the rotation R, so its smallest singular value is at
least 1: no kinematic blind direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import detect, dynamics, kernels, model

MAX_POSES = 2000  # poses evaluated along the log (evenly spaced)
BLIND_SIGMA_M = 0.02  # a joint-side singular value below this (m) is a blind direction
STRUCTURAL_SHARE = 0.9  # blind for this share of the motion: a structural blind point


@dataclass(frozen=True)
class Observability:
    """Joint-side observability along the trajectory at the sampled poses.

    idx: (P,) grid sample indices; links: contact points (the middle of each link's segment, and
    the EE), named by their link frame; points: (L, 3) their local coordinates (m);
    sigma_min: (P, L) smallest singular value of J_v^T per point (m); blind_dir: (P, L, 3) its
    force direction (F_0, unit, signed by :func:`signed`); base_sigma_min: (P,) smallest
    singular value of the base transport at the EE (dimensionless, >= 1).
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


def sample_poses(M: int) -> np.ndarray:
    """Evenly spaced sample indices, at most MAX_POSES, at which the poses are evaluated."""
    return np.unique(np.linspace(0, max(M - 1, 0), min(M, MAX_POSES)).astype(int))


def force_transport(p: np.ndarray, sensor_pose: np.ndarray) -> np.ndarray:
    """(P, 6, 3): base reading (sensor frame) per newton of a force at p (F_0)."""
    return dynamics.wrench_transport(p, sensor_pose)[:, :, :3]


def contact_points(robot: model.RobotModel) -> tuple[tuple[str, ...], np.ndarray]:
    """The points the studies load: the middle of each link's segment, then the EE; their
    frames and (L, 3) local coordinates (m)."""
    mids = model.link_midpoints(robot)
    links = (*(name for name, _ in mids), robot.ee_frame)
    return links, np.vstack([*(pt for _, pt in mids), np.zeros(3)])


@dataclass(frozen=True)
class PoseMaps:
    """The Jacobians of every contact point at the sampled poses, made once per analysis for
    the observability, the minimum detectable forces and the noise sweep.

    idx: (P,) grid sample indices (:func:`sample_poses`); links, points: as
    :func:`contact_points` (the EE last); J: (P, L, 6, dof) each point's Jacobian
    (``dynamics.point_jacobians``' convention: ``tau = -J^T F``); p: (P, L, 3) m, the points in
    F_0; base: (P, L, 6, 3) their :func:`force_transport` to the base sensor.
    """

    idx: np.ndarray
    links: tuple[str, ...]
    points: np.ndarray
    J: np.ndarray
    p: np.ndarray
    base: np.ndarray

    def joint_map(self, point: int) -> np.ndarray:
        """(P, dof, 3): joint torques per newton of a force at the point, ``-J_v^T``."""
        return -np.transpose(self.J[:, point, :3, :], (0, 2, 1))

    def base_map(self, point: int) -> np.ndarray:
        """(P, 6, 3): base reading per newton of a force at the point (:func:`force_transport`)."""
        return self.base[:, point]


def pose_maps(robot: model.RobotModel, q: np.ndarray) -> PoseMaps:
    """The contact points' Jacobians at the sampled poses of q (N, dof), one kinematics pass
    per pose for all of them (``dynamics.jacobians_at_points``), and their transport to the
    base sensor."""
    idx = sample_poses(q.shape[0])
    return pose_maps_at(robot, q[idx], idx)


def pose_maps_at(robot: model.RobotModel, q_at: np.ndarray, idx: np.ndarray) -> PoseMaps:
    """:func:`pose_maps` from the poses q_at (P, dof) at the sampled rows idx (however they
    were gathered)."""
    links, points = contact_points(robot)
    J, p = dynamics.jacobians_at_points(robot, q_at, list(zip(links, points, strict=True)))
    base = force_transport(p.reshape(-1, 3), robot.sensor_pose).reshape(*p.shape[:2], 6, 3)
    return PoseMaps(idx, links, points, J, p, base)


def observability(
    robot: model.RobotModel, q: np.ndarray, maps: PoseMaps | None = None
) -> Observability:
    """Singular values of the joint-side map of a force at each link's middle and at the EE.

    ``maps``: the points' Jacobians made once (:func:`pose_maps`), all points' maps then
    decomposed in one call; None: each point's own (``dynamics.point_jacobians``, the
    reference)."""
    if maps is not None:
        return _observability_of(maps)
    idx = sample_poses(q.shape[0])
    links, points = contact_points(robot)
    P = idx.size
    smin = np.empty((P, len(links)))
    blind = np.empty((P, len(links), 3))
    base_min = np.ones(P)
    for j, (link, point) in enumerate(zip(links, points, strict=True)):
        J, p = dynamics.point_jacobians(robot, q[idx], link, point)
        Jt = np.transpose(J[:, :3, :], (0, 2, 1))  # (P, dof, 3): tau = -Jt f
        _, s, Vt = np.linalg.svd(Jt, full_matrices=False)
        smin[:, j] = s[:, -1]
        blind[:, j] = signed(Vt[:, -1, :])
        if j == len(links) - 1:
            base_min = np.linalg.svd(force_transport(p, robot.sensor_pose), compute_uv=False)[:, -1]
    return Observability(idx, links, points, smin, blind, base_min)


def _observability_of(maps: PoseMaps) -> Observability:
    """:func:`observability` from the maps: the smallest singular values and their directions
    of all points at once (``kernels.smallest_singular``)."""
    P, L, _, dof = maps.J.shape
    Jt = np.ascontiguousarray(np.transpose(maps.J[:, :, :3, :], (0, 1, 3, 2)))  # tau = -Jt f
    smin, blind = np.empty(P * L), np.empty((P * L, 3))
    kernels.smallest_singular(Jt.reshape(P * L, dof, 3), smin, blind)
    base_min, _ = np.empty(P), np.empty((P, 3))
    kernels.smallest_singular(np.ascontiguousarray(maps.base_map(-1)), base_min, _)
    blind_dir = signed(blind.reshape(P, L, 3))
    return Observability(maps.idx, maps.links, maps.points, smin.reshape(P, L), blind_dir, base_min)


def signed(u: np.ndarray) -> np.ndarray:
    """Directions u (..., 3) with the sign that makes their largest component positive: a
    singular vector's sign is the decomposition's choice, and LAPACK's flips with changes of
    the map at the level of rounding (a structural zero that is 1e-17 in another Jacobian)."""
    k = np.argmax(np.abs(u), axis=-1)[..., None]
    return np.where(np.take_along_axis(u, k, axis=-1) < 0, -u, u)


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


class PerSample:
    """:func:`per_sample`'s column made for the rows asked for (``col[a:b]``): sample j takes
    the pose whose run holds it, the count of the runs' last samples before j; the log's
    column is never made whole (an 8-hour log's is 0.23 GB)."""

    def __init__(self, values: np.ndarray, idx: np.ndarray, M: int) -> None:
        self.values, self.idx, self.size = values, idx, M
        self.ends = np.clip((idx[:-1] + idx[1:]) // 2, -1, M - 1)
        self.shape = (M,)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, rows: slice) -> np.ndarray:
        a, b, step = rows.indices(self.size)
        j = np.arange(a, b, step, dtype=np.int64)
        if self.idx.size == 0:
            return np.full(j.size, np.nan)
        k = np.searchsorted(self.ends, j, side="left")
        return np.asarray(self.values[: self.idx.size][k])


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
