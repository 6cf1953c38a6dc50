"""Pushes at known points on the links' own surfaces: the truth for judging contact localisation.

Every push acts at a point the engine finds on its link's URDF collision geometry
(``scene.Extras(link_geoms=True)``): a MuJoCo ray cast (``mj_ray``) over all the links' geoms
from a random point 0.5 m out towards a random point of the link's geom, kept when the first
geom it meets is the link's, the hit is not grazing, and the line along the outward normal is
clear of every link (a pusher can reach the point). The force points into the surface within a
friction cone about the inward normal: ``F = -|F| (n cos a + t sin a)``, ``t`` a random
tangent, ``a <= CONE_DEG``, at the posture the point was found in (the planned one at the
push's start). A ``Push`` holds its point fixed in the link frame; the logs are simulated with
``link_forces``, so its force too turns with the link from its first step (a sticking contact):
the controller yields to a push (on the panda's wrist by some 14 degrees for 20 N), and a force
fixed in the world would soon pull on the surface or slide along it.

Beside each log, the truth's ``contacts`` hold per push the link, the point, the outward normal
and the force in the link frame, and the point, the normal and the force in the world at the
start and at the middle of the hold (from the engine's own posture then).

Obstacles (``obstacle_suite``, logs of their own): compliant spheres fixed in the world that
the links' collision geometry touches (``record.simulate(spheres=...)``), each placed where
the planned motion sweeps one link into it once and no other link comes near it (``place_ball``
on the plan, with the convex hulls the engine's contacts use). Their truth comes from the
engine's contacts (``Touches``) at each contact span's strongest step: the link (geom -> body
-> link), the force-weighted mean of its contact positions, the force on the robot (the
obstacle's push on the link, from ``mj_contactForce`` in the contact frame, whose normal
points from geom1 to geom2) and the link frame's pose then.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from tests.engine import motion, record, scene

FOLDER = Path("/tmp/engine-locate-logs")
ROBOTS = ("panda", "ur5")
REACH_M = 0.5  # rays start this far out from the point they aim at
CONE_DEG = 20.0  # the force's largest angle to the inward normal
FORCE_N = (20.0, 150.0)  # the pushes' peak forces, log-uniform
BALL_FORCE_N = (20.0, 80.0)  # the obstacles' quasi-static forces, log-uniform (impacts add)
HOLD_S = (0.3, 0.6)  # how long a push holds its peak
RISE_S = (0.005, 0.02)
SPEED = (0.3, 0.6)  # the motion's share of the joints' velocity limits
FIRST_S = 1.2  # the first push's slot starts after the motion's fade-in
SLOT_S = 2.4  # a push starts in its slot's first 0.3 s and ends by 0.9 s: >= 1.5 s quiet after
GRAZE = 0.25  # a hit whose ray meets the surface at a cosine below this is cast again
TRIES = 500
TRUTH_VERSION = 4  # part of the logs' names: a new version writes them again
BALL_RADIUS_M = (0.03, 0.06)  # the obstacles' radii
BALL_OFFSET_M = 0.2  # an obstacle's centre lies at most its radius + this out along the normal
BALL_TIMECONST_S = 0.02  # its contact's time constant (its stiffness)
IMPACT_N = 120.0  # the largest impact force an obstacle may ask, Lambda_n v_n 2 / timeconst
APPROACH_COS = 0.5  # the surface point moves towards the obstacle at least this squarely
GRID_S = 0.02  # the planned motion is checked for contacts at this spacing
CLEAR_M = 0.02  # the other links and the rest of the motion keep this far off the obstacle
DEPTH_M = (0.004, 0.06)  # the planned motion's deepest penetration into the obstacle
TOUCH_S = 1.5  # an obstacle's planned contact lasts at most this and at least a tenth of it
BALL_LOG_S = 10.5  # an obstacle log's length
QUIET_S = 1.5  # the obstacles' planned contacts lie this far apart and from the log's ends
LOG_TRIES = 300  # tries to place an obstacle in a log
HULL_M = 0.002  # an obstacle's planned contact on a link's hull lies this near its surface
MIN_SPEED = 0.04  # m/s: the surface point's planned speed when it nears the obstacle
PROBE_M = 1e-3  # the radius of the point-like sphere whose distances to the links are measured
AHEAD_SPREAD = 0.5  # the rays that look for a leading point spread this much about its velocity


@dataclass(frozen=True)
class Surface:
    """A point on a link's collision surface (m) and its outward unit normal, in the link frame
    and in the world at the posture it was found in; ``geom`` is the engine's geom there."""

    link: str
    geom: str
    point_link: tuple[float, float, float]
    normal_link: tuple[float, float, float]
    point_world: tuple[float, float, float]
    normal_world: tuple[float, float, float]


