"""MuJoCo Atlas: single-support model from the user's URDF and the whole-robot balance loop.
MuJoCo is imported only inside the functions that need it (the ``mujoco`` extra)."""

from .calibration import Calibration, CalibrationError, calibrate
from .model import AtlasModel, MujocoMissingError, build_model, import_mujoco, place
from .sim import (
    STATUSES, AtlasBalance, AtlasResult, AtlasSimError, acrobot_prediction, push_initial_velocity,
    recovery_limits,
)

__all__ = [
    "AtlasModel", "MujocoMissingError", "build_model",
    "import_mujoco", "place", "STATUSES", "AtlasBalance", "AtlasResult", "AtlasSimError",
    "acrobot_prediction", "push_initial_velocity", "recovery_limits", "Calibration", "CalibrationError", "calibrate",
]
