"""Open-loop experiments of Figs 6 and 7: a square-wave waist torque near saturation reversing
every half period (the first segment half as long, so the waist velocity swings
symmetrically about zero), plus proportional feedback keeping q2 near 0."""

from __future__ import annotations

from dataclasses import dataclass

import math

from . import kernels as K
from .base import KernelController, _positive, gain

GAIN_LAYOUT = ("amplitude", "half_period", "kp_hold", "kd_hold")
G_AMPLITUDE, G_HALF_PERIOD, G_KP_HOLD, G_KD_HOLD = range(4)
CS_T0 = 0  # start time of the square wave


@dataclass(frozen=True)
class OscillationGains:
    """amplitude: N m; half_period: s (note: 0.1 s); kp_hold: N m/rad; kd_hold: N m s/rad."""

    amplitude: float = gain(9.0, "N m", "square-wave waist torque amplitude")
    half_period: float = gain(0.1, "s", "time between torque reversals (note: 0.1 s)")
    kp_hold: float = gain(10.0, "N m/rad", "proportional feedback keeping q2 near 0")
    kd_hold: float = gain(0.0, "N m s/rad", "damping of the hold feedback")

    def __post_init__(self):
        _positive("amplitude", self.amplitude, allow_zero=True)
        _positive("half_period", self.half_period)
        _positive("kp_hold", self.kp_hold, allow_zero=True)
        _positive("kd_hold", self.kd_hold, allow_zero=True)


@K.law(K.STEP_SIG)
def oscillation_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, gains, cs = K.arrays(cm_p, gains_p, cs_p)
    out = K.out_array(out_p)
    K.transformed_state(cm, q1, q2, qd1, qd2, out)
    amp, half = gains[G_AMPLITUDE], gains[G_HALF_PERIOD]
    # first segment half as long, so the waist velocity swings symmetrically about zero
    k = math.floor((t - cs[CS_T0]) / half + 0.5 + 1e-9)
    sq = 1.0 if (k % 2) == 0 else -1.0
    out[K.OUT_TAU_FF] = amp * sq + gains[G_KP_HOLD] * (0.0 - q2) - gains[G_KD_HOLD] * qd2


@K.law(K.RESET_SIG)
def oscillation_reset(cm_p, gains_p, cs_p, t0, q1, q2, qd1, qd2):
    _, _, cs = K.arrays(cm_p, gains_p, cs_p)
    cs[CS_T0] = t0


class Oscillation(KernelController):
    """The open-loop waist experiment of Figs 6-7 (not a balance controller)."""

    name = "oscillation"
    law = K.KernelLaw.of(oscillation_step, oscillation_reset)
    gain_layout = GAIN_LAYOUT
    stateful = True

    def __init__(self, params, gains: OscillationGains | None = None, gravity=None):
        super().__init__(params, gains or OscillationGains(), gravity)