@dataclass(frozen=True)
class Ball:
    """An obstacle: a compliant sphere fixed in the world (centre and radius, m) that the planned
    motion sweeps ``link`` into over ``touch_s``, deepest (``depth_m`` into it) at ``at_s``;
    ``force_N`` is the
    quasi-static force that depth asks of the controller, ``Kp Lambda_n depth`` (``Lambda_n``
    the link's inertia along the normal there, ``1 / (n' J M^-1 J' n)``)."""

    link: str
    at_s: float
    touch_s: tuple[float, float]
    centre: tuple[float, float, float]
    radius: float
    depth_m: float
    force_N: float
    timeconst_s: float = BALL_TIMECONST_S


@dataclass(frozen=True)
class Case:
    """A scenario and the surface point of each of its pushes (in the pushes' order), or the
    obstacles its motion runs the links into (in the order it meets them)."""

    scenario: record.Scenario
    surfaces: tuple[Surface, ...]
    balls: tuple[Ball, ...] = ()

    @property
    def spheres(self) -> tuple[record.Sphere, ...]:
        """The obstacles as the engine's world spheres, named ``ball<i>``."""
        return tuple(
            (f"ball{i}", b.centre, b.radius, b.timeconst_s) for i, b in enumerate(self.balls)
        )

    @property
    def name(self) -> str:
        text = json.dumps([TRUTH_VERSION, asdict(self)], default=str, sort_keys=True)
        sc = self.scenario
        return f"{sc.robot}-{sc.seed}-{hashlib.sha1(text.encode()).hexdigest()[:10]}"


