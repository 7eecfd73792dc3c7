"""State estimation: which model errors the robot's measurements can tell apart (the rank test of
``observability.py``, backing docs/estimation.md). Imports ``model`` only (docs/architecture.md)."""

from .observability import (
    MEASUREMENTS, MODEL_ERRORS, ObservabilityError, ObservabilityResult, linearised_system, observability,
    observability_matrix, observability_table, rank_test,
)

__all__ = [
    "MEASUREMENTS", "MODEL_ERRORS", "ObservabilityError", "ObservabilityResult", "linearised_system",
    "observability", "observability_matrix", "observability_table", "rank_test",
]
