"""Identification in two passes, wired from the stages: every log is analysed
(``pipeline.analyze``), the payload or the whole arm identified from the residuals
(``ftaudit.identify``), the logs analysed again with the first estimate in the model (an unknown
load also pulls the F/T clock offset and the events), and identified once more."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ftaudit import identify, model
from ftaudit.config import CellConfig, PayloadConfig, RobotConfig
from ftaudit.errors import AnalysisError
from ftaudit.pipeline import Progress, analyze


def identify_payload(
    paths: list[Path],
    cfg: CellConfig,
    layouts: tuple[str, ...] | None = None,
    progress: Progress | None = None,
    segments: identify.Segments = None,
) -> identify.PayloadEstimate:
    """The EE payload of logs of one robot and load, in two passes: an unknown load also pulls
    the F/T clock offset (the base moments change with the motion), so the logs are analysed
    again with the first estimate in the model, and the payload is estimated once more from
    residuals on the re-aligned grid (as a whole, not as a correction). ``segments``: the
    contact-free time ranges to use (identify.Segments), else in each pass the samples outside
    the filter's events, unless those cover more than half a log (the unknown load's residual
    raised them: identify.events_are_contacts), then every valid sample (outliers trimmed).
    The final estimate is refused (AnalysisError) where identify.payload_refusal says why."""
    say = progress or (lambda _s: None)
    analyses = [analyze(p, cfg, progress=say, keep_motion=True) for p in paths]
    say("identifying the payload")
    first = identify.identify_payload(
        analyses, layouts, segments=segments, contact_free=identify.events_are_contacts(analyses)
    )
    payload = PayloadConfig(
        mass=first.mass,
        com=(float(first.com[0]), float(first.com[1]), float(first.com[2])),
        inertia=identify.inertia_six(first),
    )
    again = replace(cfg, robot=replace(cfg.robot, payload=payload))
    analyses = [analyze(p, again, progress=say, keep_motion=True) for p in paths]
    say("identifying the payload on the re-aligned logs")
    known = identify.known_parameters(analyses[0].robot, first)
    est = identify.identify_payload(
        analyses, layouts, known=known, segments=segments,
        contact_free=identify.events_are_contacts(analyses),
    )  # fmt: skip
    why = identify.payload_refusal(est)
    if why is not None:
        raise AnalysisError(f"identify --payload: no payload written: {why}")
    return est


def identify_model(
    paths: list[Path],
    cfg: CellConfig,
    layouts: tuple[str, ...] | None = None,
    progress: Progress | None = None,
    segments: identify.Segments = None,
) -> tuple[identify.ModelEstimate, model.RobotModel]:
    """The inertial parameters of the whole arm from logs of one robot, in two passes: the
    given model's error also pulls the F/T clock offset and raises false events, so the logs
    are analysed again with the first estimate as the model (its URDF in a temporary folder),
    and the parameters are estimated once more from the contact-free samples of that analysis
    (as a whole, against the given model). Returns the estimate and the given (nominal) robot,
    whose URDF the identified model is written into. ``segments``: the contact-free time ranges
    to use (identify.Segments), else the samples outside the filter's events. Each pass's
    estimate is refused (AnalysisError) where identify.refusal gives a reason."""
    import tempfile

    say = progress or (lambda _s: None)
    analyses = [analyze(p, cfg, progress=say, keep_motion=True) for p in paths]
    nominal_robot = analyses[0].robot
    nominal = model.body_parameters(nominal_robot)
    say("identifying the model")
    first = identify.identify_model(analyses, layouts, nominal=nominal, segments=segments)
    _refuse_unless_better(first)
    with tempfile.TemporaryDirectory(prefix="ftaudit-identify-") as tmp:
        urdf = Path(tmp) / "first.urdf"
        urdf.write_text(model.urdf_with_inertias(nominal_robot, first.pi), encoding="utf-8")
        again = replace(cfg, robot=identified_robot(cfg.robot, urdf, nominal_robot.ee_frame))
        analyses = [analyze(p, again, progress=say, keep_motion=True) for p in paths]
    say("identifying the model on the re-analysed logs")
    est = identify.identify_model(analyses, layouts, nominal=nominal, segments=segments)
    _refuse_unless_better(est)
    return est, nominal_robot


def _refuse_unless_better(est: identify.ModelEstimate) -> None:
    """AnalysisError (one line, the motion to record) when the estimate must not be written."""
    why = identify.refusal(est)
    if why is not None:
        raise AnalysisError(f"identify: no model written: {why}")


def identified_robot(cfg: RobotConfig, urdf: Path, ee_frame: str | None) -> RobotConfig:
    """The robot configuration with an identified URDF as its model: the payload is in the
    URDF's bodies now (none on top); the EE frame, locked joints and joint map are kept."""
    return replace(
        cfg,
        name=None,
        urdf=urdf,
        dh=None,
        from_log=False,
        payload=None,
        ee_frame=cfg.ee_frame or ee_frame,
    )
