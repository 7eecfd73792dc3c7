"""Reduce a multibody robot (URDF) to the seven acrobot parameters; measure them by experiment
on the 3D simulation (:mod:`.experiments`, needs MuJoCo)."""

from .reduce import (
    FIT_Q1, FIT_Q2, POSTURE_PRESETS, STANCES, Bodies, Identification, IdentificationError,
    PlanarRobot, bodies_from_mujoco, composite_roll, identify, identify_planar, planar_robot,
    posture_angles, reduce_planar, stance_names,
)
from .urdf import RobotModel, UrdfError, load_urdf, parse_urdf

__all__ = [
    "FIT_Q1", "FIT_Q2", "POSTURE_PRESETS", "STANCES", "Bodies", "Identification",
    "IdentificationError", "PlanarRobot", "bodies_from_mujoco", "composite_roll", "identify",
    "identify_planar", "planar_robot", "posture_angles", "reduce_planar", "stance_names",
    "RobotModel", "UrdfError", "load_urdf", "parse_urdf",
]
