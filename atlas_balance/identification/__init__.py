"""Reduce a multibody robot (URDF) to the seven acrobot parameters. Measuring them by experiment
on the 3D simulation (needs MuJoCo) is :mod:`atlas_balance.atlas.experiments`."""

from .reduce import (
    FIT_Q1, FIT_Q2, POSTURE_PRESETS, STANCES, Bodies, Identification, IdentificationError,
    PlanarRobot, bodies_from_mujoco, composite_roll, identify, identify_planar, load_robot, planar_robot,
    posture_angles, reduce_planar, required_joints, stance_names,
)
from .urdf import RobotModel, UrdfError, load_urdf, parse_urdf

__all__ = [
    "FIT_Q1", "FIT_Q2", "POSTURE_PRESETS", "STANCES", "Bodies", "Identification",
    "IdentificationError", "PlanarRobot", "bodies_from_mujoco", "composite_roll", "identify",
    "identify_planar", "load_robot", "planar_robot", "posture_angles", "reduce_planar", "required_joints",
    "stance_names",
    "RobotModel", "UrdfError", "load_urdf", "parse_urdf",
]
