"""Synthetic logs with ground truth: the report's scenario, contact events and a sensor model.

The motion is the report's (section "generátor pohybu"): every joint follows its own sinusoid
``q_i(t) = c_i + A_i sin(2 pi f_i t + phi_i)`` with analytic v and a, kept inside the joint's
position and velocity limits. An optional end-effector wrench is generated the same way, one
sinusoid per component (the report's signal (1)). Contact events add a wrench on a chosen frame
(half-sine, ramp-and-hold "clamp", or step profile). The clean sensor readings come from
``dynamics.rnea_with_contacts`` (RNEA with external forces, an independent path from the
transfer formulas the tests check); each channel then gets the sensor model
``y = clip(quantise(x + b + drift(t) + white), +-range)``.

The simulated robot may differ from the model the log records on /robot_description (the one an
analysis is given): an unknown EE payload (``payload``), and per-link perturbations of the
moving bodies (``perturb_mass``, ``perturb_com``, ``perturb_inertia``; :func:`perturb_bodies`),
drawn from their own stream of the seed, so the motion and the sensor noise are those of the
unperturbed log of the same seed. The truth sidecar then holds the simulated bodies' dynamic
parameters, and ``<log>.truth.urdf`` is the simulated model.

Everything is drawn from ``np.random.default_rng(seed)``: the same seed gives the same log.
"""

from __future__ import annotations

import enum
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ftaudit import dynamics, ingest, model
from ftaudit.config import pose_matrix
from ftaudit.errors import ConfigError
from ftaudit.records import JointStream, LogFormat, WrenchStream

JOINT_TOPIC = "/joint_states"
BASE_TOPIC = "/ft_base/wrench"
BASE_FRAME = "ft_base"


class Profile(enum.Enum):
    """Time profile of a contact force."""

    HALF_SINE = "half-sine"  # a transient bump: F sin(pi s / T)
    CLAMP = "clamp"  # a slowly building quasi-static clamp: linear ramp to F over T/2, then hold
    STEP = "step"  # on at full force for T
    RAMP = "ramp"  # linear from 0 to F over T, then released


@dataclass(frozen=True)
class Contact:
    """A contact event: force (N) and moment (N m) in the robot base frame, on ``frame``."""

    frame: str
    start_s: float
    duration_s: float
    force: tuple[float, float, float]
    moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in the frame's local coordinates
    profile: Profile = Profile.HALF_SINE


@dataclass(frozen=True)
class SensorNoise:
    """Sensor model of one layout, per channel kind (force channels / moment or torque channels).

    white: standard deviation of white noise; bias_std: spread of the constant offset drawn per
    channel; drift: random-walk intensity (unit/sqrt(s)); quantum: resolution step (0 = none);
    range: saturation limit (+-, inf = none). Units N for forces, N m for moments and torques.
    """

    white: float = 0.0
    bias_std: float = 0.0
    drift: float = 0.0
    quantum: float = 0.0
    range: float = float("inf")


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a synthetic log."""

    robot: str = "lwa4d"
    duration_s: float = 10.0
    rate_hz: float = 1000.0
    base_rate_hz: float | None = None  # None: same as the joint rate
    seed: int = 0
    joints_present: bool = True
    base_present: bool = True
    velocity_logged: bool = True
    static: bool = False  # hold the start pose for the whole log (a static log for the noise study)
    rest_s: float = 0.0  # hold the start pose this long, then blend into motion (REST_BLEND_S)
    payload: model.Payload | None = None  # carried by the simulated robot; the log's URDF
    # (robot_description) stays the nominal one, so the analysis does not know it
    perturb_mass: float = 0.0  # each moving body's mass times 1 +- this (random sign)
    perturb_com: float = 0.0  # m, each body's COM moved this far in a random direction
    perturb_inertia: float = 0.0  # each inertia about the COM times 1 +- this (and the mass factor)
    perturb_seed: int | None = None  # the perturbations' seed (None: seed); logs of one robot
    contacts: tuple[Contact, ...] = ()
    ee_wrench: tuple[float, float] = (
        0.0,
        0.0,
    )  # sinusoid amplitudes (N, N m) of the report's EE wrench
    joint_noise: SensorNoise = field(default_factory=SensorNoise)
    base_force_noise: SensorNoise = field(default_factory=SensorNoise)
    base_moment_noise: SensorNoise = field(default_factory=SensorNoise)
    clock_offset_s: float = 0.0  # F/T header stamps = true time + offset
    sensor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # T_0^b translation
    sensor_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # T_0^b rotation
    latency_s: float = 0.0003  # recorder receive time minus header stamp (mean)


REALISTIC_JOINT_NOISE = SensorNoise(white=0.05, bias_std=0.2, drift=0.002, quantum=0.001)
REALISTIC_FORCE_NOISE = SensorNoise(white=0.3, bias_std=2.0, drift=0.01, quantum=0.01, range=1500)
REALISTIC_MOMENT_NOISE = SensorNoise(
    white=0.02, bias_std=0.2, drift=0.001, quantum=0.001, range=200
)


def default_contacts(cfg: SimConfig, ee_frame: str, mid_frame: str) -> tuple[Contact, ...]:
    """The demo's events: a transient bump on the EE and a slow clamp on a middle link."""
    d = cfg.duration_s
    return (
        Contact(ee_frame, 0.35 * d, min(0.3, 0.1 * d), (0.0, 25.0, -30.0)),
        Contact(mid_frame, 0.7 * d, min(2.0, 0.2 * d), (40.0, 0.0, 0.0), profile=Profile.CLAMP),
    )


