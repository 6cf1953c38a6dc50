"""ftaudit's external torque estimate beside the robot's own (Franka's ``tau_ext_hat_filtered``,
KUKA's external joint torque; what each vendor publishes and its sign: ``ftaudit.vendors``).

Sign. ftaudit's joint residual is ``dtau = tau_meas - tau_comp``, and a wrench F BY the
environment ON the robot gives ``dtau = -J^T F``; its filter's external effect ``e`` follows
that residual during events and is held at 0 outside them (docs/method.md). libfranka documents
``tau_ext_hat_filtered`` as "the error between tau_J and the expected torques given by the robot
model", low-pass filtered (``include/franka/robot_state.h``), and KUKA its external torque as
the measured torques with the robot's own removed: measured minus model, the same sign. So the
two are compared as they are, ``d = e - tau_ext_hat`` per joint, and a simulated contact gives
both ``-J^T F`` (tests/test_vendor_estimate.py). (Franka's ``O_F_ext_hat_K`` is the wrench BY
the robot ON the environment, ``-F``: kept in the record, not compared.) An estimate with no
joint torque (Kinova's tool wrench) is not compared; a finding names it.

The robot's estimate is itself model-based (its own dynamic model with the configured end
effector and load), and Franka's is filtered: a difference says the two models or filters
disagree, not which is right.

The robot's "events" are where ``|tau_ext_hat_j|`` exceeds its default collision thresholds
(Franka's, ``ftaudit.vendor_events``; a vendor without published defaults has none, and no
events are matched). Beside the thresholds: ftaudit's minimum detectable torque on each joint
alone, ``tau_min,j = F_min`` of ``ftaudit.detectability.force_detectability`` with ``H u = e_j``
(a unit torque on joint j; the detector, noise, bias absorption and detection probability of the
force MDF), which is a detection level at P_D, while the robot's is a plain threshold on its
estimate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftaudit import detect
from ftaudit.align import JointGrid
from ftaudit.config import DetectionConfig, TimeSource
from ftaudit.detectability import bias_time_constant, force_detectability
from ftaudit.records import ExternalEstimate, Finding, Log, Severity
from ftaudit.vendor_events import MATCH_TOLERANCE_S, RobotEvent, match_events, robot_events
from ftaudit.vendors import VENDORS


@dataclass(frozen=True)
class VendorComparison:
    """ftaudit's filtered external torque against the robot's, per model joint (N m).

    rms/mean: of ``e - tau_ext_hat`` over the compared grid samples (``samples``); in_events:
    the RMS inside ftaudit's events; robot_rms_quiet: the robot's estimate's RMS outside them.
    thresholds: the robot's per joint; min_detectable: ftaudit's. t_s, ftaudit, robot: the
    compared samples' times (s from the grid start) and both estimates of joint ``worst``
    (largest RMS difference), for the report's figure. matched: (ftaudit event, robot event)
    index pairs; only_ftaudit, only_robot: the events the other did not find.
    """

    topic: str
    vendor: str
    msgtype: str
    names_from: str
    channels: tuple[str, ...]
    samples: int
    rms: np.ndarray
    mean: np.ndarray
    in_events: np.ndarray
    robot_rms_quiet: np.ndarray
    thresholds: np.ndarray
    min_detectable: np.ndarray
    worst: int | None
    t_s: np.ndarray
    ftaudit: np.ndarray
    robot: np.ndarray
    robot_events: tuple[RobotEvent, ...]
    matched: tuple[tuple[int, int], ...]
    only_ftaudit: tuple[int, ...]
    only_robot: tuple[int, ...]

    def as_dict(self) -> dict[str, Any]:
        """summary.json's ``vendor_estimate`` (NaN and inf as null)."""
        return {
            "vendor": self.vendor,
            "topic": self.topic,
            "msgtype": self.msgtype,
            "joint_names_from": self.names_from,
            "estimate_field": VENDORS[self.vendor].field,
            "sign": VENDORS[self.vendor].sign,
            "caveat": VENDORS[self.vendor].caveat,
            "channels": list(self.channels),
            "samples": self.samples,
            "rms_difference_Nm": _floats(self.rms),
            "mean_difference_Nm": _floats(self.mean),
            "rms_difference_in_events_Nm": _floats(self.in_events),
            "robot_rms_outside_events_Nm": _floats(self.robot_rms_quiet),
            "largest_difference_joint": None if self.worst is None else self.channels[self.worst],
            "robot_thresholds_Nm": _floats(self.thresholds),
            "robot_thresholds_source": VENDORS[self.vendor].thresholds_source,
            "ftaudit_min_detectable_torque_Nm": _floats(self.min_detectable),
            "robot_events": [
                {
                    "t_start_s": e.t_start_s,
                    "t_end_s": e.t_end_s,
                    "joints": list(e.joints),
                    "peak_ratio": e.peak_ratio,
                }
                for e in self.robot_events
            ],
            "matched": [list(p) for p in self.matched],
            "only_ftaudit": list(self.only_ftaudit),
            "only_robot": list(self.only_robot),
            "match_tolerance_s": MATCH_TOLERANCE_S,
        }


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(x) if np.isfinite(x) else None for x in np.asarray(a, dtype=float)]


