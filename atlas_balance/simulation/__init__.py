"""Simulation: one entry point, :func:`simulate`, and its batch form."""

from .simulate import SimulationError, SimulationOptions, SimulationResult, simulate
from .kernels import STATUS_NAMES

__all__ = ["simulate", "SimulationOptions", "SimulationResult", "SimulationError", "STATUS_NAMES"]
