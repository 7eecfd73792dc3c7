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

from dataclasses import dataclass

from . import kernels as K
from .base import Controller, _positive
from .lqr import LQRGains, linearize_upright, lqr_gain

import numpy as np


@dataclass(frozen=True)
class SwitchingGains:
    """q2a, q2b: rad, magnitudes of the lean and reverse waist poses (note: 1.25 and 0.8);
    wn: rad/s and zeta: -, of the fast-move tracking; tol_q: rad and tol_qd: rad/s, when a move
    counts as settled; catch_Q, catch_R: weights of the final catch LQR."""

    q2a: float = 1.25
    q2b: float = 0.8
    wn: float = 60.0
    zeta: float = 1.0
    tol_q: float = 0.02
    tol_qd: float = 0.2
    catch_Q: tuple = (10.0, 10.0, 1.0, 1.0)
    catch_R: float = 1.0

    def __post_init__(self):
        for name in ("q2a", "q2b", "wn", "zeta", "tol_q", "tol_qd"):
            _positive(name, getattr(self, name))
        LQRGains(Q=self.catch_Q, R=self.catch_R)


class Switching(Controller):
    """Fig 8's lean-freeze-reverse-freeze-straighten strategy. Stateful (its phase)."""

    name = "switching"
    kind = K.KIND_SWITCHING
    stateful = True

    def __init__(self, params, gains: SwitchingGains | None = None, gravity=None):
        gains = gains or SwitchingGains()
        A, B = linearize_upright(params)
        Kmat, _ = lqr_gain(A, B, np.diag(gains.catch_Q), np.array([[gains.catch_R]]))
        self._catch_K = [float(v) for v in Kmat.ravel()]
        super().__init__(params, gains, gravity)

    def _gain_vector(self):
        g = self.gains
        return [g.q2a, g.q2b, g.wn, g.zeta, g.tol_q, g.tol_qd, *self._catch_K]

    @property
    def phase(self) -> str:
        return K.PHASE_NAMES[int(self.cstate[0])]
