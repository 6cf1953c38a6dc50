"""Where an event touched the robot: the link, the point on its surface and the force, from
the event's own samples of the estimated external torques, base wrench, or both.

A single point contact at p with force F gives the joint residual ``dtau = -J_p(q)^T F`` and
the base wrench residual ``[f; mu] = [F; p x F]`` in ``F_0`` (moved into the sensor frame).
Every point of every link's surface (``ftaudit.contact.surfaces``) is a candidate: at each of
the event's chosen samples the force that best explains the residuals there is fitted by
weighted least squares (each channel divided by its noise), and the candidate's misfit is the
sum of the squared weighted remainders over the samples. A contact pushes: a candidate whose
fitted force is not within 60 degrees of the inward normal (the far side of the line of
action, where it leaves the link, or a pull) is not a contact. The candidates' probabilities
are ``exp(-(misfit - best) / 2 s^2)``, normalised, with s^2 the best candidate's misfit per
degree of freedom when that is above one (the model's own error, and residuals correlated
from sample to sample, make the misfits larger than the noise alone would); a link's
probability is the sum over its points. The point's uncertainty adds, in squares, the spread
of those probabilities about it (the readings' noise), the sampling of the surface (the RMS
distance from a point of the area it stands for) and the RMS distance from it of each sample's
own best point (a contact that slides during the event moves it).

A layout cannot isolate where its equations cannot place a point: the joints see a contact on
a link only through the joints before it, and with three or fewer of them every point fits
each sample's three force components exactly (such a link is named, with no point); the base
wrench places the force's line of action, and every link that line crosses is a candidate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from ftaudit import dynamics, model

MAX_SAMPLES = 12  # of an event's samples, spread over where its force is at least half its peak
STRONG_SHARE = 0.5  # of the event's peak weighted residual: the samples the estimate uses
INWARD_COS = -0.5  # a contact's force lies within 60 deg of the inward normal (friction 1.7)
DETERMINED = 1e-6  # a force's weakest direction this share of its strongest: all 3 components known
MIN_JOINTS = 4  # joints that must see a link for the joint torques to place a point on it
LISTED = 3  # candidate links reported per layout, most probable first
MIN_LISTED = 1e-3  # a less probable link is not listed
COARSE = 4  # every COARSE-th surface point in the first search (about 2 cm apart at 1 cm)
REFINE_SHARE = 1e-3  # coarse points this probable, relative to the best, are searched about
REFINE_EACH = 3  # and each link's best coarse points
REFINE_MOST = 6  # of a link's probable coarse points, the most probable searched about
REFINE_RADIUS_M = 0.03  # the radius searched about them, on the fine surface
ISOLATED = 0.9  # a layout isolates the contact when its most probable link is this probable
FINE_M = 0.003  # the fine surfaces' spacing (m): 1.5 mm from any point to the nearest


class Surface(Protocol):
    """A link's surface as points with outward normals in the link's own frame."""

    @property
    def link(self) -> str: ...

    @property
    def frame(self) -> str: ...

    @property
    def points(self) -> np.ndarray: ...  # (N, 3) m

    @property
    def normals(self) -> np.ndarray: ...  # (N, 3)

    @property
    def source(self) -> str: ...  # "mesh", "primitive" or "capsule"

    @property
    def area_m2(self) -> float: ...


@dataclass(frozen=True)
class Candidate:
    """One candidate link: its most probable point (link frame and ``F_0``, m, at the event's
    strongest sample), the force fitted there (``F_0``, N, exerted on the robot), the link's
    probability, and the point's uncertainty (m, an RMS distance: the spread of the link's
    points' probabilities about it, the surface's sampling and the movement of each sample's
    own best point over the event, added in squares); point, force and uncertainty are None
    when the layout places no point on the link (every point fits, each with its own
    force)."""

    link: str
    surface: str  # where the link's surface came from (``Surface.source``)
    probability: float
    point_link_m: tuple[float, float, float] | None
    point_world_m: tuple[float, float, float] | None
    force_world_N: tuple[float, float, float] | None
    point_uncertainty_m: float | None


@dataclass(frozen=True)
class ContactEstimate:
    """A layout's answer for one event: its candidate links, most probable first (their
    probabilities sum to one over every link, not only the listed ones), whether it places a
    point, and if not why not (one sentence); the candidates' points and forces are those at
    the strongest sample used."""

    layout: str
    candidates: tuple[Candidate, ...]
    isolated: bool
    note: str | None
    samples: int  # the event's samples used
    misfit_scale: float = 1.0  # s^2: the best point's misfit per degree of freedom, at least 1
    strongest: int | None = None  # the row of the samples given of the strongest one used
    at_s: float | None = None  # that sample's time (s from the log's start), where known
    q_rad: tuple[float, ...] | None = None  # the joint positions at that sample, where known

    @property
    def best(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None


@dataclass(frozen=True)
class _Readings:
    """A layout's residual at the chosen samples, divided by its noise: ``z`` (K, m)."""

    z: np.ndarray
    sigma: np.ndarray


