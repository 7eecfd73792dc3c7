"""The ROS side of the joint mapping: the nodes' names for :mod:`atlas_balance.identification.mapping`
(where the mapping lives, below both the 3D loop and ROS), and the lean sources a controller
node can read."""

from ..identification.mapping import (
    COMMAND_FIELDS, WAIST_JOINT, WaistCommand, acrobot_command, acrobot_state, hold_command, joint_angles,
    lean_from_ankle, lean_from_imu, lean_quaternion, quat_matrix, waist_command,
)

LEAN_SOURCES = ("imu", "ankle")

__all__ = ["COMMAND_FIELDS", "LEAN_SOURCES", "WAIST_JOINT", "WaistCommand", "acrobot_command", "acrobot_state",
           "hold_command", "joint_angles", "lean_from_ankle", "lean_from_imu", "lean_quaternion", "quat_matrix",
           "waist_command"]
