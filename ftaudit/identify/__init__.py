"""Identification from the residuals: an EE payload (``payload``) or every link's inertial
parameters (``arm``), on the samples ``samples`` selects, with the least squares of ``lstsq``
and the cross-validation of ``heldout``; the records they return are in ``records``. The two
passes over a set of logs (analyse, identify, analyse again with the estimate, identify) are
``passes``, imported on its own: it runs the pipeline."""

from ftaudit.identify.arm import (
    BODY_SCALE,
    identify_model,
    model_dict,
    model_fragment,
    model_note,
    refusal,
    robot_from_fragment,
    structure,
)
from ftaudit.identify.lstsq import consistent_minimum
from ftaudit.identify.payload import (
    cell_fragment,
    estimate_dict,
    identify_payload,
    inertia_six,
    known_parameters,
    payload_refusal,
)
from ftaudit.identify.records import (
    PARAMETERS,
    BaseParameter,
    ChannelCheck,
    HeldOut,
    ModelEstimate,
    PayloadEstimate,
    Segments,
)
from ftaudit.identify.samples import events_are_contacts, parse_segment

__all__ = [
    "BODY_SCALE",
    "PARAMETERS",
    "BaseParameter",
    "ChannelCheck",
    "HeldOut",
    "ModelEstimate",
    "PayloadEstimate",
    "Segments",
    "cell_fragment",
    "consistent_minimum",
    "estimate_dict",
    "events_are_contacts",
    "identify_model",
    "identify_payload",
    "inertia_six",
    "known_parameters",
    "model_dict",
    "model_fragment",
    "model_note",
    "parse_segment",
    "payload_refusal",
    "refusal",
    "robot_from_fragment",
    "structure",
]
