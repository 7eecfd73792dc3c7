"""State estimation for balance: the compiled Kalman filter with its model-error state
(:mod:`.kalman`), its settings and Python-level face (:mod:`.estimator`) and the rank test that
chose its model-error state (:mod:`.observability`). docs/estimation.md."""

from .estimator import ESTIMATORS, Estimate, EstimatorError, KalmanSettings, StateEstimator, estimator_name, estimator_settings

__all__ = ["ESTIMATORS", "Estimate", "EstimatorError", "KalmanSettings", "StateEstimator", "estimator_name",
           "estimator_settings"]