def _estimate(log: Log, joint_topic: str) -> ExternalEstimate | None:
    """The estimate on the joint topic, else the first by topic name (None without one)."""
    if joint_topic in log.estimates:
        return log.estimates[joint_topic]
    return log.estimates[min(log.estimates)] if log.estimates else None


def _on_grid(t_ns: np.ndarray, grid_ns: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Columns of x (N, k) at the grid times, linear between samples, NaN outside their span."""
    out = np.full((grid_ns.size, x.shape[1]), np.nan)
    order = np.argsort(t_ns, kind="stable")
    t = (t_ns[order] - grid_ns[0]).astype(np.float64)
    g = (grid_ns - grid_ns[0]).astype(np.float64)
    for k in range(x.shape[1]):
        ok = np.isfinite(x[order, k])
        if ok.sum() >= 2:
            out[:, k] = np.interp(g, t[ok], x[order, k][ok], left=np.nan, right=np.nan)
    return out


def min_detectable_torque(ev: detect.EventAnalysis, dt: float, cfg: DetectionConfig) -> np.ndarray:
    """ftaudit's minimum detectable torque on each joint alone (N m; NaN without the joint
    layout): the force MDF's GLR terms with ``H u = e_j``."""
    f = ev.filters.get("joints")
    if f is None:
        return np.full(0, np.nan)
    sigma = np.asarray(f.noise.sigma, dtype=np.float64)
    tau_b = bias_time_constant(sigma**2, np.asarray(f.noise.bias_rw) ** 2, dt)
    th = ev.thresholds
    cov = ev.window_cov
    whiten = None
    if cov is not None and "joints" in cov.whiten and cov.windows == th.windows:
        whiten = cov.whiten["joints"]
    return force_detectability(
        np.eye(sigma.size), sigma, tau_b, dt, th.windows, th.on["joints"],
        cfg.detection_probability, cfg.window_s, whiten,
    )  # fmt: skip