def strong_samples(weighted: np.ndarray, most: int = MAX_SAMPLES) -> np.ndarray:
    """Rows of an event's samples to use: where the weighted residual's norm ``weighted``
    (K,) is at least STRONG_SHARE of its largest, at most ``most`` of them spread evenly."""
    if weighted.size == 0:
        return np.zeros(0, dtype=np.int64)
    top = float(np.nanmax(weighted)) if np.isfinite(weighted).any() else 0.0
    rows = np.flatnonzero(np.nan_to_num(weighted) >= STRONG_SHARE * top)
    if rows.size > most:
        rows = rows[np.round(np.linspace(0, rows.size - 1, most)).astype(np.int64)]
    return rows


def locate(
    robot: model.RobotModel,
    surfaces: Sequence[Surface],
    q: np.ndarray,
    residuals: Mapping[str, np.ndarray],
    sigma: Mapping[str, np.ndarray],
    fine: Sequence[Surface] | None = None,
    reference: bool = False,
) -> dict[str, ContactEstimate]:
    """The contact estimate of each layout ("joints", "base") and of both ("fused") from an
    event's samples: ``q`` (K, dof), ``residuals[layout]`` the estimated external effect on
    the layout's channels at the same samples (joints (K, dof) N m; base (K, 6) N, N m in the
    sensor frame), ``sigma[layout]`` each channel's noise; ``surfaces`` the links' surfaces
    and ``fine`` the same links sampled more finely (None: the same), searched about the
    probable points. The samples used are the strongest (:func:`strong_samples`).
    ``reference``: every point of every fine surface searched at once (the plain search the
    two-level one is checked against)."""
    names = [n for n in ("joints", "base") if n in residuals]
    if not names:
        return {}
    weighted = np.sum(
        [np.linalg.norm(np.nan_to_num(residuals[n] / sigma[n]), axis=1) for n in names], axis=0
    )
    rows = strong_samples(weighted)
    q = np.asarray(q)
    finite = [np.isfinite(residuals[n][rows]).all(axis=1) for n in names]
    ok = rows[np.all([*finite, np.isfinite(q[rows]).all(axis=1)], axis=0)]
    qk = q[ok]
    readings = {n: _Readings(residuals[n][ok] / sigma[n], np.asarray(sigma[n])) for n in names}
    fine = fine if fine is not None else surfaces
    links = [_link(robot, s, f, qk) for s, f in zip(surfaces, fine, strict=True)]
    k = int(np.argmax(weighted[ok])) if ok.size else 0  # the strongest sample used
    out = {n: _search(robot, n, (n,), links, readings, k, reference) for n in names}
    if len(names) == 2:
        # each layout's readings weighted by its own misfit scale: where the model leaves one
        # layout more unexplained than its noise, that layout counts for less in the fusion
        scaled = {n: _Readings(r.z / np.sqrt(out[n].misfit_scale),
                               r.sigma * np.sqrt(out[n].misfit_scale))
                  for n, r in readings.items()}  # fmt: skip
        both = ("joints", "base")
        out["fused"] = _search(robot, "fused", both, links, scaled, k, reference)
    strongest = int(ok[k]) if ok.size else None
    return {n: replace(est, strongest=strongest) for n, est in out.items()}


@dataclass(frozen=True)
class _Link:
    """A link's placement (``R`` (K, 3, 3), ``t`` (K, 3) m in ``F_0``) and motion Jacobian
    (``Jv``, ``Jw`` (K, 3, dof)) at the chosen samples, the number of joints that move it, and
    its surface sampled twice."""

    surface: Surface
    fine: Surface
    R: np.ndarray
    t: np.ndarray
    Jv: np.ndarray
    Jw: np.ndarray
    joints: int

    def at(self, points: np.ndarray, normals: np.ndarray) -> _LinkMaps:
        """The link-frame ``points`` and ``normals`` (n, 3) in ``F_0`` at each sample."""
        p = np.einsum("kij,nj->kni", self.R, points) + self.t[:, None, :]
        return _LinkMaps(p, np.einsum("kij,nj->kni", self.R, normals), self.Jv, self.Jw)


