"""Open-loop experiments of Figs 6 and 7: a square-wave waist torque near saturation reversing
every half period (the first segment half as long, so the waist velocity swings
symmetrically about zero), plus proportional feedback keeping q2 near 0."""

from __future__ import annotations

from dataclasses import dataclass

from . import kernels as K
from .base import Controller, _positive


@dataclass(frozen=True)
class OscillationGains:
    """amplitude: N m; half_period: s (note: 0.1 s); kp_hold: N m/rad; kd_hold: N m s/rad."""

    amplitude: float = 9.0
    half_period: float = 0.1
    kp_hold: float = 10.0
    kd_hold: float = 0.0

    def __post_init__(self):
        _positive("amplitude", self.amplitude, allow_zero=True)
        _positive("half_period", self.half_period)
        _positive("kp_hold", self.kp_hold, allow_zero=True)
        _positive("kd_hold", self.kd_hold, allow_zero=True)


class Oscillation(Controller):
    name = "oscillation"
    kind = K.KIND_OPEN_LOOP
    stateful = True

    def __init__(self, params, gains: OscillationGains | None = None, gravity=None):
        super().__init__(params, gains or OscillationGains(), gravity)

    def _gain_vector(self):
        g = self.gains
        return [g.amplitude, g.half_period, g.kp_hold, g.kd_hold]
