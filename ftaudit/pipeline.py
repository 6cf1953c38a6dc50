"""The one place that wires the stages: ingest -> align -> model/dynamics -> residuals -> report."""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import (
    align,
    descriptions,
    detect,
    dynamics,
    ingest,
    kernels,
    model,
    momentum,
    noise,
    observability,
    plausibility,
    residuals,
    sanity,
    velocity_lag,
    vendor_estimate,
    vendor_states,
    verdicts,
)
from ftaudit.config import CellConfig, RobotConfig
from ftaudit.detect import EventAnalysis
from ftaudit.errors import InputError, ModelError
from ftaudit.observability import BlindInterval, Detectability, NoiseSweep, Observability
from ftaudit.records import Finding, JointStream, Log, Severity, WrenchStream
from ftaudit.residuals import ChannelFit, ModelFit, Residuals
from ftaudit.safe_read import sha256_file

Progress = Callable[[str], None]  # called with the name of each stage as it starts
ResidualsHook = Callable[[align.JointGrid, model.RobotModel, residuals.Residuals], None]
ANALYZE_STEPS = 7  # the stages analyze() announces (tests/test_cli.py counts them)


@dataclass(frozen=True)
class InputFile:
    """One input file: path, SHA-256 of its bytes, and the log format it was read as."""

    path: str
    sha256: str
    format: str


@dataclass(frozen=True)
class Analysis:
    """Everything one ``analyze`` run produced, stage by stage."""

    config: CellConfig
    inputs: tuple[InputFile, ...]
    log: Log  # index, findings, robot description; the streams are on the grid, not kept here
    robot: model.RobotModel
    joint_topic: str
    base_topic: str | None
    base_frame: str | None
    grid: align.JointGrid
    base_grid: align.WrenchGrid | None
    residuals: Residuals
    fits: dict[str, ModelFit]  # per layout: contact-free and all-samples fit, noise floor
    events: EventAnalysis
    observability: Observability
    blind: tuple[BlindInterval, ...]
    detectability: Detectability
    noise: dict[str, noise.LayoutNoise]
    sweep: dict[str, NoiseSweep]  # detectability versus noise, per layout
    health: dict[str, sanity.LayoutHealth]  # constant, stuck or saturated channels per layout
    verdicts: dict[str, verdicts.Verdict]  # whether the log supports each layout's verdicts
    findings: tuple[Finding, ...]
    stage_seconds: dict[str, float] = field(default_factory=dict)
    robot_estimate: vendor_estimate.VendorComparison | None = None  # against the robot's own

    @property
    def fit_joints(self) -> ChannelFit | None:
        """The joint layout's contact-free model fit (None without joint torques)."""
        return self.fits["joints"].contact_free if "joints" in self.fits else None

    @property
    def fit_base(self) -> ChannelFit | None:
        """The base layout's contact-free model fit (None without a base F/T sensor)."""
        return self.fits["base"].contact_free if "base" in self.fits else None


def _hash_inputs(path: Path, fmt: str) -> tuple[InputFile, ...]:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    out = []
    for f in files:
        out.append(InputFile(str(f), sha256_file(f), fmt))
    return tuple(out)


def pick_topic(
    kind: str, wanted: str | None, candidates: list[str], log_path: Path, section: str, flag: str
) -> str | None:
    """The topic to use for one stream kind: the configured one (``flag`` on the command line,
    ``[section] topic`` in the cell file), or the only candidate."""
    if wanted is not None:
        if wanted not in candidates:
            raise InputError(
                f"topic '{wanted}' not in {log_path.name}; {kind} topics there: {candidates}; "
                f"set [{section}] topic in the cell file (analyze: or pass {flag} TOPIC)"
            )
        return wanted
    if len(candidates) > 1:
        raise InputError(
            f"{log_path.name} has several {kind} topics {candidates}; "
            f"set [{section}] topic in the cell file (analyze: or pass {flag} TOPIC)"
        )
    return candidates[0] if candidates else None


