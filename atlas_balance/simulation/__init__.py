"""Simulation: one entry point, :func:`simulate`, and its batch form."""

from .simulate import SimulationError, SimulationOptions, SimulationResult, simulate
from .status import STATUS_NAMES
from .batch import BatchResult, simulate_batch

__all__ = ["simulate", "SimulationOptions", "SimulationResult", "SimulationError", "STATUS_NAMES",
           "simulate_batch", "BatchResult"]
