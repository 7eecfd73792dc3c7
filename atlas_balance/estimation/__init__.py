"""State estimation for balance (docs/estimation.md): the compiled Kalman filter with its
model-error state (:mod:`.kalman`), its settings and Python-level face (:mod:`.estimator`), and
the rank test of the linearised robot that chose that state (:mod:`.observability`), and the
least waist motion at rest any linear stabiliser needs behind a noisy lean (:mod:`.resting`)."""

from .estimator import (
    ESTIMATORS, ROBOT, Estimate, Estimated, EstimatorError, KalmanSettings, StateEstimator, estimator_name,
    estimator_settings,
)
from .observability import (
    MEASUREMENTS, MODEL_ERRORS, ObservabilityError, ObservabilityResult, linearised_system, observability,
    observability_matrix, observability_table, rank_test,
)
from .resting import RestBound, rest_bound

__all__ = [
    "ESTIMATORS", "ROBOT", "Estimate", "Estimated", "EstimatorError", "KalmanSettings", "StateEstimator",
    "estimator_name", "estimator_settings",
    "MEASUREMENTS", "MODEL_ERRORS", "ObservabilityError", "ObservabilityResult", "linearised_system",
    "observability", "observability_matrix", "observability_table", "rank_test", "RestBound", "rest_bound",
]
