"""Transformed coordinates x = [D, h, g, g_dot] and their dynamics (note eqs. 12-17).

With the waist acceleration u = q2_ddot as the input (eq. 8 makes it available):

    x_dot = A x + d(q, qd) + B u                                   (eq. 17)
    A = [[0,1,0,0],[0,0,1,0],[0,0,0,1],[0,0,a43,0]],  B = [0,0,0,b4]^T   (eq. 16, errata 4)
    a43 = Kg1/M11,  b4 = Kg2 - Kg1 M12/M11                          (eq. 15)
    d1 = -c sin q2 (2 q1 + q2) qd2,  d4 = -(Kg1/M11) c1             (eqs. 11, 16)

g is the *control* gravity state, g = -g(1) ~ Kg1 q1 + Kg2 q2 (errata 2). Row 2 of eq. 16
(dh/dt = g) is exact when g is the true -g(1) (eq. 6); with the linear gravity model it holds
to the accuracy of the fit.

The same linearisation in the joint coordinates (q1, q2, q1_dot, q2_dot) with the waist torque
tau2 as the input is :func:`linearize_upright`.
"""

from __future__ import annotations

import numpy as np

from .dynamics import (
    angular_momentum,
    coriolis_vector,
    displacement,
    displacement_rate_correction,
    mass_matrix_entries,
)
from .gravity import GravityModel
from .params import AcrobotParams


def transformed_state(params: AcrobotParams, gravity: GravityModel, q, qd) -> np.ndarray:
    """x = [D, h, g, g_dot] (eq. 12), shape ``(..., 4)``; g from the linear model (eq. 4)."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    return np.stack(
        [
            displacement(params, q),
            angular_momentum(params, q, qd),
            gravity.load(q),
            gravity.rate(qd),
        ],
        axis=-1,
    )


def input_gain(params: AcrobotParams, gravity: GravityModel, q2):
    """(a43, b4) of eq. 15 at waist angle q2. b4 vanishes where M12/M11 = Kg2/Kg1 (errata 8)."""
    m11, m12, _ = mass_matrix_entries(params, np.asarray(q2, dtype=float))
    return gravity.Kg1 / m11, gravity.Kg2 - gravity.Kg1 * m12 / m11


def nonlinear_terms(params: AcrobotParams, gravity: GravityModel, q, qd):
    """(d1, d4) of eq. 16."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    m11, _, _ = mass_matrix_entries(params, q[..., 1])
    c1 = coriolis_vector(params, q, qd)[..., 0]
    return displacement_rate_correction(params, q, qd), -(gravity.Kg1 / m11) * c1


def linear_system(params: AcrobotParams, gravity: GravityModel, q2: float = 0.0):
    """(A, B) of eq. 16 evaluated at a waist angle (default upright)."""
    a43, b4 = input_gain(params, gravity, q2)
    A = np.array(
        [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, float(a43), 0.0]]
    )
    B = np.array([0.0, 0.0, 0.0, float(b4)])
    return A, B


def linearize_upright(params: AcrobotParams):
    """(A, B) of the full acrobot about q = qd = 0 on (q1, q2, q1_dot, q2_dot) with input tau2
    (the torque LQR's model, ``controllers.lqr``, and the estimator's, ``estimation``).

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


def linearize_upright_acceleration(params: AcrobotParams):
    """(A, B) of the acrobot about q = qd = 0 on (q1, q2, q1_dot, q2_dot) with the waist
    *acceleration* q2_ddot as the input (an ideal servo; the torque eliminated from the lean's
    row of :func:`linearize_upright`'s model: M11 q1_ddot + M12 q2_ddot + (d + e) q1 + e q2 = 0).
    The resting bound's model (estimation.resting)."""
    a, b, c, d, e = params.constants
    m11, m12 = a + b + 2.0 * c, b + c
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[2, 1] = -(d + e) / m11, -e / m11
    B = np.array([[0.0], [0.0], [-m12 / m11], [1.0]])
    return A, B


def transformed_state_rate(params: AcrobotParams, gravity: GravityModel, q, qd, u) -> np.ndarray:
    """x_dot from eq. 17, A(q2) x + d + B(q2) u, shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    x = transformed_state(params, gravity, q, qd)
    a43, b4 = input_gain(params, gravity, q[..., 1])
    d1, d4 = nonlinear_terms(params, gravity, q, qd)
    return np.stack(
        [x[..., 1] + d1, x[..., 2], x[..., 3], a43 * x[..., 2] + d4 + b4 * np.asarray(u, dtype=float)],
        axis=-1,
    )
