"""summary.json and the per-sample table columns of an analysis: every stage's result as plain
data (numbers, strings, lists; NaN and inf as null), in the schema ``ftaudit/schemas/
summary.schema.json`` (``SCHEMA``), with the versions that made it."""

from __future__ import annotations

import importlib
import importlib.metadata
import platform
from collections.abc import Mapping
from typing import Any

import numpy as np

from ftaudit import (
    __version__,
    align,
    detect,
    detectability,
    noise,
    observability,
    residuals,
    sanity,
    verdicts,
)
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig
from ftaudit.contact.locate import ContactEstimate
from ftaudit.detectability import NoiseSweep
from ftaudit.records import LogIndex
from ftaudit.residuals import ChannelFit, ModelFit
from ftaudit.verdicts import Verdict, withheld_for

SCHEMA = "ftaudit.summary/1"


def versions() -> dict[str, str]:
    """Versions of ftaudit, Python and the libraries that shape its numbers."""
    out = {"ftaudit": __version__, "python": platform.python_version()}
    for dist in (
        "numpy",
        "scipy",
        "pandas",
        "rosbags",
        "mcap",
        "mcap-ros2-support",
        "pin",
        "example-robot-data",
        "filterpy",
        "jinja2",
        "typer",
    ):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "absent"
    return out


def index_summary(index: LogIndex) -> dict[str, Any]:
    """The ``log`` object of summary.json (also what ``inspect --json`` prints)."""
    t0, t1 = index.t0_ns, index.t1_ns
    out: dict[str, Any] = {
        "t0_ns": t0,
        "duration_s": (t1 - t0) * 1e-9 if t0 is not None and t1 is not None else 0.0,
        "topics": {name: info.as_dict() for name, info in sorted(index.topics.items())},
    }
    if index.range_s is not None:  # analyze --start/--end: t0_ns and duration_s are the range's
        out["range_s"] = list(index.range_s)
    return out


def _fit_dict(mf: ModelFit | None) -> dict[str, Any] | None:
    """summary.json's ``model_fit.<layout>``: the contact-free fit, its noise floor, and the
    all-samples figures under ``all_samples``."""
    if mf is None:
        return None
    fit, every = mf.contact_free, mf.all_samples
    return {
        "basis": "valid samples outside events",
        **_fit_columns(fit),
        "noise_sigma": _floats(mf.noise_sigma),
        "gain_readable": [bool(x) for x in mf.gain_readable],
        "gain_floor_sigmas": residuals.GAIN_FLOOR,
        "unexplained_limit_sigmas": verdicts.UNEXPLAINED_LIMIT,
        "all_samples": {
            k: v for k, v in _fit_columns(every).items() if k not in ("channels", "units")
        },
    }


def _fit_columns(fit: ChannelFit) -> dict[str, Any]:
    return {
        "channels": list(fit.channels),
        "units": list(fit.units),
        "samples": fit.samples,
        "rms": _floats(fit.rms),
        "mean": _floats(fit.mean),
        "max_abs": _floats(fit.max_abs),
        "meas_std": _floats(fit.meas_std),
        "explained": _floats(fit.explained),
        "pred_std": _floats(fit.pred_std),
        "gain": _floats(fit.gain),
        "corr": _floats(fit.corr),
    }


def event_dict(e: detect.Event, verdicts: Mapping[str, Verdict]) -> dict[str, Any]:
    """One event of summary.json (times in s from the grid start, forces N); each contact
    estimate says whether the layouts' verdicts support it."""
    return {
        "t_start_s": e.t_start_s,
        "t_end_s": e.t_end_s,
        "layouts": list(e.layouts),
        "detectors": list(e.detectors),
        "peak_force_N": _finite(e.peak_force_N),
        "peak_force_by_layout_N": {k: _finite(v) for k, v in e.peak_force_by_layout.items()},
        "peak_residual": e.peak_residual,
        "link_hint": e.link_hint,
        "link_hint_detail": e.link_hint_detail,
        "peak_statistic_ratio": e.peak_T_ratio,
        "false_alarm_probability": e.false_alarm_probability,
        "t_start_uncertainty_s": _finite(e.start_uncertainty_s),
        "t_end_uncertainty_s": _finite(e.end_uncertainty_s),
        "timing": e.timing.value,
        "contact": {
            name: _contact_dict(c, withheld_for(verdicts, name)) for name, c in e.contact.items()
        },
    }