@dataclass(frozen=True)
class _LinkMaps:
    """Points of a link in ``F_0`` at each sample (K, n, 3), their normals, and the link's
    motion Jacobian (K, 3, dof) twice."""

    p: np.ndarray
    n: np.ndarray
    Jv: np.ndarray
    Jw: np.ndarray


def _link(robot: model.RobotModel, s: Surface, fine: Surface, q: np.ndarray) -> _Link:
    R, t, Jv, Jw = dynamics.frame_motion(robot, q, s.frame)
    joints = int(np.count_nonzero(np.abs(Jw).sum(axis=(0, 1)) + np.abs(Jv).sum(axis=(0, 1))))
    return _Link(s, fine, R, t, Jv, Jw, joints)


@dataclass(frozen=True)
class _Normal:
    """A layout's normal equations for the force at each sample and point of a surface:
    ``AtA`` (K, N, 3, 3), ``Atb`` (K, N, 3) and ``bb`` (K,), from the weighted map A (K, N,
    rows, 3) of a point force to the layout's channels and the weighted readings b (K, rows);
    two layouts' equations add."""

    AtA: np.ndarray
    Atb: np.ndarray
    bb: np.ndarray

    def __add__(self, other: _Normal) -> _Normal:
        return _Normal(self.AtA + other.AtA, self.Atb + other.Atb, self.bb + other.bb)


