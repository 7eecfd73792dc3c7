"""The switching strategy of Fig 8 as a state machine.

Phases (recorded as ``phase`` 0-5): lean, freeze, reverse, freeze-2, straighten, catch.

* lean: move the waist fast to q2 = s q2a, *into* the fall (s = sign of the unstable mode
  D + h/omega at the start), by computed torque tracking (natural frequency wn, damping zeta);
* freeze: hold q2 while gravity, now reversed, builds angular momentum against the fall;
* switching rule: reverse as soon as an instantaneous waist move to -s q2b (constant h, along
  the fast-move curve dq1/dq2 = -M12/M11) would leave the frozen-waist pendulum with exactly
  enough kinetic energy to coast to rest at the pose from which a final move to q2 = 0 lands
  upright; that is, 0.5 M11(q2b) q1_dot^2 >= V(q1*) - V(q1), heading toward q1*;
* reverse: move fast to -s q2b; freeze-2: hold until q1_dot crosses zero (h ~ 0, D ~ 0);
* straighten: move fast to q2 = 0; catch: an LQR holds the (unstable) upright pose against the
  residual error of the open-loop moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model.kernels import inertia_terms
from . import kernels as K
from .base import KernelController, _positive, gain
from .lqr import LQRGains, linearize_upright, lqr_gain, lqr_torque

PHASE_NAMES = ("lean", "freeze", "reverse", "freeze-2", "straighten", "catch")
GAIN_LAYOUT = ("q2a", "q2b", "wn", "zeta", "tol_q", "tol_qd", "catch_k_q1", "catch_k_q2", "catch_k_q1d",
               "catch_k_q2d")
G_Q2A, G_Q2B, G_WN, G_ZETA, G_TOL_Q, G_TOL_QD, G_CATCH_K = range(7)
CS_PHASE, CS_FALL_SIGN, CS_TARGET, CS_QD1_SIGN = range(4)


@dataclass(frozen=True)
class SwitchingGains:
    """q2a, q2b: rad, magnitudes of the lean and reverse waist poses (note: 1.25 and 0.8);
    wn: rad/s and zeta: -, of the fast-move tracking; tol_q: rad and tol_qd: rad/s, when a move
    counts as settled; catch_Q, catch_R: weights of the final catch LQR."""

    q2a: float = gain(1.25, "rad", "waist pose of the first move, into the fall (note: 1.25)")
    q2b: float = gain(0.8, "rad", "waist pose of the reverse move (note: 0.8)")
    wn: float = gain(60.0, "rad/s", "natural frequency of the fast-move tracking")
    zeta: float = gain(1.0, "-", "damping ratio of the fast-move tracking")
    tol_q: float = gain(0.02, "rad", "waist error at which a move counts as done")
    tol_qd: float = gain(0.2, "rad/s", "waist rate at which a move counts as done")
    catch_Q: tuple = gain((10.0, 10.0, 1.0, 1.0), "as LQR Q", "state weights of the final catch LQR", length=4)
    catch_R: float = gain(1.0, "1/(N m)^2", "input weight of the final catch LQR")

    def __post_init__(self):
        for name in ("q2a", "q2b", "wn", "zeta", "tol_q", "tol_qd"):
            _positive(name, getattr(self, name))
        LQRGains(Q=self.catch_Q, R=self.catch_R)


@njit(cache=True, error_model="numpy")
def _fast_move_F(cm, x):
    """F(x) = int_0^x M12/M11 dq2 in closed form (|x| < pi): the fast-move curve is
    q1 = const - F(q2), i.e. dq1/dq2 = -M12/M11 at constant angular momentum."""
    a, b, c = cm[K.CM_A], cm[K.CM_B], cm[K.CM_C]
    A = a + b
    B = 2.0 * c
    r = math.sqrt(A * A - B * B)
    return 0.5 * x + (b - a) / r * math.atan(math.sqrt((A - B) / (A + B)) * math.tan(0.5 * x))


@njit(cache=True, error_model="numpy")
def _track(cm, wn, zeta, target, q1, q2, qd1, qd2):
    u = wn * wn * (target - q2) - 2.0 * zeta * wn * qd2
    return u, K.computed_torque(cm, q1, q2, qd1, qd2, u)


@K.law(K.STEP_SIG)
def switching_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    """The Fig 8 state machine (phases: PHASE_NAMES)."""
    cm, gains, cs = K.arrays(cm_p, gains_p, cs_p)
    out = K.out_array(out_p)
    q2b, wn, zeta = gains[G_Q2B], gains[G_WN], gains[G_ZETA]
    tol_q, tol_qd = gains[G_TOL_Q], gains[G_TOL_QD]
    m11, m12, b4, a43 = K.transformed_state(cm, q1, q2, qd1, qd2, out)
    phase = int(cs[CS_PHASE])
    sgn = cs[CS_FALL_SIGN]
    settled = abs(q2 - cs[CS_TARGET]) < tol_q and abs(qd2) < tol_qd
    if phase == 0 and settled:
        phase = 1
    if phase == 1:
        # Switching rule: reverse when, after an instantaneous move to q2b (constant h, along the
        # fast-move curve), the frozen-waist pendulum would coast to rest exactly at the pose
        # from which the final move to q2 = 0 lands upright.
        q2b_t = -sgn * q2b
        d, e = cm[K.CM_D], cm[K.CM_E]
        a, b, c = cm[K.CM_A], cm[K.CM_B], cm[K.CM_C]
        m11b = inertia_terms(a, b, c, math.cos(q2b_t))[0]
        # the equivalent instantaneous move happens ~2/wn after the switch (the lag of a
        # critically damped tracking response): add the drift at the current momentum
        h = out[K.OUT_H]
        q1_3 = q1 - (_fast_move_F(cm, q2b_t) - _fast_move_F(cm, q2)) + h / m11 * (2.0 / wn)
        w1_3 = h / m11b
        q1_star = -_fast_move_F(cm, q2b_t)
        v3 = -d * math.cos(q1_3) - e * math.cos(q1_3 + q2b_t)
        vs = -d * math.cos(q1_star) - e * math.cos(q1_star + q2b_t)
        heading = w1_3 * (q1_star - q1_3) > 0.0
        if heading and 0.5 * m11b * w1_3 * w1_3 >= vs - v3:
            phase = 2
            cs[CS_TARGET] = q2b_t
    elif phase == 2 and settled:
        phase = 3
        cs[CS_QD1_SIGN] = 1.0 if qd1 > 0.0 else -1.0
    elif phase == 3 and qd1 * cs[CS_QD1_SIGN] <= 0.0:
        phase = 4
        cs[CS_TARGET] = 0.0
    elif phase == 4 and settled:
        phase = 5
    cs[CS_PHASE] = phase
    out[K.OUT_PHASE] = phase
    if phase == 5:
        out[K.OUT_TAU_FF] = lqr_torque(gains, G_CATCH_K, q1, q2, qd1, qd2)
        out[K.OUT_U] = math.nan
    else:
        u, tau = _track(cm, wn, zeta, cs[CS_TARGET], q1, q2, qd1, qd2)
        out[K.OUT_TAU_FF] = tau
        out[K.OUT_U] = u


@K.law(K.RESET_SIG)
def switching_reset(cm_p, gains_p, cs_p, t0, q1, q2, qd1, qd2):
    cm, gains, cs = K.arrays(cm_p, gains_p, cs_p)
    a, b, c = cm[K.CM_A], cm[K.CM_B], cm[K.CM_C]
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    D = m11 * q1 + m12 * q2
    h = m11 * qd1 + m12 * qd2
    omega = math.sqrt(cm[K.CM_KG1] / m11)
    z = D + h / omega  # unstable mode: the direction of the fall
    cs[CS_FALL_SIGN] = 1.0 if z >= 0.0 else -1.0
    cs[CS_TARGET] = cs[CS_FALL_SIGN] * gains[G_Q2A]  # lean into the fall
    cs[CS_PHASE] = 0.0


class Switching(KernelController):
    """Fig 8's lean-freeze-reverse-freeze-straighten strategy. Stateful (its phase)."""

    name = "switching"
    law = K.KernelLaw.of(switching_step, switching_reset)
    gain_layout = GAIN_LAYOUT
    stateful = True

    def __init__(self, params, gains: SwitchingGains | None = None, gravity=None):
        gains = gains or SwitchingGains()
        A, B = linearize_upright(params)
        Kmat, _ = lqr_gain(A, B, np.diag(gains.catch_Q), np.array([[gains.catch_R]]))
        self._catch_K = [float(v) for v in Kmat.ravel()]
        super().__init__(params, gains, gravity)

    def kernel_gains(self):
        g = self.gains
        named = {n: float(getattr(g, n)) for n in GAIN_LAYOUT[:6]}
        named.update(zip(GAIN_LAYOUT[6:], self._catch_K))
        return named

    @property
    def phase(self) -> str:
        return PHASE_NAMES[int(self.cstate[CS_PHASE])]
