"""The physical limit of balance recovery by trajectory optimisation (docs/physical-limit.md).

A state x0 = (q1, q2, q1_dot, q2_dot) is *physically recoverable* when some admissible waist
torque history brings the acrobot to rest upright:

    find tau2(t), t in [0, T]   such that   x(0) = x0,  x(T) = 0,
    |tau2| <= tau_max,  |q2| <= q2_max,  |q2_dot| <= q2d_max,  |q1| <= q1_max (< pi/2)

with the true nonlinear dynamics (eqs. 1-3, gravity sign of errata 1). The problem is solved by
multiple shooting with casadi and IPOPT: the torque is piecewise constant (zero-order hold) on
a graded grid (``n_intervals`` equal intervals of the horizon T, the first ``fine_time``
seconds cut into one-RK4-step intervals where the optimal torque switches), each interval
integrated by classical RK4 steps; the path limits are imposed at every RK4 sub-step. The largest lean is found in one
solve by making the scale s of x0 = base + s * direction a decision variable and maximising it.

Every solution can be *replayed*: :func:`replay` integrates the same held torques with the
package's compiled plant kernels (:func:`atlas_balance.model.kernels.advance`, the simulator's
RK4 at its control and physics rates) and reports the end state and the limits along the way.

casadi is an optional extra (``pip install atlas-balance[optimize]``); it is imported only
inside the functions that solve.

Modules:

* :mod:`.problem`: :class:`Limits` (the waist limits and the fall bound), :class:`LimitSettings`, :func:`effective_bounds`, the casadi
  dynamics, the multiple-shooting NLP and its cache, one solve (:class:`LimitSolution`).
* :mod:`.search`: :func:`max_recoverable_scale`, :func:`recoverable` (:class:`Recoverability`),
  :func:`physical_limit` (:class:`PhysicalLimit`).
* :mod:`.replay`: :func:`replay` (:class:`ReplayResult`).
* :mod:`.slice`: :func:`limit_boundary_on_slice` (:class:`SliceBoundary`), :func:`inside_boundary`.
* :mod:`.tasks`: :func:`~.tasks.run_tasks`, independent searches on local worker processes.

Results are frozen dataclasses; their ``to_json()`` gives the JSON-ready dict of the reports.
"""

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
