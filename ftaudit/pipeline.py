"""The one place that wires the stages: ingest -> align -> model/dynamics -> residuals -> report."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import (
    align,
    detect,
    detectability,
    detection_limits,
    dynamics,
    ingest,
    kernels,
    model,
    momentum,
    noise,
    numerics,
    observability,
    plausibility,
    process,
    residuals,
    sanity,
    sources,
    velocity_lag,
    vendor_estimate,
    verdicts,
)
from ftaudit.analysis import Analysis, InputFile
from ftaudit.config import CellConfig, check_joint_map
from ftaudit.detect import EventAnalysis
from ftaudit.detect.analysis import detection_findings
from ftaudit.detect.describe import surface_findings
from ftaudit.detect.load import load_findings
from ftaudit.detectability import Detectability, NoiseSweep
from ftaudit.errors import ConfigError, InputError, MarginTooShort, NotInBlocks
from ftaudit.findings import (
    fit_findings,
    lag_finding,
    noise_findings,
    observability_findings,
    offset_finding,
)
from ftaudit.observability import BlindInterval, Observability, PoseMaps
from ftaudit.records import Finding, JointStream, Log, Severity, WrenchStream
from ftaudit.residuals import ModelFit, Residuals
from ftaudit.safe_read import sha256_file
from ftaudit.streamed import FrontEnd, front_end
from ftaudit.streamed import fits as streamed_fits
from ftaudit.streamed import noise as streamed_noise
from ftaudit.streamed import poses as streamed_poses
from ftaudit.streamed import sanity as streamed_sanity
from ftaudit.streamed.detection import Blocks, GridTimes, detection_passes, momentum_rows
from ftaudit.streamed.front import DETECTION_KEYS, spill_blocks
from ftaudit.streamed.spill import Spill, SpilledRows

Progress = Callable[[str], None]  # called with the name of each stage as it starts
ANALYZE_STEPS = 7  # the stages analyze() announces (tests/test_cli.py counts them)
BLOCK_STEPS = 6  # the stages analyze_in_blocks() announces
# logs with more messages ftaudit decodes than this are analysed in time blocks by default:
# half an hour of a 1 kHz joint stream and base sensor, whose analysis held whole peaks near
# 1.4 GiB (an hour: 2.4 GiB)
BLOCKS_ABOVE_MESSAGES = 3_600_000
# a grid row's scratch bytes: q and v per joint, the speed, 5 flags, per channel the readings,
# both residuals, the tested one and a pass's rescaled sums, and two passes' statistic per
# detector at once
SPILL_JOINT, SPILL_ROW, SPILL_CHANNEL, SPILL_DETECTOR = 16, 8 + 5, 40, 16


def wants_blocks(path: Path) -> bool:
    """Whether a log is analysed in time blocks by default: more than BLOCKS_ABOVE_MESSAGES
    messages of the types ftaudit decodes (its index; a table, read whole anyway, never)."""
    index = ingest.inspect_log(path)
    if index.format.is_table:
        return False
    decoded = sum(t.count for t in index.topics.values() if ingest.decoded(t.name, t.type))
    return decoded > BLOCKS_ABOVE_MESSAGES


def _hash_inputs(path: Path, fmt: str) -> tuple[InputFile, ...]:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    out = []
    for f in files:
        out.append(InputFile(str(f), sha256_file(f), fmt))
    return tuple(out)


def analyze(
    path: Path,
    cfg: CellConfig,
    progress: Progress | None = None,
    *,
    reference: bool = False,
    keep_motion: bool = False,
    span_s: tuple[float | None, float | None] = (None, None),
) -> Analysis:
    """Run the spine on one log: read, align, model, expected wrenches, residuals, fit.

    ``span_s``: analyse only the samples from ``start`` to ``end`` s after the log's first
    message (log time; None: the log's start or end), ``ingest.within``.

    ``reference=True`` takes every stage's plain reference path (np.interp, the per-sample
    RNEA loop, the lag-by-lag offset search, numpy fit statistics, full filter outputs, numpy
    detection, and the pose studies' per-point Jacobians, LAPACK decompositions and one noise
    setting at a time): the same numbers, slowly; the tests compare the two. The grid's
    velocities and accelerations are dropped once the expected wrenches are made (an hour of
    them is 0.4 GB) unless ``keep_motion`` (identification fits them again). The arrays are
    made on ordinary pages where that pays (``process.small_pages``)."""
    with process.small_pages():
        return _analyze(
            path,
            cfg,
            progress,
            reference=reference,
            keep_motion=keep_motion,
            span_s=span_s,
        )


class _Timer:
    """Seconds per stage: ``with timer("align", "aligning streams"):`` says the message (when
    given) and adds the block's wall time to ``seconds``; ``after`` runs at each stage's end."""

    def __init__(self, say: Progress, after: Callable[[], None] | None = None) -> None:
        self.say, self.after = say, after
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, stage: str, message: str | None = None) -> Iterator[None]:
        t = time.perf_counter()
        if message is not None:
            self.say(message)
        try:
            yield
        finally:
            if self.after is not None:
                self.after()
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t


def _analyze(
    path: Path,
    cfg: CellConfig,
    progress: Progress | None,
    *,
    reference: bool,
    keep_motion: bool,
    span_s: tuple[float | None, float | None],
) -> Analysis:
    timer = _Timer(progress or (lambda _s: None))
    with timer("read", f"reading {path}"):
        log, inputs, warming = _read(path, reference, span_s)
    findings: list[Finding] = list(log.index.findings) + list(log.findings)
    js, ws = sources.select_streams(log, cfg)
    check_joint_map(cfg, js.names, f"{js.topic} in {path}")
    joint_topic = js.topic
    base_topic, base_frame = (ws.topic, ws.frame_id) if ws is not None else (None, None)
    with timer("model"):
        robot, idx, js, log, f = sources.robot_for(cfg, log, js)
        findings += f
    with timer("align", "aligning streams"):
        if warming is not None:
            warming.result()  # the compiled kernels are ready
        # the joint stream is handed over (an hour of it is 0.7 GB that nothing reads again
        # once it is on the grid): align frees each column as it is interpolated
        log = replace(log, joints={})
        taken = [js]
        del js
        grid, f = _joint_grid(taken, idx, cfg, reference)
        findings += f
    with timer("dynamics", f"expected wrenches for {grid.t_ns.size} samples"):
        grid, expected, motion, f = _dynamics(robot, grid, cfg, reference, keep_motion)
        findings += f
    with timer("residuals"):
        base = _base_stream(ws, robot, grid, expected, motion, cfg, reference)
        grid, expected, base_grid, ft_static = base.grid, base.expected, base.wrench, base.static
        findings += base.findings
        del base
        if not keep_motion:
            grid = replace(grid, v=None, a=None)
        # the wrench stream is no longer needed (but its samples at rest, for the noise study),
        # nor the accelerations the clock offset's lag term held
        del ws
        motion = replace(motion, lag_term=None)
        log = replace(log, wrenches={})
        res, f = _residuals(grid, expected, robot, base_grid, joint_topic)
        findings += f
        del expected  # its memory holds the residuals
        layouts = res.layouts()
    with timer("filter", "filtering residuals and detecting events"):
        ev, health, slopes, f = _detection(res, robot, grid, motion.v, motion.speed, cfg, reference)
        findings += f + surface_findings(robot, ev.events)
        motion = replace(motion, v=None)
    with timer("model_fit"):
        fits = model_fits(layouts, ev, reference)
        for name, mf in fits.items():
            findings += fit_findings(mf, name)
    with timer("detectability", "observability and detectability"):
        obs, blind, det, maps = _detectability(robot, grid, ev, cfg, reference)
        findings += observability_findings(blind, det)
    with timer("noise", "noise study"):
        study = _noise_study(layouts, robot, grid, base_grid, ft_static, motion.speed, ev, cfg)
        findings += noise_findings(study, cfg)
    with timer("sweep", "detectability versus noise"):
        sweep = _noise_sweep(robot, grid, det, ev, study, cfg, maps)
        del maps
    reasons = _reasons(layouts, health, ev, motion.speed, fits, slopes, grid, cfg)
    findings += [r.finding for r in reasons if r.finding not in findings]
    robot_estimate = vendor_estimate.compare(
        log, joint_topic, grid, ev, robot.joint_names, cfg.detection, cfg.robot.joint_map
    )
    findings += vendor_estimate.comparison_findings(robot_estimate)
    findings += vendor_estimate.uncompared(log, joint_topic)
    return Analysis(config=cfg, inputs=inputs, log=log, robot=robot, joint_topic=joint_topic,
                    base_topic=base_topic, base_frame=base_frame, grid=grid, base_grid=base_grid,
                    residuals=res, fits=fits, events=ev, observability=obs, blind=blind,
                    detectability=det, noise=study, sweep=sweep, health=health,
                    verdicts=verdicts.layout_verdicts(layouts, reasons),
                    findings=tuple(findings), stage_seconds=timer.seconds,
                    robot_estimate=robot_estimate)  # fmt: skip


@contextlib.contextmanager
def analysis_of(
    path: Path,
    cfg: CellConfig,
    in_blocks: bool,
    *,
    fall_back: bool = True,
    scratch: Path | None = None,
    block_s: float = 60.0,
    progress: Progress | None = None,
    warn: Callable[[str], None] | None = None,
    detail: Progress | None = None,
) -> Iterator[Analysis]:
    """The analysis ``ftaudit analyze`` and ``batch`` make: in time blocks when ``in_blocks``
    (:func:`analyze_in_blocks`, its spill in ``scratch`` or the system's temporary folder,
    open while the block runs, so that the outputs can be written from it; freed memory
    handed back before they are), else held whole (:func:`analyze`). A log the blocks do not
    take is analysed whole when ``fall_back`` (``warn`` is told why), else the error stands;
    ``detail`` is told the passes within the blocks' stages."""
    if not in_blocks:
        yield analyze(path, cfg, progress)
        return
    try:
        spill = Spill(scratch)
    except OSError as err:
        raise ConfigError(
            f"cannot make the time blocks' scratch folder in "
            f"'{scratch or tempfile.gettempdir()}': {err.strerror or err}; give --scratch an "
            "existing, writable folder"
        ) from err
    with spill:
        try:
            result = analyze_in_blocks(path, cfg, spill, progress, block_s=block_s,
                                       detail=detail)  # fmt: skip
        except (NotInBlocks, MarginTooShort) as err:
            if not fall_back:
                raise
            if warn is not None:
                warn(f"not analysed in time blocks ({err}); analysing the log whole")
            result = analyze(path, cfg, progress)
        process.release_freed()
        yield result