def robot_spec(
    cfg: RobotConfig, log: Log, sensor_pose: np.ndarray, joint_names: tuple[str, ...] = ()
) -> tuple[model.RobotSpec, list[Finding]]:
    """The model source: the configured one, else the URDF recorded in the log (the arm's of
    several, by :func:`descriptions.choose` on the JointState stream's ``joint_names``)."""
    payload = None
    if cfg.payload is not None:
        payload = model.Payload(
            mass=cfg.payload.mass,
            com=np.asarray(cfg.payload.com, dtype=float),
            inertia=cfg.payload.inertia_matrix(),
        )
    common: dict[str, Any] = {
        "ee_frame": cfg.ee_frame,
        "locked_joints": dict(cfg.locked_joints),
        "payload": payload,
        "sensor_pose": sensor_pose,
    }
    if cfg.name:
        return model.RobotSpec(name=cfg.name, **common), []
    if cfg.urdf:
        return model.RobotSpec(urdf_path=cfg.urdf, **common), []
    if cfg.dh:
        return model.RobotSpec(dh_path=cfg.dh, **common), []
    topic, found = descriptions.choose(
        log.robot_descriptions, cfg.description_topic, joint_names, cfg.joint_map
    )
    if topic is not None:
        return model.RobotSpec(urdf_text=log.robot_descriptions[topic], **common), found
    if cfg.from_log:
        raise ModelError(
            f"{log.index.path.name} has no /robot_description; pass --robot NAME|FILE.urdf "
            f"(built-in robots: {', '.join(model.builtin_robots())})"
        )
    names = ", ".join(model.builtin_robots())
    raise ModelError(
        f"no robot model: {log.index.path.name} has no /robot_description and none was given; "
        f"pass --robot NAME|FILE.urdf|DH.toml (built-in robots: {names})"
    )


def _select_streams(log: Log, cfg: CellConfig) -> tuple[JointStream, WrenchStream | None]:
    path = log.index.path
    topics = vendor_states.joint_topics(log, cfg.joints.topic)
    joint_topic = pick_topic(
        "JointState", cfg.joints.topic, topics, path, "sensors.joints", "--joint-topic"
    )
    if joint_topic is None:
        undecodable = [
            f"{name} ({info.reason})"
            for name, info in sorted(log.index.topics.items())
            if info.type.endswith("JointState") and not info.decodable
        ]
        if undecodable:
            raise InputError(
                f"{path.name}: cannot decode its JointState topic(s): {'; '.join(undecodable)}"
            )
        raise InputError(
            f"{path.name} has no sensor_msgs/JointState topic; topics there: "
            f"{sorted(log.index.topics)}; ftaudit needs the joint motion"
        )
    base_topic = pick_topic(
        "wrench", cfg.base.topic, sorted(log.wrenches), path, "sensors.base", "--base-topic"
    )
    return log.joints[joint_topic], (log.wrenches[base_topic] if base_topic else None)


@contextlib.contextmanager
def small_pages() -> Iterator[None]:
    """numpy's arrays on ordinary pages while the block runs (numpy's setting is put back).

    numpy asks the kernel for transparent huge pages (``madvise(MADV_HUGEPAGE)``) for every
    array of 4 MiB or more. On a VM whose balloon reports free memory to the host, a new huge
    page costs host faults: a fresh process writing 1 GiB of new arrays took 3.1 s with them
    and 0.4 s without on the 2-core benchmark machine (``benchmarks/bench_hour.py`` prints
    both), and an hour's analysis ran 2 s faster without. The setting is numpy's one for the
    whole process (``NUMPY_MADVISE_HUGEPAGE``), so the block should not run beside other
    numpy work that wants huge pages."""
    multiarray = importlib.import_module("numpy._core.multiarray")
    setter: Callable[[bool], bool] | None = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None:
        yield
        return
    before = setter(False)
    try:
        yield
    finally:
        setter(before)


def analyze(
    path: Path,
    cfg: CellConfig,
    progress: Progress | None = None,
    *,
    reference: bool = False,
    keep_motion: bool = False,
    on_residuals: ResidualsHook | None = None,
) -> Analysis:
    """Run the spine on one log: read, align, model, expected wrenches, residuals, fit.

    ``reference=True`` takes every stage's plain reference path (np.interp, the per-sample
    RNEA loop, the lag-by-lag offset search, numpy fit statistics, full filter outputs and
    numpy detection): the same numbers, slowly; the tests compare the two. The grid's
    velocities and accelerations are dropped once the expected wrenches are made (an hour of
    them is 0.4 GB) unless ``keep_motion`` (identification fits them again). The arrays are
    made on ordinary pages (``small_pages``). ``on_residuals(grid, robot, residuals)`` is
    called once the residuals are made, before the filter stage (the command line starts the
    report's first figures there: ``early.EarlyFigures``)."""
    with small_pages():
        return _analyze(
            path,
            cfg,
            progress,
            reference=reference,
            keep_motion=keep_motion,
            on_residuals=on_residuals,
        )


