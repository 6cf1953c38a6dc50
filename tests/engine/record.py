"""Logs from the independent engine: a controller tracks a trajectory in MuJoCo, the engine's
actuator torques and plate wrench are sampled on each sensor's own clock with its own noise,
and the log is written as a real bag/MCAP with the truth beside it.

The controller is computed torque on the engine's own mass matrix and bias forces (it does not
know the contacts): ``tau = M(q) (a_d + Kp (q_d - q) + Kd (v_d - v)) + c(q, v)``, recomputed at
every engine step (semi-implicit Euler at the greatest common period of the sensors). The joint
stream logs the engine's q (quantised like an encoder), v (plus white noise) and the actuator
torque (plus the sensor model); the F/T stream logs the plate sensor's wrench, sign-flipped to
robot-on-mount, on its own rate, with its header stamps ``true time + clock_offset_s``.

Sensor model per channel, drawn on the sensor's own samples: constant bias + random-walk drift
(intensity ``drift`` unit/sqrt(s)) + white noise, then quantisation.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ftaudit import ingest
from ftaudit.records import JointStream, LogFormat, WrenchStream
from tests.engine import motion, scene

JOINT_TOPIC = "/joint_states"
BASE_TOPIC = "/ft_sensor/wrench"
BASE_FRAME = "ft_sensor"
BOUNCE_S = 0.05  # contacts closer than this are the bounces of one impact
KP, KD = 400.0, 40.0  # 1/s^2, 1/s: the controller's critically damped 20 rad/s loop


@dataclass(frozen=True)
class Noise:
    """One sensor channel kind: white std, bias std, random-walk intensity, quantum."""

    white: float = 0.0
    bias: float = 0.0
    drift: float = 0.0  # unit / sqrt(s)
    quantum: float = 0.0


JOINT_NOISE = Noise(white=0.05, bias=0.2, drift=0.002, quantum=0.001)  # N m
FORCE_NOISE = Noise(white=0.35, bias=2.0, drift=0.01, quantum=0.01)  # N
MOMENT_NOISE = Noise(white=0.02, bias=0.2, drift=0.001, quantum=0.001)  # N m
NOISE_FREE: dict[str, Any] = dict(  # Scenario fields for a run without sensor noise or latency
    joint_noise=Noise(),
    force_noise=Noise(),
    moment_noise=Noise(),
    q_quantum=0.0,
    v_noise=0.0,
    latency_s=0.0,
)


@dataclass(frozen=True)
class Push:
    """A force on a link: ``force`` (N, world = robot base frame) at ``point`` (m, link frame),
    rising linearly over ``rise_s``, held, falling over ``rise_s``; ``start_s`` is when it starts
    to rise and ``start_s + duration_s`` when it has fallen to zero."""

    link: str
    start_s: float
    duration_s: float
    force: tuple[float, float, float]
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rise_s: float = 0.002


@dataclass(frozen=True)
class Obstacle:
    """A compliant sphere the probe on ``link`` runs into at ``at_s`` of the planned motion,
    ``depth`` m deep (the sphere is placed on the probe's planned path)."""

    link: str
    at_s: float
    depth: float = 0.02
    radius: float = 0.05
    probe: tuple[float, float, float] = (0.0, 0.0, 0.0)
    timeconst_s: float = 0.01


@dataclass(frozen=True)
class Scenario:
    robot: str = "panda"
    duration_s: float = 20.0
    seed: int = 0
    motion: motion.Kind = motion.Kind.SINES
    speed: float = 1.0  # scales the trajectory's velocities (share of the joints' limits / 2)
    joint_rate_hz: float = 1000.0
    ft_rate_hz: float | None = 1000.0  # None: no base sensor
    joint_torques: bool = True
    clock_offset_s: float = 0.0  # F/T header stamps = true time + offset
    joint_noise: Noise = JOINT_NOISE
    force_noise: Noise = FORCE_NOISE
    moment_noise: Noise = MOMENT_NOISE
    q_quantum: float = 2 * math.pi / 2**20  # rad, encoder resolution
    v_noise: float = 1e-3  # rad/s, white noise of the logged velocities
    pushes: tuple[Push, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    latency_s: float = 0.0003  # recorder receive time minus header stamp
    # engine steps per sample of the fastest sensor: its semi-implicit Euler step makes the
    # logged velocities lag the efforts (and the inertial wrench lead) by half a step
    substeps: int = 1


@dataclass
class Run:
    """The engine's record at its own step: noise-free sensor values and the truth."""

    t_ns: np.ndarray  # (K,) engine time
    q: np.ndarray
    v: np.ndarray
    qacc: np.ndarray
    tau: np.ndarray  # actuator torques
    wrench: np.ndarray  # (K, 6) robot-on-mount, sensor frame, plate weight included
    contact_force: np.ndarray  # (K,) N, norm of the external force on the robot
    joint_names: tuple[str, ...]
    events: list[dict[str, object]] = field(default_factory=list)


def _period_ns(rate_hz: float) -> int:
    p = round(1e9 / rate_hz)
    if abs(1e9 / p - rate_hz) > 1e-9 * rate_hz:
        raise ValueError(f"rate {rate_hz} Hz is not a whole number of ns")
    return p


def _step_ns(sc: Scenario) -> int:
    p = _period_ns(sc.joint_rate_hz)
    fastest = math.gcd(p, _period_ns(sc.ft_rate_hz)) if sc.ft_rate_hz else p
    if fastest % sc.substeps:
        raise ValueError(f"{sc.substeps} steps do not divide the sensors' {fastest} ns period")
    return fastest // sc.substeps


Sphere = tuple[str, tuple[float, ...], float, float]  # name, centre (world), radius, time constant


def build(
    sc: Scenario, plan: motion.Plan, step_s: float, spheres: tuple[Sphere, ...] = ()
) -> tuple[mujoco.MjModel, scene.Urdf]:
    """The scene: the robot, the probes and obstacles placed on the planned path; ``spheres``
    are obstacles fixed in the world that the links' own collision geometry touches."""
    text, locked = scene.urdf_text(sc.robot)
    urdf = scene.read_urdf(text, locked)
    placed = []
    if sc.obstacles:
        bare = mujoco.MjModel.from_xml_string(
            scene.mjcf(urdf, step_s, scene.Extras(sites=_probe_sites(sc)))
        )
        d = mujoco.MjData(bare)
        for i, ob in enumerate(sc.obstacles):
            k = round(ob.at_s / plan.dt)
            p0 = _site_at(bare, d, plan.q[k], f"probe{i}")
            p1 = _site_at(bare, d, plan.q[k + 1], f"probe{i}")
            u = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-12)
            side = np.cross(u, [0.0, 0.0, 1.0])  # beside the path: it grazes the sphere
            if np.linalg.norm(side) < 0.1:
                side = np.cross(u, [1.0, 0.0, 0.0])
            side /= np.linalg.norm(side)
            centre = p0 + side * (ob.radius + scene.Extras.probe_radius - ob.depth)
            placed.append((i, ob, centre))
    extras = scene.Extras(
        sites=_probe_sites(sc),
        probes=tuple((f"probe{i}", ob.link, ob.probe) for i, ob, _ in placed),
        obstacles=tuple(
            (f"obstacle{i}", tuple(c), ob.radius, ob.timeconst_s) for i, ob, c in placed
        )
        + spheres,
        link_geoms=bool(spheres),
        link_contacts=bool(spheres),
    )
    return mujoco.MjModel.from_xml_string(scene.mjcf(urdf, step_s, extras)), urdf


def _probe_sites(sc: Scenario) -> dict[str, tuple[str, tuple[float, float, float]]]:
    return {f"probe{i}": (ob.link, ob.probe) for i, ob in enumerate(sc.obstacles)}


def _site_at(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray, site: str) -> np.ndarray:
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    return np.array(d.site(site).xpos)


def _push_wrench(p: Push, t: float) -> float:
    """The push's force factor 0..1 at time t."""
    s = t - p.start_s
    if s <= 0 or s >= p.duration_s:
        return 0.0
    return min(1.0, s / p.rise_s, (p.duration_s - s) / p.rise_s)


def planned(sc: Scenario) -> motion.Plan:
    """The motion the controller tracks, at the engine's step (two steps past the end)."""
    dt = _step_ns(sc) * 1e-9
    text, locked = scene.urdf_text(sc.robot)
    urdf = scene.read_urdf(text, locked)
    # the joints in the order the engine numbers them (depth-first, as urdf.moving)
    order = {j.name: j for j in urdf.joints}
    lo = np.array([order[n].lower for n in urdf.moving])
    hi = np.array([order[n].upper for n in urdf.moving])
    vmax = np.array([order[n].velocity for n in urdf.moving])
    K = round(sc.duration_s / dt) + 1
    return motion.plan(sc.motion, K + 2, dt, lo, hi, vmax * sc.speed, sc.seed)


def simulate(
    sc: Scenario,
    link_forces: bool = False,
    spheres: tuple[Sphere, ...] = (),
    observe: Callable[[int, mujoco.MjModel, mujoco.MjData], None] | None = None,
) -> Run:
    """Run the engine; record every step (noise-free). With ``link_forces`` a push's force is
    ``force`` in the world at its first step and from then on fixed in its link's frame (a
    sticking contact: it turns with the link), else fixed in the world. ``spheres`` are as in
    ``build``; ``observe(k, m, d)``, when given, sees the engine's data at every step ``k``
    once its contacts and forces are computed."""
    step_ns = _step_ns(sc)
    dt = step_ns * 1e-9
    K = round(sc.duration_s / dt) + 1
    plan = planned(sc)
    m, urdf = build(sc, plan, dt, spheres)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    d = mujoco.MjData(m)
    nv = m.nv
    d.qpos[:] = plan.q[0]
    d.qvel[:] = plan.v[0]
    out = {k: np.empty((K, nv)) for k in ("q", "v", "qacc", "tau")}
    wrench = np.empty((K, 6))
    fc = np.zeros(K)
    push_bodies = [m.body(scene.BODY + p.link).id for p in sc.pushes]
    push_points = [np.array(p.point) for p in sc.pushes]
    held: list[np.ndarray | None] = [None] * len(sc.pushes)  # link_forces: in the link frame
    f6 = np.zeros(6)
    Ma = np.zeros(nv)
    for k in range(K):
        t = k * dt
        mujoco.mj_forward(m, d)
        a_cmd = plan.a[k] + KP * (plan.q[k] - d.qpos) + KD * (plan.v[k] - d.qvel)
        mujoco.mj_mulM(m, d, Ma, a_cmd)
        d.ctrl[:] = Ma + d.qfrc_bias
        total = np.zeros(3)
        d.xfrc_applied[:] = 0.0
        for i, (p, body, point) in enumerate(zip(sc.pushes, push_bodies, push_points, strict=True)):
            s = _push_wrench(p, t)
            if s > 0:
                R = d.xmat[body].reshape(3, 3)
                F = s * np.array(p.force)
                if link_forces:
                    f = held[i]
                    if f is None:
                        f = held[i] = R.T @ np.array(p.force)
                    F = s * (R @ f)
                world = d.xpos[body] + R @ point
                d.xfrc_applied[body, :3] += F
                d.xfrc_applied[body, 3:] += np.cross(world - d.xipos[body], F)
                total += F
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f6)
            total += d.contact[i].frame.reshape(3, 3).T @ f6[:3]
        out["q"][k] = d.qpos
        out["v"][k] = d.qvel
        out["qacc"][k] = d.qacc
        out["tau"][k] = d.actuator_force
        wrench[k, :3] = -d.sensordata[0:3]
        wrench[k, 3:] = -d.sensordata[3:6]
        fc[k] = np.linalg.norm(total)
        if observe is not None:
            observe(k, m, d)
        mujoco.mj_Euler(m, d)
    run = Run(
        t_ns=np.arange(K, dtype=np.int64) * step_ns,
        q=out["q"],
        v=out["v"],
        qacc=out["qacc"],
        tau=out["tau"],
        wrench=wrench,
        contact_force=fc,
        joint_names=urdf.moving,
    )
    run.events = _events(sc, run)
    return run


