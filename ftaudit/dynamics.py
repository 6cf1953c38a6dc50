"""Expected joint torques and base F/T wrench from the inverse dynamic model.

Sign conventions (say them in every report):

- ``F`` (external) = wrench exerted BY the environment ON the robot, ``[f; mu]``.
- ``tau`` = what a joint torque sensor reads: torque transmitted from the drive to the link.
- ``base`` = wrench exerted BY the robot ON its mount, in the sensor frame ``F_b``, about the
  sensor origin: ``f_b = -R_0^b f_1``,
  ``u_b = -R_0^b (u_1 + ((R_0^b)^T r_b0^b) x f_1)``, with ``f_1, u_1`` what the root's child
  links receive across their joints (in ``F_0``).
  With these, ``dtau = -J^T F`` and ``dF_base = +[f; mu + O_e x f]`` (docs/method.md §3.4).

The fixed base link's own weight is NOT in ``base``: it is constant, so it is part of the base
sensor's tare. Both the reference loop (sum of ``data.f`` over the root's children, the report's
``f_1``) and the batched free-flyer path (root body with zero inertia) follow this choice.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ftaudit import kernels
from ftaudit.errors import ModelError
from ftaudit.model import RobotModel, _frame_id

__all__ = [
    "Expected",
    "arm_pose",
    "contact_effect",
    "expected_wrenches",
    "expected_wrenches_reference",
    "frame_positions",
    "jacobians_at_points",
    "rnea_with_contacts",
]

CHUNK = 65536  # samples per batched call: bounds the temporary (nq + 7, CHUNK) arrays


@dataclass(frozen=True)
class Expected:
    """What the model expects the sensors to read.

    tau: (N, dof) N m (N for prismatic joints), joint torques in model joint order.
    base: (N, 6) ``[fx fy fz mx my mz]`` N, N m: wrench BY the robot ON its mount, in the sensor
    frame ``F_b`` about the sensor origin.
    """

    tau: np.ndarray
    base: np.ndarray


def load_at_rest(robot: RobotModel, q: np.ndarray) -> Expected:
    """The joint torques and base wrench of the robot held still at the poses q (v = a = 0):
    what a sensor reads at rest, less its noise and bias."""
    return expected_wrenches(robot, q, np.zeros_like(q), np.zeros_like(q))


def expected_wrenches(
    robot: RobotModel,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    *,
    threads: int = 2,
    compiled: bool = True,
) -> Expected:
    """Joint torques and base wrench of every sample by the recursive Newton-Euler algorithm.

    q, v, a: (N, dof) rad, rad/s, rad/s^2 (m, m/s, m/s^2 for prismatic joints), model order.
    For chains of one-dof revolute and prismatic joints (every built-in robot, URDF and DH
    model) the RNEA runs compiled (``kernels.rnea_chain``: pinocchio's algorithm and
    conventions on the model's own joint placements and inertias, samples split over
    ``threads``); the base wrench is then minus the forces the root's children receive, moved
    to ``F_0``, as in :func:`expected_wrenches_reference`. Otherwise, or with
    ``compiled=False``, pinocchio's batched RNEA on a free-flyer copy of the model
    (``pin.rneaInParallel``): the root joint is a free flyer at identity with zero velocity and
    acceleration, its 6 torque components are the wrench the mount exerts on the robot in
    ``F_0`` (LOCAL = ``F_0`` at identity), whose negation is the robot-on-mount wrench. Either
    way the wrench is then moved into ``F_b``.
    """
    q, v, a = _check_motion(robot, q, v, a)
    if not isinstance(threads, int) or threads < 1:
        raise ModelError(f"threads must be a positive integer, found {threads!r}")
    n, dof = q.shape
    tau = np.empty((n, dof))
    wrench0 = np.empty((n, 6))
    chain = _chain(robot.pin_model) if compiled else None
    if n and chain is not None:
        parts = np.linspace(0, n, min(threads, max(1, n // 10_000)) + 1).astype(int)

        c = chain

        def run(start: int, stop: int) -> None:
            kernels.rnea_chain(
                c.parent, c.kind, c.axis, c.col, c.Rp, c.pp, c.mass, c.com, c.Ic, c.gravity,
                q, v, a, start, stop, tau, wrench0,
            )  # fmt: skip

        if parts.size > 2:
            with ThreadPoolExecutor(parts.size - 1) as pool:  # the kernel releases the GIL
                for f in [pool.submit(run, int(s), int(e)) for s, e in itertools.pairwise(parts)]:
                    f.result()
        else:
            run(0, n)
    elif n:
        ff = _free_flyer(robot.pin_model)
        pool = pin.ModelPool(ff, threads)
        for start in range(0, n, CHUNK):
            stop = min(start + CHUNK, n)
            m = stop - start
            # (m, nq) C arrays, passed transposed: (nq, m) column-major, one sample per column.
            Q = np.zeros((m, dof + 7))
            Q[:, 6] = 1.0  # identity quaternion (x, y, z, w)
            Q[:, 7:] = q[start:stop]
            V = np.zeros((m, dof + 6))
            V[:, 6:] = v[start:stop]
            A = np.zeros((m, dof + 6))
            A[:, 6:] = a[start:stop]
            try:
                T = np.asarray(pin.rneaInParallel(threads, pool, Q.T, V.T, A.T))
            except (ValueError, RuntimeError) as err:
                raise ModelError(f"batched RNEA failed for {robot.name}: {err}") from err
            tau[start:stop] = T[6:].T
            wrench0[start:stop] = -T[:6].T
    return Expected(tau=tau, base=_to_sensor(wrench0, robot.sensor_pose, in_place=True))


_KINDS = {
    "JointModelRX": (kernels.RX, (1.0, 0.0, 0.0)),
    "JointModelRY": (kernels.RY, (0.0, 1.0, 0.0)),
    "JointModelRZ": (kernels.RZ, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (kernels.R_AXIS, None),
    "JointModelPX": (kernels.PX, (1.0, 0.0, 0.0)),
    "JointModelPY": (kernels.PY, (0.0, 1.0, 0.0)),
    "JointModelPZ": (kernels.PZ, (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": (kernels.P_AXIS, None),
}


@dataclass(frozen=True)
class _Chain:
    """A model as kernels.rnea_chain's arrays, one row per joint (see there)."""

    parent: np.ndarray
    kind: np.ndarray
    axis: np.ndarray
    col: np.ndarray
    Rp: np.ndarray
    pp: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    Ic: np.ndarray
    gravity: np.ndarray


