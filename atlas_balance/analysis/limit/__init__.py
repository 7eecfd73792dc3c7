"""The physical limit of balance recovery by trajectory optimisation (docs/physical-limit.md).

A state x0 is *physically recoverable* when some admissible waist torque history brings the
acrobot to rest upright: tau2(t) on [0, T] with x(0) = x0, x(T) = 0, |tau2| <= tau_max,
|q2| <= q2_max, |q2_dot| <= q2d_max and |q1| <= q1_max, under the true nonlinear dynamics
(eqs. 1-3, errata 1's gravity sign). Multiple shooting with casadi and IPOPT (the ``optimize``
extra, imported inside the functions that solve); the largest lean is one solve with the lean's
scale a decision variable; :func:`replay` certifies a solution with the simulator's own kernels."""

from .problem import (
    LimitError, Limits, LimitValueError, LimitSettings, LimitSolution, OptionalDependencyError, casadi_dynamics,
    command_torque_bound, effective_bounds,
)
from .replay import ReplayResult, replay
from .search import (
    PhysicalLimit, Recoverability, is_mirror_symmetric, max_recoverable_scale, mirror, physical_limit, recoverable,
)
from .slice import STATE_NAMES, SliceBoundary, inside_boundary, limit_boundary_on_slice

__all__ = [
    "LimitError", "LimitValueError", "LimitSettings", "LimitSolution", "Limits", "OptionalDependencyError", "PhysicalLimit",
    "Recoverability", "ReplayResult", "STATE_NAMES", "SliceBoundary", "casadi_dynamics", "command_torque_bound", "effective_bounds",
    "inside_boundary", "is_mirror_symmetric", "limit_boundary_on_slice", "mirror", "max_recoverable_scale", "physical_limit", "recoverable",
    "replay",
]