def _events(sc: Scenario, run: Run) -> list[dict[str, object]]:
    """The true contacts: pushes as scheduled, obstacle contacts where the engine saw force;
    each from the start of its first engine step with force to the end of its last."""
    out: list[dict[str, object]] = []
    t = run.t_ns * 1e-9
    step = float(t[1] - t[0]) if t.size > 1 else 0.0
    for p in sc.pushes:
        # as for the obstacle's contacts: from the start of the first engine step whose force
        # is not 0 to the end of the last (a step's force holds over the step; the push's is
        # 0 at its start_s)
        on = np.flatnonzero((t > p.start_s) & (t < p.start_s + p.duration_s))
        out.append(
            {
                "kind": "push",
                "link": p.link,
                "point": list(p.point),
                "start_s": float(t[on[0]]) if on.size else p.start_s,
                "end_s": float(t[on[-1]] + step) if on.size else p.start_s + p.duration_s,
                "peak_N": float(np.linalg.norm(p.force)),
            }
        )
    pushing = np.zeros(run.t_ns.size, dtype=bool)
    for p in sc.pushes:
        pushing |= (t > p.start_s) & (t < p.start_s + p.duration_s)
    touching = (run.contact_force > 1e-9) & ~pushing
    edges = np.flatnonzero(np.diff(np.concatenate([[0], touching.astype(np.int8), [0]])))
    spans: list[list[int]] = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if spans and t[a] - t[spans[-1][1] - 1] < BOUNCE_S:
            spans[-1][1] = b  # a bounce of the same impact
        else:
            spans.append([a, b])
    for i, (a, b) in enumerate(spans):
        ob = sc.obstacles[min(i, len(sc.obstacles) - 1)] if sc.obstacles else None
        out.append(
            {
                "kind": "obstacle",
                "link": ob.link if ob else "",
                "start_s": float(t[a]),
                "end_s": float(t[b - 1] + step),
                "peak_N": float(run.contact_force[a:b].max()),
            }
        )
    return sorted(out, key=lambda e: float(e["start_s"]))  # type: ignore[arg-type]


