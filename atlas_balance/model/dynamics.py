"""Acrobot rigid-body dynamics, note eqs. 1-11, as pure broadcasting functions.

Every function takes ``params`` (an :class:`AcrobotParams`) and arrays whose last axis holds
the two joints: ``q = (..., 2)`` with ``q[..., 0] = q1`` (absolute angle of link 1, the
unactuated stance ankle) and ``q[..., 1] = q2`` (waist angle relative to link 1).  Leading
batch dimensions broadcast.  Torque ``tau2`` is the waist torque, shape ``(...)``.

Sign conventions are in ``docs/conventions.md``; in particular the gravity vector uses the
physically right sign of errata 1, ``G1 = d sin q1 + e sin(q1 + q2)``, so upright is an
unstable equilibrium.
"""

from __future__ import annotations

import numpy as np

from .params import AcrobotParams


def _split(q):
    q = np.asarray(q, dtype=float)
    return q[..., 0], q[..., 1]


def inertia_terms(a, b, c, cos_q2):
    """(M11, M12, det M) of eq. 1 from a, b, c and cos q2 (M22 = b). Plain arithmetic, so the
    one expression serves every execution model: numpy arrays here, numba (model.kernels and
    the controllers compile this very function) and casadi symbols (analysis.limit)."""
    m11 = a + b + 2.0 * c * cos_q2
    m12 = b + c * cos_q2
    return m11, m12, m11 * b - m12 * m12


def mass_matrix(params: AcrobotParams, q) -> np.ndarray:
    """M(q), eq. 1. Shape ``(..., 2, 2)``, symmetric positive definite."""
    _, q2 = _split(q)
    b = params.b
    m11, m12, _ = inertia_terms(params.a, b, params.c, np.cos(q2))
    out = np.empty(np.shape(q2) + (2, 2))
    out[..., 0, 0] = m11
    out[..., 0, 1] = m12
    out[..., 1, 0] = m12
    out[..., 1, 1] = b
    return out


def mass_matrix_entries(params: AcrobotParams, q2):
    """(M11, M12, M22) as arrays of the shape of ``q2`` (M depends on q2 only)."""
    m11, m12, _ = inertia_terms(params.a, params.b, params.c, np.cos(q2))
    return m11, m12, params.b


def coriolis_matrix(params: AcrobotParams, q, qd) -> np.ndarray:
    """C(q, qd), eq. 2. Shape ``(..., 2, 2)``; c(q, qd) = C qd."""
    _, q2 = _split(q)
    qd1, qd2 = _split(qd)
    cs = params.c * np.sin(q2)
    shape = np.broadcast_shapes(np.shape(q2), np.shape(qd1))
    out = np.zeros(shape + (2, 2))
    out[..., 0, 0] = -cs * qd2
    out[..., 0, 1] = -cs * (qd1 + qd2)
    out[..., 1, 0] = cs * qd1
    return out


def coriolis_vector(params: AcrobotParams, q, qd) -> np.ndarray:
    """c(q, qd) = C(q, qd) qd (eq. 7). Shape ``(..., 2)``.

    c1 = -c sin q2 (2 qd1 qd2 + qd2^2),  c2 = c sin q2 qd1^2.
    """
    _, q2 = _split(q)
    qd1, qd2 = _split(qd)
    cs = params.c * np.sin(q2)
    return np.stack([-cs * (2.0 * qd1 * qd2 + qd2 * qd2), cs * qd1 * qd1], axis=-1)


def gravity_vector(params: AcrobotParams, q) -> np.ndarray:
    """g(q), eq. 3 with the sign of errata 1. Shape ``(..., 2)``.

    G1 = d sin q1 + e sin(q1 + q2),  G2 = e sin(q1 + q2).
    """
    q1, q2 = _split(q)
    s12 = params.e * np.sin(q1 + q2)
    return np.stack([params.d * np.sin(q1) + s12, s12], axis=-1)


def gravity_load(params: AcrobotParams, q) -> np.ndarray:
    """g(1), the gravity term of joint 1 [N m] (eq. 3, first row). Shape ``(...)``."""
    q1, q2 = _split(q)
    return params.d * np.sin(q1) + params.e * np.sin(q1 + q2)


