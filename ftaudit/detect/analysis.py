"""The detection stage: filter both layouts, detect events in passes until their extents settle,
time and describe each event, check the filter's consistency (``analyse_events``)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np

from ftaudit import kalman, model, numerics, sanity, velocity_lag, whitening
from ftaudit.config import AlignmentConfig, DetectionConfig, FilterConfig
from ftaudit.detect.confirm import (
    FullRun,
    QuietInnovations,
    event_mask,
    frozen_segment_stands,
    mostly,
)
from ftaudit.detect.consistency import filter_consistency
from ftaudit.detect.describe import describe_event
from ftaudit.detect.filter_noise import NOISE_BLOCK_S, filter_params, noise_model
from ftaudit.detect.glr import (
    Cumulative,
    cumulative,
    detect,
    detect_reference,
    group_events,
    normalised_innovations,
    thresholds,
    valid_count,
)
from ftaudit.detect.load import load_findings, static_load
from ftaudit.detect.records import (
    Consistency,
    Detection,
    Event,
    EventAnalysis,
    Integrated,
    LayoutFilter,
    Noise,
    Thresholds,
)
from ftaudit.detect.timing import finalise_extents
from ftaudit.records import Finding, Severity
from ftaudit.residuals import Layout, Residuals
from ftaudit.whitening import WindowCovariance

COV_MIN_LAGS = 100  # contact-free samples, in lags, that the window covariance needs
CONVERGED_FRACTION = 0.01  # detection passes stop when at most 1 % of the event samples change


_T = TypeVar("_T")


def per_layout(job: Callable[[str, Layout], _T], layouts: dict[str, Layout]) -> dict[str, _T]:
    """``job(name, layout)`` for every layout, on one thread per layout (at most two)."""
    if len(layouts) < 2:
        return {name: job(name, lay) for name, lay in layouts.items()}
    with ThreadPoolExecutor(min(2, len(layouts))) as pool:
        futures = {name: pool.submit(job, name, lay) for name, lay in layouts.items()}
        return {name: f.result() for name, f in futures.items()}


def _layout_pass(
    name: str,
    lay: Layout,
    *,
    mask: np.ndarray,
    dt: float,
    fcfg: FilterConfig,
    reference: bool,
    previous: Mapping[str, Noise],
) -> tuple[Noise, kalman.FilterParams]:
    """One detection pass's first work on one layout: its noise and filter parameters from the
    samples outside ``mask`` (the ``previous`` pass's figures where they are too few);
    the noise from the residual as measured (``Layout.raw``, the sensors' noise and the model
    input's; the tested residual is smoothed) and the filter's first bias from the tested
    one."""
    raw = lay.res if lay.raw is None else lay.raw
    given = getattr(fcfg, name)
    noise = noise_model(raw, lay.valid & ~mask, dt, given, fcfg, reference, previous.get(name))
    return noise, filter_params(lay.res, lay.valid & ~mask, dt, noise, fcfg)


def _track(
    name: str,
    lay: Layout,
    *,
    mask: np.ndarray,
    dt: float,
    params: dict[str, kalman.FilterParams],
    cumulative: bool,
    nis: bool,
) -> kalman.FilterTrack:
    """The layout's filter run as a track; with ``nis``, the block sums its NIS check needs."""
    block = max(1, round(NOISE_BLOCK_S / dt)) if nis else 0
    return kalman.track_filter(
        lay.res, mask, lay.valid, dt, params[name], cumulative=cumulative, block=block
    )


def detector_channels(dof: dict[str, int]) -> dict[str, slice]:
    """Each detector's channels among the layouts' stacked innovations (the layouts in order;
    the fused detector all of them)."""
    out: dict[str, slice] = {}
    col = 0
    for name, m in dof.items():
        out[name] = slice(0, col) if name == "fused" else slice(col, col + m)
        col += 0 if name == "fused" else m
    return out


def covariance_measurable(quiet: np.ndarray, lag: int) -> bool:
    """Enough contact-free samples for the window covariance (COV_MIN_LAGS lags' worth and
    half of the log); else a pass keeps the previous pass's (the first: white)."""
    n = int(np.count_nonzero(quiet))
    return n >= COV_MIN_LAGS * max(lag, 1) and n >= quiet.size / 2


def innovation_covariance(
    parts: list[np.ndarray],
    ok: np.ndarray,
    lag: int,
    dof: dict[str, int],
    th: Thresholds,
    reference: bool = False,
) -> WindowCovariance:
    """The covariance of every detector's window sums (``ftaudit.whitening``) from the layouts'
    cumulative sums of normalised quiet innovations ``parts``, over the samples ``ok``."""
    gamma, blocks, dropped = whitening.autocovariance(parts, ok, lag, reference)
    return whitening.window_covariances(
        gamma, lag, th.windows, detector_channels(dof), blocks, dropped
    )


def _detect_reference(
    runs: dict[str, kalman.FilterRun],
    layouts: dict[str, Layout],
    dof: dict[str, int],
    th: Thresholds,
    quiet: np.ndarray,
    lag: int,
    previous: WindowCovariance,
    scales: dict[str, tuple[int, np.ndarray]],
    measure: bool,
    posed: Callable[[WindowCovariance], WindowCovariance],
) -> tuple[list[Detection], dict[str, np.ndarray], dict[str, np.ndarray], WindowCovariance]:
    """A pass's detection written plainly: normalised innovations from the full filter outputs
    divided by their local scale, their cumulative sums per detector (the fused one on a
    stacked copy), their window covariance from the samples ``quiet`` (plain lag sums) made
    ``posed`` (along the pose), detect_reference."""
    w = {name: normalised_innovations(runs[name], lay.valid) for name, lay in layouts.items()}
    for name, (n, rho) in scales.items():
        w[name] = w[name] / whitening.expand(rho, n, w[name].shape[0])
    v = {name: lay.valid for name, lay in layouts.items()}
    if "fused" in dof:
        w["fused"] = np.hstack([w["joints"], w["base"]])
        v["fused"] = v["joints"] & v["base"]
    found: list[Detection] = []
    stat: dict[str, np.ndarray] = {}
    C: dict[str, np.ndarray] = {}
    for name in dof:
        C[name], _ = cumulative(w[name], v[name])
    cov = previous
    if measure and covariance_measurable(quiet, lag):
        cov = posed(innovation_covariance([C[name] for name in layouts], quiet, lag, dof, th, True))
    for name in dof:
        d, stat[name] = detect_reference(name, C[name], valid_count(v[name]), th, cov)
        found += d
    return found, stat, C, cov


def _along_the_pose(
    s: _Stage,
    cov: WindowCovariance,
    *,
    params: dict[str, kalman.FilterParams],
    quiet: np.ndarray,
) -> WindowCovariance:
    """``cov`` with its whiteners along the pose (``whitening.along_the_pose``), the filter's
    measurement variance standing for the innovations' (their steady state, to the bias's
    share)."""
    if s.pose is None:
        return cov
    S = np.concatenate([params[name].R for name in s.layouts])
    scales = [s.scales[name] for name in s.layouts]
    return whitening.along_the_pose(cov, s.pose, S, scales, quiet, detector_channels(s.dof))


def as_measured(lay: Layout) -> Layout:
    """The layout with the residual as measured where it holds the tested one besides."""
    return lay if lay.raw is None else replace(lay, res=lay.raw, raw=None)


def _without_ends(lay: Layout, half: int) -> Layout:
    """The layout with its first and last ``half`` samples not valid: there the acceleration's
    centred fit is evaluated off its centre, an extrapolation with several times its noise."""
    if half <= 0 or lay.valid.size <= 2 * half:
        return lay
    valid = lay.valid.copy()
    valid[:half] = False
    valid[-half:] = False
    return replace(lay, valid=valid)


def silenced(layouts: Mapping[str, Layout], dof: Mapping[str, int]) -> set[str]:
    """The detectors whose events are not contacts: a dead layout's and the fused one with it
    (``ftaudit.sanity`` reports the sensor as constant and withholds its verdicts)."""
    dead = {name for name, lay in layouts.items() if sanity.dead(lay)}
    return dead | ({"fused"} if dead and "fused" in dof else set())


def _cum(run: kalman.FilterTrack) -> np.ndarray:
    assert run.cum is not None
    return run.cum


@dataclass(frozen=True)
class _Stage:
    """What every detection pass shares: the layouts (their ends left out), each detector's
    degrees of freedom, the thresholds, the muted detectors, the margin (samples), the samples
    every layout holds, the noise's local scale per layout and the lag (samples)."""

    layouts: dict[str, Layout]
    dof: dict[str, int]
    th: Thresholds
    mute: set[str]
    margin: int
    quiet_all: np.ndarray
    scales: dict[str, tuple[int, np.ndarray]]
    lag: int
    dt: float
    fcfg: FilterConfig
    reference: bool
    pose: whitening.PoseInertia | None = None


@dataclass(frozen=True)
class _Pass:
    """One pass's noise and filter parameters per layout, statistic per detector, grouped
    detections and the window covariance it tested with."""

    noise: dict[str, Noise]
    params: dict[str, kalman.FilterParams]
    stat: dict[str, np.ndarray]
    groups: list[tuple[int, int, list[Detection]]]
    cov: WindowCovariance


def _stage(
    res: Residuals,
    dt: float,
    fcfg: FilterConfig,
    dcfg: DetectionConfig,
    lag: int | None,
    reference: bool,
    robot: model.RobotModel | None = None,
    q: np.ndarray | None = None,
    accel_filter: np.ndarray | None = None,
) -> _Stage:
    """The layouts, detectors, thresholds and local noise scales of the passes, and the
    inertial directions along the poses q (with the robot) with the autocorrelation of the
    acceleration estimate's filter ``accel_filter`` (default: the default Savitzky-Golay
    derivative of the lag's window)."""
    if lag is None:
        lag = max(1, round(AlignmentConfig().accel_window_s / dt))
    layouts = {name: _without_ends(lay, lag // 2) for name, lay in res.layouts().items()}
    dof = {name: len(lay.channels) for name, lay in layouts.items()}
    if len(layouts) > 1:
        dof["fused"] = sum(dof.values())
    quiet_all = np.ones(res.t_ns.size, dtype=bool)
    for lay in layouts.values():
        quiet_all &= lay.valid
    # the noise's local scale along the motion, of the residual as measured (its sensor noise;
    # the acceleration noise's share, which follows the pose, the covariance along the pose has)
    scales = {
        name: whitening.local_scale(as_measured(lay).res, lay.valid, lag, dt, reference)
        for name, lay in layouts.items()
    }
    th = thresholds(dof, 1.0 / dt, dcfg.windows_s, dcfg)
    pose = None
    if robot is not None and q is not None and q.shape[0] == res.t_ns.size:
        if accel_filter is None:
            accel_filter = numerics.savgol_coeffs(lag | 1, AlignmentConfig().accel_polyorder, 1, dt)
        inertial = functools.partial(layout_inertial, robot, list(layouts), reference)
        pose = whitening.pose_inertia(inertial, q, dt, accel_filter)
    return _Stage(layouts, dof, th, silenced(layouts, dof), round(dcfg.margin_s / dt), quiet_all,
                  scales, lag, dt, fcfg, reference, pose)  # fmt: skip


def layout_inertial(
    robot: model.RobotModel, names: list[str], reference: bool, q: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The layouts' torques and wrench (in ``names``' order) of the accelerations x alone."""
    e = velocity_lag.inertial(robot, q, x, reference)
    return tuple(e.tau if name == "joints" else e.base for name in names)


def _valid_counts(s: _Stage, M: int) -> np.ndarray:
    """The detectors' cumulative valid counts as rows of one array, which ``detect`` uses as it
    is (the same in every pass; int32: half the memory of float64, the same statistic); none
    on the reference path."""
    if s.reference:
        return np.zeros((0, M + 1), dtype=np.int32)
    valid = [lay.valid for lay in s.layouts.values()]
    if "fused" in s.dof:
        valid.append(s.layouts["joints"].valid & s.layouts["base"].valid)
    cvs = np.zeros((len(valid), M + 1), dtype=np.int32 if M < 2**31 else np.int64)
    for row, v in zip(cvs, valid, strict=True):
        np.cumsum(v, out=row[1:])
    return cvs


def _detection_pass(
    s: _Stage,
    mask: np.ndarray,
    cov: WindowCovariance,
    cvs: np.ndarray,
    measure: bool,
    previous: Mapping[str, Noise],
    seen: np.ndarray | None = None,
) -> _Pass:
    """One pass: noise and filter from the samples outside ``mask`` (all in the first pass;
    the ``previous`` pass's noise where they do not measure the random walk),
    the filter run with ``mask``, the window covariance measured outside it (when ``measure``
    and measurable; else ``cov`` stands), detection and grouping. Each pass's sums and maxima
    are made anew: kept from the previous pass, they were held beside the noise estimate's
    buffers and raised the peak memory."""
    layouts, dof, th = s.layouts, s.dof, s.th
    quiet_now = s.quiet_all & ~mask
    # the layouts are independent: one thread each (the compiled kernels release the GIL)
    job = functools.partial(
        _layout_pass, mask=mask, dt=s.dt, fcfg=s.fcfg, reference=s.reference, previous=previous
    )
    done = per_layout(job, layouts)
    noise = {name: x[0] for name, x in done.items()}
    params = {name: x[1] for name, x in done.items()}
    del done
    C: dict[str, Cumulative] | dict[str, np.ndarray]
    quiet: dict[str, QuietInnovations]
    if s.reference:
        full = {
            name: kalman.run_filter(lay.res, mask, lay.valid, s.dt, params[name])
            for name, lay in layouts.items()
        }
        posed = functools.partial(_along_the_pose, s, params=params, quiet=quiet_now)
        found, stat, C, cov = _detect_reference(
            full, layouts, dof, th, quiet_now, s.lag, cov, s.scales, measure, posed
        )
        quiet = {name: FullRun(r) for name, r in full.items()}
        del full
    else:
        # no NIS block sums: only the reported run's are checked
        track = functools.partial(
            _track, mask=mask, dt=s.dt, params=params, cumulative=True, nis=False
        )
        runs = per_layout(track, layouts)
        # the pass's sums are its own: divided by the local scale where they are
        sums = {
            name: whitening.rescaled(_cum(runs[name]), *s.scales[name], in_place=True)
            for name in layouts
        }
        C = {name: Cumulative((sums[name],), cvs[i]) for i, name in enumerate(layouts)}
        if "fused" in dof:
            C["fused"] = Cumulative((C["joints"].parts[0], C["base"].parts[0]), cvs[-1])
        if measure and covariance_measurable(quiet_now, s.lag):
            cov = innovation_covariance([sums[name] for name in layouts], quiet_now, s.lag, dof, th)
            cov = _along_the_pose(s, cov, params=params, quiet=quiet_now)
        del sums
        found, stat = detect(C, th, cov)
        quiet = {name: kalman.OutputWindow(r, ("nu_q", "S_q")) for name, r in runs.items()}
    # a segment mostly inside the span the run had frozen is tested against the bias error
    # its samples share (a stretch masked only because the previous pass's bias absorbed
    # and released a contact would otherwise sustain itself); segments seen with the bias
    # tracking stand on the window statistic
    found = [d for d in found if d.detector not in s.mute]
    keep = functools.partial(frozen_segment_stands, mask, quiet, params, th, seen=seen)
    groups = group_events(found, C, th, s.margin, keep, s.reference)
    return _Pass(noise, params, stat, groups, cov)


def analyse_events(
    res: Residuals,
    robot: model.RobotModel,
    q: np.ndarray,
    dt: float,
    fcfg: FilterConfig,
    dcfg: DetectionConfig,
    reference: bool = False,
    integrated: Integrated | None = None,
    lag: int | None = None,
    accel_filter: np.ndarray | None = None,
) -> tuple[EventAnalysis, list[Finding]]:
    """Filter both layouts, detect events in passes, time them (on the momentum residual
    ``integrated`` when given: :func:`finalise_extents`) and describe each event.

    ``lag`` (samples): beyond it the innovations are taken as white (the acceleration
    estimate's window; default the default window at this rate). The innovations are divided
    by the noise's local scale (``whitening.local_scale``). The first pass tests the window sums
    as white (the noise is the readings' own, estimated on the residual as measured: the
    smoothing for the test keeps white noise's long-run variance and lowers it in short
    windows), and every later pass with their covariance measured outside the previous pass's
    events, so that no contact enters it, along the pose (``whitening.along_the_pose``) where
    the acceleration noise matters. The passes test the readings at the acceleration's
    bandwidth (``residuals.at_acceleration_bandwidth``); the reported filter runs on them as
    measured.
    A dead layout (every channel holding one value) has no events, and the fused detector
    none with it (:func:`silenced`).

    The fast path keeps compact filter runs (``kalman.track_filter``: cumulative sums and
    checkpoints, outputs recomputed where needed), runs the layouts on two threads and the
    detectors in one compiled pass; ``reference=True`` takes every plain path instead (full
    filter outputs, numpy noise estimate, detect_reference, the numpy partition and NIS check),
    for the tests that compare the two."""
    M = res.t_ns.size
    s = _stage(res, dt, fcfg, dcfg, lag, reference, robot, q, accel_filter)
    cov = whitening.white(s.dof, s.th.windows)
    mask = np.zeros(M, dtype=bool)
    cvs = _valid_counts(s, M)
    passes, converged = 0, False
    noise: dict[str, Noise] = {}
    seen = np.zeros(M, dtype=bool)  # segments found with the bias tracking (measured passes)
    for attempt in range(1, dcfg.passes + 1):
        passes = attempt
        p = _detection_pass(s, mask, cov, cvs, attempt > 1, noise, seen)
        noise = p.noise
        cov = p.cov
        if attempt > 1:
            for gs, ge, _ in p.groups:
                if not mostly(mask, gs, ge):
                    seen[gs : ge + 1] = True
        new_mask = _held_contacts(s, p.groups, integrated, event_mask(p.groups, M, s.margin))
        changed = int(np.count_nonzero(new_mask != mask))
        mask = new_mask
        converged = changed <= CONVERGED_FRACTION * max(int(mask.sum()), 1)
        if converged:
            break
    del cvs
    # the reported filter must be the one run with the reported mask, with its NIS block sums
    # (the passes' runs have none); it runs on the residual as measured: its external estimate,
    # the events' forces and timing, the consistency check and the load see the readings, not
    # their smoothing for the test
    reported = {name: as_measured(lay) for name, lay in s.layouts.items()}
    track = functools.partial(_track, mask=mask, dt=dt, params=p.params, cumulative=False, nis=True)
    runs = per_layout(track, reported)
    filters = {
        name: LayoutFilter(name, lay, p.noise[name], p.params[name], replace(runs[name], cum=None))
        for name, lay in reported.items()
    }
    del runs
    t0 = res.t_ns[0] if M else 0
    measured = [lay.res for lay in reported.values()]
    timed = finalise_extents(p.groups, integrated, measured, s.th, mask, s.margin, dt)
    events = tuple(describe_event(x, g, filters, robot, q, res.t_ns, t0, s.th, M) for x, g in timed)
    consistency = {
        name: filter_consistency(f, mask, s.th, dt, reference) for name, f in filters.items()
    }
    # a persistent EE load, told from the biases by pose change over the contact-free samples;
    # reported, not subtracted (a slowly building contact is not constant, and drift is not a
    # load: removing a fitted constant load from the whole log would hide or invent events)
    load = static_load(reported, robot, q, ~mask)
    ea = EventAnalysis(filters=filters, events=events, mask=mask, thresholds=s.th, statistic=p.stat,
                       consistency=consistency, passes=passes, static_load=load, window_cov=cov,
                       scale=s.scales)  # fmt: skip
    return ea, detection_findings(consistency, events, passes, converged) + load_findings(load)


def _held_contacts(
    s: _Stage,
    groups: list[tuple[int, int, list[Detection]]],
    integrated: Integrated | None,
    mask: np.ndarray,
) -> np.ndarray:
    """The pass's event ``mask`` with the contacts the momentum residual follows from each
    event (``finalise_extents``, its stretches to the partition's 5 ms blocks: the margin
    covers them) and their margin: a held contact's force is taken up by the
    filter's bias, so the detector sees its onset and release only, and the next pass, with
    the bias frozen over the stretch between, sees the rest."""
    if integrated is None or not groups:
        return mask
    out = mask.copy()
    measured = [as_measured(lay).res for lay in s.layouts.values()]
    found = finalise_extents(groups, integrated, measured, s.th, mask, s.margin, s.dt, False)
    for ext, _ in found:
        out[max(0, ext.start - s.margin) : min(out.size, ext.end + s.margin + 1)] = True
    return out


def detection_findings(
    consistency: dict[str, Consistency],
    events: tuple[Event, ...],
    passes: int,
    converged: bool,
) -> list[Finding]:
    """The filters found inconsistent, passes that did not converge, and the events found."""
    out = []
    for name, c in consistency.items():
        if not c.consistent:
            out.append(
                Finding(
                    f"filter.{name}.inconsistent",
                    Severity.WARNING,
                    f"{name} filter is inconsistent: mean NIS {c.nis_mean:.3g} on "
                    f"{c.samples} 10 ms blocks ({c.basis}), expected {c.dof} (99 % bounds "
                    f"{c.bounds[0]:.3g}..{c.bounds[1]:.3g}); the residual is not white noise "
                    "around a slow bias: model error or wrong noise; events may be false or "
                    "missed; set [filter] noise in the cell file or fix the model",
                )
            )
    if not converged:
        out.append(
            Finding(
                "events.not_converged",
                Severity.INFO,
                f"event extents still changed by more than "
                f"{100 * CONVERGED_FRACTION:g} % after {passes} detection passes",
            )
        )
    if events:
        out.append(
            Finding(
                "events.found",
                Severity.WARNING,
                f"{len(events)} collision event(s); largest estimated force "
                f"{max((e.peak_force_N or 0.0) for e in events):.1f} N",
            )
        )
    return out