def _analyze(
    path: Path,
    cfg: CellConfig,
    progress: Progress | None,
    *,
    reference: bool,
    keep_motion: bool,
    on_residuals: ResidualsHook | None,
) -> Analysis:
    say = progress or (lambda _s: None)
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    say(f"reading {path}")
    fmt = ingest.detect_format(path)
    # hashlib releases the GIL: the inputs' SHA-256 runs beside the read instead of after it,
    # and so does numba's start-up, which the align stage would otherwise wait for
    with ThreadPoolExecutor(1) as pool:
        warming = pool.submit(kernels.warm_up) if not reference else None
        hashing = pool.submit(_hash_inputs, path, fmt.value)
        log = ingest.load_log(path)
        if log.index.message_count == 0:
            raise InputError(f"{path} holds no messages; record joint states (and wrenches) first")
        inputs = hashing.result()
        if warming is not None:
            warming.result()
    seconds["read"] = time.perf_counter() - t
    findings: list[Finding] = list(log.index.findings) + list(log.findings)
    js, ws = _select_streams(log, cfg)
    joint_topic = js.topic
    base_topic, base_frame = (ws.topic, ws.frame_id) if ws is not None else (None, None)

    t = time.perf_counter()
    spec, found = robot_spec(cfg.robot, log, cfg.base.pose(), js.names)
    findings += found
    robot = model.load_robot(spec)
    js, log = vendor_states.named_for_model(js, log, robot, cfg.robot.joint_map)
    unpublished = model.unpublished_joints(robot, js.names, cfg.robot.joint_map)
    if unpublished:
        spec = replace(spec, locked_joints={**spec.locked_joints, **unpublished})
        robot = model.load_robot(spec)
        findings.append(
            Finding(
                "model.locked_unpublished",
                Severity.INFO,
                f"{js.topic} does not publish model joints {list(unpublished)} of "
                f"{robot.name}: locked at their neutral values "
                f"({', '.join(f'{v:g}' for v in unpublished.values())}); set [robot] "
                "locked_joints in the cell file if they hold other values",
            )
        )
    idx = model.map_joints(robot, js.names, cfg.robot.joint_map)
    if robot.approximate_inertia:
        findings.append(
            Finding(
                "model.approximate_inertia",
                Severity.WARNING,
                f"robot '{robot.name}' uses approximate link inertias"
                + (f" ({'; '.join(robot.inertia_notes)})" if robot.inertia_notes else "")
                + "; expected torques and base wrench carry model error; give measured inertias "
                "(URDF or DH file) for real cells",
            )
        )
    seconds["model"] = time.perf_counter() - t

    t = time.perf_counter()
    say("aligning streams")
    # the joint stream is handed over (an hour of it is 0.7 GB that nothing reads again once
    # it is on the grid): align frees each column as it is interpolated
    log = replace(log, joints={})
    taken = [js]
    del js
    grid, f = align.align_joints(taken, idx, cfg.alignment, reference)
    findings += f
    if grid.tau is not None:
        s = cfg.joints
        tau = align.corrected(grid.tau, s.sign, s.scale, "[sensors.joints]", grid.tau.shape[1])
        grid = replace(grid, tau=tau)
    seconds["align"] = time.perf_counter() - t

    t = time.perf_counter()
    say(f"expected wrenches for {grid.t_ns.size} samples")
    wrenches = dynamics.expected_wrenches_reference if reference else dynamics.expected_wrenches
    assert grid.v is not None and grid.a is not None
    expected = wrenches(robot, grid.q, grid.v, grid.a)
    if grid.tau is not None:
        grid, expected = _velocity_lag(robot, grid, expected, cfg, findings, reference)
    assert grid.v is not None
    speed = noise.joint_speed(grid.v)  # all the noise study needs of the velocities
    # the events' momentum residual needs the logged velocities (not the accelerations)
    v_grid = None if grid.v_estimated else grid.v
    # the F/T clock offset's error from an applied lag needs the accelerations (closed over)
    lag_term = velocity_lag.offset_term(robot, grid, reference) if grid.tau is not None else None
    if not keep_motion:
        grid = replace(grid, v=None, a=None)
    seconds["dynamics"] = time.perf_counter() - t

    t = time.perf_counter()
    base_grid = None
    ft_static: tuple[np.ndarray, np.ndarray] | None = None
    if ws is not None:
        ws = replace(
            ws,
            wrench=align.corrected(ws.wrench, cfg.base.sign, cfg.base.scale, "[sensors.base]", 6),
        )
        if cfg.alignment.clock_offset_s is None:
            fit = align.estimate_clock_offset(
                grid,
                expected.base,
                ws,
                cfg.alignment,
                ee_position=lambda idx: dynamics.frame_positions(
                    robot, grid.q[idx], robot.ee_frame
                ),
                sensor_pose=robot.sensor_pose,
                reference=reference,
                lag_term=lag_term,
            )
            offset, unobservable = _offset_of(fit, grid.period_ns * 1e-9)
            if unobservable is not None:
                findings.append(unobservable)
        else:
            offset = align.ClockOffset(None, cfg.alignment.clock_offset_s, "fixed by configuration")
        base_grid, f = align.resample_wrench(ws, grid, offset, cfg.alignment, reference)
        findings += f
        if abs(offset.applied_s) > 0.5 / grid.timing.rate_hz:
            findings.append(
                Finding(
                    "align.clock_offset",
                    Severity.INFO,
                    f"F/T clock is offset by {offset.applied_s * 1e3:+.3f} ms"
                    f"{_pm_ms(offset.stderr_s)} against the joint clock ({offset.method}); "
                    "compensated",
                )
            )
        ft_static = _static_ft_samples(ws, grid, speed, offset, cfg)
    del lag_term  # and the accelerations it held
    del ws  # and so is the wrench stream (but its samples at rest, for the noise study)
    log = replace(log, wrenches={})
    # the residuals in the expected wrenches' memory (the layouts keep meas and res; the
    # prediction is their difference)
    res = residuals.compute_residuals(grid, expected, robot.joint_names, base_grid, overwrite=True)
    del expected
    layouts = res.layouts()
    if res.joints is None:
        findings.append(
            Finding(
                "sensors.no_joint_torques",
                Severity.INFO,
                f"{joint_topic} carries no efforts: no joint torque sensor layout",
            )
        )
    seconds["residuals"] = time.perf_counter() - t
    if on_residuals is not None:
        on_residuals(grid, robot, res)

    t = time.perf_counter()
    say("filtering residuals and detecting events")
    dt = grid.period_ns * 1e-9
    integrated = momentum.window_residuals(robot, grid.q, v_grid, res, dt, reference)
    ev, f = detect.analyse_events(
        res, robot, grid.q, dt, cfg.filter, cfg.detection, reference, integrated,
        lag=grid.accel_window,
    )  # fmt: skip
    del integrated, v_grid
    findings += f

    def health_of(name: str, lay: residuals.Layout) -> sanity.LayoutHealth:
        ranges = cfg.joints.range if name == "joints" else cfg.base.range
        return sanity.layout_health(name, lay, ev.mask, dt, ranges, reference)

    health = detect.per_layout(health_of, layouts)  # the layouts on two threads
    slopes = {
        name: plausibility.channel_slopes(name, lay, ~ev.mask, ev.filters[name].noise.sigma)
        for name, lay in layouts.items()
    }  # their problems reach the findings through the verdict reasons, as sanity's do
    seconds["filter"] = time.perf_counter() - t

    t = time.perf_counter()
    fits = model_fits(layouts, ev, reference)
    for name, mf in fits.items():
        findings += fit_findings(mf, name)
    seconds["model_fit"] = time.perf_counter() - t

    t = time.perf_counter()
    say("observability and detectability")
    obs = observability.observability(robot, grid.q)
    t_s = (grid.t_ns - grid.t_ns[0]) * 1e-9
    blind = tuple(observability.blind_intervals(obs, t_s, grid.q))
    det = observability.detectability(
        robot,
        grid.q,
        ev,
        grid.period_ns * 1e-9,
        cfg.detection.window_s,
        cfg.detection.detection_probability,
    )
    findings += observability_findings(blind, det)
    seconds["detectability"] = time.perf_counter() - t

    t = time.perf_counter()
    say("noise study")

    def study_of(name: str, lay: residuals.Layout) -> noise.LayoutNoise:
        ranges = cfg.joints.range if name == "joints" else cfg.base.range
        own = _own_samples(name, lay, robot, grid, base_grid, ft_static)
        return noise.study(
            lay,
            speed,
            grid.period_ns * 1e-9,
            ev.mask,
            ranges,
            cfg.noise.static_velocity,
            cfg.noise.min_static_s,
            cfg.noise.static,
            own,
        )

    study = detect.per_layout(study_of, layouts)  # the layouts on two threads
    findings += noise_findings(study, cfg)
    seconds["noise"] = time.perf_counter() - t

    t = time.perf_counter()
    say("detectability versus noise")
    target = cfg.detection.target_mdf_N
    source = "cell file"
    if target is None:
        target = min(limit for _, limit, _ in observability.ISO_TS_15066)
        source = "lowest ISO/TS 15066 quasi-static limit"

    def sweep_of(name: str, _lay: residuals.Layout) -> NoiseSweep:
        return observability.noise_sweep(
            robot,
            grid.q,
            det,
            ev,
            name,
            np.array([c.grid_std for c in study[name].channels]) if name in study else None,
            grid.period_ns * 1e-9,
            target,
            source,
        )

    sweep = detect.per_layout(sweep_of, {name: f.layout for name, f in ev.filters.items()})
    seconds["sweep"] = time.perf_counter() - t
    # the rules that may withhold a layout's verdicts (ftaudit.verdicts), one line each
    reasons = [
        *verdicts.sensor_reasons(health),
        *verdicts.filter_reasons(ev.consistency),
        *verdicts.motion_reasons(layouts, speed, dt, cfg.noise.static_velocity),
        *verdicts.length_reasons(
            {n: lay.valid for n, lay in layouts.items()}, ev.mask, dt, max(cfg.detection.windows_s)
        ),
        *verdicts.plausibility_reasons(slopes),
        *verdicts.model_fit_reasons(fits),
    ]
    findings += [r.finding for r in reasons if r.finding not in findings]
    robot_estimate = vendor_estimate.compare(
        log, joint_topic, grid, ev, robot.joint_names, cfg.detection, cfg.robot.joint_map
    )
    findings += vendor_estimate.comparison_findings(robot_estimate)
    return Analysis(
        config=cfg,
        inputs=inputs,
        log=log,
        robot=robot,
        joint_topic=joint_topic,
        base_topic=base_topic,
        base_frame=base_frame,
        grid=grid,
        base_grid=base_grid,
        residuals=res,
        fits=fits,
        events=ev,
        observability=obs,
        blind=blind,
        detectability=det,
        noise=study,
        sweep=sweep,
        health=health,
        verdicts=verdicts.layout_verdicts(layouts, reasons),
        findings=tuple(findings),
        stage_seconds=seconds,
        robot_estimate=robot_estimate,
    )