def _contact_dict(c: ContactEstimate, withheld: tuple[str, ...]) -> dict[str, Any]:
    """One layout's contact estimate of an event (m, N, F_0 and link frames); ``withheld``: the
    layouts it rests on that are not assessable."""
    return {
        "supported": not withheld,
        "not_assessable": list(withheld),
        "isolated": c.isolated,
        "note": c.note,
        "samples": c.samples,
        "misfit_scale": c.misfit_scale,
        "at_s": _finite(c.at_s),
        "candidates": [
            {
                "link": k.link,
                "probability": k.probability,
                "surface": k.surface,
                "point_link_m": _floats(np.array(k.point_link_m)) if k.point_link_m else None,
                "point_world_m": _floats(np.array(k.point_world_m)) if k.point_world_m else None,
                "force_world_N": _floats(np.array(k.force_world_N)) if k.force_world_N else None,
                "force_N": _finite(float(np.linalg.norm(k.force_world_N)))
                if k.force_world_N
                else None,
                "point_uncertainty_m": _finite(k.point_uncertainty_m),
            }
            for k in c.candidates
        ],
    }


def _filter_dict(ev: detect.EventAnalysis, cfg: CellConfig) -> dict[str, Any]:
    th = ev.thresholds
    out: dict[str, Any] = {}
    for name, f in ev.filters.items():
        c = ev.consistency[name]
        end = f.run.last()
        has = end.b.shape[0] > 0
        out[name] = {
            "channels": list(f.layout.channels),
            "units": list(f.layout.units),
            "bias": _floats(end.b[0]) if has else [],
            "bias_std": _floats(np.sqrt(end.var_b[0])) if has else [],
            "drift_per_hour": _floats(3600 * end.d[0]) if has else [],
            "noise_std": _floats(f.noise.sigma),
            "bias_rw_per_sqrt_s": _floats(f.noise.bias_rw),
            "drift_rw": _floats(f.noise.drift_rw),
            "noise_source": f.noise.source,
            "nis_mean": _finite(c.nis_mean),
            "nis_dof": c.dof,
            "nis_bounds": [_finite(c.bounds[0]), _finite(c.bounds[1])],
            "nis_blocks": c.samples,
            "nis_basis": c.basis,
            "nis_exceed_fraction_99": _finite(c.exceed_fraction),
            "consistent": c.consistent,
        }
    out["threshold"] = {
        "windows_samples": list(th.windows),
        "alpha_per_test": th.alpha,
        "dof": th.dof,
        "alarm": {k: _floats(v) for k, v in th.on.items()},
        "release": {k: _floats(v) for k, v in th.off.items()},
    }
    load = ev.static_load
    out["static_load"] = None
    if load is not None:
        told = load.identifiable and load.plausible  # else the numbers mean nothing
        out["static_load"] = {
            "wrench_at_ee": _floats(load.wrench) if told else None,
            "wrench_std": _floats(np.sqrt(np.diag(load.cov))) if told else None,
            "frame": "robot base frame F_0 axes, about the EE origin; by environment on robot",
            "chi2": _finite(load.chi2) if told else None,
            "threshold": _finite(load.threshold),
            "significant": load.significant and told,
            "samples": load.samples,
            "identifiable": load.identifiable,
            "plausible": load.plausible,
            "variation": _floats(load.variation),
            "arm_weight_N": load.weight_N,
        }
    out["false_alarms_per_hour"] = cfg.detection.false_alarms_per_hour
    out["passes"] = ev.passes
    out["event_samples"] = int(ev.mask.sum())
    return out


def sample_columns(a: Analysis) -> dict[str, observability.PerSample]:
    """Per-sample observability and detectability columns of residuals.parquet, each made for
    the rows asked for (``col[a:b]``)."""
    M = a.grid.t_ns.size
    cols = {}
    for layout, mdf in a.detectability.mdf.items():
        cols[f"mdf_{layout}_N"] = observability.PerSample(mdf, a.detectability.idx, M)
    if a.residuals.joints is not None:
        obs = a.observability
        cols["sigma_min_joints"] = observability.PerSample(obs.sigma_min[:, -1], obs.idx, M)
    return cols


def _time_offset_dict(name: str, x: align.ClockOffset | None) -> dict[str, Any]:
    """A fitted time offset's summary keys, ``name`` + _s (applied), _estimated_s, _method,
    _stderr_s, _observable, _information_z (all None without one)."""
    return {
        f"{name}_s": x.applied_s if x else None,
        f"{name}_estimated_s": x.estimated_s if x else None,
        f"{name}_method": x.method if x else None,
        f"{name}_stderr_s": _finite(x.stderr_s) if x else None,
        f"{name}_observable": x.observable if x else None,
        f"{name}_information_z": _finite(x.information_z) if x else None,
    }