@dataclass(frozen=True)
class Truth:
    """Ground truth of a simulated log (arrays on the joint clock; see ``save``)."""

    t_ns: np.ndarray  # (N,) int64, true sample times
    q: np.ndarray  # (N, dof) rad
    v: np.ndarray  # (N, dof) rad/s
    a: np.ndarray  # (N, dof) rad/s^2
    tau_clean: np.ndarray  # (N, dof) N m, noise-free joint torque sensor readings
    base_clean: np.ndarray  # (N, 6) noise-free base F/T reading (sensor frame)
    tau_ext: np.ndarray  # (N, dof) N m, part of tau_clean due to contacts/EE wrench
    base_ext: np.ndarray  # (N, 6) part of base_clean due to contacts/EE wrench
    contact_active: np.ndarray  # (N,) bool
    joint_offset: np.ndarray  # (N, dof) N m, slow sensor error: constant bias + random-walk drift
    base_offset: np.ndarray  # (N, 6) the same for the base sensor (sensor frame)
    joint_names: tuple[str, ...]
    load_frames: tuple[str, ...]  # frame of each applied load (EE wrench, contacts)
    load_points: np.ndarray  # (K, 3) m, application points in the frames' local coordinates
    load_F: np.ndarray  # (K, N, 6) [f; mu] N, N m in the robot base frame, by environment on robot
    body_links: tuple[str, ...] = ()  # URDF link of each moving body
    body_parameters: np.ndarray = field(default_factory=lambda: np.zeros((0, 10)))  # (dof, 10)
    # simulated dynamic parameters per body (model.body_parameters: joint frame, pinocchio
    # order), payload included
    nominal_parameters: np.ndarray = field(default_factory=lambda: np.zeros((0, 10)))  # (dof, 10)
    # the same of the recorded (nominal) model

    def save(self, path: Path, cfg: SimConfig) -> None:
        """Write ``path`` (.npz arrays) and ``path`` with .json (the configuration)."""
        arrays: dict[str, np.ndarray] = {
            k: v for k, v in asdict_shallow(self).items() if isinstance(v, np.ndarray)
        }
        arrays["joint_names"] = np.array(self.joint_names)
        arrays["load_frames"] = np.array(self.load_frames, dtype=str)
        arrays["body_links"] = np.array(self.body_links, dtype=str)
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
        meta = _jsonable(asdict(cfg))
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")


def asdict_shallow(obj: object) -> dict[str, object]:
    """Fields of a dataclass without deep-copying arrays."""
    return {k: getattr(obj, k) for k in obj.__dataclass_fields__}  # type: ignore[attr-defined]


def _jsonable(x: object) -> object:
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    return x


@dataclass(frozen=True)
class SimResult:
    """The streams to write, the URDF to record, and the truth."""

    joints: JointStream
    base: WrenchStream | None
    robot: model.RobotModel  # the simulated robot (perturbed, payload merged)
    robot_description: str | None  # the nominal URDF, recorded in the log
    truth: Truth