def analyze_in_blocks(
    path: Path,
    cfg: CellConfig,
    spill: Spill,
    progress: Progress | None = None,
    *,
    block_s: float = 60.0,
    margin_s: float = 1.0,
    detail: Progress | None = None,
) -> Analysis:
    """:func:`analyze` of a log too long to hold, in time blocks of ``block_s`` seconds (with
    ``margin_s`` on each side) whose rows go to ``spill`` (``ftaudit.streamed``): the same
    results, made in passes over the blocks; memory a block's rows and a few bytes a sample.
    The robot's own estimate is not compared in blocks (a finding says so when the log has
    one). ``detail`` is told each pass within a stage. ``errors.NotInBlocks`` or
    ``MarginTooShort`` for what blocks do not take (``streamed.front``)."""
    timer = _Timer(progress or (lambda _s: None), after=process.release_freed)
    with timer("read", f"surveying {path} in blocks of {block_s:g} s"):
        fmt = ingest.detect_format(path)
        with ThreadPoolExecutor(1) as pool:  # hashlib releases the GIL: beside the passes
            hashing = pool.submit(_hash_inputs, path, fmt.value)
            fe = front_end(path, cfg, block_s=block_s, margin_s=margin_s, say=detail)
            inputs = hashing.result()
    sv = fe.joints
    dt = sv.period_ns * 1e-9
    findings: list[Finding] = list(fe.read_findings) + list(fe.findings)
    layouts = fe.layouts()
    _check_scratch(spill, sv.rows, layouts, fe.robot.dof)
    if "joints" not in layouts:
        findings.append(_no_joint_torques(fe.joint_topic))
    with timer("residuals", "expected wrenches and residuals, block by block"):
        index = spill_blocks(fe.blocks(), spill, DETECTION_KEYS)
        b = Blocks(spill, [(lo, hi) for _, lo, hi in index], layouts, sv.rows, sv.t0_ns,
                   sv.period_ns)  # fmt: skip
    with timer("filter", "filtering residuals and detecting events"):
        p = cfg.alignment.accel_polyorder
        accel = numerics.savgol_coeffs(sv.accel_window, p, 1 if sv.has_v else 2, dt)
        integrated = momentum_rows(b, fe.robot, dt, sv.has_v)
        result = detection_passes(
            b, fe.robot, dt, cfg.filter, cfg.detection, sv.accel_window, accel, integrated,
            say=detail,
        )  # fmt: skip
        findings += (
            detection_findings(result.consistency, result.events, result.passes, result.converged)
            + load_findings(result.static_load)
            + surface_findings(fe.robot, result.events)
        )
        health = {
            name: streamed_sanity.layout_health(
                b, name, result.mask, dt, cfg.joints.range if name == "joints" else cfg.base.range,
                cfg.noise.static_velocity,
            )
            for name in layouts
        }  # fmt: skip
        sigma = {name: result.noise[name].sigma for name in result.noise}
        slopes = streamed_fits.plausibility_slopes(b, result.mask, sigma)
    with timer("model_fit"):
        fits = streamed_fits.model_fits(b, result.mask, sigma)
        for name, mf in fits.items():
            findings += fit_findings(mf, name)
    with timer("detectability", "observability and detectability"):
        d = cfg.detection
        obs, blind, det, maps = streamed_poses.pose_studies(
            b, fe.robot, result, dt, d.window_s, d.detection_probability
        )
        findings += observability_findings(blind, det)
    with timer("noise", "noise study"):
        wrench = fe.wrench_samples if fe.ft is not None else None
        rate = fe.ft.timing.rate_hz if fe.ft is not None else None
        study = streamed_noise.noise_studies(b, fe.robot, result.mask, cfg, wrench, rate)
        findings += noise_findings(study, cfg)
    with timer("sweep", "detectability versus noise"):
        sweep = streamed_poses.noise_sweeps(result, det, study, dt, d.target_mdf_N, maps)
        del maps
    moving, free = _block_counts(b, result.mask, cfg.noise.static_velocity)
    reasons = _verdict_reasons(
        layouts, health, result.consistency, float(moving) * dt,
        {n: float(c) * dt for n, c in free.items()}, fits, slopes, cfg,
    )  # fmt: skip
    findings += [r.finding for r in reasons if r.finding not in findings]
    if fe.estimate_topics:
        findings.append(_estimate_not_compared(fe.estimate_topics))
    return Analysis(config=cfg, inputs=inputs, log=Log(fe.index, findings=fe.read_findings),
                    robot=fe.robot, joint_topic=fe.joint_topic, base_topic=fe.base_topic,
                    base_frame=fe.base_frame, grid=_spilled_grid(fe, b),
                    base_grid=_spilled_wrench(fe, b), residuals=_spilled_residuals(b), fits=fits,
                    events=streamed_poses.event_analysis(result, dt), observability=obs,
                    blind=blind, detectability=det, noise=study, sweep=sweep, health=health,
                    verdicts=verdicts.layout_verdicts(layouts, reasons),
                    findings=tuple(findings), stage_seconds=timer.seconds)  # fmt: skip


