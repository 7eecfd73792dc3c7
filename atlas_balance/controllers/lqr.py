"""LQR baseline linearised at upright: state (q1, q2, q1_dot, q2_dot), input tau2, u = -K x."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from numba import njit

from ..model.params import AcrobotParams
from ..model.state_space import linearize_upright
from . import kernels as K
from .base import GainError, KernelController, gain, no_reset


def lqr_gain(A, B, Q, R):
    """K of u = -K x minimising the integral of x'Qx + u'Ru; also returns the Riccati P.
    GainError naming Q and R when the Riccati equation has no stabilising solution."""
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        Kmat = np.linalg.solve(R, B.T @ P)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise GainError(f"LQR weights Q={np.diag(Q).tolist()!r}, R={np.ravel(R).tolist()!r} give no stabilising "
                        f"gain ({exc})") from None
    if not np.all(np.isfinite(Kmat)):
        raise GainError(f"LQR weights Q={np.diag(Q).tolist()!r}, R={np.ravel(R).tolist()!r} give a non-finite gain")
    return Kmat, P


@dataclass(frozen=True)
class LQRGains:
    """Q: weights on (q1 [rad], q2 [rad], q1_dot [rad/s], q2_dot [rad/s]); R: on tau2 [N m].
    K: the resulting gain of u = -K x, derived at construction of the controller (not a flag)."""

    Q: tuple = gain((10.0, 10.0, 1.0, 1.0), "1/rad^2, 1/rad^2, s^2/rad^2, s^2/rad^2",
                    "LQR state weights on q1, q2, q1_dot, q2_dot", length=4)
    R: float = gain(1.0, "1/(N m)^2", "LQR input weight on tau2")
    K: tuple = field(default=(), compare=False, metadata={"derived": True})

    def __post_init__(self):
        Q = tuple(float(v) for v in np.ravel(self.Q))
        if len(Q) != 4 or any(not np.isfinite(v) or v < 0 for v in Q):
            raise GainError(f"LQR Q={self.Q!r} must be 4 non-negative finite weights")
        if not np.isfinite(self.R) or self.R <= 0:
            raise GainError(f"LQR R={self.R!r} must be > 0")
        object.__setattr__(self, "Q", Q)


# gains vector layout: the state feedback gain K of u = -K x
GAIN_LAYOUT = ("k_q1", "k_q2", "k_q1d", "k_q2d")
G_K_Q1 = 0


@njit(cache=True, error_model="numpy", inline="always")
def lqr_torque(gains, off, q1, q2, qd1, qd2):
    """-K x with K at gains[off:off + 4] (x = q1, q2, q1_dot, q2_dot)."""
    return -(gains[off] * q1 + gains[off + 1] * q2 + gains[off + 2] * qd1 + gains[off + 3] * qd2)


@K.law(K.STEP_SIG)
def lqr_step(cm_p, gains_p, cs_p, t, dt, q1, q2, qd1, qd2, out_p):
    cm, gains, _ = K.arrays(cm_p, gains_p, cs_p)
    out = K.out_array(out_p)
    K.transformed_state(cm, q1, q2, qd1, qd2, out)
    out[K.OUT_TAU_FF] = lqr_torque(gains, G_K_Q1, q1, q2, qd1, qd2)


def atlas_defaults(params: AcrobotParams) -> dict:
    """Gains for an identified whole robot (docs/gains.md, "Atlas"): Bryson's rule on the
    states, Q = diag(1/0.05^2, 1/0.5^2, 1/0.5^2, 1/2^2), and R = 0.1 /(N m)^2; for R >= 1e-3 K is
    the minimum-energy stabilising gain, and Bryson's R = 1/effort^2 chattered at the torque
    limit in 3D."""
    return {"Q": (1 / 0.05**2, 1 / 0.5**2, 1 / 0.5**2, 1 / 2.0**2), "R": 0.1}


class LQR(KernelController):
    """Torque LQR designed on the upright linearisation of the controller's model. Stateless."""

    name = "lqr"
    law = K.KernelLaw.of(lqr_step, no_reset)
    gain_layout = GAIN_LAYOUT

    def __init__(self, params, gains: LQRGains | None = None, gravity=None):
        gains = gains or LQRGains()
        A, B = linearize_upright(params)
        Kmat, P = lqr_gain(A, B, np.diag(gains.Q), np.array([[gains.R]]))
        self.riccati = P
        gains = LQRGains(Q=gains.Q, R=gains.R, K=tuple(float(v) for v in Kmat.ravel()))
        super().__init__(params, gains, gravity)

    def kernel_gains(self):
        return dict(zip(GAIN_LAYOUT, self.gains.K))