def _velocity_lag(
    robot: model.RobotModel,
    grid: align.JointGrid,
    expected: dynamics.Expected,
    cfg: CellConfig,
    findings: list[Finding],
    reference: bool,
) -> tuple[align.JointGrid, dynamics.Expected]:
    """velocity_lag.compensate, and the finding when a lag of a tenth of a period or more was
    applied."""
    grid, expected = velocity_lag.compensate(
        robot, grid, expected, cfg.alignment.velocity_lag_s, reference
    )
    lag = grid.velocity_lag
    period_s = grid.period_ns * 1e-9
    if lag is not None and abs(lag.applied_s) > 0.1 * period_s:
        findings.append(
            Finding(
                "align.velocity_lag",
                Severity.INFO,
                f"joint velocities lag the efforts by {lag.applied_s * 1e3:+.3f} ms"
                f"{_pm_ms(lag.stderr_s)} ({lag.method}); the acceleration is taken that much "
                "later",
            )
        )
    return grid, expected


def _offset_of(fit: align.OffsetFit, period_s: float) -> tuple[align.ClockOffset, Finding | None]:
    """The clock offset to apply from the fit, and the finding when it is not observable: the
    information no more than noise gives it (a log without motion), or a standard error of half
    a sample period or more (interpolating by a guess would only mix samples)."""
    z = fit.information_z
    if fit.observable and fit.stderr_s < 0.5 * period_s:
        method = "least squares against the model"
        return align.ClockOffset(fit.offset_s, fit.offset_s, method, fit.stderr_s, True, z), None
    if fit.observable:
        why = (
            f"standard error {fit.stderr_s * 1e3:.3g} ms, half a sample period or more, for "
            f"{fit.offset_s * 1e3:+.3f} ms"
        )
    else:
        why = (
            f"the motion's information on it is {z:.2g} x what noise alone gives, below the "
            f"{fit.required_z:.2g} a claim needs (too little motion)"
        )
    offset = align.ClockOffset(None, 0.0, "not observable; stamps kept", None, False, z)
    finding = Finding(
        "align.clock_offset_unobservable",
        Severity.INFO,
        f"F/T clock offset not observable ({why}); the stamps are kept as they are (0 applied); "
        "set [alignment] clock_offset_s if it is known",
    )
    return offset, finding