def _sensor(rng: np.random.Generator, x: np.ndarray, n: Noise, dt: float) -> np.ndarray:
    """x + bias + random walk + white, quantised, on the sensor's own samples."""
    N, c = x.shape
    y = x + rng.normal(0.0, n.bias, c) if n.bias else x.copy()
    if n.drift:
        y += np.cumsum(rng.normal(0.0, n.drift * math.sqrt(dt), (N, c)), axis=0)
    if n.white:
        y += rng.normal(0.0, n.white, (N, c))
    if n.quantum:
        y = np.round(y / n.quantum) * n.quantum
    return y


def streams(sc: Scenario, run: Run) -> tuple[JointStream, WrenchStream | None]:
    """The sensors' samples of the engine's record, with their noise and stamps."""
    rng = np.random.default_rng([sc.seed, 7])
    step_ns = int(run.t_ns[1] - run.t_ns[0])
    t0 = 1_700_000_000 * 10**9
    jn = _period_ns(sc.joint_rate_hz) // step_ns
    q = run.q[::jn]
    if sc.q_quantum:
        q = np.round(q / sc.q_quantum) * sc.q_quantum
    v = run.v[::jn] + rng.normal(0.0, sc.v_noise, q.shape) if sc.v_noise else run.v[::jn]
    jdt = jn * step_ns * 1e-9
    tau = _sensor(rng, run.tau[::jn], sc.joint_noise, jdt) if sc.joint_torques else None
    th = t0 + run.t_ns[::jn]
    lat = np.round(rng.exponential(sc.latency_s, th.size) * 1e9).astype(np.int64)
    lat = np.maximum.accumulate(th + lat) - th  # one publisher: received in order
    js = JointStream(
        topic=JOINT_TOPIC,
        names=run.joint_names,
        log_ns=th + lat,
        header_ns=th,
        position=q,
        velocity=v,
        effort=tau if tau is not None else np.full(q.shape, np.nan),
    )
    if sc.ft_rate_hz is None:
        return js, None
    fn = _period_ns(sc.ft_rate_hz) // step_ns
    fdt = fn * step_ns * 1e-9
    w = run.wrench[::fn]
    w = np.column_stack(
        [_sensor(rng, w[:, :3], sc.force_noise, fdt), _sensor(rng, w[:, 3:], sc.moment_noise, fdt)]
    )
    fh = t0 + run.t_ns[::fn] + round(sc.clock_offset_s * 1e9)
    ft = t0 + run.t_ns[::fn]
    flat = np.round(rng.exponential(sc.latency_s, fh.size) * 1e9).astype(np.int64)
    flat = np.maximum.accumulate(ft + flat) - ft
    ws = WrenchStream(
        topic=BASE_TOPIC,
        frame_id=BASE_FRAME,
        log_ns=ft + flat,
        header_ns=fh,
        wrench=w,
    )
    return js, ws


