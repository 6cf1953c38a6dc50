"""The report's figure jobs: which figures an analysis has, each a job rendered in forked
workers (nothing pickled: the workers inherit the jobs) or here, and the figures started early
(``report.early``) collected."""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import numpy as np

from ftaudit.detect import EventAnalysis, LayoutFilter
from ftaudit.observability import BLIND_SIGMA_M
from ftaudit.report.drawing import (
    FitSeries,
    allan_figure,
    decimate_columns,
    detectability_figure,
    detection_figure,
    draw_fit,
    draw_motion,
    filter_figures,
    fit_series,
    observability_figure,
    row_slices,
    sweep_figure,
    vendor_figure,
)
from ftaudit.residuals import Layout, Residuals

if TYPE_CHECKING:
    from ftaudit.align import JointGrid
    from ftaudit.analysis import Analysis
    from ftaudit.report.early import EarlyFigures


def forking(workers: int | None, jobs: int) -> int:
    """How many forked workers render ``jobs`` figures (0: none, render them here)."""
    n = min(workers or os.cpu_count() or 1, 4, jobs)
    return n if n > 1 and "fork" in mp.get_all_start_methods() else 0


def idle_priority() -> None:
    """This process runs only on a core nothing else wants (SCHED_IDLE; elsewhere nice 19)."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)


@dataclass(frozen=True)
class FilterFigures:
    """A layout's filter figures by key and the 1 s means of its NIS that the detection figure
    draws (:func:`filter_figures`, from one recomputation of the filter's outputs)."""

    figures: dict[str, str]
    nis: tuple[np.ndarray, int, int] | None


def _filter_job(
    t_s: np.ndarray,
    f: LayoutFilter,
    spans: list[tuple[float, float]],
    title: str,
    mask: np.ndarray,
) -> FilterFigures:
    return FilterFigures(*filter_figures(t_s, f, spans, title, mask))


Rendered = str | dict[str, str] | FilterFigures  # a PNG data URL, several by key, or a filter's


FigureJob = tuple[str, Callable[[], Rendered]]


def _fit_args(t_s: np.ndarray, layout: Layout, title: str) -> tuple[FitSeries, str]:
    return fit_series(t_s, layout), title


def _motion_args(
    t_s: np.ndarray, q: np.ndarray, names: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    return (*decimate_columns(t_s, row_slices(q)), names)


def _drawn(draw: Callable[..., str], args: Callable[[], tuple[Any, ...]]) -> str:
    return draw(*args())


def _seconds(grid: JointGrid) -> np.ndarray:
    """The grid's times in s from its first sample (the figures' time axis)."""
    return np.asarray((grid.t_ns - grid.t_ns[0]) * 1e-9)


def spine_jobs(
    grid: JointGrid,
    joint_names: tuple[str, ...],
    res: Residuals,
    decimated: bool = False,
    t_s: np.ndarray | None = None,
) -> list[FigureJob]:
    """The figures of the motion and of the residuals: those that need nothing after the
    residuals stage. Each render decimates its series and draws them; with ``decimated`` the
    series are decimated here, and each render only draws a few thousand points (and pickles
    small: ``early.EarlyFigures`` sends them to its worker). ``t_s``: the grid's
    :func:`_seconds`, when the caller has them."""
    t_s = _seconds(grid) if t_s is None else t_s
    parts: list[tuple[str, Callable[..., str], Callable[[], tuple[Any, ...]]]] = [
        ("motion", draw_motion, functools.partial(_motion_args, t_s, grid.q, joint_names))
    ]
    for key, layout, title in (("joints", res.joints, "Joint torques"),
                               ("base", res.base, "Base wrench")):  # fmt: skip
        if layout is not None:
            parts.append((key, draw_fit, functools.partial(_fit_args, t_s, layout, title)))
    if decimated:
        return [(key, functools.partial(draw, *args())) for key, draw, args in parts]
    return [(key, functools.partial(_drawn, draw, args)) for key, draw, args in parts]


def figure_jobs(a: Analysis) -> tuple[list[FigureJob], Callable[[list[Rendered]], str]]:
    """Every figure of the report as (key, render) pairs; render() gives a PNG data URL, or
    several figures by their keys (those made from one recomputation of a filter's outputs);
    and the detection figure's render, given the results of the filters' jobs (in the order of
    the events' filters)."""
    t_s = _seconds(a.grid)
    jobs = spine_jobs(a.grid, a.robot.joint_names, a.residuals, t_s=t_s)
    res = a.residuals
    ev = a.events
    spans = [(e.t_start_s, e.t_end_s) for e in ev.events]
    titles = {"joints": "Joint torque sensors", "base": "Base F/T sensor"}
    # a job per layout's filter (the costliest: its outputs recomputed); the detection figure,
    # which draws both layouts' NIS, is made from their results (figures)
    for name, f in ev.filters.items():
        render = functools.partial(_filter_job, t_s, f, spans, titles[name], ev.mask)
        jobs.append((f"filters_{name}", render))
    if res.joints is not None:
        jobs.append(
            ("observability", functools.partial(observability_figure, t_s, a.observability,
                                                BLIND_SIGMA_M))
        )  # fmt: skip
    if a.detectability.mdf:
        jobs.append(
            ("detectability", functools.partial(detectability_figure, t_s, a.detectability))
        )
    if a.sweep:
        jobs.append(("sweep", functools.partial(sweep_figure, a.sweep)))
    for name, study in a.noise.items():
        if study.taus.size:
            jobs.append((f"allan_{name}", functools.partial(allan_figure, study, titles[name])))
    if a.robot_estimate is not None and a.robot_estimate.worst is not None:
        jobs.append(("vendor", functools.partial(vendor_figure, a.robot_estimate, spans)))
    return jobs, functools.partial(_detection, t_s, ev, spans)


_COSTLY = ("filters_joints", "filters_base", "joints", "base")  # recompute or decimate


_FORKED_JOBS: list[FigureJob] = []  # the jobs a forked worker inherits (nothing is pickled)


def _render_forked(i: int) -> Rendered:
    return _FORKED_JOBS[i][1]()


def figures(
    a: Analysis,
    workers: int | None = None,
    beside: Callable[[], None] | None = None,
    early: EarlyFigures | None = None,
) -> dict[str, str]:
    """Every figure of the report, as embedded PNG data URLs.

    With more than one worker (default: the CPUs, at most 4) the figures render in forked
    processes, which inherit the analysis (matplotlib's layout and PNG encoding are pure Python
    and single-threaded), and ``beside`` (other work, e.g. writing the tables) runs in this
    process meanwhile; ``workers=1`` renders them here, one after another, after ``beside``
    (the reference: the bytes are the same, tested). The jobs ``early`` was handed are taken
    from it.
    """
    jobs, detection_of = figure_jobs(a)
    taken = early.keys() if early is not None else set()
    here = [i for i, (key, _) in enumerate(jobs) if key not in taken]
    n = forking(workers, len(here))
    done: dict[int, Rendered] = {}
    filters = [i for i, (key, _) in enumerate(jobs) if key.startswith("filters_")]
    detection = ""
    if n == 0:
        if beside is not None:
            beside()
        done = {i: jobs[i][1]() for i in here}
        detection = detection_of([done[i] for i in filters])
    else:
        global _FORKED_JOBS
        _FORKED_JOBS = jobs
        try:
            # the workers yield to this process (nice +5): ``beside`` is the longest single job
            nice = (5,) if beside is not None else (0,)
            with ProcessPoolExecutor(
                n, mp_context=mp.get_context("fork"), initializer=os.nice, initargs=nice
            ) as pool:
                # the costly ones first, so that the pool ends together; submitting forks the
                # workers now, before ``beside`` starts any thread here
                order = sorted(here, key=lambda i: jobs[i][0] not in _COSTLY)
                futures = dict(zip(order, (pool.submit(_render_forked, i) for i in order),
                                   strict=True))  # fmt: skip
                if beside is not None:
                    beside()
                # the detection figure here, as soon as the filters' jobs are done, while the
                # workers render the rest
                detection = detection_of([futures[i].result() for i in filters])
                done = {i: f.result() for i, f in futures.items()}
        finally:
            _FORKED_JOBS = []
    if early is not None:
        done.update({i: early.result(key) for i, (key, _) in enumerate(jobs) if key in taken})
    out = _by_key([(jobs[i][0], done[i]) for i in range(len(jobs))])
    if detection:
        out["detection"] = detection
    return out


def _detection(
    t_s: np.ndarray, ev: EventAnalysis, spans: list[tuple[float, float]], filters: list[Rendered]
) -> str:
    """The detection figure from the filters' jobs' NIS means ("" without filters)."""
    if not ev.filters:
        return ""
    series = {
        name: r.nis
        for name, r in zip(ev.filters, filters, strict=True)
        if isinstance(r, FilterFigures) and r.nis is not None
    }
    return detection_figure(t_s, ev.statistic, series, spans)


def _by_key(rendered: list[tuple[str, Rendered]]) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, r in rendered:
        if isinstance(r, FilterFigures):
            out.update(r.figures)
        else:
            out.update(r if isinstance(r, dict) else {key: r})
    return out