def forward_dynamics(params: AcrobotParams, q, qd, tau2) -> np.ndarray:
    """Joint accelerations q_ddot = M^-1 (tau - c - g) with tau = (0, tau2) (eq. 7)."""
    q1, q2 = _split(q)
    qd1, qd2 = _split(qd)
    tau2 = np.asarray(tau2, dtype=float)
    a, b, c, d, e = params.constants
    c2, s2 = np.cos(q2), np.sin(q2)
    m11, m12, det = inertia_terms(a, b, c, c2)
    s12 = e * np.sin(q1 + q2)
    r1 = c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2) - (d * np.sin(q1) + s12)
    r2 = tau2 - c * s2 * qd1 * qd1 - s12
    return np.stack([(b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det], axis=-1)


def acceleration_bias(params: AcrobotParams, q, qd):
    """Eq. 8: q2_ddot = beta + Minv22 tau2. Returns ``(beta, Minv22)``.

    (The note calls the bias "b"; it is not the inertia constant b, errata 6.)
    """
    q1, q2 = _split(q)
    m11, m12, m22 = mass_matrix_entries(params, q2)
    det = m11 * m22 - m12 * m12
    minv21, minv22 = -m12 / det, m11 / det
    cv = coriolis_vector(params, q, qd)
    gv = gravity_vector(params, q)
    beta = minv21 * (-cv[..., 0] - gv[..., 0]) + minv22 * (-cv[..., 1] - gv[..., 1])
    return beta, minv22


def computed_torque(params: AcrobotParams, q, qd, q2dd_desired) -> np.ndarray:
    """Waist torque that produces the desired q2_ddot (eq. 8 solved for tau2)."""
    beta, minv22 = acceleration_bias(params, q, qd)
    return (np.asarray(q2dd_desired, dtype=float) - beta) / minv22


def angular_momentum(params: AcrobotParams, q, qd) -> np.ndarray:
    """h = M11 qd1 + M12 qd2 (eq. 5) [kg m^2/s]: momentum about joint 1; dh/dt = -g(1) (eq. 6)."""
    _, q2 = _split(q)
    qd1, qd2 = _split(qd)
    m11, m12, _ = mass_matrix_entries(params, q2)
    return m11 * qd1 + m12 * qd2


def displacement(params: AcrobotParams, q) -> np.ndarray:
    """D = M11 q1 + M12 q2 (eq. 10) [kg m^2 rad]."""
    q1, q2 = _split(q)
    m11, m12, _ = mass_matrix_entries(params, q2)
    return m11 * q1 + m12 * q2


def displacement_rate_correction(params: AcrobotParams, q, qd) -> np.ndarray:
    """d1 = -c sin q2 (2 q1 + q2) qd2, so that dD/dt = h + d1 (eqs. 11, 13)."""
    q1, q2 = _split(q)
    _, qd2 = _split(qd)
    return -params.c * np.sin(q2) * (2.0 * q1 + q2) * qd2


def displacement_rate(params: AcrobotParams, q, qd) -> np.ndarray:
    """dD/dt = h - c sin q2 (2 q1 + q2) qd2 (eq. 11, corrected per errata 5)."""
    return angular_momentum(params, q, qd) + displacement_rate_correction(params, q, qd)


def kinetic_energy(params: AcrobotParams, q, qd) -> np.ndarray:
    _, q2 = _split(q)
    qd1, qd2 = _split(qd)
    m11, m12, m22 = mass_matrix_entries(params, q2)
    return 0.5 * (m11 * qd1 * qd1 + 2.0 * m12 * qd1 * qd2 + m22 * qd2 * qd2)


def potential_energy(params: AcrobotParams, q) -> np.ndarray:
    """V = -d cos q1 - e cos(q1 + q2) [J], zero at the pivot height; grad V = g(q)."""
    q1, q2 = _split(q)
    return -params.d * np.cos(q1) - params.e * np.cos(q1 + q2)


def total_energy(params: AcrobotParams, q, qd) -> np.ndarray:
    """Kinetic plus potential energy [J]; conserved when tau2 = 0."""
    return kinetic_energy(params, q, qd) + potential_energy(params, q)


def inertia_ratio(params: AcrobotParams, q2) -> np.ndarray:
    """M12/M11 at waist angle q2: the fast-move slope is dq1/dq2 = -M12/M11."""
    m11, m12, _ = mass_matrix_entries(params, np.asarray(q2, dtype=float))
    return m12 / m11


def link_points(params: AcrobotParams, q) -> dict[str, np.ndarray]:
    """Positions (lateral y, height z) [m] of the waist joint, the link tip and the centres of mass.

    y is positive to the robot's left: positive q1 leans the robot left.
    """
    q1, q2 = _split(q)
    waist = np.stack([params.L1 * np.sin(q1), params.L1 * np.cos(q1)], axis=-1)
    com1 = np.stack([params.Lc1 * np.sin(q1), params.Lc1 * np.cos(q1)], axis=-1)
    dir2 = np.stack([np.sin(q1 + q2), np.cos(q1 + q2)], axis=-1)
    com2 = waist + params.Lc2 * dir2
    tip = waist + 2.0 * params.Lc2 * dir2
    com = (params.m1 * com1 + params.m2 * com2) / params.total_mass
    return {"waist": waist, "com1": com1, "com2": com2, "tip": tip, "com": com}