def _spilled_grid(fe: FrontEnd, b: Blocks) -> align.JointGrid:
    """The joint grid of a log analysed in blocks: its times made and its positions and
    efforts read from the spill as they are sliced, its validity held."""
    sv = fe.joints
    tau = SpilledRows(b.spill, "tested.joints.meas") if "joints" in b.layouts else None
    return align.JointGrid(
        GridTimes(sv.t0_ns, sv.period_ns, sv.rows), SpilledRows(b.spill, "q"), None, None, tau,  # type: ignore[arg-type]
        sv.valid, not sv.has_v, sv.accel_window, sv.stream.timing, fe.lag,
    )  # fmt: skip


def _spilled_wrench(fe: FrontEnd, b: Blocks) -> align.WrenchGrid | None:
    """The base wrench on the grid of a log analysed in blocks, read from the spill."""
    if fe.ft is None or fe.offset is None:
        return None
    wrench, valid = SpilledRows(b.spill, "tested.base.meas"), SpilledRows(b.spill, "wrench_valid")
    return align.WrenchGrid(wrench, valid, fe.ft.timing, fe.offset)  # type: ignore[arg-type]


def _spilled_residuals(b: Blocks) -> residuals.Residuals:
    """The residual layouts of a log analysed in blocks: readings and residuals read from the
    spill as they are sliced, validity held (a byte a sample)."""
    out: dict[str, residuals.Layout] = {}
    for name, lay in b.layouts.items():
        valid = np.concatenate([b.column(f"layouts.{name}.valid", lo, hi) for lo, hi in b.rows])
        meas = SpilledRows(b.spill, f"tested.{name}.meas")
        res = SpilledRows(b.spill, f"layouts.{name}.res")
        out[name] = residuals.Layout(lay.channels, lay.units, meas, res, valid)  # type: ignore[arg-type]
    t = GridTimes(b.t0_ns, b.period_ns, b.samples)
    return residuals.Residuals(t, out.get("joints"), out.get("base"))  # type: ignore[arg-type]