def _noise_dict(s: noise.LayoutNoise) -> dict[str, Any]:
    def col(attr: str) -> list[float | None]:
        vals = [getattr(c, attr) for c in s.channels]
        return [float(v) if v is not None and np.isfinite(v) else None for v in vals]

    return {
        "channels": [c.channel for c in s.channels],
        "units": [c.unit for c in s.channels],
        "static_segments_s": s.static_s,
        "std": col("std"),
        "white_density": col("white_density"),
        "bias_instability": col("bias_instability"),
        "random_walk": col("random_walk"),
        "random_walk_resolved": [
            bool(np.isfinite(c.random_walk_stderr)) if np.isfinite(c.random_walk) else None
            for c in s.channels
        ],
        "random_walk_stderr": col("random_walk_stderr"),
        "random_walk_upper": col("random_walk_upper"),
        "quantum": col("quantum"),
        "saturated": [c.saturated for c in s.channels],
        "sigma_motion": col("sigma_motion"),
        "model_error": col("model_error"),
        "grid_std": col("grid_std"),
        "rate_hz": _finite(s.rate_hz),
        "samples": s.samples,
        "units_note": "white_density unit/sqrt(Hz), bias_instability unit, "
        "random_walk unit/sqrt(s) (random_walk_resolved false: the log is too short for it to "
        "stand out of the white noise, and random_walk_upper is all it tells); std and the "
        "terms describe the samples at rate_hz "
        "(samples 'own': the sensor's own samples at its stamps; 'grid': the joint grid); "
        "grid_std: the static spread on the joint grid",
    }


def _observability_dict(a: Analysis) -> dict[str, Any]:
    obs = a.observability
    joints = None
    if a.residuals.joints is not None:
        joints = {
            "points": list(obs.links),
            "sigma_min_min_m": _floats(obs.sigma_min.min(axis=0)) if obs.idx.size else [],
            "sigma_min_min": float(obs.sigma_min[:, -1].min()) if obs.idx.size else None,
            "threshold_m": observability.BLIND_SIGMA_M,
            "structurally_blind": observability.structurally_blind(obs),
            "blind_intervals": [
                {
                    "t_start_s": b.t_start_s,
                    "t_end_s": b.t_end_s,
                    "link": b.link,
                    "sigma_min_m": b.sigma_min_m,
                    "direction": list(b.direction),
                    "q": list(b.q),
                }
                for b in a.blind
            ],
        }
    base = None
    if a.residuals.base is not None:
        base = {"sigma_min_min": float(obs.base_sigma_min.min()) if obs.idx.size else None}
    return {"poses": int(obs.idx.size), "joints": joints, "base": base}


def _detectability_dict(a: Analysis) -> dict[str, Any]:
    det = a.detectability
    out: dict[str, Any] = {
        "params": {
            "false_alarms_per_hour": a.config.detection.false_alarms_per_hour,
            "detection_probability": det.detection_probability,
            "window_s": det.window_s,
            "point": a.robot.ee_frame,
            "direction": "worst",
            "noise": "as the filter sees it (long-run sigma, bias random walk)",
        },
        "poses": int(det.idx.size),
    }
    for layout in ("joints", "base"):
        mdf = det.mdf.get(layout)
        out[layout] = {"mdf_N": observability.summarise(mdf)} if mdf is not None else None
    out["ee_axes"] = {
        layout: {axis: observability.summarise(x) for axis, x in axes.items()}
        for layout, axes in det.ee_axes.items()
    }
    out["links"] = [
        {"link": link, "layout": layout, "mdf_N": observability.summarise(x)}
        for link, per in det.links.items()
        for layout, x in per.items()
    ]
    withheld = {name for name, v in a.verdicts.items() if not v.assessed}
    out["iso_ts_15066"] = detectability.iso_table(det, withheld)
    out["versus_noise"] = {name: _sweep_dict(sw) for name, sw in a.sweep.items()}
    return out