def _vec3(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


@functools.cache
def engine(robot: str) -> tuple[mujoco.MjModel, scene.Urdf]:
    """The robot with its links' collision geometry (the truth's model; it is not simulated)."""
    text, locked = scene.urdf_text(robot)
    urdf = scene.read_urdf(text, locked)
    xml = scene.mjcf(urdf, 1e-3, scene.Extras(link_geoms=True))
    return mujoco.MjModel.from_xml_string(xml), urdf


def moved_by(urdf: scene.Urdf, link: str) -> str | None:
    """The joint that moves ``link``: its own or the nearest moving one above it (None: the
    link is welded to the mount)."""
    parent = {j.child: j for j in urdf.joints}
    while link in parent:
        j = parent[link]
        if j.kind != "fixed":
            return j.name
        link = j.parent
    return None


def surface_links(robot: str) -> tuple[str, ...]:
    """The links a push may touch: those with mass and collision geometry that a joint moves."""
    _, urdf = engine(robot)
    return tuple(
        link
        for link in urdf.collisions
        if link in urdf.inertials
        and urdf.inertials[link].mass > 0
        and moved_by(urdf, link) is not None
    )


def _at(m: mujoco.MjModel, q: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    return d


def ray(
    m: mujoco.MjModel, d: mujoco.MjData, start: np.ndarray, direction: np.ndarray
) -> tuple[float, int, np.ndarray]:
    """The first link geom on the ray ``start + x direction`` (unit direction): x (m, -1 when
    none), the geom's id and its outward normal there (world)."""
    group = np.zeros(6, np.uint8)
    group[scene.LINK_GROUP] = 1
    gid = np.full(1, -1, np.int32)
    normal = np.zeros(3)
    x = mujoco.mj_ray(m, d, start, direction, group, 1, -1, gid, normal)
    return float(x), int(gid[0]), normal


def surface_point(
    robot: str,
    link: str,
    q: np.ndarray,
    rng: np.random.Generator,
    ahead: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Surface:
    """A point on ``link``'s collision surface that a pusher can reach at the posture ``q``;
    with ``ahead`` (a world point's velocity), one the rays come to from ahead of it."""
    m, _ = engine(robot)
    d = _at(m, q)
    body = m.body(scene.BODY + link).id
    geoms = [
        g
        for g in range(m.ngeom)
        if m.geom_bodyid[g] == body and m.geom_group[g] == scene.LINK_GROUP
    ]
    if not geoms:
        raise ValueError(f"link {link!r} of {robot} has no collision geometry")
    R = d.xmat[body].reshape(3, 3)
    for _ in range(TRIES):
        g = int(rng.choice(geoms))
        centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        aim = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3) @ (
            centre + rng.uniform(-1, 1, 3) * half
        )
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        if ahead is not None:
            u = ahead(aim) / max(float(np.linalg.norm(ahead(aim))), 1e-12) + AHEAD_SPREAD * u
            u /= np.linalg.norm(u)
        x, hit, n = ray(m, d, aim + REACH_M * u, -u)
        if x < 0 or hit != g or n @ u < GRAZE:  # n faces the ray's start, along u
            continue
        p = aim + REACH_M * u - x * u
        back, hit_back, _ = ray(m, d, p + REACH_M * n, -n)  # the approach along the normal
        if hit_back != g or abs(back - REACH_M) > 1e-9:
            continue
        return Surface(
            link=link,
            geom=m.geom(g).name,
            point_link=_vec3(R.T @ (p - d.xpos[body])),
            normal_link=_vec3(R.T @ n),
            point_world=_vec3(p),
            normal_world=_vec3(n),
        )
    raise RuntimeError(f"no reachable point on {link!r} of {robot} in {TRIES} ray casts")


def force_into(normal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A force (N) into the surface of outward ``normal``, in the cone: -|F| (n cos a + t sin a)."""
    n = normal / np.linalg.norm(normal)
    t: np.ndarray = np.cross(n, rng.normal(size=3))
    t /= np.linalg.norm(t)
    a = math.radians(rng.uniform(0.0, CONE_DEG))
    size = math.exp(rng.uniform(math.log(FORCE_N[0]), math.log(FORCE_N[1])))
    F: np.ndarray = -size * (n * math.cos(a) + t * math.sin(a))
    return F


def _count(seed: int) -> int:
    return 3 + seed % 2


def _links(robot: str, seed: int, count: int) -> list[str]:
    """The pushes' links: consecutive in one fixed shuffle of the robot's links, seed after seed,
    so that seeds 1..k spread their pushes evenly over all the links."""
    links = surface_links(robot)
    cycle = np.random.default_rng([2027, ROBOTS.index(robot)]).permutation(len(links))
    first = sum(_count(k) for k in range(1, seed))
    return [links[cycle[(first + i) % len(links)]] for i in range(count)]


def scenario(robot: str, seed: int, count: int | None = None, *, noise_free: bool = False) -> Case:
    """A log of ``count`` (default 3 or 4) pushes on different links at points on their
    surfaces, into the surface, while the arm moves slowly; 8.7 s with 3 pushes, 11.1 s with 4."""
    rng = np.random.default_rng([seed, 2027, ROBOTS.index(robot)])
    n = _count(seed) if count is None else count
    links = _links(robot, seed, n)
    if len(set(links)) < n:
        raise ValueError(f"{n} pushes on different links, but {robot} has {len(set(links))}")
    base = record.Scenario(
        robot=robot,
        duration_s=round(FIRST_S + n * SLOT_S + 0.3, 6),
        seed=seed,
        motion=(motion.Kind.SINES, motion.Kind.MOVES)[int(rng.integers(2))],
        speed=float(rng.uniform(*SPEED)),
        **(record.NOISE_FREE if noise_free else {}),
    )
    plan = record.planned(base)
    pushes, surfaces = [], []
    for i, link in enumerate(links):
        rise = float(rng.uniform(*RISE_S))
        start = round(FIRST_S + i * SLOT_S + rng.uniform(0.0, 0.3), 4)
        s = surface_point(robot, link, plan.q[round(start / plan.dt)], rng)
        F = force_into(np.array(s.normal_world), rng)
        hold = float(rng.uniform(*HOLD_S))
        pushes.append(record.Push(link, start, hold + 2 * rise, _vec3(F), s.point_link, rise))
        surfaces.append(s)
    return Case(replace(base, pushes=tuple(pushes)), tuple(surfaces))


@functools.cache
def _probe_model(robot: str) -> mujoco.MjModel:
    """The robot's links and a point-like sphere (``probe``) that ``distances`` moves."""
    text, locked = scene.urdf_text(robot)
    urdf = scene.read_urdf(text, locked)
    probe = (("probe", (0.0, 0.0, 0.0), PROBE_M, BALL_TIMECONST_S),)
    extras = scene.Extras(obstacles=probe, link_geoms=True, link_contacts=True)
    return mujoco.MjModel.from_xml_string(scene.mjcf(urdf, 1e-3, extras))


@functools.cache
def _geom_places(robot: str, sc: record.Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The planned motion on the grid of ``GRID_S``: its postures (T, nq) and the centres of
    the links' geoms (T, ngeom, 3, world)."""
    m = _probe_model(robot)
    plan = record.planned(sc)
    every = round(GRID_S / plan.dt)
    q = plan.q[: round(sc.duration_s / plan.dt) + 1 : every]
    d = mujoco.MjData(m)
    centres = np.empty((len(q), m.ngeom, 3))
    for k, qk in enumerate(q):
        d.qpos[:] = qk
        mujoco.mj_kinematics(m, d)
        centres[k] = d.geom_xpos
    return q, centres


def distances(
    robot: str,
    sc: record.Scenario,
    point: np.ndarray,
    reach: float,
    only: str | None = None,
    span_s: tuple[float, float] | None = None,
) -> dict[str, np.ndarray]:
    """Per link (or for ``only``), the distance (m) from ``point`` (world) to the link's
    collision geometry (the convex hulls the engine's contacts use) along the planned motion
    on the grid of ``GRID_S`` (or its part in ``span_s``); ``reach`` where it is farther."""
    m = _probe_model(robot)
    q, centres = _geom_places(robot, sc)
    if span_s is not None:
        part = slice(max(0, round(span_s[0] / GRID_S)), round(span_s[1] / GRID_S) + 1)
        q, centres = q[part], centres[part]
    probe = m.geom("probe").id
    names = [m.body(m.geom_bodyid[g]).name.removeprefix(scene.BODY) for g in range(m.ngeom)]
    links = (m.geom_group == scene.LINK_GROUP) & np.array([only in (None, x) for x in names])
    near = (np.linalg.norm(centres - point, axis=2) - m.geom_rbound < reach) & links
    out = {names[g]: np.full(len(q), reach) for g in np.flatnonzero(links)}
    d = mujoco.MjData(m)
    fromto = np.zeros(6)
    for k in np.flatnonzero(near.any(axis=1)):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(m, d)
        d.geom_xpos[probe] = point
        for g in np.flatnonzero(near[k]):
            x = mujoco.mj_geomDistance(m, d, probe, g, reach, fromto) + PROBE_M
            out[names[g]][k] = min(out[names[g]][k], x)
    return out


def on_mesh(robot: str, q: np.ndarray, centre: np.ndarray, link: str) -> bool:
    """Whether the point of ``link``'s convex hulls nearest to ``centre`` (world) at the
    posture ``q`` lies on its own collision surface (within ``HULL_M``): a ray from the centre
    towards it meets the link's geometry there and not deeper, in a hollow the hull spans."""
    m = _probe_model(robot)
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    probe = m.geom("probe").id
    d.geom_xpos[probe] = centre
    body = m.body(scene.BODY + link).id
    best, fromto, near = math.inf, np.zeros(6), np.zeros(3)
    for g in np.flatnonzero((m.geom_bodyid == body) & (m.geom_group == scene.LINK_GROUP)):
        x = mujoco.mj_geomDistance(m, d, probe, g, 1.0, fromto)
        if x < best:
            best, near = x, fromto[3:].copy()
    u = (near - centre) / np.linalg.norm(near - centre)
    me, _ = engine(robot)
    x, hit, _ = ray(me, _at(me, q), centre, u)
    return bool(hit >= 0 and me.geom_bodyid[hit] == body and abs(x - (best + PROBE_M)) <= HULL_M)


def inertia_along(robot: str, q: np.ndarray, link: str, point: np.ndarray, n: np.ndarray) -> float:
    """The link's inertia (kg) at ``point`` (link frame) along ``n`` (world) at the posture
    ``q``: ``Lambda_n = 1 / (n' J M^-1 J' n)``, what the controller's ``Kp`` acts through."""
    m, _ = engine(robot)
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_fwdPosition(m, d)
    body = m.body(scene.BODY + link).id
    world = d.xpos[body] + d.xmat[body].reshape(3, 3) @ point
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jacp, None, world, body)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    j = n @ jacp
    return 1.0 / float(j @ np.linalg.solve(M, j))


def place_ball(sc: record.Scenario, link: str, t_s: float, rng: np.random.Generator) -> Ball | None:
    """An obstacle that the planned motion sweeps ``link`` into from ``t_s`` on, once, for at
    most ``TOUCH_S``, that no other link comes within ``CLEAR_M`` of (None when this try fails).

    A reachable point ``p`` of the link's surface at ``t_s`` that moves along its outward
    normal ``n``; a radius ``r`` and a depth drawn so that ``Kp Lambda_n depth`` is log-uniform
    in ``BALL_FORCE_N``; the centre ``p + rho n``, ``rho >= r`` found by bisection so that the
    link's closest planned approach to it is ``r - depth``."""
    m, _ = engine(sc.robot)
    plan = record.planned(sc)
    every = round(GRID_S / plan.dt)
    k = round(t_s / plan.dt)
    (x0, R0), (x1, R1) = (_pose(m, plan.q[j], link) for j in (k, k + every))

    def velocity(p: np.ndarray) -> np.ndarray:
        v: np.ndarray = (x1 - x0 + (R1 - R0) @ R0.T @ (p - x0)) / (every * plan.dt)
        return v

    try:
        s = surface_point(sc.robot, link, plan.q[k], rng, ahead=velocity)
    except RuntimeError:  # the link's leading side is covered
        return None
    p, n = np.array(s.point_world), np.array(s.normal_world)
    v = velocity(p)
    speed = float(np.linalg.norm(v))
    if speed < MIN_SPEED or v @ n < APPROACH_COS * speed:
        return None
    r = rng.uniform(*BALL_RADIUS_M)
    lam = inertia_along(sc.robot, plan.q[k], link, np.array(s.point_link), n)
    if lam * float(v @ n) * 2 / BALL_TIMECONST_S > IMPACT_N:  # the contact's damping stops it
        return None
    size = math.exp(rng.uniform(math.log(BALL_FORCE_N[0]), math.log(BALL_FORCE_N[1])))
    depth = min(max(size / (record.KP * lam), DEPTH_M[0]), DEPTH_M[1])
    reach = r + BALL_OFFSET_M + CLEAR_M

    def closest(rho: float) -> float:
        h = distances(sc.robot, sc, p + rho * n, reach, link, (t_s, t_s + TOUCH_S))
        return float(h[link].min())

    lo, hi = r, r + BALL_OFFSET_M
    if closest(lo) > r - depth or closest(hi) < r - depth:
        return None
    for _ in range(12):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if closest(mid) < r - depth else (lo, mid)
    centre = p + hi * n
    h = distances(sc.robot, sc, centre, reach)
    near = h.pop(link)
    inside = np.flatnonzero(near < r)
    grid_t = np.arange(near.size) * GRID_S
    around = (grid_t > grid_t[inside[0]] - 0.3) & (grid_t < grid_t[inside[-1]] + 0.3)
    if (
        inside[-1] - inside[0] + 1 != inside.size
        or grid_t[inside[0]] < t_s
        or grid_t[inside[-1]] > t_s + TOUCH_S
        or grid_t[inside[-1]] - grid_t[inside[0]] < TOUCH_S / 10
        or (near[~around] < r + CLEAR_M).any()
        or any((other < r + CLEAR_M).any() for other in h.values())
    ):
        return None
    at = float(grid_t[int(np.argmin(near))])
    if not on_mesh(sc.robot, _geom_places(sc.robot, sc)[0][int(np.argmin(near))], centre, link):
        return None
    span = (float(grid_t[inside[0]]), float(grid_t[inside[-1]]))
    return Ball(link, at, span, _vec3(centre), float(r), depth, record.KP * lam * depth)


def _obstacle_log(
    robot: str, seed: int, noise_free: bool = False
) -> tuple[record.Scenario, np.random.Generator]:
    """An obstacle log's scenario and the generator its obstacles are drawn from."""
    rng = np.random.default_rng([seed, 2028, ROBOTS.index(robot)])
    sc = record.Scenario(
        robot=robot,
        duration_s=BALL_LOG_S,
        seed=seed,
        motion=(motion.Kind.SINES, motion.Kind.MOVES)[int(rng.integers(2))],
        speed=float(rng.uniform(*SPEED)),
        **(record.NOISE_FREE if noise_free else {}),
    )
    return sc, rng


def obstacle_scenario(
    robot: str, seed: int, links: tuple[str, ...], count: int = 3, *, noise_free: bool = False
) -> Case:
    """A log of up to ``count`` obstacles that the slow motion runs different links into, their
    contacts ``QUIET_S`` apart and from the log's ends: tries at random times, each on the
    first of ``links`` (the most preferred first) the log has no obstacle for yet; 10.5 s."""
    sc, rng = _obstacle_log(robot, seed, noise_free)
    balls: list[Ball] = []
    for i in range(LOG_TRIES):
        free = [x for x in links if all(b.link != x for b in balls)]
        if len(balls) == count or not free:
            break
        t = float(rng.uniform(FIRST_S, sc.duration_s - QUIET_S))
        ball = place_ball(sc, free[i % len(free)], t, rng)
        if (
            ball is not None
            and all(
                ball.touch_s[0] > b.touch_s[1] + QUIET_S or b.touch_s[0] > ball.touch_s[1] + QUIET_S
                for b in balls
            )
            and ball.touch_s[1] < sc.duration_s - QUIET_S
        ):
            balls.append(ball)
    return _kept(Case(sc, (), tuple(sorted(balls, key=lambda b: b.at_s))))


def _kept(case: Case) -> Case:
    """The case with the obstacles the engine finds as planned: each touched in one contact
    span, by its link only, with a peak force in ``FORCE_N``, at a point on the link's own
    surface (``on_surface``; the engine's contacts are with the hulls of its meshes)."""
    if not case.balls:
        return case
    touches = Touches()
    run = record.simulate(case.scenario, spheres=case.spheres, observe=touches)
    truth = _obstacle_truth(case, touches, run)
    kept = []
    for i, ball in enumerate(case.balls):
        mine = [c for c in truth if f"ball{i}" in c["obstacles_touched"]]
        if len(mine) == 1 and (
            mine[0]["links_touched"] == [ball.link]
            and mine[0]["obstacles_touched"] == [f"ball{i}"]
            and FORCE_N[0] <= mine[0]["peak_N"] <= FORCE_N[1]
            and on_surface(case.scenario.robot, mine[0])
        ):
            kept.append(ball)
    return replace(case, balls=tuple(kept))


def on_surface(robot: str, contact: dict[str, Any], reach: float = 0.05) -> bool:
    """Whether an obstacle contact's point lies on its link's collision surface, within half
    the overlap and ``HULL_M``: a ray from ``reach`` out along the normal meets it there."""
    m, _ = engine(robot)
    d = _at(m, np.array(contact["q_peak"]))
    p, n = np.array(contact["point_world_m"]), np.array(contact["normal_world"])
    x, hit, _ = ray(m, d, p + reach * n, -n)
    body = m.body(scene.BODY + contact["link"]).id
    return bool(
        hit >= 0
        and m.geom_bodyid[hit] == body
        and abs(x - reach) <= contact["depth_m"] / 2 + HULL_M
    )


BALLS = 6  # obstacles per robot: its obstacle logs are seeds 11, 12, ... until they hold these


@functools.cache
def obstacle_suite(folder: Path = FOLDER) -> tuple[Case, ...]:
    """The obstacle logs: seed after seed, each log preferring the links the robot's logs have
    touched least (in one fixed shuffle). Placing them takes minutes, so the placements are
    kept in ``folder`` under a digest of the engine's and this module's code."""
    code = b"".join(f.read_bytes() for f in sorted(Path(record.__file__).parent.glob("*.py")))
    digest = hashlib.sha1(Path(__file__).read_bytes() + code).hexdigest()[:12]
    path = folder / f"obstacles-{digest}.json"
    if path.is_file():
        return tuple(
            Case(_obstacle_log(c["robot"], c["seed"])[0], (), tuple(map(_ball, c["balls"])))
            for c in json.loads(path.read_text(encoding="utf-8"))
        )
    out: list[Case] = []
    for robot in ROBOTS:
        links = surface_links(robot)
        order = np.random.default_rng([2028, ROBOTS.index(robot)]).permutation(len(links))
        used = dict.fromkeys(links, 0)
        for seed in range(11, 41):
            if sum(used.values()) >= BALLS:
                break
            prefer = sorted((links[i] for i in order), key=lambda x: used[x])
            case = obstacle_scenario(robot, seed, tuple(prefer), min(3, BALLS - sum(used.values())))
            for ball in case.balls:
                used[ball.link] += 1
            if case.balls:
                out.append(case)
    folder.mkdir(parents=True, exist_ok=True)
    text = [dict(robot=c.scenario.robot, seed=c.scenario.seed, balls=_balls(c)) for c in out]
    path.write_text(json.dumps(text, indent=1), encoding="utf-8")
    return tuple(out)


def _ball(b: dict[str, Any]) -> Ball:
    return Ball(**{**b, "touch_s": tuple(b["touch_s"]), "centre": tuple(b["centre"])})


def _pose(m: mujoco.MjModel, q: np.ndarray, link: str) -> tuple[np.ndarray, np.ndarray]:
    """The link frame's origin (m, world) and rotation at the posture ``q``."""
    d = _at(m, q)
    body = m.body(scene.BODY + link).id
    return d.xpos[body].copy(), d.xmat[body].reshape(3, 3).copy()


def _push_truth(case: Case, run: record.Run) -> list[dict[str, Any]]:
    """The pushes' contacts: their points, normals and forces (fixed on the link from the first
    step) carried by the engine's own postures; the peak is the middle of the hold."""
    m, urdf = engine(case.scenario.robot)
    dt = float(run.t_ns[1] - run.t_ns[0]) * 1e-9
    events = [e for e in run.events if e["kind"] == "push"]
    out: list[dict[str, Any]] = []
    for p, s in zip(case.scenario.pushes, case.surfaces, strict=True):
        ev = next(e for e in events if e["link"] == p.link and e["point"] == list(p.point))
        start, end = float(ev["start_s"]), float(ev["end_s"])  # type: ignore[arg-type]
        peak = p.start_s + p.duration_s / 2
        (x0, R0), (x1, R1) = (_pose(m, run.q[round(t / dt)], p.link) for t in (start, peak))
        point, normal = np.array(p.point), np.array(s.normal_link)
        f = R0.T @ np.array(p.force)  # in the link frame from the first step on
        out.append(
            {
                "kind": "push",
                "link": p.link,
                "moved_by": moved_by(urdf, p.link),
                "geom": s.geom,
                "start_s": start,
                "end_s": end,
                "peak_s": peak,
                "point_link_m": list(s.point_link),
                "normal_link": list(s.normal_link),
                "point_world_start_m": (x0 + R0 @ point).tolist(),
                "point_world_peak_m": (x1 + R1 @ point).tolist(),
                "normal_world_start": (R0 @ normal).tolist(),
                "normal_world_peak": (R1 @ normal).tolist(),
                "force_link_N": f.tolist(),
                "force_world_start_N": (R0 @ f).tolist(),
                "force_world_N": (R1 @ f).tolist(),
                "peak_N": float(np.linalg.norm(f)),
                "cone_deg": _cone_deg(f, normal),
            }
        )
    return out


@dataclass(frozen=True)
class Touch:
    """One engine contact of an obstacle with a link: the link, its geom and the obstacle's,
    the contact's position (m, world: halfway through the overlap), the force on the robot
    (N, world: the obstacle's push on the link), the link's outward normal (world), the
    overlap (m) and the link frame's pose (origin m, rotation, world)."""

    link: str
    geom: str
    obstacle: str
    point: np.ndarray
    force: np.ndarray
    normal: np.ndarray
    depth: float
    x: np.ndarray
    R: np.ndarray


class Touches:
    """The links' contacts with the obstacles at every engine step that has any (an observer
    for ``record.simulate``)."""

    def __init__(self) -> None:
        self.steps: dict[int, list[Touch]] = {}
        self._f6 = np.zeros(6)

    def __call__(self, k: int, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        rows = []
        for i in range(d.ncon):
            c = d.contact[i]
            mujoco.mj_contactForce(m, d, i, self._f6)
            frame = c.frame.reshape(3, 3)  # rows: the normal from geom1 to geom2, tangents
            on2 = frame.T @ self._f6[:3]  # the force on geom2 (from geom1)
            g1, g2 = int(c.geom1), int(c.geom2)
            robot_is_2 = m.geom_bodyid[g2] != 0
            g, other = (g2, g1) if robot_is_2 else (g1, g2)
            body = int(m.geom_bodyid[g])
            rows.append(
                Touch(
                    link=m.body(body).name.removeprefix(scene.BODY),
                    geom=m.geom(g).name,
                    obstacle=m.geom(other).name,
                    point=c.pos.copy(),
                    force=on2 if robot_is_2 else -on2,
                    normal=-frame[0] if robot_is_2 else frame[0].copy(),
                    depth=-float(c.dist),
                    x=d.xpos[body].copy(),
                    R=d.xmat[body].reshape(3, 3).copy(),
                )
            )
        if rows:
            self.steps[k] = rows


def _obstacle_truth(case: Case, touches: Touches, run: record.Run) -> list[dict[str, Any]]:
    """The obstacles' contacts, one per contact span of the engine's record, at its strongest
    step: the link the most force acts on, the force-weighted mean of its contact positions,
    the total force on it (N, on the robot) and its frame's pose then."""
    _, urdf = engine(case.scenario.robot)
    dt = float(run.t_ns[1] - run.t_ns[0]) * 1e-9
    plan = record.planned(case.scenario)
    out: list[dict[str, Any]] = []
    for ev in (e for e in run.events if e["kind"] == "obstacle"):
        start, end = float(ev["start_s"]), float(ev["end_s"])  # type: ignore[arg-type]
        span = [k for k in range(round(start / dt), round(end / dt)) if k in touches.steps]
        k = max(span, key=lambda j: np.linalg.norm(sum(t.force for t in touches.steps[j])))
        rows = touches.steps[k]
        link = max({t.link for t in rows}, key=lambda x: sum(
            float(np.linalg.norm(t.force)) for t in rows if t.link == x))  # fmt: skip
        mine = [t for t in rows if t.link == link]
        w = np.array([np.linalg.norm(t.force) for t in mine])
        point = (w @ np.array([t.point for t in mine])) / w.sum()
        normal = w @ np.array([t.normal for t in mine])
        normal /= np.linalg.norm(normal)
        F = np.sum([t.force for t in mine], axis=0)
        x, R = mine[0].x, mine[0].R
        after = slice(round((end + 0.5) / dt), round((end + 0.6) / dt))
        out.append(
            {
                "kind": "obstacle",
                "link": link,
                "moved_by": moved_by(urdf, link),
                "geom": mine[int(np.argmax(w))].geom,
                "obstacle": mine[0].obstacle,
                "links_touched": sorted({t.link for k in span for t in touches.steps[k]}),
                "obstacles_touched": sorted({t.obstacle for k in span for t in touches.steps[k]}),
                "start_s": start,
                "end_s": end,
                "peak_s": float(run.t_ns[k]) * 1e-9,  # the clock of the events
                "q_peak": run.q[k].tolist(),
                "link_origin_m": x.tolist(),
                "link_rotation": R.tolist(),
                "point_world_m": point.tolist(),
                "point_link_m": (R.T @ (point - x)).tolist(),
                "normal_world": normal.tolist(),
                "normal_link": (R.T @ normal).tolist(),
                "force_world_N": F.tolist(),
                "force_link_N": (R.T @ F).tolist(),
                "peak_N": float(np.linalg.norm(F)),
                "cone_deg": _cone_deg(F, normal),
                "depth_m": max(t.depth for t in mine),
                "contacts": len(mine),
                "tracking_after_rad": float(np.abs(run.q[after] - plan.q[after]).max()),
            }
        )
    return out


def _cone_deg(F: np.ndarray, normal: np.ndarray) -> float:
    """The angle (deg) of the force on the link to the inward normal ``-normal``."""
    c = -(F @ normal) / (np.linalg.norm(F) * np.linalg.norm(normal))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def log_for(case: Case, folder: Path = FOLDER) -> Path:
    """The case's log in ``folder`` (written once; reused while its scenario is the same)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{case.name}.mcap"
    truth = Path(str(path) + ".truth.json")
    if truth.is_file() and path.is_file():
        got = json.loads(truth.read_text(encoding="utf-8"))
        want = json.loads(json.dumps(asdict(case.scenario), default=str))
        normals = [list(s.normal_link) for s in case.surfaces]
        pushes = [c["normal_link"] for c in got.get("contacts", []) if c["kind"] == "push"]
        if got["scenario"] == want and pushes == normals and got.get("balls", []) == _balls(case):
            return path
    path.unlink(missing_ok=True)
    truth.unlink(missing_ok=True)
    if not case.balls:
        record.write(
            case.scenario, path, contacts=functools.partial(_push_truth, case), link_forces=True
        )
        return path
    touches = Touches()
    record.write(
        case.scenario,
        path,
        contacts=functools.partial(_obstacle_truth, case, touches),
        spheres=case.spheres,
        observe=touches,
    )
    got = json.loads(truth.read_text(encoding="utf-8"))
    got["balls"] = _balls(case)
    truth.write_text(json.dumps(got, indent=1), encoding="utf-8")
    return path


def _balls(case: Case) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = json.loads(json.dumps([asdict(b) for b in case.balls]))
    return out


SUITE: tuple[Case, ...] = tuple(scenario("panda", s) for s in range(1, 7)) + tuple(
    scenario("ur5", s) for s in (1, 2)
)


class Kind(enum.StrEnum):
    """What made a contact: a push at a known point, or an obstacle the motion ran into."""

    PUSH = "push"
    OBSTACLE = "obstacle"


@dataclass(frozen=True)
class Located:
    """One true contact (a push or an obstacle's, ``kind``) and one layout's estimate of the
    event that overlaps it (``found`` False: no event did): whether the layout placed a point,
    whether its most probable link is the contact's, the probability it gives that link, and
    where the link is right the point's distance from the contact's (link frame, m), its stated
    uncertainty (m) and the force's error at the estimate's strongest sample against the
    contact's peak (N)."""

    log: str
    robot: str
    kind: Kind
    link: str
    peak_N: float
    layout: str
    found: bool
    isolated: bool = False
    link_right: bool = False
    probability: float = 0.0
    point_error_m: float | None = None
    point_uncertainty_m: float | None = None
    force_N: float | None = None


def localisation(case: Case, path: Path, cfg: Any = None) -> list[Located]:
    """Every true contact of a case's log with each layout's estimate of the event matched to
    it (the event that overlaps the contact, the nearest onset first), from
    ``pipeline.analyze``."""
    from ftaudit import pipeline
    from ftaudit.config import CellConfig

    truth = json.loads(Path(str(path) + ".truth.json").read_text(encoding="utf-8"))
    a = pipeline.analyze(path, cfg or CellConfig())
    shift = float(a.grid.t_ns[0] - truth["t0_ns"]) * 1e-9
    events = [(e.t_start_s + shift, e.t_end_s + shift, e) for e in a.events.events]
    out = []
    for c in truth["contacts"]:
        s, e = float(c["start_s"]), float(c["end_s"])
        hit = [x for x in events if x[0] <= e + 0.05 and x[1] >= s - 0.05]
        base = dict(
            log=path.name,
            robot=case.scenario.robot,
            kind=Kind(c["kind"]),
            link=c["link"],
            peak_N=c["peak_N"],
        )
        if not hit:
            out += [Located(**base, layout=n, found=False) for n in ("joints", "base", "fused")]
            continue
        ev = min(hit, key=lambda x: abs(x[0] - s))[2]
        for name, est in ev.contact.items():
            best = est.best
            right = best is not None and best.link == c["link"]
            prob = next((k.probability for k in est.candidates if k.link == c["link"]), 0.0)
            err = unc = force = None
            if right and best is not None and best.point_link_m is not None:
                err = float(np.linalg.norm(np.array(best.point_link_m) - c["point_link_m"]))
                unc = best.point_uncertainty_m
            if best is not None and best.force_world_N is not None:
                force = float(np.linalg.norm(best.force_world_N)) - float(c["peak_N"])
            out.append(Located(**base, layout=name, found=True, isolated=est.isolated,
                               link_right=right, probability=prob, point_error_m=err,
                               point_uncertainty_m=unc, force_N=force))  # fmt: skip
    return out


def cases() -> tuple[Case, ...]:
    """The whole suite: the push logs, then the obstacle logs."""
    return SUITE + obstacle_suite()


@functools.cache
def located() -> tuple[Located, ...]:
    """Every contact of the whole suite, located (its logs written first where they are not)."""
    out: list[Located] = []
    for case in cases():
        out += localisation(case, log_for(case))
    return tuple(out)