def _block_counts(
    b: Blocks, mask: np.ndarray, static_velocity: float
) -> tuple[int, dict[str, int]]:
    """The samples in which the arm moves (a joint faster than ``static_velocity``) and each
    layout's contact-free valid samples, counted block by block."""
    moving = 0
    free = dict.fromkeys(b.layouts, 0)
    for lo, hi in b.rows:
        moving += int(np.count_nonzero(b.column("speed", lo, hi) > static_velocity))
        for name in b.layouts:
            valid = b.column(f"layouts.{name}.valid", lo, hi)
            free[name] += int(np.count_nonzero(valid & ~mask[lo:hi]))
    return moving, free


def _check_scratch(spill: Spill, rows: int, layouts: dict[str, residuals.Layout], dof: int) -> None:
    """ConfigError (before the blocks are written) when the scratch folder's disk has not room
    for the spill at its largest (the SPILL_* bytes per grid row, a tenth more)."""
    channels = sum(len(lay.channels) for lay in layouts.values())
    detectors = len(layouts) + (len(layouts) > 1)
    per_row = (SPILL_JOINT * dof + SPILL_ROW + SPILL_CHANNEL * channels
               + SPILL_DETECTOR * detectors)  # fmt: skip
    need = int(1.1 * rows * per_row)
    free = shutil.disk_usage(spill.folder).free
    if need > free:
        raise ConfigError(
            f"analysing {rows} grid samples in time blocks needs about {need / 1e9:.3g} GB of "
            f"scratch space in '{spill.folder}', {free / 1e9:.3g} GB free; give --scratch a "
            "folder on a larger disk"
        )


