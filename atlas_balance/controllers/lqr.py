"""LQR baseline linearised at upright: state (q1, q2, q1_dot, q2_dot), input tau2, u = -K x."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..model.params import AcrobotParams
from . import kernels as K
from .base import Controller, GainError


def linearize_upright(params: AcrobotParams):
    """(A, B) of the full acrobot about q = qd = 0 with input tau2.

    M0 q_ddot + dG/dq q = [0, 1] tau2, with dG/dq = [[d + e, e], [e, e]].
    """
    a, b, c, d, e = params.constants
    M0 = np.array([[a + b + 2 * c, b + c], [b + c, b]])
    Gq = np.array([[d + e, e], [e, e]])
    Minv = np.linalg.inv(M0)
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, :2] = -Minv @ Gq
    B = np.zeros((4, 1))
    B[2:, 0] = Minv @ np.array([0.0, 1.0])
    return A, B


def lqr_gain(A, B, Q, R):
    """K of u = -K x minimising the integral of x'Qx + u'Ru; also returns the Riccati P."""
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    Kmat = np.linalg.solve(R, B.T @ P)
    return Kmat, P


@dataclass(frozen=True)
class LQRGains:
    """Q: weights on (q1 [rad], q2 [rad], q1_dot [rad/s], q2_dot [rad/s]); R: on tau2 [N m]."""

    Q: tuple = (10.0, 10.0, 1.0, 1.0)
    R: float = 1.0
    K: tuple = field(default=(), compare=False)

    def __post_init__(self):
        Q = tuple(float(v) for v in np.ravel(self.Q))
        if len(Q) != 4 or any(not np.isfinite(v) or v < 0 for v in Q):
            raise GainError(f"LQR Q={self.Q!r} must be 4 non-negative finite weights")
        if not np.isfinite(self.R) or self.R <= 0:
            raise GainError(f"LQR R={self.R!r} must be > 0")
        object.__setattr__(self, "Q", Q)


class LQR(Controller):
    """Torque LQR designed on the upright linearisation of the controller's model. Stateless."""

    name = "lqr"
    kind = K.KIND_LQR

    def __init__(self, params, gains: LQRGains | None = None, gravity=None):
        gains = gains or LQRGains()
        A, B = linearize_upright(params)
        Kmat, P = lqr_gain(A, B, np.diag(gains.Q), np.array([[gains.R]]))
        self.riccati = P
        gains = LQRGains(Q=gains.Q, R=gains.R, K=tuple(float(v) for v in Kmat.ravel()))
        super().__init__(params, gains, gravity)

    def _gain_vector(self):
        return list(self.gains.K)
