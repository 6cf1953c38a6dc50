"""Franka's state messages: their published definitions, for logs that carry none.

A ROS 2 sqlite3 bag written before rosbag2 stored message definitions (Humble and earlier)
carries only the type names, so its ``franka_msgs`` messages decode only against definitions
ftaudit brings; ROS 1 bags and MCAP files carry their own and decode through those. The field
lists below (comments dropped) are the published ones:

- ROS 1 ``franka_msgs/FrankaState`` and ``franka_msgs/Errors``: github.com/frankaemika/franka_ros
  at c11f000c2737acc22ed8dfeff40555b2644a4294 (0.10.x), ``franka_msgs/msg/``. Flat arrays:
  ``q``, ``dq``, ``tau_J``, ``tau_ext_hat_filtered``, ``O_F_ext_hat_K``.
- ROS 2 ``franka_msgs/msg/FrankaState``: github.com/frankaemika/franka_ros2 at
  4260f2b237799cc726888a074f0c2b2a4a4f1cb9, the last before it was removed (2021): flat
  ``q``, ``dq``, ``tau_j``, ``tau_ext_hat_filtered``, nested
  ``geometry_msgs/WrenchStamped o_f_ext_hat_k``.
- ROS 2 ``franka_msgs/msg/FrankaRobotState`` (what franka_ros2's state broadcaster publishes
  since 2023) with ``CollisionIndicators`` and ``Elbow``: franka_ros2 at
  40cf08b6f0c2d66fa568b2a3336f1ac7971995ed (v0.1.13): nested ``sensor_msgs/JointState
  measured_joint_state`` (q, dq, tau_J, with names), ``tau_ext_hat_filtered`` (effort) and
  ``o_f_ext_hat_k``. Its v0.1.0 to v0.1.8 form was flat (``tau_j`` and 6-arrays); a log that
  carries that definition decodes through it, and ``ftaudit.ingest.joint_sources`` reads both.

``Errors`` is the ROS 1 list of 41 flags; ROS 2 has its first 36.
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

FRANKA_STATE = "franka_msgs/msg/FrankaState"
FRANKA_ROBOT_STATE = "franka_msgs/msg/FrankaRobotState"
ERRORS = "franka_msgs/msg/Errors"

_ERRORS = (
    "joint_position_limits_violation",
    "cartesian_position_limits_violation",
    "self_collision_avoidance_violation",
    "joint_velocity_violation",
    "cartesian_velocity_violation",
    "force_control_safety_violation",
    "joint_reflex",
    "cartesian_reflex",
    "max_goal_pose_deviation_violation",
    "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation",
    "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation",
    "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid",
    "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation",
    "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity",
    "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid",
    "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame",
    "force_controller_desired_force_tolerance_violation",
    "controller_torque_discontinuity",
    "start_elbow_sign_inconsistent",
    "communication_constraints_violation",
    "power_limit_violation",
    "joint_p2p_insufficient_torque_for_planning",
    "tau_j_range_violation",
    "instability_detected",
    "joint_move_in_wrong_direction",
    "cartesian_spline_motion_generator_violation",
    "joint_via_motion_generator_planning_joint_limit_violation",
    "base_acceleration_initialization_timeout",
    "base_acceleration_invalid_reading",
)


_ROS1_FRANKA_STATE = """\
std_msgs/Header header
float64[6] cartesian_collision
float64[6] cartesian_contact
float64[7] q
float64[7] q_d
float64[7] dq
float64[7] dq_d
float64[7] ddq_d
float64[7] theta
float64[7] dtheta
float64[7] tau_J
float64[7] dtau_J
float64[7] tau_J_d
float64[6] K_F_ext_hat_K
float64[2] elbow
float64[2] elbow_d
float64[2] elbow_c
float64[2] delbow_c
float64[2] ddelbow_c
float64[7] joint_collision
float64[7] joint_contact
float64[6] O_F_ext_hat_K
float64[6] O_dP_EE_d
float64[3] O_ddP_O
float64[6] O_dP_EE_c
float64[6] O_ddP_EE_c
float64[7] tau_ext_hat_filtered
float64 m_ee
float64[3] F_x_Cee
float64[9] I_ee
float64 m_load
float64[3] F_x_Cload
float64[9] I_load
float64 m_total
float64[3] F_x_Ctotal
float64[9] I_total
float64[16] O_T_EE
float64[16] O_T_EE_d
float64[16] O_T_EE_c
float64[16] F_T_EE
float64[16] F_T_NE
float64[16] NE_T_EE
float64[16] EE_T_K
float64 time
float64 control_command_success_rate
uint8 ROBOT_MODE_OTHER=0
uint8 ROBOT_MODE_IDLE=1
uint8 ROBOT_MODE_MOVE=2
uint8 ROBOT_MODE_GUIDING=3
uint8 ROBOT_MODE_REFLEX=4
uint8 ROBOT_MODE_USER_STOPPED=5
uint8 ROBOT_MODE_AUTOMATIC_ERROR_RECOVERY=6
uint8 robot_mode
franka_msgs/Errors current_errors
franka_msgs/Errors last_motion_errors
"""

_ROS2_FRANKA_STATE = """\
uint8 ROBOT_MODE_OTHER=0
uint8 ROBOT_MODE_IDLE=1
uint8 ROBOT_MODE_MOVE=2
uint8 ROBOT_MODE_GUIDING=3
uint8 ROBOT_MODE_REFLEX=4
uint8 ROBOT_MODE_USER_STOPPED=5
uint8 ROBOT_MODE_AUTOMATIC_ERROR_RECOVERY=6
std_msgs/Header header
bool[6] cartesian_collision
bool[6] cartesian_contact
float64[7] q
float64[7] q_d
float64[7] dq
float64[7] dq_d
float64[7] ddq_d
float64[7] theta
float64[7] dtheta
float64[7] tau_j
float64[7] dtau_j
float64[7] tau_j_d
geometry_msgs/WrenchStamped k_f_ext_hat_k
float64[2] elbow
float64[2] elbow_d
float64[2] elbow_c
float64[2] delbow_c
float64[2] ddelbow_c
bool[7] joint_collision
bool[7] joint_contact
geometry_msgs/WrenchStamped o_f_ext_hat_k
geometry_msgs/TwistStamped o_dp_ee_d
geometry_msgs/TwistStamped o_dp_ee_c
geometry_msgs/AccelStamped o_ddp_ee_c
float64[7] tau_ext_hat_filtered
geometry_msgs/InertiaStamped ee
geometry_msgs/InertiaStamped load
geometry_msgs/InertiaStamped total
geometry_msgs/TransformStamped o_t_ee
geometry_msgs/TransformStamped o_t_ee_d
geometry_msgs/TransformStamped o_t_ee_c
geometry_msgs/TransformStamped f_t_ee
geometry_msgs/TransformStamped f_t_ne
geometry_msgs/TransformStamped ne_t_ee
geometry_msgs/TransformStamped ee_t_k
builtin_interfaces/Duration robot_time
float64 control_command_success_rate
uint8 robot_mode
Errors current_errors
Errors last_motion_errors
"""

_ROS2_FRANKA_ROBOT_STATE = """\
std_msgs/Header header
CollisionIndicators collision_indicators
sensor_msgs/JointState measured_joint_state
sensor_msgs/JointState desired_joint_state
sensor_msgs/JointState measured_joint_motor_state
float64[7] ddq_d
float64[7] dtau_j
sensor_msgs/JointState tau_ext_hat_filtered
Elbow elbow
geometry_msgs/WrenchStamped k_f_ext_hat_k
geometry_msgs/WrenchStamped o_f_ext_hat_k
geometry_msgs/InertiaStamped inertia_ee
geometry_msgs/InertiaStamped inertia_load
geometry_msgs/InertiaStamped inertia_total
geometry_msgs/PoseStamped o_t_ee
geometry_msgs/PoseStamped o_t_ee_d
geometry_msgs/PoseStamped o_t_ee_c
geometry_msgs/PoseStamped f_t_ee
geometry_msgs/PoseStamped ee_t_k
geometry_msgs/TwistStamped o_dp_ee_d
geometry_msgs/TwistStamped o_dp_ee_c
geometry_msgs/AccelStamped o_ddp_ee_c
float64 time
float64 control_command_success_rate
uint8 ROBOT_MODE_OTHER=0
uint8 ROBOT_MODE_IDLE=1
uint8 ROBOT_MODE_MOVE=2
uint8 ROBOT_MODE_GUIDING=3
uint8 ROBOT_MODE_REFLEX=4
uint8 ROBOT_MODE_USER_STOPPED=5
uint8 ROBOT_MODE_AUTOMATIC_ERROR_RECOVERY=6
uint8 robot_mode
Errors current_errors
Errors last_motion_errors
"""

_ROS2_COLLISION_INDICATORS = """\
geometry_msgs/Vector3 is_cartesian_linear_collision
geometry_msgs/Vector3 is_cartesian_angular_collision
geometry_msgs/Vector3 is_cartesian_linear_contact
geometry_msgs/Vector3 is_cartesian_angular_contact
float64[7] is_joint_collision
float64[7] is_joint_contact
"""

_ROS2_ELBOW = """\
float64[2] position
float64[2] desired_position
float64[2] commanded_position
float64[2] commanded_velocity
float64[2] commanded_acceleration
"""


def _errors(count: int) -> str:
    return "".join(f"bool {name}\n" for name in _ERRORS[:count])


_ROS2_ERRORS = 36


def definitions(ros1: bool) -> dict[str, str]:
    """The msg text of each Franka type of one ROS generation, by ROS 2 style type name."""
    if ros1:
        return {FRANKA_STATE: _ROS1_FRANKA_STATE, ERRORS: _errors(len(_ERRORS))}
    return {
        FRANKA_STATE: _ROS2_FRANKA_STATE,
        FRANKA_ROBOT_STATE: _ROS2_FRANKA_ROBOT_STATE,
        "franka_msgs/msg/CollisionIndicators": _ROS2_COLLISION_INDICATORS,
        "franka_msgs/msg/Elbow": _ROS2_ELBOW,
        ERRORS: _errors(_ROS2_ERRORS),
    }


def register(store: Typestore, ros1: bool) -> Typestore:
    """``store`` with Franka's types of one ROS generation added (returned for chaining)."""
    typs: dict[str, Any] = {}
    for name, text in definitions(ros1).items():
        typs.update(get_types_from_msg(text, name))
    store.register(typs)
    return store