def _estimate_not_compared(topics: tuple[str, ...]) -> Finding:
    return Finding(
        "vendor_estimate.not_compared",
        Severity.INFO,
        f"{', '.join(topics)}: the robot's own external-load estimate is not compared with "
        "ftaudit's when the log is analysed in time blocks; analyse it whole (--blocks off) "
        "to compare them",
    )


def _no_joint_torques(joint_topic: str) -> Finding:
    return Finding(
        "sensors.no_joint_torques",
        Severity.INFO,
        f"{joint_topic} carries no efforts: no joint torque sensor layout",
    )


def _read(
    path: Path, reference: bool, span_s: tuple[float | None, float | None]
) -> tuple[Log, tuple[InputFile, ...], Future[None] | None]:
    """The log (within ``span_s``), its inputs' hashes, and numba's start-up under way.
    hashlib releases the GIL: the inputs' SHA-256 runs beside the read instead of after it;
    numba's start-up follows it on the same thread and goes on beside the model stage, so the
    caller waits for it (the returned future) only before the align stage's kernels."""
    fmt = ingest.detect_format(path)
    pool = ThreadPoolExecutor(1)
    try:
        hashing = pool.submit(_hash_inputs, path, fmt.value)
        warming = pool.submit(kernels.warm_up) if not reference else None
        log = ingest.load_log(path)
        if log.index.message_count == 0:
            raise InputError(f"{path} holds no messages; record joint states (and wrenches) first")
        inputs = hashing.result()
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=False)
    return ingest.within(log, *span_s), inputs, warming


def _joint_grid(
    taken: list[JointStream], idx: np.ndarray, cfg: CellConfig, reference: bool
) -> tuple[align.JointGrid, list[Finding]]:
    """The joint grid of the stream in ``taken`` (freed as it is interpolated), with the
    efforts' sign and scale corrected."""
    grid, findings = align.align_joints(taken, idx, cfg.alignment, reference)
    if grid.tau is not None:
        s = cfg.joints
        tau = align.corrected(grid.tau, s.sign, s.scale, "[sensors.joints]", grid.tau.shape[1])
        grid = replace(grid, tau=tau)
    return grid, findings


