"""The linear capture bound (docs/capture-bound.md). Linearised about upright with the waist moved
fast (D and h change only through gravity, d1 ~ 0), eqs. 15-16 give D_ddot = omega^2 D + b4 q2,
omega^2 = Kg1/M11; the unstable mode z = D + h/omega obeys z_dot = omega z + (b4/omega) q2, so
with |q2| <= q2_max it can be brought back only if |D + h/omega| < |b4| q2_max / omega^2. At
rest (h = 0, q2 = 0, D = M11 q1) the largest recoverable lean is |b4| q2_max / Kg1. M11, M12
and b4 are the upright robot's (q2 = 0)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.gravity import GravityModel, fit_gravity_model
from ..model.params import AcrobotParams
from ..model.state_space import input_gain
from ..model.dynamics import mass_matrix_entries


def _gravity(params, gravity):
    return gravity if gravity is not None else fit_gravity_model(params).model


@dataclass(frozen=True)
class CaptureConstants:
    """The constants of the bound at upright: omega [1/s] (omega^2 = Kg1/M11), b4 [N m/rad],
    the mass-matrix entries M11, M12 [kg m^2] and the gravity model's Kg1, Kg2 [N m/rad]."""

    omega: float
    b4: float
    M11: float
    M12: float
    Kg1: float
    Kg2: float

    def to_json(self) -> dict:
        return {"omega": self.omega, "b4": self.b4, "M11": self.M11, "M12": self.M12,
                "Kg1": self.Kg1, "Kg2": self.Kg2}


def capture_constants(params: AcrobotParams, gravity: GravityModel | None = None) -> CaptureConstants:
    """omega [1/s], b4 [N m/rad], M11, M12 at upright, for the bound."""
    gravity = _gravity(params, gravity)
    m11, m12, _ = mass_matrix_entries(params, 0.0)
    _, b4 = input_gain(params, gravity, 0.0)
    omega = math.sqrt(gravity.Kg1 / float(m11))
    return CaptureConstants(omega=omega, b4=float(b4), M11=float(m11), M12=float(m12),
                            Kg1=gravity.Kg1, Kg2=gravity.Kg2)


def capture_lean_bound(params: AcrobotParams, q2_max: float, gravity: GravityModel | None = None) -> float:
    """Largest recoverable lean at rest, |b4| q2_max / Kg1 [rad] (inf when q2_max is inf)."""
    gravity = _gravity(params, gravity)
    if math.isinf(q2_max):
        return math.inf
    return abs(capture_constants(params, gravity).b4) * q2_max / gravity.Kg1


def unstable_mode(params: AcrobotParams, x, gravity: GravityModel | None = None) -> np.ndarray:
    """z = D + h/omega for states x = (..., 4) (q1, q2, q1_dot, q2_dot), upright M."""
    k = capture_constants(params, gravity)
    x = np.asarray(x, dtype=float)
    D = k.M11 * x[..., 0] + k.M12 * x[..., 1]
    h = k.M11 * x[..., 2] + k.M12 * x[..., 3]
    return D + h / k.omega


def capture_margin(params: AcrobotParams, x, q2_max: float, gravity: GravityModel | None = None) -> np.ndarray:
    """|b4| q2_max / omega^2 - |z|: positive inside the linear capture region."""
    k = capture_constants(params, gravity)
    return abs(k.b4) * q2_max / k.omega ** 2 - np.abs(unstable_mode(params, x, gravity))
