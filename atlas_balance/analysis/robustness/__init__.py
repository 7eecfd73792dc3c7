"""Robustness of a balance controller (docs/robustness.md): a fixed set of test states (leans at
rest in both directions and a small seeded sample) simulated under one perturbation at a time,
each swept over levels, and under all of them at random (Monte Carlo); each condition reports
the success rate and the median settle time. The controller is a registered name or any
controller object; only the servo-bandwidth family needs a registered one (it rebuilds it)."""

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