@dataclass(frozen=True)
class _Motion:
    """What the later stages need of the velocities once the expected wrenches are made: the
    joint speed (the noise study), the logged velocities (the events' momentum residual; None
    when they were estimated from the positions) and the F/T clock offset's lag term (which
    holds the accelerations)."""

    speed: np.ndarray
    v: np.ndarray | None
    lag_term: tuple[Callable[[np.ndarray], np.ndarray], float] | None


def _dynamics(
    robot: model.RobotModel, grid: align.JointGrid, cfg: CellConfig, reference: bool,
    keep_motion: bool,
) -> tuple[align.JointGrid, dynamics.Expected, _Motion, list[Finding]]:  # fmt: skip
    """The expected torques and base wrench (with the velocities' lag compensated), and the
    grid without its velocities and accelerations (an hour of them is 0.4 GB) unless
    ``keep_motion`` or the joints carry no efforts (the base wrench then estimates the lag,
    :func:`_base_stream`)."""
    findings: list[Finding] = []
    wrenches = dynamics.expected_wrenches_reference if reference else dynamics.expected_wrenches
    assert grid.v is not None and grid.a is not None
    expected = wrenches(robot, grid.q, grid.v, grid.a)
    if grid.tau is not None:
        grid, expected = _velocity_lag(robot, grid, expected, cfg, findings, reference)
    assert grid.v is not None
    motion = _Motion(
        speed=noise.joint_speed(grid.v),
        # the events' momentum residual needs the logged velocities (not the accelerations)
        v=None if grid.v_estimated else grid.v,
        # the F/T clock offset's error from an applied lag needs the accelerations
        lag_term=velocity_lag.offset_term(robot, grid, reference) if grid.tau is not None else None,
    )
    if not keep_motion and grid.tau is not None:
        grid = replace(grid, v=None, a=None)
    return grid, expected, motion, findings


@dataclass(frozen=True)
class _Base:
    """The base stage's results: the grid and expected wrenches (with the velocities' lag the
    base wrench gave, when the joints carry no efforts), the base wrench on the grid and its
    samples at rest (None without a base sensor), and its findings."""

    grid: align.JointGrid
    expected: dynamics.Expected
    wrench: align.WrenchGrid | None
    static: tuple[np.ndarray, np.ndarray] | None
    findings: list[Finding]


def _base_stream(
    ws: WrenchStream | None,
    robot: model.RobotModel,
    grid: align.JointGrid,
    expected: dynamics.Expected,
    motion: _Motion,
    cfg: CellConfig,
    reference: bool,
) -> _Base:
    """The base F/T stream on the joint grid (its clock offset estimated where observable, or
    fixed by the cell file) and its samples at rest for the noise study; None without one.
    When the joints carry no efforts, the velocities' lag is estimated from the base wrench
    once it is on the grid, and, when applied (the expected wrenches made again in place of
    ``expected``'s), the offset estimated again against the compensated prediction. Returns
    the grid and expected wrenches too (the lag's)."""
    findings: list[Finding] = []
    if ws is None:
        return _Base(grid, expected, None, None, findings)
    ws = replace(
        ws, wrench=align.corrected(ws.wrench, cfg.base.sign, cfg.base.scale, "[sensors.base]", 6)
    )
    offset, unobservable = _offset(ws, robot, grid, expected, motion.lag_term, cfg, reference)
    base_grid, f = align.resample_wrench(ws, grid, offset, cfg.alignment, reference)
    if grid.tau is None and grid.a is not None:
        grid, expected = velocity_lag.compensate(
            robot, grid, expected, cfg.alignment.velocity_lag_s, reference, base=base_grid
        )
        findings += lag_finding(grid.velocity_lag, grid.period_ns * 1e-9)
        lag = grid.velocity_lag
        if lag is not None and lag.applied_s != 0.0 and cfg.alignment.clock_offset_s is None:
            term = velocity_lag.offset_term(robot, grid, reference)
            offset, unobservable = _offset(ws, robot, grid, expected, term, cfg, reference)
            base_grid, f = align.resample_wrench(ws, grid, offset, cfg.alignment, reference)
    if unobservable is not None:
        findings.append(unobservable)
    findings += f
    findings += offset_finding(offset, grid.timing.rate_hz)
    static = _static_ft_samples(ws, grid, motion.speed, offset, cfg)
    return _Base(grid, expected, base_grid, static, findings)


