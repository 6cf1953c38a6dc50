"""What ftaudit knows of each vendor's own external-load estimate, by ``ExternalEstimate.vendor``:
the field its joint-space estimate is published in, that estimate's sign against ftaudit's
residual and where the sign is documented, the caveat, and the robot's default collision
thresholds (its "events", ``ftaudit.vendor_events``; none known: none derived).

ftaudit's joint residual is ``dtau = tau_meas - tau_comp`` (docs/method.md): a wrench F
BY the environment ON the robot gives ``dtau = -J^T F``. A vendor's estimate of the same sign is
compared as it is.

- Franka: ``tau_ext_hat_filtered``, documented by libfranka (``include/franka/robot_state.h``)
  as "the error between tau_J and the expected torques given by the robot model", low-pass
  filtered: measured minus model. Thresholds: ``vendor_events``.
- KUKA (iiwa_stack's ``ExternalJointTorque``, Sunrise's ``getExternalTorque``): documented by
  the KUKA Sunrise.FRI Client SDK (``friLBRState.h``, ``getExternalTorque``) as the measured
  torques with the torques the robot induces itself removed: measured minus model. Its
  collision detection is set per application in the Sunrise safety configuration, with no
  published default: no events are derived.
- Kinova: ros_kortex publishes no external joint torque, only the tool's external wrench, in a
  frame its definition does not state: nothing to compare joint by joint (the wrench is kept in
  the log's record and named in a finding).
"""

from __future__ import annotations

from dataclasses import dataclass

from ftaudit.vendor_events import FRANKA_LOWER_TORQUE_THRESHOLDS_NM, THRESHOLDS_SOURCE

_SAME_SIGN = (
    "both are measured minus model joint torque (= -J^T F for a wrench F by the environment on "
    "the robot); compared as they are: difference = ftaudit - robot"
)


@dataclass(frozen=True)
class VendorEstimate:
    """One vendor's estimate: ``field`` of its joint-space estimate ("" when it publishes none;
    ``uncompared`` then says what it publishes instead), ``sign`` and ``caveat`` as the
    comparison states them, default collision ``thresholds`` per joint (N m; () none known) and
    their source."""

    field: str
    sign: str
    caveat: str
    thresholds: tuple[float, ...]
    thresholds_source: str
    uncompared: str = ""


VENDORS: dict[str, VendorEstimate] = {
    "franka": VendorEstimate(
        "tau_ext_hat_filtered",
        _SAME_SIGN,
        "Franka's estimate is itself model-based (its own dynamic model with the configured end "
        "effector and load) and low-pass filtered: a difference says the two disagree, not which "
        "is right",
        FRANKA_LOWER_TORQUE_THRESHOLDS_NM,
        THRESHOLDS_SOURCE,
    ),
    "kuka": VendorEstimate(
        "ExternalJointTorque",
        _SAME_SIGN,
        "KUKA's estimate is itself model-based (the controller's model with the configured tool "
        "and load data): a difference says the two disagree, not which is right",
        (),
        "KUKA publishes no default collision thresholds (they are set per application in the "
        "Sunrise safety configuration): the robot's events are not derived",
    ),
    "kinova": VendorEstimate(
        "",
        "",
        "",
        (),
        "",
        "the tool's external wrench only (BaseFeedback tool_external_wrench_*, in a frame its "
        "definition does not state), no external joint torque",
    ),
}