def _static_ft_samples(
    ws: WrenchStream,
    grid: align.JointGrid,
    speed: np.ndarray,
    offset: align.ClockOffset,
    cfg: CellConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The F/T stream's own samples (grid-clock times (n,), wrenches (n, 6)) inside the
    stretches where the arm is at rest (the noise study's candidates; all with [noise] static)."""
    dt = grid.period_ns * 1e-9
    if cfg.noise.static:
        spans = [(0, grid.t_ns.size - 1)]
    else:
        spans = noise.static_segments(
            speed, grid.valid, dt, cfg.noise.static_velocity, cfg.noise.min_static_s
        )
    return align.wrench_samples(
        ws, cfg.alignment, offset, [(int(grid.t_ns[a]), int(grid.t_ns[b])) for a, b in spans]
    )


def _own_samples(
    name: str,
    lay: residuals.Layout,
    robot: model.RobotModel,
    grid: align.JointGrid,
    base_grid: align.WrenchGrid | None,
    ft_static: tuple[np.ndarray, np.ndarray] | None,
) -> noise.OwnSource:
    """The noise study's own samples of a layout over a static grid range: the reading at the
    stream's stamps less the model's load at rest (v = a = 0: at rest the acceleration estimate
    is noise, not motion) brought to those stamps. The joint torques' stamps are the grid's
    when the joint stream is uniform (it is resampled onto the grid otherwise)."""

    def own(a: int, b: int) -> noise.OwnSamples:
        q = grid.q[a : b + 1]
        rest = dynamics.expected_wrenches(robot, q, np.zeros_like(q), np.zeros_like(q))
        t_grid = grid.t_ns[a : b + 1]
        if name == "joints" or base_grid is None or ft_static is None:
            meas = lay.meas[a : b + 1]
            return noise.OwnSamples(t_grid, meas, meas - rest.tau, 1e9 / grid.period_ns)
        t_ft, w = ft_static
        inside = (t_ft >= t_grid[0]) & (t_ft <= t_grid[-1])
        t, meas = t_ft[inside], w[inside]
        x, xp = (t - t_grid[0]).astype(np.float64), (t_grid - t_grid[0]).astype(np.float64)
        pred = np.column_stack([np.interp(x, xp, rest.base[:, c]) for c in range(6)])
        return noise.OwnSamples(t, meas, meas - pred, base_grid.timing.rate_hz)

    return own


def noise_findings(study: dict[str, noise.LayoutNoise], cfg: CellConfig) -> list[Finding]:
    """No static data to study, and saturated channels."""
    out = []
    for name, s in study.items():
        if s.static_s == 0:
            out.append(
                Finding(
                    f"noise.{name}.no_static",
                    Severity.INFO,
                    f"{name}: no static segment (all joints below {cfg.noise.static_velocity} "
                    f"rad/s for {cfg.noise.min_static_s} s); the noise study needs one, or "
                    "[noise] static = true for a recording at rest",
                )
            )
        sat = [(c.channel, c.saturated) for c in s.channels if c.saturated]
        if sat:
            out.append(
                Finding(
                    f"noise.{name}.saturated",
                    Severity.WARNING,
                    f"{name}: readings at the sensor range: "
                    + ", ".join(f"{ch} {n} samples" for ch, n in sat),
                )
            )
    return out


def observability_findings(
    blind: tuple[observability.BlindInterval, ...], det: observability.Detectability
) -> list[Finding]:
    """Blind stretches of the joint sensors, and layouts that never detect at the ISO limits."""
    out = []
    if blind:
        total = sum(b.t_end_s - b.t_start_s for b in blind)
        links = sorted({b.link for b in blind})
        out.append(
            Finding(
                "observability.blind",
                Severity.WARNING,
                f"{len(blind)} interval(s), {total:.2f} s in all, where the joint torque sensors "
                f"are blind to a force direction on {', '.join(links)} (smallest singular value "
                f"of J^T below {observability.BLIND_SIGMA_M} m); the base sensor sees every "
                "direction",
            )
        )
    low = min(limit for _, limit, _ in observability.ISO_TS_15066)
    for layout, mdf in det.mdf.items():
        share = float(np.mean(mdf <= low)) if mdf.size else 0.0
        if share < 1.0:
            out.append(
                Finding(
                    f"detectability.{layout}",
                    Severity.WARNING,
                    f"{layout}: the minimum detectable EE force exceeds the lowest ISO/TS 15066 "
                    f"limit ({low:g} N, face) in {100 * (1 - share):.1f} % of the motion",
                )
            )
    return out


GAIN_WARNING = 0.05
CORR_WARNING = 0.8


def _pm_ms(stderr_s: float | None) -> str:
    return f" ± {stderr_s * 1e3:.3f}" if stderr_s is not None and np.isfinite(stderr_s) else ""


def model_fits(
    layouts: dict[str, residuals.Layout], ev: detect.EventAnalysis, reference: bool
) -> dict[str, ModelFit]:
    """Each layout's model fit over its valid samples outside events and over all of them,
    with the filter's noise sigma per channel (NaN where the layout has no filter)."""
    fit = residuals.fit_statistics_reference if reference else residuals.fit_statistics

    def one(name: str, lay: residuals.Layout) -> ModelFit:
        flt = ev.filters.get(name)
        sigma = flt.noise.sigma if flt is not None else np.full(len(lay.channels), np.nan)
        return ModelFit(fit(lay, ev.mask), fit(lay), np.asarray(sigma, dtype=np.float64))

    return detect.per_layout(one, layouts)  # the layouts on two threads


def fit_findings(mf: ModelFit | None, layout: str) -> list[Finding]:
    """Warn about channels whose contact-free residual follows the prediction: a model (not
    sensor) error.

    A channel is flagged when its predicted motion-induced spread stands above the noise floor
    (``ModelFit.gain_readable``), the residual's regression gain on the prediction exceeds
    GAIN_WARNING (5 %) and their correlation exceeds CORR_WARNING (0.8): a model error then
    dominates the residual. Lower correlations are shown in the report but not claimed: over a
    few cycles of slow motion, drift correlates with the prediction by chance.
    """
    if mf is None or mf.contact_free.samples == 0:
        return []
    fit = mf.contact_free
    out = []
    for ch, unit, gain, corr, sd, readable in zip(
        fit.channels, fit.units, fit.gain, fit.corr, fit.pred_std, mf.gain_readable, strict=True
    ):
        if readable and abs(gain) > GAIN_WARNING and abs(corr) > CORR_WARNING:
            out.append(
                Finding(
                    f"model_fit.{layout}",
                    Severity.WARNING,
                    f"{ch}: the residual follows the prediction with gain {100 * gain:+.1f} % "
                    f"(correlation {corr:+.2f}, predicted motion-induced std {sd:.4g} {unit}); "
                    "the model's masses, inertias, payload or sensor pose are likely off",
                )
            )
    return out