def _sweep_dict(sw: NoiseSweep) -> dict[str, Any]:
    return {
        "factors": list(sw.factors),
        "sensor_noise": {"median_N": _floats(sw.sensor_median), "p95_N": _floats(sw.sensor_p95)},
        "model_error": {"median_N": _floats(sw.model_median), "p95_N": _floats(sw.model_p95)},
        "sigma_sensor": _floats(sw.sigma_sensor),
        "sigma_model": _floats(sw.sigma_model),
        "split": sw.split,
        "target": {
            "mdf_N": sw.target_N,
            "statistic": detectability.TARGET_STATISTIC,
            "source": sw.target_source,
            "floor_N": _finite(sw.floor_N),
            "required_sensor_factor": sw.required_factor,
            "required_sigma_sensor": None
            if sw.required_factor is None
            else _floats(sw.required_factor * sw.sigma_sensor),
        },
    }


def _health_dict(h: sanity.LayoutHealth) -> dict[str, Any]:
    cols = ("channel", "samples", "constant", "stuck_s", "saturated_share")
    return {
        "checked": h.checked,
        **{f"{c}s" if c == "channel" else c: [getattr(x, c) for x in h.channels] for c in cols},
    }


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(x) if np.isfinite(x) else None for x in np.asarray(a, dtype=float)]


def _timing_dict(t: align.StreamTiming) -> dict[str, Any]:
    return {
        "topic": t.topic,
        "count": t.count,
        "time_source": t.time_source.value,
        "rate_hz": t.rate_hz,
        "duplicates": t.duplicates,
        "out_of_order": t.out_of_order,
        "jumps": t.jumps,
        "nan_samples": t.nan_samples,
        "gaps": len(t.gaps),
        "header_minus_log_s": t.header_minus_log_s,
    }


def summary(a: Analysis, argv: list[str] | None = None) -> dict[str, Any]:
    """The machine-readable summary (summary.json, schema ``ftaudit.summary/1``)."""
    gaps = list(a.grid.timing.gaps) + (list(a.base_grid.timing.gaps) if a.base_grid else [])
    offset = a.base_grid.offset if a.base_grid else None
    lag = a.grid.velocity_lag
    streams = [a.grid.timing] + ([a.base_grid.timing] if a.base_grid else [])
    return {
        "schema": SCHEMA,
        "ftaudit_version": __version__,
        "inputs": [{"path": i.path, "sha256": i.sha256, "format": i.format} for i in a.inputs],
        "log": index_summary(a.log.index),
        "robot": {
            "name": a.robot.name,
            "source": a.robot.source.value,
            "dof": a.robot.dof,
            "joints": list(a.robot.joint_names),
            "ee_frame": a.robot.ee_frame,
            "approximate_inertia": a.robot.approximate_inertia,
        },
        "sensors": {
            "joints": {
                "present": a.residuals.joints is not None,
                "topic": a.joint_topic,
            },
            "base": {
                "present": a.residuals.base is not None,
                "topic": a.base_topic,
                "frame": a.base_frame,
                "pose_T0b": a.robot.sensor_pose.tolist(),
            },
        },
        "alignment": {
            **_time_offset_dict("clock_offset", offset),
            **_time_offset_dict("velocity_lag", lag),
            "gaps": [
                {"topic": g.topic, "start_s": g.start_s, "duration_s": g.duration_s} for g in gaps
            ],
            "grid": {
                "rate_hz": 1e9 / a.grid.period_ns if a.grid.period_ns else None,
                "samples": int(a.grid.t_ns.size),
                "valid_fraction": float(a.grid.valid.mean()) if a.grid.valid.size else 0.0,
            },
            "streams": [_timing_dict(s) for s in streams],
            "acceleration": {
                "method": "centred Savitzky-Golay derivative (zero phase, lag-free)",
                "source": "position" if a.grid.v_estimated else "velocity",
                "window_samples": a.grid.accel_window,
                "polyorder": a.config.alignment.accel_polyorder,
            },
        },
        "model_fit": {
            "joints": _fit_dict(a.fits.get("joints")),
            "base": _fit_dict(a.fits.get("base")),
        },
        "events": [event_dict(e, a.verdicts) for e in a.events.events],
        "filter": _filter_dict(a.events, a.config),
        "noise": {name: _noise_dict(s) for name, s in a.noise.items()},
        "observability": _observability_dict(a),
        "detectability": _detectability_dict(a),
        "verdicts": {name: v.as_dict() for name, v in a.verdicts.items()},
        "sensor_health": {name: _health_dict(h) for name, h in a.health.items()},
        "vendor_estimate": a.robot_estimate.as_dict() if a.robot_estimate is not None else None,
        "findings": [f.as_dict() for f in a.findings],
        "config": a.config.as_dict(),
        "versions": versions(),
        "command": argv,
        "stage_seconds": a.stage_seconds,
    }
