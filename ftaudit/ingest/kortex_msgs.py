"""Kinova's cyclic feedback message: its published definition, for logs that carry none.

ros_kortex (the Kinova Gen3 ROS 1 driver) publishes ``kortex_driver/BaseCyclic_Feedback`` on
``/<robot_name>/base_feedback`` (``kortex_driver/src/non-generated/driver/kortex_arm_driver.cpp``,
``publishRobotFeedback``). The field lists below (blank first lines dropped) are the published
ones: github.com/Kinovarobotics/ros_kortex at 6cd75d45f4d00413d73fe2af96f4d0c7d8f234be
(noetic-devel), ``kortex_driver/msg/generated/base_cyclic/``, ``interconnect_cyclic/`` and
``gripper_cyclic/``, unchanged since release 2.0.0 (2019). Each ``generated/*`` folder is added
to the one ``kortex_driver`` package, so the types are ``kortex_driver/<Name>``.

The message has no header (``frame_id`` is a uint32 counter, not a frame): its samples are
stamped with the log time. Units as the Kortex API's ``BaseCyclic.proto`` states them:
``ActuatorFeedback`` position in degrees, velocity in degrees per second, torque in N m (the
actuator's joint torque sensor); ``BaseFeedback.tool_external_wrench_*`` in N and N m, "computed
from external wrench", in a frame the definition does not state.
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

BASE_CYCLIC_FEEDBACK = "kortex_driver/msg/BaseCyclic_Feedback"

_BASE_CYCLIC_FEEDBACK = """\
uint32 frame_id
BaseFeedback base
ActuatorFeedback[] actuators
InterconnectCyclic_Feedback interconnect
"""

_BASE_FEEDBACK = """\
uint32 active_state_connection_identifier
uint32 active_state
float32 arm_voltage
float32 arm_current
float32 temperature_cpu
float32 temperature_ambient
float32 imu_acceleration_x
float32 imu_acceleration_y
float32 imu_acceleration_z
float32 imu_angular_velocity_x
float32 imu_angular_velocity_y
float32 imu_angular_velocity_z
float32 tool_pose_x
float32 tool_pose_y
float32 tool_pose_z
float32 tool_pose_theta_x
float32 tool_pose_theta_y
float32 tool_pose_theta_z
float32 tool_twist_linear_x
float32 tool_twist_linear_y
float32 tool_twist_linear_z
float32 tool_twist_angular_x
float32 tool_twist_angular_y
float32 tool_twist_angular_z
float32 tool_external_wrench_force_x
float32 tool_external_wrench_force_y
float32 tool_external_wrench_force_z
float32 tool_external_wrench_torque_x
float32 tool_external_wrench_torque_y
float32 tool_external_wrench_torque_z
uint32 fault_bank_a
uint32 fault_bank_b
uint32 warning_bank_a
uint32 warning_bank_b
float32 commanded_tool_pose_x
float32 commanded_tool_pose_y
float32 commanded_tool_pose_z
float32 commanded_tool_pose_theta_x
float32 commanded_tool_pose_theta_y
float32 commanded_tool_pose_theta_z
"""

_ACTUATOR_FEEDBACK = """\
uint32 command_id
uint32 status_flags
uint32 jitter_comm
float32 position
float32 velocity
float32 torque
float32 current_motor
float32 voltage
float32 temperature_motor
float32 temperature_core
uint32 fault_bank_a
uint32 fault_bank_b
uint32 warning_bank_a
uint32 warning_bank_b
"""

_INTERCONNECT_FEEDBACK = """\
InterconnectCyclic_MessageId feedback_id
uint32 status_flags
uint32 jitter_comm
float32 imu_acceleration_x
float32 imu_acceleration_y
float32 imu_acceleration_z
float32 imu_angular_velocity_x
float32 imu_angular_velocity_y
float32 imu_angular_velocity_z
float32 voltage
float32 temperature_core
uint32 fault_bank_a
uint32 fault_bank_b
uint32 warning_bank_a
uint32 warning_bank_b
InterconnectCyclic_Feedback_tool_feedback oneof_tool_feedback
"""

_TOOL_FEEDBACK = "GripperCyclic_Feedback[] gripper_feedback\n"

_GRIPPER_FEEDBACK = """\
GripperCyclic_MessageId feedback_id
uint32 status_flags
uint32 fault_bank_a
uint32 fault_bank_b
uint32 warning_bank_a
uint32 warning_bank_b
MotorFeedback[] motor
"""

_MOTOR_FEEDBACK = """\
uint32 motor_id
float32 position
float32 velocity
float32 current_motor
float32 voltage
float32 temperature_motor
"""

_MESSAGE_ID = "uint32 identifier\n"


def definitions() -> dict[str, str]:
    """The msg text of ``BaseCyclic_Feedback`` and the types it holds, by ROS 2 style name."""
    pkg = "kortex_driver/msg/"
    return {
        BASE_CYCLIC_FEEDBACK: _BASE_CYCLIC_FEEDBACK,
        pkg + "BaseFeedback": _BASE_FEEDBACK,
        pkg + "ActuatorFeedback": _ACTUATOR_FEEDBACK,
        pkg + "InterconnectCyclic_Feedback": _INTERCONNECT_FEEDBACK,
        pkg + "InterconnectCyclic_MessageId": _MESSAGE_ID,
        pkg + "InterconnectCyclic_Feedback_tool_feedback": _TOOL_FEEDBACK,
        pkg + "GripperCyclic_Feedback": _GRIPPER_FEEDBACK,
        pkg + "GripperCyclic_MessageId": _MESSAGE_ID,
        pkg + "MotorFeedback": _MOTOR_FEEDBACK,
    }


def register(store: Typestore) -> Typestore:
    """``store`` with Kinova's feedback types added (returned for chaining)."""
    typs: dict[str, Any] = {}
    for name, text in definitions().items():
        typs.update(get_types_from_msg(text, name))
    store.register(typs)
    return store