def _trajectory(
    rng: np.random.Generator,
    t: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    vmax: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = lo.size
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    span = hi - lo
    amp = rng.uniform(0.15, 0.35, n) * np.minimum(span, 2 * np.pi) / 2
    centre = (lo + hi) / 2 + rng.uniform(-0.3, 0.3, n) * (span / 2 - amp)
    freq = rng.uniform(0.08, 0.4, n)
    vlim = np.where(np.isfinite(vmax) & (vmax > 0), vmax, 2.0)
    freq = np.minimum(freq, 0.7 * vlim / (2 * np.pi * amp))
    phase = rng.uniform(0, 2 * np.pi, n)
    w = 2 * np.pi * freq
    arg = np.outer(t, w) + phase
    q = centre + amp * np.sin(arg)
    v = amp * w * np.cos(arg)
    a = -amp * w**2 * np.sin(arg)
    return q, v, a


def _profile(c: Contact, t: np.ndarray) -> np.ndarray:
    s = (t - c.start_s) / c.duration_s
    inside = (s >= 0) & (s < 1)
    if c.profile is Profile.HALF_SINE:
        g = np.sin(np.pi * s)
    elif c.profile is Profile.CLAMP:
        g = np.minimum(2 * s, 1.0)
    elif c.profile is Profile.RAMP:
        g = s
    else:
        g = np.ones_like(s)
    return np.where(inside, g, 0.0)


def _sensor(
    rng: np.random.Generator, clean: np.ndarray, noise: SensorNoise, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Readings and the slow sensor error (bias + drift, (N, m)) of one channel group."""
    n, m = clean.shape
    bias = np.asarray(rng.normal(0.0, noise.bias_std, m) if noise.bias_std > 0 else np.zeros(m))
    offset = np.broadcast_to(bias, (n, m)).copy()
    if noise.drift > 0:
        offset += np.cumsum(rng.normal(0.0, noise.drift * np.sqrt(dt), (n, m)), axis=0)
    y = clean + offset
    if noise.white > 0:
        y = y + rng.normal(0.0, noise.white, (n, m))
    if noise.quantum > 0:
        y = np.round(y / noise.quantum) * noise.quantum
    if np.isfinite(noise.range):
        y = np.clip(y, -noise.range, noise.range)
    return y, offset


REST_BLEND_S = 2.0


def _start_at_rest(
    t: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, rest_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q0 + w(t) (q(t) - q0)`` with a quintic smoothstep w from 0 at rest_s to 1 at rest_s +
    REST_BLEND_S: at rest before, the motion after, position, velocity and acceleration
    continuous (exact derivatives by the product rule)."""
    x = np.clip((t - rest_s) / REST_BLEND_S, 0.0, 1.0)[:, None]
    w = x**3 * (10 - 15 * x + 6 * x**2)
    dw = 30 * x**2 * (1 - x) ** 2 / REST_BLEND_S
    ddw = 60 * x * (1 - x) * (1 - 2 * x) / REST_BLEND_S**2
    d = q - q[0]
    return q[0] + w * d, dw * d + w * v, ddw * d + 2 * dw * v + w * a


def simulate(cfg: SimConfig) -> SimResult:
    """Simulate one log: motion, contacts, clean readings, sensor model, stamps (the random
    numbers drawn in that order, so that a seed gives the same log)."""
    if cfg.duration_s <= 0 or cfg.rate_hz <= 0:
        raise ConfigError("simulate: duration and rate must be > 0")
    if not (cfg.joints_present or cfg.base_present):
        raise ConfigError("simulate: enable at least one sensor layout (joints or base)")
    rng = np.random.default_rng(cfg.seed)
    sensor_pose = pose_matrix(cfg.sensor_xyz, cfg.sensor_rpy)
    nominal = model.load_robot(model.RobotSpec(name=cfg.robot, sensor_pose=sensor_pose))
    robot = perturb_bodies(nominal, cfg)
    period_ns = round(1e9 / cfg.rate_hz)
    n = round(cfg.duration_s * cfg.rate_hz)
    t0_ns = 1_700_000_000 * 10**9
    t_ns = t0_ns + np.arange(n, dtype=np.int64) * period_ns
    t = (t_ns - t0_ns) * 1e-9
    q, v, a = _motion(cfg, rng, robot, t)
    loads, active = _loads(cfg, rng, robot, t)
    free = dynamics.expected_wrenches(robot, q, v, a)
    tau_clean, base_clean = _loaded(robot, q, v, a, free, loads, active)
    dt = period_ns * 1e-9
    tau_meas, joint_offset = _sensor(rng, tau_clean, cfg.joint_noise, dt)
    f_meas, f_offset = _sensor(rng, base_clean[:, :3], cfg.base_force_noise, dt)
    m_meas, m_offset = _sensor(rng, base_clean[:, 3:], cfg.base_moment_noise, dt)
    # JointState is always recorded (q, v); efforts only when joint torque sensors exist.
    joints = JointStream(
        topic=JOINT_TOPIC,
        names=robot.joint_names,
        log_ns=t_ns + _latency_ns(rng, cfg.latency_s, n, period_ns),
        header_ns=t_ns.copy(),
        position=q.copy(),
        velocity=v.copy() if cfg.velocity_logged else np.full_like(v, np.nan),
        effort=tau_meas if cfg.joints_present else np.full_like(tau_meas, np.nan),
    )
    base = None
    if cfg.base_present:
        base = _base_stream(cfg, rng, t_ns, np.column_stack([f_meas, m_meas]))
    truth = Truth(
        t_ns=t_ns,
        q=q,
        v=v,
        a=a,
        tau_clean=tau_clean,
        base_clean=base_clean,
        tau_ext=tau_clean - free.tau,
        base_ext=base_clean - free.base,
        contact_active=active,
        joint_offset=joint_offset,
        base_offset=np.column_stack([f_offset, m_offset]),
        joint_names=robot.joint_names,
        load_frames=tuple(f for f, _, _ in loads),
        load_points=np.array([p for _, p, _ in loads]).reshape(len(loads), 3),
        load_F=np.array([F for _, _, F in loads]).reshape(len(loads), n, 6),
        body_links=model.body_links(robot),
        body_parameters=model.body_parameters(robot),
        nominal_parameters=model.body_parameters(nominal),
    )
    return SimResult(
        joints=joints, base=base, robot=robot, robot_description=nominal.urdf, truth=truth
    )


def _motion(
    cfg: SimConfig, rng: np.random.Generator, robot: model.RobotModel, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, v, a (n, dof): the trajectory, held at its start pose for a static log, else starting
    at rest over ``rest_s``."""
    lo, hi = model.position_limits(robot)
    q, v, a = _trajectory(rng, t, lo, hi, model.velocity_limits(robot))
    if cfg.static:
        q = np.broadcast_to(q[0], q.shape).copy()
        v = np.zeros_like(v)
        a = np.zeros_like(a)
    elif cfg.rest_s > 0:
        q, v, a = _start_at_rest(t, q, v, a, cfg.rest_s)
    return q, v, a


def _loads(
    cfg: SimConfig, rng: np.random.Generator, robot: model.RobotModel, t: np.ndarray
) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], np.ndarray]:
    """The external loads (frame, point in it, (n, 6) wrench by the environment): a slowly
    varying EE wrench when asked for, and the contacts; and where any acts, (n,) bool."""
    loads: list[tuple[str, np.ndarray, np.ndarray]] = []
    active = np.zeros(t.size, dtype=bool)
    if any(cfg.ee_wrench):
        fa, ma = cfg.ee_wrench
        amp = np.array([fa, fa, fa, ma, ma, ma]) * rng.uniform(0.5, 1.0, 6)
        w = 2 * np.pi * rng.uniform(0.1, 0.6, 6)
        ph = rng.uniform(0, 2 * np.pi, 6)
        loads.append((robot.ee_frame, np.zeros(3), amp * np.sin(np.outer(t, w) + ph)))
        active[:] = True
    for c in cfg.contacts:
        g = _profile(c, t)
        F = np.outer(g, np.r_[c.force, c.moment])
        loads.append((c.frame, np.asarray(c.point, dtype=float), F))
        active |= g != 0
    return loads, active


def _loaded(
    robot: model.RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray,
    free: dynamics.Expected, loads: list[tuple[str, np.ndarray, np.ndarray]], active: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The clean joint torques and base wrench with the loads where they act."""
    tau_clean = free.tau.copy()
    base_clean = free.base.copy()
    if active.any():
        idx = np.flatnonzero(active)
        loaded = dynamics.rnea_with_contacts(
            robot, q[idx], v[idx], a[idx], [(f, p, F[idx]) for f, p, F in loads]
        )
        tau_clean[idx] = loaded.tau
        base_clean[idx] = loaded.base
    return tau_clean, base_clean


def _base_stream(
    cfg: SimConfig, rng: np.random.Generator, t_ns: np.ndarray, wrench: np.ndarray
) -> WrenchStream:
    """The base F/T stream at its own rate (the wrench interpolated onto its stamps) and with
    its clock offset against the joint clock."""
    t0_ns = int(t_ns[0])
    period_ns = round(1e9 / cfg.rate_hz)
    brate = cfg.base_rate_hz or cfg.rate_hz
    b_period = round(1e9 / brate)
    nb = round(cfg.duration_s * brate)
    tb = t0_ns + np.arange(nb, dtype=np.int64) * b_period
    if b_period != period_ns:
        x = (t_ns - t0_ns).astype(float)
        xb = (tb - t0_ns).astype(float)
        wrench = np.column_stack([np.interp(xb, x, wrench[:, k]) for k in range(6)])
    off = round(cfg.clock_offset_s * 1e9)
    return WrenchStream(
        topic=BASE_TOPIC,
        frame_id=BASE_FRAME,
        log_ns=tb + max(off, 0) + _latency_ns(rng, cfg.latency_s, nb, b_period),
        header_ns=tb + off,
        wrench=wrench,
    )


def perturb_bodies(nominal: model.RobotModel, cfg: SimConfig) -> model.RobotModel:
    """The simulated robot: the nominal one with each moving body perturbed, then the payload.

    Per body, from ``np.random.default_rng([perturb_seed or seed, 8])`` (not the motion's
    stream; one perturb_seed for several seeds gives logs of the same robot): mass
    ``m (1 + s_m perturb_mass)``, COM ``c + perturb_com u`` (u a random unit vector, joint
    frame), inertia about the COM ``I_c (1 + s_m perturb_mass)(1 + s_I perturb_inertia)``, with
    random signs s; every result is physically consistent. The payload (EE frame) is then added
    to the EE's body unperturbed.
    """
    for name in ("perturb_mass", "perturb_inertia"):
        x = getattr(cfg, name)
        if not (np.isfinite(x) and 0.0 <= x < 1.0):
            raise ConfigError(f"simulate: {name} must be in [0, 1), found {x}")
    if not (np.isfinite(cfg.perturb_com) and cfg.perturb_com >= 0.0):
        raise ConfigError(f"simulate: perturb_com must be >= 0 m, found {cfg.perturb_com}")
    pi = model.body_parameters(nominal)
    if cfg.perturb_mass or cfg.perturb_com or cfg.perturb_inertia:
        seed = cfg.seed if cfg.perturb_seed is None else cfg.perturb_seed
        rng = np.random.default_rng([seed, 8])
        for k in range(pi.shape[0]):
            m, c, Ic = dynamics.body_from_parameters(pi[k])
            fm = 1.0 + rng.choice([-1.0, 1.0]) * cfg.perturb_mass
            fi = 1.0 + rng.choice([-1.0, 1.0]) * cfg.perturb_inertia
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            pi[k] = dynamics.dynamic_parameters(m * fm, c + cfg.perturb_com * u, Ic * fm * fi)
    if cfg.payload is not None:
        p = cfg.payload
        k = nominal.joint_names.index(dynamics.ee_joint_name(nominal))
        pi[k] += dynamics.payload_parameters(nominal, p.mass, p.com, p.inertia)
    return model.with_body_parameters(nominal, pi)


def _latency_ns(rng: np.random.Generator, mean_s: float, n: int, period_ns: int) -> np.ndarray:
    """Recorder receive delay: mean_s with jitter, kept below one period so order is kept."""
    if mean_s <= 0:
        return np.zeros(n, dtype=np.int64)
    d = rng.normal(mean_s, mean_s / 4, n) * 1e9
    return np.clip(d, 0, 0.9 * period_ns).astype(np.int64)


def write_simulation(result: SimResult, path: Path, fmt: LogFormat, cfg: SimConfig) -> Path:
    """Write the log in ``fmt`` and the truth sidecar ``<path>.truth.npz`` (+ .truth.json, and
    .truth.urdf: the simulated model, perturbed bodies and payload included).

    A table has one clock: there every stream is stamped with the joint (true sample) time, so the
    F/T clock offset and the recorder latency are not in a table export.
    """
    joints, base = result.joints, result.base
    if fmt.is_table:
        t = joints.header_ns
        joints = replace(joints, log_ns=t)
        if base is not None:
            if len(base) != len(joints):
                raise ConfigError(
                    "simulate: a table needs the F/T rate equal to the joint rate; "
                    "drop --base-rate or write a bag/MCAP"
                )
            base = replace(base, log_ns=t, header_ns=t)
    ingest.write_log(
        path,
        fmt,
        joints=[joints],
        wrenches=[base] if base is not None else [],
        robot_description=None if fmt.is_table else result.robot_description,
    )
    truth_path = truth_path_for(path)
    result.truth.save(truth_path, cfg)
    if result.robot.urdf is not None:
        note = (
            f"The model ftaudit simulate simulated for {path.name} (seed {cfg.seed}; "
            f"perturb_mass {cfg.perturb_mass}, perturb_com {cfg.perturb_com} m, "
            f"perturb_inertia {cfg.perturb_inertia}; payload "
            f"{'none' if cfg.payload is None else f'{cfg.payload.mass} kg'} merged into the "
            "EE's link): the truth that identification should find."
        )
        text = model.urdf_with_inertias(result.robot, model.body_parameters(result.robot), note)
        truth_path.with_name(path.name + ".truth.urdf").write_text(text, encoding="utf-8")
    return truth_path


def truth_path_for(path: Path) -> Path:
    """Where the truth sidecar of a simulated log lives."""
    return path.with_name(path.name + ".truth.npz")


def parse_contact(text: str) -> Contact:
    """Parse ``FRAME:START_S:DURATION_S:FX,FY,FZ[:PROFILE]`` (N, base frame)."""
    parts = text.split(":")
    if len(parts) not in (4, 5):
        raise ConfigError(
            f"contact '{text}': expected FRAME:START_S:DURATION_S:FX,FY,FZ[:PROFILE], "
            "e.g. 'ee:4.0:0.5:0,0,-30:half-sine'"
        )
    try:
        force = tuple(float(x) for x in parts[3].split(","))
        start, dur = float(parts[1]), float(parts[2])
        profile = Profile(parts[4]) if len(parts) == 5 else Profile.HALF_SINE
    except ValueError as err:
        raise ConfigError(
            f"contact '{text}': {err}; profiles: {[p.value for p in Profile]}"
        ) from err
    if len(force) != 3 or dur <= 0:
        raise ConfigError(f"contact '{text}': need 3 force components and a duration > 0")
    fx, fy, fz = force
    return Contact(parts[0], start, dur, (fx, fy, fz), profile=profile)


def parse_payload(text: str) -> model.Payload:
    """Parse ``MASS_KG[:CX,CY,CZ]`` (COM in m, EE frame): a solid sphere of radius 5 cm."""
    head, _, tail = text.partition(":")
    try:
        mass = float(head)
        com = [float(x) for x in tail.split(",")] if tail else [0.0, 0.0, 0.0]
    except ValueError as err:
        raise ConfigError(
            f"payload '{text}': expected MASS_KG[:CX,CY,CZ], e.g. '1.5:0,0,0.05'"
        ) from err
    if len(com) != 3 or not (np.isfinite(mass) and mass > 0):
        raise ConfigError(f"payload '{text}': need a mass > 0 kg and 3 COM components (m)")
    return model.Payload(mass=mass, com=np.array(com), inertia=np.eye(3) * 0.4 * mass * 0.05**2)


def resolve_frames(cfg: SimConfig, contacts: Sequence[Contact]) -> tuple[Contact, ...]:
    """Replace the frame alias 'ee' with the robot's EE frame."""
    robot = model.load_robot(model.RobotSpec(name=cfg.robot))
    out = []
    for c in contacts:
        frame = robot.ee_frame if c.frame == "ee" else c.frame
        out.append(Contact(frame, c.start_s, c.duration_s, c.force, c.moment, c.point, c.profile))
    return tuple(out)
