"""iiwa_stack's joint state messages: their published definitions, for logs that carry none.

iiwa_stack (the KUKA LBR iiwa ROS 1 stack, its Sunrise application ``iiwa_ros_java``) publishes
the arm's state on one topic per quantity, ``<robot name>/state/<type>``
(``iiwa_ros_java/src/de/tum/in/camp/kuka/ros/iiwaPublisher.java``): ``JointPosition``,
``JointPositionVelocity``, ``JointVelocity``, ``JointTorque`` (the measured torques) and
``ExternalJointTorque`` (a ``JointTorque`` too: the controller's external torque). The field
lists below are the published ones: github.com/IFL-CAMP/iiwa_stack at
44f9d13c1b444d5dc9fd3e43ba60b7d3b2ea2bbb (master), ``iiwa_msgs/msg/``, unchanged since 2016.
``JointQuantity`` holds the seven joints as ``float32 a1..a7`` (rad, rad/s, N m).
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

JOINT_POSITION = "iiwa_msgs/msg/JointPosition"
JOINT_POSITION_VELOCITY = "iiwa_msgs/msg/JointPositionVelocity"
JOINT_VELOCITY = "iiwa_msgs/msg/JointVelocity"
JOINT_TORQUE = "iiwa_msgs/msg/JointTorque"
JOINT_QUANTITY = "iiwa_msgs/msg/JointQuantity"
AXES = tuple(f"a{k}" for k in range(1, 8))  # JointQuantity's fields, joint 1 to 7

_DEFINITIONS = {
    JOINT_POSITION: "Header header\nJointQuantity position\n",
    JOINT_POSITION_VELOCITY: "Header header\nJointQuantity position\nJointQuantity velocity\n",
    JOINT_VELOCITY: "Header header\nJointQuantity velocity\n",
    JOINT_TORQUE: "Header header\nJointQuantity torque\n",
    JOINT_QUANTITY: "".join(f"float32 {a}\n" for a in AXES),
}


def definitions() -> dict[str, str]:
    """The msg text of each iiwa_msgs joint type ftaudit reads, by ROS 2 style type name."""
    return dict(_DEFINITIONS)


def register(store: Typestore) -> Typestore:
    """``store`` with iiwa_stack's joint types added (returned for chaining)."""
    typs: dict[str, Any] = {}
    for name, text in _DEFINITIONS.items():
        typs.update(get_types_from_msg(text, name))
    store.register(typs)
    return store
