"""The figures of one analysis's report, by key: the motion, the model fit per layout, each
filter's external effect and bias (with the NIS the detection figure draws, from one
recomputation of the filter's outputs), the detection statistic, the studies, and the robot's
own estimate; drawn here, one after another (SVG, a few ms each)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ftaudit.contact.surfaces import link_surfaces
from ftaudit.observability import BLIND_SIGMA_M
from ftaudit.report.contact_figures import chosen, contact_picture
from ftaudit.report.decimate import Seconds, decimate_columns, row_slices
from ftaudit.report.drawing import (
    detection_figure,
    draw_fit,
    draw_motion,
    filter_figures,
    fit_series,
    vendor_figure,
)
from ftaudit.report.studies import (
    allan_figure,
    detectability_figure,
    observability_figure,
    sweep_figure,
)

if TYPE_CHECKING:
    from ftaudit.align import JointGrid
    from ftaudit.analysis import Analysis

FIT_TITLES = {"joints": "Joint torques", "base": "Base wrench"}


LAYOUT_TITLES = {"joints": "Joint torque sensors", "base": "Base F/T sensor"}


def _seconds(grid: JointGrid) -> Seconds:
    """The grid's times in s from its first sample (the figures' time axis)."""
    return Seconds(grid.t_ns)


def figures(a: Analysis) -> dict[str, str]:
    """Every figure of the report as an SVG data URL, by key: motion, joints, base,
    ext_<layout>, bias_<layout>, observability, detectability, sweep, allan_<layout>, vendor,
    detection, contact_<event number> (the largest events' contacts first; those the analysis
    has data for)."""
    t_s = _seconds(a.grid)
    out = {"motion": draw_motion(*decimate_columns(t_s, row_slices(a.grid.q)),
                                 a.robot.joint_names)}  # fmt: skip
    for key, layout in (("joints", a.residuals.joints), ("base", a.residuals.base)):
        if layout is not None:
            out[key] = draw_fit(fit_series(t_s, layout), FIT_TITLES[key])
    ev = a.events
    spans = [(e.t_start_s, e.t_end_s) for e in ev.events]
    nis = {}
    for name, f in ev.filters.items():
        drawn, series = filter_figures(t_s, f, spans, LAYOUT_TITLES[name], ev.mask)
        out.update(drawn)
        if series is not None:
            nis[name] = series
    if a.residuals.joints is not None:
        out["observability"] = observability_figure(t_s, a.observability, BLIND_SIGMA_M)
    if a.detectability.mdf:
        out["detectability"] = detectability_figure(t_s, a.detectability)
    if a.sweep:
        out["sweep"] = sweep_figure(a.sweep)
    for name, study in a.noise.items():
        if study.taus.size:
            out[f"allan_{name}"] = allan_figure(study, LAYOUT_TITLES[name])
    if a.robot_estimate is not None and a.robot_estimate.worst is not None:
        out["vendor"] = vendor_figure(a.robot_estimate, spans)
    if ev.filters:
        out["detection"] = detection_figure(t_s, ev.statistic, nis, spans)
    drawn_events = chosen(ev.events)
    if drawn_events:
        surfaces = link_surfaces(a.robot)
        for n, e in drawn_events:
            out[f"contact_{n}"] = contact_picture(a.robot, surfaces, n, e).figure.data_url()
    return out