def _chain(model: Any) -> _Chain | None:
    """The model as kernels.rnea_chain's arrays, or None when a joint is not one of the one-dof
    kinds it knows."""
    nj = model.njoints - 1
    if nj < 1 or model.nq != nj or model.nv != nj:
        return None
    parent = np.empty(nj, dtype=np.int64)
    kind = np.empty(nj, dtype=np.int64)
    axis = np.empty((nj, 3))
    col = np.empty(nj, dtype=np.int64)
    Rp, pp = np.empty((nj, 3, 3)), np.empty((nj, 3))
    mass, com, Ic = np.empty(nj), np.empty((nj, 3)), np.empty((nj, 3, 3))
    for i in range(nj):
        joint = model.joints[i + 1]
        known = _KINDS.get(joint.shortname())
        if known is None or joint.nv != 1:
            return None
        kind[i] = known[0]
        axis[i] = known[1] if known[1] is not None else np.asarray(joint.extract().axis)
        parent[i] = model.parents[i + 1] - 1
        col[i] = joint.idx_v
        M = model.jointPlacements[i + 1]
        Rp[i], pp[i] = M.rotation, M.translation
        body = model.inertias[i + 1]
        mass[i], com[i], Ic[i] = body.mass, body.lever, body.inertia
    gravity = np.array(model.gravity.linear, dtype=np.float64)
    return _Chain(parent, kind, axis, col, Rp, pp, mass, com, Ic, gravity)


def expected_wrenches_reference(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray
) -> Expected:
    """Plain loop: ``pin.rnea`` per sample, base from ``liMi.act(data.f)`` of the root's children.

    The reference for :func:`expected_wrenches`; same units and conventions.
    """
    return _rnea_loop(robot, *_check_motion(robot, q, v, a), contacts=())