def compare(
    log: Log,
    joint_topic: str,
    grid: JointGrid,
    ev: detect.EventAnalysis,
    channels: tuple[str, ...],
    cfg: DetectionConfig,
    joint_map: Mapping[str, str],
) -> VendorComparison | None:
    """ftaudit's ``e`` of the joint layout against the log's vendor estimate, per model joint
    ``channels`` (None when the log carries no estimate, or one without joint torques)."""
    est = _estimate(log, joint_topic)
    if est is None or grid.t_ns.size == 0 or not np.isfinite(est.tau_ext).any():
        return None
    m = len(channels)
    column = {joint_map.get(n, n): k for k, n in enumerate(est.names)}
    cols = [column.get(c) for c in channels]
    thr_all = np.asarray(VENDORS[est.vendor].thresholds, dtype=np.float64)
    thresholds = np.array([thr_all[k] if k is not None and k < thr_all.size else np.nan
                           for k in cols])  # fmt: skip
    stamps = est.header_ns if grid.timing.time_source is TimeSource.HEADER else est.log_ns
    theirs_full = np.full((len(est), m), np.nan)
    for j, k in enumerate(cols):
        if k is not None:
            theirs_full[:, j] = est.tau_ext[:, k]
    dt = grid.period_ns * 1e-9
    t_grid = (grid.t_ns - grid.t_ns[0]) * 1e-9
    f = ev.filters.get("joints")
    ours = f.run.outputs(("e",))["e"] if f is not None else np.full((grid.t_ns.size, m), np.nan)
    theirs = _on_grid(stamps, grid.t_ns, theirs_full)
    valid = grid.valid & np.isfinite(theirs).all(axis=1) & np.isfinite(ours).all(axis=1)
    if f is not None:
        valid &= f.layout.valid
    d = ours[valid] - theirs[valid]
    inside = ev.mask[valid]
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.mean(d**2, axis=0)) if d.shape[0] else np.full(m, np.nan)
        mean = d.mean(axis=0) if d.shape[0] else np.full(m, np.nan)
        in_ev = np.sqrt(np.mean(d[inside] ** 2, axis=0)) if inside.any() else np.full(m, np.nan)
        quiet = theirs[valid][~inside]
        robot_quiet = np.sqrt(np.mean(quiet**2, axis=0)) if quiet.shape[0] else np.full(m, np.nan)
    worst = int(np.nanargmax(rms)) if np.isfinite(rms).any() else None
    order = np.argsort(stamps, kind="stable")
    t_est = (stamps[order] - grid.t_ns[0]) * 1e-9
    theirs_events: tuple[RobotEvent, ...] = ()
    pairs: tuple[tuple[int, int], ...] = ()
    only_ours: tuple[int, ...] = ()
    only_theirs: tuple[int, ...] = ()
    if np.isfinite(thresholds).any():  # without the robot's thresholds it has no events
        theirs_events = robot_events(t_est, theirs_full[order], thresholds, channels)
        pairs, only_ours, only_theirs = match_events(
            [(e.t_start_s, e.t_end_s) for e in ev.events],
            [(e.t_start_s, e.t_end_s) for e in theirs_events],
        )
    mdt = min_detectable_torque(ev, dt, cfg)
    return VendorComparison(
        topic=est.topic,
        vendor=est.vendor,
        msgtype=est.msgtype,
        names_from=est.names_from,
        channels=channels,
        samples=int(valid.sum()),
        rms=rms,
        mean=mean,
        in_events=in_ev,
        robot_rms_quiet=robot_quiet,
        thresholds=thresholds,
        min_detectable=mdt if mdt.size == m else np.full(m, np.nan),
        worst=worst,
        t_s=t_grid[valid],
        ftaudit=ours[valid, worst] if worst is not None else np.empty(0),
        robot=theirs[valid, worst] if worst is not None else np.empty(0),
        robot_events=theirs_events,
        matched=pairs,
        only_ftaudit=only_ours,
        only_robot=only_theirs,
    )


def comparison_findings(c: VendorComparison | None) -> list[Finding]:
    """A warning for the robot's events that ftaudit did not find (its model or detector, or the
    robot's, is off there), and a note of ftaudit's events below the robot's thresholds."""
    if c is None:
        return []
    out = []
    if c.only_robot:
        where = ", ".join(
            f"{e.t_start_s:.2f}-{e.t_end_s:.2f} s ({', '.join(e.joints)})"
            for e in (c.robot_events[j] for j in c.only_robot[:5])
        )
        out.append(
            Finding(
                "vendor_estimate.only_robot",
                Severity.WARNING,
                f"{c.topic}: the robot's own external torque estimate exceeds its collision "
                f"thresholds where ftaudit found no event: {len(c.only_robot)} time(s), {where}; "
                "compare the two estimates there (report section on the robot's estimate)",
            )
        )
    if c.only_ftaudit:
        out.append(
            Finding(
                "vendor_estimate.only_ftaudit",
                Severity.INFO,
                f"{c.topic}: {len(c.only_ftaudit)} of ftaudit's events stay below the robot's "
                "default collision thresholds in its own estimate",
            )
        )
    return out


def uncompared(log: Log, joint_topic: str) -> list[Finding]:
    """A note of the robot's own estimate when it has no joint torque to compare (Kinova's tool
    wrench): what it is, read into the log's record and not compared."""
    est = _estimate(log, joint_topic)
    if est is None or np.isfinite(est.tau_ext).any() or not np.isfinite(est.wrench).any():
        return []
    what = VENDORS[est.vendor].uncompared or "a wrench only, no external joint torque"
    return [
        Finding(
            "vendor_estimate.wrench_only",
            Severity.INFO,
            f"{est.topic}: the robot's own external-load estimate ({est.msgtype}) is {what}: "
            "read, not compared with ftaudit's estimate joint by joint",
        )
    ]