def _offset(
    ws: WrenchStream,
    robot: model.RobotModel,
    grid: align.JointGrid,
    expected: dynamics.Expected,
    lag_term: tuple[Callable[[np.ndarray], np.ndarray], float] | None,
    cfg: CellConfig,
    reference: bool,
) -> tuple[align.ClockOffset, Finding | None]:
    """The F/T clock offset to apply (estimated where observable, or fixed by the cell file),
    and the finding when it is not observable."""
    if cfg.alignment.clock_offset_s is not None:
        fixed = align.ClockOffset(None, cfg.alignment.clock_offset_s, "fixed by configuration")
        return fixed, None
    fit = align.estimate_clock_offset(
        grid,
        expected.base,
        ws,
        cfg.alignment,
        ee_position=lambda idx: dynamics.frame_positions(
            robot, grid.q[idx], robot.ee_frame, compiled=not reference
        ),
        sensor_pose=robot.sensor_pose,
        reference=reference,
        lag_term=lag_term,
    )
    return align.applied_offset(fit, grid.period_ns * 1e-9)


def _residuals(
    grid: align.JointGrid,
    expected: dynamics.Expected,
    robot: model.RobotModel,
    base_grid: align.WrenchGrid | None,
    joint_topic: str,
) -> tuple[Residuals, list[Finding]]:
    """The residuals, made in the expected wrenches' memory (the layouts keep meas and res; the
    prediction is their difference)."""
    res = residuals.compute_residuals(grid, expected, robot.joint_names, base_grid, overwrite=True)
    return res, [] if res.joints is not None else [_no_joint_torques(joint_topic)]


def _detection(
    res: Residuals,
    robot: model.RobotModel,
    grid: align.JointGrid,
    v: np.ndarray | None,
    speed: np.ndarray,
    cfg: CellConfig,
    reference: bool,
) -> tuple[
    EventAnalysis, dict[str, sanity.LayoutHealth], dict[str, Any], list[Finding]
]:  # fmt: skip
    """Events (timed on the momentum residual of the logged velocities ``v``), each layout's
    sensor health (its runs across the events where the largest joint ``speed`` (M,) says the
    robot moves) and its channels' plausibility slopes."""
    dt = grid.period_ns * 1e-9
    layouts = res.layouts()
    integrated = momentum.window_residuals(robot, grid.q, v, res, dt, reference)
    polyorder = cfg.alignment.accel_polyorder
    tested = residuals.at_acceleration_bandwidth(res, grid, polyorder, reference)
    ev, findings = detect.analyse_events(
        tested, robot, grid.q, dt, cfg.filter, cfg.detection, reference, integrated,
        lag=grid.accel_window, accel_filter=align.acceleration_filter(grid, polyorder),
    )  # fmt: skip
    del integrated, tested

    moving = speed > cfg.noise.static_velocity

    def health_of(name: str, lay: residuals.Layout) -> sanity.LayoutHealth:
        ranges = cfg.joints.range if name == "joints" else cfg.base.range
        return sanity.layout_health(name, lay, ev.mask, dt, ranges, reference, moving)

    health = detect.per_layout(health_of, layouts)  # the layouts on two threads
    slopes = {
        name: plausibility.channel_slopes(
            name, lay, ~ev.mask, ev.filters[name].noise.sigma, reference
        )
        for name, lay in layouts.items()
    }  # their problems reach the findings through the verdict reasons, as sanity's do
    return ev, health, slopes, findings