def rnea_with_contacts(
    robot: RobotModel,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    contacts: Sequence[tuple[str, np.ndarray, np.ndarray]],
) -> Expected:
    """What the sensors read with external wrenches acting: RNEA with ``fext`` (simulation truth).

    contacts: (frame, point, F) with point (3,) m in the frame's local coordinates and F (N, 6)
    (or (6,)) ``[f; mu]`` BY the environment ON the robot, in ``F_0`` axes, moment about the
    point. Each becomes ``fext`` in its parent joint's LOCAL frame; ``tau`` then includes
    ``-J^T F`` and ``base`` the transmitted external wrench, as real sensors would see them.
    """
    q, v, a = _check_motion(robot, q, v, a)
    model = robot.pin_model
    n = q.shape[0]
    resolved = []
    for frame, point, F in contacts:
        fid = _frame_id(model, frame, robot.name)
        resolved.append((fid, _check_point(point), _check_wrench(F, n)))
    return _rnea_loop(robot, q, v, a, contacts=resolved)


def point_jacobians(
    robot: RobotModel, q: np.ndarray, frame: str, point: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Geometric Jacobians of a point on a link, and the point's positions.

    Returns ``J`` (N, 6, dof): ``[v_p; omega] = J qdot`` with ``v_p`` the velocity of the point,
    ``F_0`` axes (LOCAL_WORLD_ALIGNED), so that ``tau = -J^T F`` for a wrench F at the point
    (docs/method.md §3.4); and ``p`` (N, 3) m, the point in ``F_0``. ``point`` is in the local
    coordinates of ``frame``. Columns of joints that do not support the link are zero.
    """
    R, t, Jv, Jw = frame_motion(robot, q, frame)  # q and frame checked first, as before
    point = _check_point(point)
    p = np.einsum("nij,j->ni", R, point) + t
    # the twist at the F_0 origin moved to p: v_p = v_0 + omega x p
    J = np.concatenate([Jv + np.cross(Jw, p[:, :, None], axis=1), Jw], axis=1)
    return J, p


def frame_motion(
    robot: RobotModel, q: np.ndarray, frame: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A link frame's placement and the Jacobian of the link's motion, per sample: ``R`` (N,
    3, 3) and ``t`` (N, 3) m, the frame's axes and origin in ``F_0``, and ``Jv`` (N, 3, dof),
    ``Jw`` (N, 3, dof): the link's velocity at the ``F_0`` origin and its angular velocity, so
    that any point p of the link (in ``F_0``) moves with ``Jv + Jw x p`` (as
    :func:`point_jacobians` makes it for one point). Columns of joints that do not support the
    link are zero."""
    q = _check_q(robot, q)
    model = robot.pin_model
    n, dof = q.shape
    fid = _frame_id(model, frame, robot.name)
    jid = model.frames[fid].parentJoint
    data = model.createData()
    R, t = np.empty((n, 3, 3)), np.empty((n, 3))
    J = np.zeros((n, 6, dof))
    for k in range(n):
        pin.computeJointJacobians(model, data, q[k])  # WORLD Jacobians, refreshes oMi
        placement = pin.updateFramePlacement(model, data, fid)
        R[k], t[k] = placement.rotation, placement.translation
        if jid != 0:
            J[k] = data.J
    for j in range(1, model.njoints):
        if jid == 0 or j not in model.supports[jid]:
            J[:, :, model.joints[j].idx_v] = 0.0
    return R, t, np.ascontiguousarray(J[:, :3]), np.ascontiguousarray(J[:, 3:])


def jacobians_at_points(
    robot: RobotModel,
    q: np.ndarray,
    points: Sequence[tuple[str, np.ndarray]],
    *,
    compiled: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`point_jacobians` of several points (frame, local coordinates (3,) m) from one
    kinematics pass per sample: ``J`` (N, L, 6, dof) and ``p`` (N, L, 3) m, point l in row l.

    For chains of one-dof joints (``kernels.point_jacobians``: the forward kinematics on the
    model's own joint placements, as the compiled RNEA takes them); otherwise, or with
    ``compiled=False``, pinocchio's ``computeJointJacobians`` once per sample serves every
    point, each then as :func:`point_jacobians` makes it.
    """
    q = _check_q(robot, q)
    model = robot.pin_model
    n, dof = q.shape
    joints, local = [], []
    for frame, point in points:
        fid = _frame_id(model, frame, robot.name)
        joints.append(int(model.frames[fid].parentJoint))
        local.append(np.asarray(model.frames[fid].placement.act(_check_point(point))))
    J = np.zeros((n, len(joints), 6, dof))
    p = np.empty((n, len(joints), 3))
    chain = _chain(model) if compiled else None
    if chain is not None and n:
        kernels.point_jacobians(
            chain.parent, chain.kind, chain.axis, chain.col, chain.Rp, chain.pp, q,
            np.array(joints, dtype=np.int64) - 1, np.array(local).reshape(-1, 3), J, p,
        )  # fmt: skip
        return J, p
    data = model.createData()
    Jw = np.empty((n, 6, dof))
    moving = sorted(set(joints) - {0})
    R = {j: np.empty((n, 3, 3)) for j in moving}
    t = {j: np.empty((n, 3)) for j in moving}
    for k in range(n):
        pin.computeJointJacobians(model, data, q[k])  # WORLD Jacobians, refreshes oMi
        Jw[k] = data.J
        for j in moving:
            R[j][k], t[j][k] = data.oMi[j].rotation, data.oMi[j].translation
    for i, (jid, x) in enumerate(zip(joints, local, strict=True)):
        if jid == 0:
            p[:, i] = x
            continue
        p[:, i] = np.einsum("kab,b->ka", R[jid], x) + t[jid]
        Ji = Jw.copy()
        for j in range(1, model.njoints):
            if j not in model.supports[jid]:
                Ji[:, :, model.joints[j].idx_v] = 0.0
        # WORLD Jacobian gives the twist at the F_0 origin; at p: v_p = v_0 + omega x p.
        Ji[:, :3, :] += np.cross(Ji[:, 3:, :], p[:, i, :, None], axis=1)
        J[:, i] = Ji
    return J, p


def wrench_transport(p: np.ndarray, sensor_pose: np.ndarray) -> np.ndarray:
    """(N, 6, 6): the base reading (robot on mount, sensor frame) per unit component of a
    wrench ``[f; mu]`` (F_0 axes) applied at points p (N, 3) in F_0, transported to the base
    sensor with T_0^b.

    Column i is the transport of the unit wrench e_i: ``[R f; R (mu + p x f) + r x R f]``.
    """
    p = np.asarray(p, dtype=float)
    out = np.empty((p.shape[0], 6, 6))
    for i in range(6):
        unit = np.zeros((p.shape[0], 6))
        unit[:, i] = 1.0
        out[:, :, i] = _to_sensor(_about_origin(unit, p), sensor_pose)
    return out


def contact_effect(
    robot: RobotModel, q: np.ndarray, frame: str, point: np.ndarray, F: np.ndarray
) -> Expected:
    """Direct transfer of an external wrench to both sensor layouts (``-J^T F`` on the joints, its
    transport to the base sensor).

    F: (N, 6) or (6,) ``[f; mu]`` BY the environment ON the robot, ``F_0`` axes, moment about
    ``point`` ((3,) m in the local coordinates of ``frame``).
    ``tau = -J_p(q)^T F`` with ``J_p`` the geometric Jacobian of the contact point
    (LOCAL_WORLD_ALIGNED: linear velocity of the point, angular velocity, ``F_0`` axes);
    ``base = [f; mu + p x f]`` (p the contact point in ``F_0``) moved into ``F_b``.
    Joints distal to the contact link get zero.
    """
    q = _check_q(robot, q)
    model = robot.pin_model
    n, dof = q.shape
    fid = _frame_id(model, frame, robot.name)
    point = _check_point(point)
    F = _check_wrench(F, n)
    jid = model.frames[fid].parentJoint
    local = model.frames[fid].placement.act(point)  # contact point in the parent joint's frame
    tau = np.zeros((n, dof))
    if jid == 0:
        p = np.broadcast_to(local, (n, 3))
    else:
        # Only the joints supporting the contact link respond (their columns of J).
        cols = [model.joints[j].idx_v for j in model.supports[jid] if j > 0]
        data = model.createData()
        p = np.empty((n, 3))
        for start in range(0, n, CHUNK):
            stop = min(start + CHUNK, n)
            J = np.empty((stop - start, 6, len(cols)))
            for k in range(start, stop):
                pin.computeJointJacobians(model, data, q[k])  # WORLD Jacobians, refreshes oMi
                J[k - start] = data.J[:, cols]
                p[k] = data.oMi[jid].act(local)
            w = _about_origin(F[start:stop], p[start:stop])
            # J_p^T F = J_0^T [f; mu + p x f], J_0 the WORLD (F_0 origin) Jacobian.
            tau[start:stop, cols] = -np.einsum("kij,ki->kj", J, w)
    return Expected(tau=tau, base=_to_sensor(_about_origin(F, p), robot.sensor_pose))


def frame_positions(
    robot: RobotModel, q: np.ndarray, frame: str, compiled: bool = False
) -> np.ndarray:
    """Origin of ``frame`` in ``F_0`` for each sample: (N, 3) m; pinocchio's forward
    kinematics per sample, or (``compiled``) the compiled kinematics pass of
    :func:`jacobians_at_points` (the same positions to rounding)."""
    if compiled:
        return np.ascontiguousarray(jacobians_at_points(robot, q, [(frame, np.zeros(3))])[1][:, 0])
    q = _check_q(robot, q)
    model = robot.pin_model
    fid = _frame_id(model, frame, robot.name)
    data = model.createData()
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[k])
        out[k] = pin.updateFramePlacement(model, data, fid).translation
    return out


def arm_pose(
    robot: RobotModel, q: np.ndarray, frames: Sequence[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The arm at one configuration ``q`` (rad): its skeleton, (S, 2, 3) m in ``F_0``, a segment
    from each joint's parent joint origin (``F_0``'s origin for the first) to the joint's own
    origin; and the placement in ``F_0`` of each frame in ``frames`` (4x4, homogeneous)."""
    q = _check_q(robot, np.asarray(q, dtype=float).reshape(1, -1))[0]
    model = robot.pin_model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    origins = [data.oMi[j].translation.copy() for j in range(model.njoints)]
    skeleton = np.array([[origins[model.parents[j]], origins[j]] for j in range(1, model.njoints)])
    placements = {}
    for frame in frames:
        fid = _frame_id(model, frame, robot.name)
        placements[frame] = pin.updateFramePlacement(model, data, fid).homogeneous.copy()
    return skeleton.reshape(-1, 2, 3), placements


# --------------------------------------------------------------------------------------------


def _rnea_loop(
    robot: RobotModel,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    contacts: Sequence[tuple[int, np.ndarray, np.ndarray]],
) -> Expected:
    model = robot.pin_model
    data = model.createData()
    n, dof = q.shape
    children = [j for j in range(1, model.njoints) if model.parents[j] == 0]
    tau = np.empty((n, dof))
    wrench0 = np.zeros((n, 6))
    fext_local = _fext_local(model, data, q, contacts, wrench0)
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    for k in range(n):
        try:
            if fext_local:
                for jid, w in fext_local.items():
                    fext[jid] = pin.Force(w[k])
                tau[k] = pin.rnea(model, data, q[k], v[k], a[k], fext)
            else:
                tau[k] = pin.rnea(model, data, q[k], v[k], a[k])
        except (ValueError, RuntimeError) as err:
            raise ModelError(f"RNEA failed for {robot.name} at sample {k}: {err}") from err
        f1 = pin.Force.Zero()
        for j in children:
            f1 = f1 + data.liMi[j].act(data.f[j])  # what the root's children receive, in F_0
        wrench0[k] -= f1.vector
    return Expected(tau=tau, base=_to_sensor(wrench0, robot.sensor_pose))


def _fext_local(
    model: Any,
    data: Any,
    q: np.ndarray,
    contacts: Sequence[tuple[int, np.ndarray, np.ndarray]],
    wrench0: np.ndarray,
) -> dict[int, np.ndarray]:
    """External wrenches per joint, (N, 6) in the joint's LOCAL frame about its origin.

    Contacts on the fixed base link (joint 0) go straight to the mount: added to ``wrench0``.
    """
    n = q.shape[0]
    joints = sorted({model.frames[fid].parentJoint for fid, _, _ in contacts} - {0})
    R = {j: np.empty((n, 3, 3)) for j in joints}
    t = {j: np.empty((n, 3)) for j in joints}
    if joints:
        for k in range(n):
            pin.forwardKinematics(model, data, q[k])  # rnea does not refresh oMi
            for j in joints:
                R[j][k] = data.oMi[j].rotation
                t[j][k] = data.oMi[j].translation
    out: dict[int, np.ndarray] = {}
    for fid, point, F in contacts:
        jid = model.frames[fid].parentJoint
        local = model.frames[fid].placement.act(point)
        if jid == 0:
            wrench0 += _about_origin(F, np.broadcast_to(local, (n, 3)))
            continue
        p = np.einsum("kij,j->ki", R[jid], local) + t[jid]
        w = _about_origin(F, p)
        # actInv of the joint placement: f_j = R^T f, n_j = R^T (n_0 - t x f).
        f = np.einsum("kji,kj->ki", R[jid], w[:, :3])
        m = np.einsum("kji,kj->ki", R[jid], w[:, 3:] - np.cross(t[jid], w[:, :3]))
        out[jid] = out.get(jid, 0.0) + np.hstack([f, m])
    return out


def _about_origin(F: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Wrenches ``[f; mu]`` (N, 6) at points p (N, 3), moved to the F_0 origin (docs/method.md
    §3.4)."""
    return np.hstack([F[:, :3], F[:, 3:] + np.cross(p, F[:, :3])])


def _free_flyer(model: Any) -> Any:
    """Copy of a fixed-base model under a free-flyer root joint whose body has zero inertia."""
    ff = pin.Model()
    ff.name = model.name
    ff.gravity = model.gravity
    root = ff.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "ftaudit_root")
    index = {0: root}
    for j in range(1, model.njoints):
        jid = ff.addJoint(
            index[model.parents[j]], model.joints[j], model.jointPlacements[j], model.names[j]
        )
        ff.appendBodyToJoint(jid, model.inertias[j], pin.SE3.Identity())
        index[j] = jid
    return ff


def _to_sensor(wrench0: np.ndarray, T: np.ndarray, *, in_place: bool = False) -> np.ndarray:
    """Wrenches (N, 6) in F_0 about its origin -> F_b about the sensor origin, ``T = T_0^b``
    (compiled; :func:`_to_sensor_reference` is the numpy form); ``in_place``: into wrench0's
    own memory (a C float64 array), which is returned."""
    w = np.ascontiguousarray(wrench0, dtype=np.float64)
    R = np.ascontiguousarray(T[:3, :3], dtype=np.float64)
    out = w if in_place and w is wrench0 else np.empty(w.shape)
    return np.asarray(
        kernels.to_sensor(w, R, np.ascontiguousarray(T[:3, 3], dtype=np.float64), out)
    )


def _to_sensor_reference(wrench0: np.ndarray, T: np.ndarray) -> np.ndarray:
    """:func:`_to_sensor` with numpy: ``f = R f_0``, ``m = R m_0 + r x f``."""
    R, r = T[:3, :3], T[:3, 3]
    f = wrench0[:, :3] @ R.T
    m = wrench0[:, 3:] @ R.T + np.cross(r, f)
    return np.ascontiguousarray(np.hstack([f, m]))


def _as_samples(x: Any, width: int, what: str, robot: RobotModel) -> np.ndarray:
    # a C float64 array is used as it is (read only here): no copy of an hour of samples
    arr = np.ascontiguousarray(x, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ModelError(
            f"{what} must have shape (N, {width}) for {robot.name}, found {np.shape(x)}"
        )
    return arr


def _check_q(robot: RobotModel, q: Any) -> np.ndarray:
    return _as_samples(q, robot.dof, "q", robot)


def _check_motion(
    robot: RobotModel, q: Any, v: Any, a: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = _as_samples(q, robot.dof, "q", robot)
    v = _as_samples(v, robot.dof, "v", robot)
    a = _as_samples(a, robot.dof, "a", robot)
    if not q.shape[0] == v.shape[0] == a.shape[0]:
        raise ModelError(
            f"q, v, a must have the same number of samples, found {q.shape[0]}, {v.shape[0]}, "
            f"{a.shape[0]}"
        )
    return q, v, a


def _check_point(point: Any) -> np.ndarray:
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,):
        raise ModelError(f"contact point must have shape (3,), found {p.shape}")
    return p.copy()


def _check_wrench(F: Any, n: int) -> np.ndarray:
    arr = np.asarray(F, dtype=np.float64)
    if arr.shape == (6,):
        return np.broadcast_to(arr, (n, 6))
    if arr.shape != (n, 6):
        raise ModelError(f"contact wrench F must have shape ({n}, 6) or (6,), found {arr.shape}")
    return arr


# ------------------------------------------------------------------------------------------
# payload identification (ftaudit.identify): the regressor of a load on the EE's body


def payload_regressor(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Joint-torque and base-wrench regressors of the inertial parameters of the EE's body.

    RNEA is linear in each body's dynamic parameters ``pi = [m, m c, I_o]`` (pinocchio order
    ``m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``, in the body's joint frame, I about its
    origin), so a payload rigidly on the EE adds ``Y pi``: returns ``Y_tau`` (N, dof, 10) N m per
    unit parameter and ``Y_base`` (N, 6, 10), the robot-on-mount wrench in the sensor frame, from
    the free-flyer model's regressor (its first six rows are the mount's wrench on the robot in
    ``F_0``; pinocchio's ``computeJointTorqueRegressor``, one call per sample).
    """
    q, v, a = _check_motion(robot, q, v, a)
    model = robot.pin_model
    ee = _frame_id(model, robot.ee_frame, robot.name)
    joint = int(model.frames[ee].parentJoint)
    if joint == 0:
        raise ModelError(f"EE frame '{robot.ee_frame}' of {robot.name} is on the fixed base")
    # free-flyer joint index = joint + 1; the regressor's columns skip the universe
    return _free_flyer_regressor(robot, q, v, a, slice(10 * joint, 10 * joint + 10))


def _free_flyer_regressor(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray, cols: slice
) -> tuple[np.ndarray, np.ndarray]:
    """The columns ``cols`` of pinocchio's ``computeJointTorqueRegressor`` on the free-flyer
    model (one call per sample, the root at rest at the origin) as joint-torque rows (N, dof, .)
    and robot-on-mount wrench rows in the sensor frame (N, 6, .): its first six rows are the
    mount's wrench on the robot in ``F_0``, turned and moved as :func:`expected_wrenches` does."""
    ff = _free_flyer(robot.pin_model)
    data = ff.createData()
    n, dof = q.shape
    width = len(range(*cols.indices(10 * (dof + 1))))
    Y = np.empty((n, 6 + dof, width))
    qf = np.zeros(dof + 7)
    qf[6] = 1.0
    vf = np.zeros(dof + 6)
    af = np.zeros(dof + 6)
    for k in range(n):
        qf[7:], vf[6:], af[6:] = q[k], v[k], a[k]
        try:
            Y[k] = pin.computeJointTorqueRegressor(ff, data, qf, vf, af)[:, cols]
        except (ValueError, RuntimeError) as err:
            raise ModelError(f"joint torque regressor failed for {robot.name}: {err}") from err
    R, r = robot.sensor_pose[:3, :3], robot.sensor_pose[:3, 3]
    f_b = np.einsum("ij,njk->nik", R, -Y[:, :3, :])
    m_b = np.einsum("ij,njk->nik", R, -Y[:, 3:6, :]) + np.cross(r[None, :, None], f_b, axis=1)
    return np.ascontiguousarray(Y[:, 6:, :]), np.concatenate([f_b, m_b], axis=1)


CONSISTENCY_ROUNDING = 1e-12  # relative: a pseudo-inertia eigenvalue this far below 0 is 0


def physically_consistent(pi: np.ndarray) -> bool:
    """True when the dynamic parameters (10,) have a positive mass and a positive semidefinite
    pseudo-inertia (the inertia's triangle inequalities), to rounding: a degenerate body (flat,
    a rod, a point mass) is the limit of real ones, and a fit can end as close to one as the
    pseudo-inertia's rounding (its smallest eigenvalue 1e-12 of the largest was seen; rounding
    then decides the sign)."""
    if not np.all(np.isfinite(pi)) or pi[0] <= 0:
        return False
    J = np.asarray(pin.Inertia.FromDynamicParameters(np.asarray(pi)).toPseudoInertia().toMatrix())
    ev = np.linalg.eigvalsh(0.5 * (J + J.T))
    return bool(ev.min() > -CONSISTENCY_ROUNDING * ev.max())


def payload_in_ee_frame(robot: RobotModel, pi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), COM (m, EE frame) and inertia about the COM (kg m^2, EE axes) of dynamic
    parameters pi (10,) given in the frame of the EE's parent joint."""
    model = robot.pin_model
    ee = _frame_id(model, robot.ee_frame, robot.name)
    inertia = pin.Inertia.FromDynamicParameters(np.asarray(pi, dtype=np.float64))
    local = model.frames[ee].placement.actInv(inertia)
    return float(local.mass), np.array(local.lever), np.array(local.inertia)


def payload_parameters(
    robot: RobotModel, mass: float, com: np.ndarray, inertia: np.ndarray
) -> np.ndarray:
    """The inverse of :func:`payload_in_ee_frame`: dynamic parameters (10,) in the joint frame."""
    model = robot.pin_model
    ee = _frame_id(model, robot.ee_frame, robot.name)
    local = pin.Inertia(
        float(mass), np.asarray(com, dtype=np.float64), np.asarray(inertia, dtype=np.float64)
    )
    return np.asarray(model.frames[ee].placement.act(local).toDynamicParameters())


def dynamic_parameters(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Dynamic parameters (10,) of a body: mass (kg), COM (m) and inertia about the COM
    (kg m^2), all in the frame the parameters are to be in."""
    body = pin.Inertia(
        float(mass), np.asarray(com, dtype=np.float64), np.asarray(inertia, dtype=np.float64)
    )
    return np.asarray(body.toDynamicParameters())


def body_from_parameters(pi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), COM (m) and inertia about the COM (kg m^2) of dynamic parameters pi (10,),
    in the frame the parameters are in (the inverse of :func:`dynamic_parameters`)."""
    body = pin.Inertia.FromDynamicParameters(np.asarray(pi, dtype=np.float64))
    return float(body.mass), np.array(body.lever), np.array(body.inertia)


def ee_joint_name(robot: RobotModel) -> str:
    """The moving joint whose body carries the EE frame (and a payload)."""
    model = robot.pin_model
    joint = int(model.frames[_frame_id(model, robot.ee_frame, robot.name)].parentJoint)
    if joint == 0:
        raise ModelError(f"EE frame '{robot.ee_frame}' of {robot.name} is on the fixed base")
    return str(model.names[joint])


def body_regressor(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Joint-torque and base-wrench regressors of every moving body's dynamic parameters.

    ``tau = Y_tau pi`` and ``base = Y_base pi`` with ``pi`` (10 dof,) the bodies' parameters in
    model joint order (:func:`model.body_parameters` flattened), as :func:`expected_wrenches`
    computes them: returns ``Y_tau`` (N, dof, 10 dof) and ``Y_base`` (N, 6, 10 dof), the
    robot-on-mount wrench in the sensor frame. From pinocchio's ``computeJointTorqueRegressor`` on
    the free-flyer model (one call per sample): its first six rows are the mount's wrench on
    the robot in ``F_0``, and its first 10 columns belong to the zero-inertia root body.
    """
    q, v, a = _check_motion(robot, q, v, a)
    return _free_flyer_regressor(robot, q, v, a, slice(10, None))


def _pseudo_inertia_basis() -> np.ndarray:
    B = np.zeros((10, 4, 4))
    B[0, 3, 3] = 1.0  # m
    for j in range(3):  # h = m c
        B[1 + j, j, 3] = B[1 + j, 3, j] = 1.0
    # Sigma = tr(I)/2 * 1 - I of I about the origin (Ixx, Ixy, Iyy, Ixz, Iyz, Izz)
    for k, (a, b) in enumerate(((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))):
        E = np.zeros((3, 3))
        E[a, b] = E[b, a] = 1.0
        B[4 + k, :3, :3] = 0.5 * np.trace(E) * np.eye(3) - E
    return B


PSEUDO_INERTIA_BASIS = _pseudo_inertia_basis()
"""(10, 4, 4): the pseudo-inertia [[Sigma, h], [h^T, m]] of dynamic parameters pi (pinocchio's
order, inertia about the origin) is ``sum_j pi_j B_j`` (linear; Wensing et al. 2017)."""


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """(4, 4) pseudo-inertia of dynamic parameters pi (10,); positive semidefinite exactly when
    the body is physically consistent (mass, triangle inequalities)."""
    return np.asarray(np.einsum("j,jab->ab", np.asarray(pi, dtype=float), PSEUDO_INERTIA_BASIS))
