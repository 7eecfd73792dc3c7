"""The limit-aware controller's margin (``aim``, docs/limit-aware.md): how much of the physically
recoverable range it claims on the nominal model against how much of that claim survives model
error and delay. For each aim, the largest lean at rest it recovers nominally in each direction
(:func:`~.compare.max_recoverable_lean`), then the same controller on plants with m2 and Lc2
each scaled by 1 -+ ``model_error`` and a measurement ``delay``, from ``fractions`` of that
range; success: the fraction of those runs that balance."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..controllers import make_controller
from ..model.limits import WaistLimits
from ..model.params import AcrobotParams
from ..simulation import SimulationOptions
from ..simulation.batch import simulate_batch
from .compare import max_recoverable_lean

DEFAULT_AIMS = (0.8, 0.85, 0.9, 0.95, 0.98, 1.0)
DEFAULT_FRACTIONS = (0.25, 0.5, 0.75, 0.9, 1.0)
PERTURBED = ("m2", "Lc2")


@dataclass(frozen=True)
class MarginPoint:
    """One aim: nominal largest leans [rad] and the success fraction under perturbation."""

    aim: float
    lean_positive: float
    lean_negative: float
    success: float
    n_runs: int

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class MarginTradeoff:
    points: tuple
    model_error: float
    delay: float
    fractions: tuple
    limits: dict

    def to_json(self) -> dict:
        return {"points": [p.to_json() for p in self.points], "model_error": self.model_error,
                "delay": self.delay, "fractions": list(self.fractions), "limits": self.limits,
                "perturbed_parameters": list(PERTURBED)}


def perturbed_plants(params: AcrobotParams, model_error: float) -> list[AcrobotParams]:
    """The plants of the study: each of PERTURBED scaled by 1 - e and 1 + e."""
    return [replace(params, **{k: getattr(params, k) * f}) for k in PERTURBED
            for f in (1.0 - model_error, 1.0 + model_error)]


def perturbed_success(params: AcrobotParams, controller, lean_positive: float, lean_negative: float,
                      options: SimulationOptions, model_error: float = 0.1, delay: float = 0.005,
                      fractions=DEFAULT_FRACTIONS, duration: float = 8.0) -> tuple[float, int]:
    """(fraction balanced, number of runs) of ``controller`` on the perturbed plants with the
    measurement delay, from leans at ``fractions`` of its nominal range in both directions."""
    X = np.zeros((2 * len(fractions), 4))
    X[:, 0] = np.concatenate([abs(lean_positive) * np.asarray(fractions), -abs(lean_negative) * np.asarray(fractions)])
    opts = replace(options, delay=delay)
    ok = np.concatenate([simulate_batch(params, controller, X, duration, opts, plant_params=pl).success
                         for pl in perturbed_plants(params, model_error)])
    return float(ok.mean()), int(ok.size)


def margin_tradeoff(params: AcrobotParams, limits: dict, aims=DEFAULT_AIMS, model_error: float = 0.1,
                    delay: float = 0.005, fractions=DEFAULT_FRACTIONS, duration: float = 8.0,
                    progress=None) -> MarginTradeoff:
    """The trade-off of recovered range against success under model error and delay (module
    docstring). ``limits``: the waist limits (anything ``WaistLimits.of`` reads), the run's and the
    controller's."""
    if not (0.0 <= model_error < 1.0 and math.isfinite(delay) and delay >= 0.0):
        raise ValueError(f"model_error={model_error!r} must be in [0, 1) and delay={delay!r} >= 0")
    limits = WaistLimits.of(limits)
    nominal = SimulationOptions().with_limits(limits)
    points = []
    for i, aim in enumerate(aims):
        ctrl = make_controller("limit-aware", params, limits=limits, aim=float(aim))
        lp = max_recoverable_lean(params, ctrl, 1.0, nominal, duration, n_scan=16, resolution=1e-4)
        ln = max_recoverable_lean(params, ctrl, -1.0, nominal, duration, n_scan=16, resolution=1e-4)
        rate, n = perturbed_success(params, ctrl, lp, ln, nominal, model_error, delay, fractions, duration)
        points.append(MarginPoint(float(aim), lp, -ln, rate, n))
        if progress is not None:
            progress(i + 1, len(aims))
    return MarginTradeoff(tuple(points), model_error, delay, tuple(fractions), limits.to_dict())
