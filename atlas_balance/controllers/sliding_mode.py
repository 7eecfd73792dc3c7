"""Sliding-mode balance controller (note eqs. 19-26) with torque output (eq. 8) or through the
joint PD position/velocity interface (eqs. 27-28)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import kernels as K
from .base import Controller, _positive


#: scaling of the defaults with the robot (see SlidingModeGains.for_model)
SIGMA_LIN_PER_M11 = 3.75  # (N m/s) per (kg m^2): 10 for the note's example (M11 = 8/3)
KP_PER_B = 6000.0  # (N m/rad) per (kg m^2): 2000 for the example (b = 1/3), 77.5 rad/s
KV_PER_B = 180.0  # (N m s/rad) per (kg m^2): 60 for the example, damping ratio 1.16


@dataclass(frozen=True)
class SlidingModeGains:
    """Gains of eqs. 19-28 (defaults chosen in docs/gains.md).

    lam:       1/s, pole of the sliding surface (s + lam)^3 D = 0 (eq. 22).
    uhat:      rad/s^2, switching gain on the commanded waist acceleration (eq. 24).
    sigma_lin: sigma units (N m s^-1 scale), boundary-layer width of sat(sigma/sigma_lin) (eq. 26).
    use_sgn:   True for the discontinuous sgn() law of eq. 24 instead of sat().
    u_max:     rad/s^2, saturation of the commanded acceleration (inf: none).
    v_max:     rad/s, saturation of the commanded velocity, PD interface only (inf: none).
    kp:        N m/rad, PD servo stiffness (PD interface only).
    kv:        N m s/rad, PD servo damping (PD interface only).
    """

    lam: float = 4.0
    uhat: float = 100.0
    sigma_lin: float = 10.0
    use_sgn: bool = False
    u_max: float = math.inf
    v_max: float = math.inf
    kp: float = 2000.0
    kv: float = 60.0

    @classmethod
    def for_model(cls, params, **overrides) -> "SlidingModeGains":
        """Defaults scaled to the robot (docs/gains.md): lam and uhat are rates and an
        acceleration and stay; sigma_lin has the units of sigma (an inertia times rad/s^3) and
        scales with M11 at upright (sigma_lin = 3.75 M11); the servo keeps its bandwidth
        77.5 rad/s and damping 1.16 on the link-2 inertia b (kp = 6000 b, kv = 180 b).
        For the note's example these are exactly the class defaults."""
        m11 = params.a + params.b + 2.0 * params.c
        values = {"sigma_lin": SIGMA_LIN_PER_M11 * m11, "kp": KP_PER_B * params.b, "kv": KV_PER_B * params.b}
        values.update(overrides)
        return cls(**values)

    def __post_init__(self):
        _positive("lam", self.lam)
        _positive("uhat", self.uhat, allow_zero=True)
        _positive("sigma_lin", self.sigma_lin)
        _positive("u_max", self.u_max, allow_inf=True)
        _positive("v_max", self.v_max, allow_inf=True)
        _positive("kp", self.kp, allow_zero=True)
        _positive("kv", self.kv, allow_zero=True)


class SlidingModeTorque(Controller):
    """Eq. 26 converted to waist torque by computed torque (eq. 8). Stateless."""

    name = "sliding-torque"
    kind = K.KIND_SLIDING_TORQUE
    stateful = False

    def __init__(self, params, gains: SlidingModeGains | None = None, gravity=None):
        super().__init__(params, gains or SlidingModeGains.for_model(params), gravity)

    def _gain_vector(self):
        g = self.gains
        return [g.lam, g.uhat, g.sigma_lin, 1.0 if g.use_sgn else 0.0, g.u_max, g.v_max, g.kp, g.kv]


class SlidingModePD(SlidingModeTorque):
    """Eq. 26 integrated into velocity and position set-points (eqs. 27-28) for the joint PD
    servo. Stateful: the set-point integrator starts from the measured q2, q2_dot at reset."""

    name = "sliding-pd"
    kind = K.KIND_SLIDING_PD
    stateful = True