def _normal(robot: model.RobotModel, m: _LinkMaps, layout: str, r: _Readings) -> _Normal:
    K, N = m.p.shape[:2]
    if layout == "joints":
        # dtau_j = -(Jv_j + Jw_j x p) . F
        lin = m.Jv[:, None, :, :] + np.cross(m.Jw[:, None, :, :], m.p[:, :, :, None], axis=2)
        A = -np.swapaxes(lin, 2, 3) / r.sigma[None, None, :, None]
    else:
        T = robot.sensor_pose
        Rs, rs = T[:3, :3], T[:3, 3]
        # [f_b; mu_b] = [R F; R (p x F) + r x (R F)]
        top = np.broadcast_to(Rs, (K, N, 3, 3))
        bottom = Rs @ _skew(m.p) + (_skew(rs) @ Rs)[None, None]
        A = np.concatenate([top, bottom], axis=2) / r.sigma[None, None, :, None]
    AtA = np.empty((K, N, 3, 3))
    for a in range(3):
        for c in range(a, 3):
            AtA[..., a, c] = AtA[..., c, a] = np.einsum("knr,knr->kn", A[..., a], A[..., c])
    Atb = (np.swapaxes(A, 2, 3) @ r.z[:, None, :, None])[..., 0]
    return _Normal(AtA, Atb, np.einsum("kr,kr->k", r.z, r.z))


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros((*v.shape[:-1], 3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def _fit(eq: _Normal) -> tuple[np.ndarray, np.ndarray]:
    """Per sample and point the least-squares force F (K, N, 3) (nearly the minimum-norm one
    where the equations do not determine it) and the squared weighted remainder (K, N)."""
    scale = np.trace(eq.AtA, axis1=2, axis2=3)[..., None, None]
    F = np.linalg.solve(eq.AtA + (1e-10 * scale + 1e-300) * np.eye(3), eq.Atb[..., None])[..., 0]
    AF = (eq.AtA @ F[..., None])[..., 0]
    rest = eq.bb[:, None] - 2 * np.einsum("kni,kni->kn", F, eq.Atb)
    rest += np.einsum("kni,kni->kn", F, AF)
    return F, np.maximum(rest, 0.0)


@dataclass(frozen=True)
class _Scored:
    """A link's searched points (link frame (n, 3) m, and in ``F_0`` at the strongest
    sample), their misfits summed over the samples (inf: a pull) and per sample (K, n),
    forces (K, n, 3) and the area each stands for (m^2)."""

    link: _Link
    points: np.ndarray
    world: np.ndarray
    chi2: np.ndarray
    chi2_k: np.ndarray
    F: np.ndarray
    area: np.ndarray

    def without(self, drop: np.ndarray) -> _Scored:
        keep = ~drop
        return _Scored(self.link, self.points[keep], self.world[keep], self.chi2[keep],
                       self.chi2_k[:, keep], self.F[:, keep], self.area[keep])  # fmt: skip

    def __add__(self, other: _Scored) -> _Scored:
        return _Scored(self.link, np.concatenate([self.points, other.points]),
                       np.concatenate([self.world, other.world]),
                       np.concatenate([self.chi2, other.chi2]),
                       np.concatenate([self.chi2_k, other.chi2_k], axis=1),
                       np.concatenate([self.F, other.F], axis=1),
                       np.concatenate([self.area, other.area]))  # fmt: skip


def _score(
    robot: model.RobotModel, link: _Link, points: np.ndarray, normals: np.ndarray,
    area: float, parts: tuple[str, ...], readings: Mapping[str, _Readings], k: int,
) -> _Scored:  # fmt: skip
    """The misfit and force of link-frame ``points`` (each standing for ``area`` m^2): the
    layouts' normal equations added, solved; a point whose force at the strongest sample
    ``k`` is determined (all three components: DETERMINED) and not within 60 degrees of the
    inward normal is no contact (inf). Where the readings leave a force component free (two
    joints in front of the link), its direction says nothing and is not judged."""
    m = link.at(points, normals)
    eq = _normal(robot, m, parts[0], readings[parts[0]])
    for part in parts[1:]:
        eq = eq + _normal(robot, m, part, readings[part])
    F, chi2_k = _fit(eq)
    f = F[k]
    cos = np.einsum("ni,ni->n", f, m.n[k]) / np.maximum(np.linalg.norm(f, axis=1), 1e-300)
    eig = np.linalg.eigvalsh(eq.AtA[k])  # ascending, per point
    determined = eig[:, 0] > DETERMINED * np.maximum(eig[:, 2], 1e-300)
    chi2 = np.where(determined & (cos > INWARD_COS), np.inf, chi2_k.sum(axis=0))
    return _Scored(link, points, m.p[k], chi2, chi2_k, F, np.full(points.shape[0], area))


def _weights(scored: list[_Scored], dof: int) -> tuple[list[np.ndarray], float] | None:
    """``exp(-(chi2 - best) / 2 s^2)`` of every searched point times the area it stands for,
    and s^2 = max(1, best / dof); None when no point explains the readings."""
    finite = [float(np.min(x.chi2)) for x in scored if x.chi2.size and np.isfinite(x.chi2).any()]
    if not finite:
        return None
    best = min(finite)
    s2 = max(1.0, best / dof)
    return [x.area * np.exp(-(x.chi2 - best) / (2.0 * s2)) for x in scored], s2


def _area_each(s: Surface, step: int) -> float:
    return float(s.area_m2) * step / max(s.points.shape[0], 1)


def _search(
    robot: model.RobotModel, layout: str, parts: tuple[str, ...], links: list[_Link],
    readings: Mapping[str, _Readings], k: int, reference: bool = False,
) -> ContactEstimate:  # fmt: skip
    """One layout's candidates: every COARSE-th point of every link's surface first, then
    the fine surface's points within REFINE_RADIUS_M of each link's REFINE_EACH best coarse
    points and of its REFINE_MOST most probable coarse points at least REFINE_SHARE as
    probable as the best, in place of the coarse points there; each point weighs the area it
    stands for."""
    K = readings[parts[0]].z.shape[0]
    if K == 0:
        return ContactEstimate(layout, (), False, "no sample of the event has finite residuals", 0)
    joints_only = parts == ("joints",)
    # a link no joint moves is no candidate of the joints': they see nothing there (fused:
    # its points leave every joint reading unexplained)
    seen = [x for x in links if (not joints_only or x.joints) and x.surface.points.shape[0]]
    rows = sum(readings[p].z.shape[1] for p in parts)
    dof = max(K * (rows - 3) - 2, 1)
    if reference:
        final = [_score(robot, x, x.fine.points, x.fine.normals, _area_each(x.fine, 1), parts,
                        readings, k) for x in seen]  # fmt: skip
    else:
        final = _two_levels(robot, seen, parts, readings, k, dof)
    weighed = _weights(final, dof)
    if weighed is None:
        return ContactEstimate(
            layout, (), False, "no point of any link's surface explains the residuals", K
        )
    weights, s2 = weighed
    total = sum(float(w.sum()) for w in weights)
    found: list[Candidate] = []
    for x, w in zip(final, weights, strict=True):
        prob = float(w.sum()) / total
        if prob < MIN_LISTED:
            continue
        j = int(np.argmax(w / x.area))  # the most probable point
        places = not joints_only or x.link.joints >= MIN_JOINTS
        found.append(
            Candidate(
                x.link.surface.link,
                x.link.surface.source,
                prob,
                _triple(x.points[j]) if places else None,
                _triple(x.world[j]) if places else None,
                _triple(x.F[k, j]) if places else None,
                _uncertainty(x, w, j) if places else None,
            )
        )
    found.sort(key=lambda c: -c.probability)
    best = found[0]
    note = None
    if best.point_link_m is None:
        note = (
            f"the joint torques cannot place a point on {best.link}: fewer than {MIN_JOINTS} "
            "joints move it, and every point fits their readings"
        )
    elif best.probability < ISOLATED:
        others = ", ".join(f"{c.link} {c.probability:.2f}" for c in found[1:LISTED])
        note = (
            f"the residuals do not tell the links apart: {best.link} {best.probability:.2f}, "
            f"{others}"
        )
    return ContactEstimate(layout, tuple(found[:LISTED]), note is None, note, K, s2)


def _two_levels(
    robot: model.RobotModel, seen: list[_Link], parts: tuple[str, ...],
    readings: Mapping[str, _Readings], k: int, dof: int,
) -> list[_Scored]:  # fmt: skip
    coarse = []
    for x in seen:
        pts, nrm = x.surface.points[::COARSE], x.surface.normals[::COARSE]
        coarse.append(_score(robot, x, pts, nrm, _area_each(x.surface, COARSE), parts,
                             readings, k))  # fmt: skip
    weighed = _weights(coarse, dof)
    if weighed is None:
        return coarse
    weights = weighed[0]
    top = max(float(np.max(w / c.area)) for w, c in zip(weights, coarse, strict=True) if w.size)
    final = []
    for c, w in zip(coarse, weights, strict=True):
        # about the link's best coarse points whatever their probability (a coarse point
        # 2 cm from the contact can fit far worse than the contact), and every probable one
        order = np.argsort(c.chi2)[:REFINE_EACH]
        probable = np.flatnonzero(w / c.area >= REFINE_SHARE * top)
        probable = probable[np.argsort(-w[probable])[:REFINE_MOST]]
        near = np.union1d(order[np.isfinite(c.chi2[order])], probable)
        if near.size == 0:
            final.append(c)
            continue
        fine = c.link.fine
        d = _distance_to(fine.points, c.points[near])
        region = d <= REFINE_RADIUS_M
        refined = _score(robot, c.link, fine.points[region], fine.normals[region],
                         _area_each(fine, 1), parts, readings, k)  # fmt: skip
        inside = _distance_to(c.points, c.points[near]) <= REFINE_RADIUS_M
        final.append(refined + c.without(inside))
    return final


def _distance_to(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Each point's distance (m) to the nearest of ``centres``."""
    out = np.full(points.shape[0], np.inf)
    for c in centres:
        np.minimum(out, np.linalg.norm(points - c, axis=1), out=out)
    return out


def _uncertainty(x: _Scored, w: np.ndarray, i: int) -> float:
    """The point's uncertainty (m, an RMS distance): the root sum of squares of its points'
    probability-weighted RMS distance from the most probable one ``i`` (the readings' noise),
    of the RMS distance from a point of the area ``i`` stands for to ``i`` (the surface's
    sampling: ``sqrt(area / 6)``, a square's), and of the RMS distance from ``i`` of each
    sample's own best point (a contact that slides during the event)."""
    d2 = np.sum((x.points - x.points[i]) ** 2, axis=1)
    spread = float(np.sum(w * d2) / w.sum()) if w.sum() > 0 else 0.0
    sampling = float(x.area[i]) / 6.0
    fits = np.flatnonzero(np.isfinite(x.chi2))
    own = fits[np.argmin(x.chi2_k[:, fits], axis=1)] if fits.size else np.array([i])
    moved = float(np.mean(d2[own]))
    return float(np.sqrt(spread + sampling + moved))


def _triple(x: np.ndarray) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


__all__ = ["Candidate", "ContactEstimate", "locate", "strong_samples"]