def _detectability(
    robot: model.RobotModel,
    grid: align.JointGrid,
    ev: EventAnalysis,
    cfg: CellConfig,
    reference: bool,
) -> tuple[Observability, tuple[BlindInterval, ...], Detectability, PoseMaps | None]:
    """The joint side's observability, its blind intervals and every layout's minimum
    detectable force along the motion, and the contact points' Jacobians at the sampled poses
    that they (and the noise sweep) share; the reference: each study its own, per point."""
    dt, window_s = grid.period_ns * 1e-9, cfg.detection.window_s
    p_detect = cfg.detection.detection_probability
    maps = None if reference else observability.pose_maps(robot, grid.q)
    obs = observability.observability(robot, grid.q, maps)
    t_s = (grid.t_ns - grid.t_ns[0]) * 1e-9
    blind = tuple(observability.blind_intervals(obs, t_s, grid.q))
    if maps is None:
        det = detectability.minimum_detectable_forces(robot, grid.q, ev, dt, window_s, p_detect)
    else:
        det = detection_limits.minimum_detectable_forces(ev, dt, window_s, p_detect, maps)
    return obs, blind, det, maps


def _noise_study(
    layouts: dict[str, residuals.Layout],
    robot: model.RobotModel,
    grid: align.JointGrid,
    base_grid: align.WrenchGrid | None,
    ft_static: tuple[np.ndarray, np.ndarray] | None,
    speed: np.ndarray,
    ev: EventAnalysis,
    cfg: CellConfig,
) -> dict[str, noise.LayoutNoise]:
    """Each layout's noise study, from the sensors' own samples where they are at rest."""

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

    return detect.per_layout(study_of, layouts)  # the layouts on two threads


def _noise_sweep(
    robot: model.RobotModel,
    grid: align.JointGrid,
    det: Detectability,
    ev: EventAnalysis,
    study: dict[str, noise.LayoutNoise],
    cfg: CellConfig,
    maps: PoseMaps | None,
) -> dict[str, NoiseSweep]:
    """Each layout's minimum detectable force as its noise is scaled, against the target (the
    cell file's, else the lowest ISO/TS 15066 quasi-static limit); from the shared maps, or
    (None) the reference's own."""
    target, source = detectability.sweep_target(cfg.detection.target_mdf_N)

    def sweep_of(name: str, _lay: residuals.Layout) -> NoiseSweep:
        static = np.array([c.grid_std for c in study[name].channels]) if name in study else None
        dt = grid.period_ns * 1e-9
        if maps is None:
            return detectability.noise_sweep(
                robot, grid.q, det, ev, name, static, dt, target, source
            )
        return detection_limits.noise_sweep(det, ev, name, static, dt, target, source, maps)

    return detect.per_layout(sweep_of, {name: f.layout for name, f in ev.filters.items()})


def _reasons(
    layouts: dict[str, residuals.Layout],
    health: dict[str, sanity.LayoutHealth],
    ev: EventAnalysis,
    speed: np.ndarray,
    fits: dict[str, ModelFit],
    slopes: dict[str, Any],
    grid: align.JointGrid,
    cfg: CellConfig,
) -> list[verdicts.Reason]:
    """The rules that may withhold a layout's verdicts (``ftaudit.verdicts``), one line each."""
    dt = grid.period_ns * 1e-9
    moving_s = float(np.count_nonzero(speed > cfg.noise.static_velocity)) * dt
    free = {n: float(np.count_nonzero(lay.valid & ~ev.mask)) * dt for n, lay in layouts.items()}
    return _verdict_reasons(layouts, health, ev.consistency, moving_s, free, fits, slopes, cfg)


def _verdict_reasons(
    layouts: dict[str, residuals.Layout],
    health: dict[str, sanity.LayoutHealth],
    consistency: dict[str, detect.Consistency],
    moving_s: float,
    free_s: dict[str, float],
    fits: dict[str, ModelFit],
    slopes: dict[str, Any],
    cfg: CellConfig,
) -> list[verdicts.Reason]:
    """The reasons of a log whose arm moves during ``moving_s`` seconds, each layout with
    ``free_s`` seconds of contact-free valid samples."""
    return [
        *verdicts.sensor_reasons(health),
        *verdicts.filter_reasons(consistency),
        *verdicts.no_motion_reasons(layouts, moving_s, cfg.noise.static_velocity),
        *verdicts.short_reasons(free_s, max(cfg.detection.windows_s)),
        *verdicts.plausibility_reasons(slopes),
        *verdicts.model_fit_reasons(fits),
    ]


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
    findings += lag_finding(grid.velocity_lag, grid.period_ns * 1e-9)
    return grid, expected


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
        rest = dynamics.load_at_rest(robot, q)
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
