"""Robustness of a balance controller (docs/robustness.md).

A fixed set of *test states* (leans at rest of one magnitude in both directions, plus a small
seeded sample) is simulated under one perturbation at a time, each swept over levels, and under
all perturbations together at random (Monte Carlo). Every condition reports the success rate
(status ``balanced``) and the median settle time of the successful runs.

* :mod:`.families`: one object per perturbation family (:data:`FAMILIES`): plant parameter
  errors ``param:<name>``, sensor noise, delay, waist friction, servo bandwidth, torque limit;
* :mod:`.study`: :func:`robustness_study` and its result dataclasses
  (:class:`RobustnessReport`; ``to_json()`` is the JSON report).

The controller is a registered name or any controller object; only the servo-bandwidth family
needs a registered controller (it rebuilds it with scaled servo gains).
"""

from .families import (
    FAMILIES, PARAM_NAMES, Condition, Delay, Family, Friction, ParamScale, RobustnessError, SensorNoise,
    ServoBandwidth, StudyContext, TorqueLimit, family, first_below,
)
from .study import (
    ConditionRuns, FactorSweep, MonteCarlo, NominalRuns, RobustnessReport, RunSummary, factor_names,
    make_test_states, robustness_study, run_states, summarize_runs,
)

__all__ = [
    "FAMILIES", "PARAM_NAMES", "Condition", "Delay", "Family", "Friction", "ParamScale", "RobustnessError",
    "SensorNoise", "ServoBandwidth", "StudyContext", "TorqueLimit", "family", "first_below",
    "ConditionRuns", "FactorSweep", "MonteCarlo", "NominalRuns", "RobustnessReport", "RunSummary",
    "factor_names", "make_test_states", "robustness_study", "run_states", "summarize_runs",
]