def write(
    sc: Scenario,
    path: Path,
    fmt: LogFormat = LogFormat.ROS2_MCAP,
    contacts: Callable[[Run], list[dict[str, object]]] | None = None,
    link_forces: bool = False,
    spheres: tuple[Sphere, ...] = (),
    observe: Callable[[int, mujoco.MjModel, mujoco.MjData], None] | None = None,
) -> Run:
    """Simulate ``sc`` (``link_forces``, ``spheres`` and ``observe`` as in ``simulate``) and
    write the log to ``path`` and its truth to ``<path>.truth.json``; ``contacts``, when given,
    makes the truth's ``contacts`` from the engine's record."""
    run = simulate(sc, link_forces, spheres, observe)
    js, ws = streams(sc, run)
    text, _ = scene.urdf_text(sc.robot)
    ingest.write_log(
        path, fmt, joints=[js], wrenches=[ws] if ws is not None else [], robot_description=text
    )
    truth = {
        "scenario": json.loads(json.dumps(asdict(sc), default=str)),
        "t0_ns": int(js.header_ns[0]),
        "events": run.events,
        "clock_offset_s": sc.clock_offset_s,
    }
    if contacts is not None:
        truth["contacts"] = contacts(run)
    Path(str(path) + ".truth.json").write_text(json.dumps(truth, indent=1), encoding="utf-8")
    return run
