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
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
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
HOLD_S = (0.3, 0.6)  # how long a push holds its peak
RISE_S = (0.005, 0.02)
SPEED = (0.3, 0.6)  # the motion's share of the joints' velocity limits
FIRST_S = 1.2  # the first push's slot starts after the motion's fade-in
SLOT_S = 2.4  # a push starts in its slot's first 0.3 s and ends by 0.9 s: >= 1.5 s quiet after
GRAZE = 0.25  # a hit whose ray meets the surface at a cosine below this is cast again
TRIES = 500
TRUTH_VERSION = 2  # part of the logs' names: a new version writes them again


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
class Case:
    """A scenario and the surface point of each of its pushes (in the pushes' order)."""

    scenario: record.Scenario
    surfaces: tuple[Surface, ...]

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


def surface_point(robot: str, link: str, q: np.ndarray, rng: np.random.Generator) -> Surface:
    """A point on ``link``'s collision surface that a pusher can reach at the posture ``q``."""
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
        if (
            got["scenario"] == want
            and [c["normal_link"] for c in got.get("contacts", [])] == normals
        ):
            return path
    path.unlink(missing_ok=True)
    truth.unlink(missing_ok=True)
    record.write(
        case.scenario, path, contacts=functools.partial(_push_truth, case), link_forces=True
    )
    return path


SUITE: tuple[Case, ...] = tuple(scenario("panda", s) for s in range(1, 7)) + tuple(
    scenario("ur5", s) for s in (1, 2)
)


@dataclass(frozen=True)
class Located:
    """One push and one layout's estimate of the event that overlaps it (``found`` False: no
    event did): whether the layout placed a point, whether its most probable link is the
    push's, the probability it gives that link, and where the link is right the point's
    distance from the push's (link frame, m), its stated uncertainty (m) and the force's error
    at the estimate's strongest sample against the push's peak (N)."""

    log: str
    robot: str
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
    """Every push of a case's log with each layout's estimate of the event matched to it (the
    event that overlaps the push, the nearest onset first), from ``pipeline.analyze``."""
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
        base = dict(log=path.name, robot=case.scenario.robot, link=c["link"], peak_N=c["peak_N"])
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
