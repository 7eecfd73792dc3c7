"""atlas-balance: balance recovery of a humanoid standing on one foot, by the waist alone.

The robot is reduced to a two-link acrobot (stance ankle unactuated, waist actuated); the
design note's sliding-mode law drives the angular momentum h and the displacement D to zero,
through the joint PD position/velocity interface. Conventions: docs/conventions.md.
"""

from .model.params import AcrobotParams, ParameterError, load_params
from .model.limits import WaistLimitError, WaistLimits
from .model.dynamics import (
    angular_momentum,
    computed_torque,
    coriolis_vector,
    displacement,
    displacement_rate,
    forward_dynamics,
    gravity_load,
    gravity_vector,
    mass_matrix,
    total_energy,
)
from .model.gravity import GravityModel, fit_gravity_model, linearized_gravity_model
from .controllers import make_controller
from .simulation import SimulationOptions, SimulationResult, simulate, simulate_batch
from .simulation.io import load_run, save_result

__version__ = "0.1.0"

__all__ = [
    "AcrobotParams", "ParameterError", "load_params", "angular_momentum", "computed_torque",
    "coriolis_vector", "displacement", "displacement_rate", "forward_dynamics", "gravity_load",
    "gravity_vector", "mass_matrix", "total_energy", "GravityModel", "fit_gravity_model",
    "linearized_gravity_model", "make_controller", "simulate", "SimulationOptions",
    "SimulationResult", "simulate_batch", "load_run", "save_result", "WaistLimits", "WaistLimitError",
]
