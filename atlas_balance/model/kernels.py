"""Compiled scalar kernels of the acrobot plant, shared by the single-run and batch simulators.

These are the same equations as :mod:`atlas_balance.model.dynamics` written on scalars for
numba; ``tests/test_kernels.py`` pins them to the broadcasting reference functions.

Plant vector ``plant`` (float64, see :func:`plant_vector`):
    0-4  a, b, c, d, e           the note's constants (eqs. 1-3)
    5    tau_max                 waist torque limit [N m] (inf: none)
    6    viscous                 waist viscous damping [N m s/rad]
    7    coulomb                 waist Coulomb friction [N m]
    8    coulomb_eps             velocity scale of the smoothed Coulomb term [rad/s]
    9    coriolis                1.0 to include Coriolis/centrifugal terms, 0.0 to drop them

Servo command ``cmd`` (float64[5], the joint-level interface, held over a control period):
    tau_ff, q2_ref, q2d_ref, kp, kv
    tau2 = clip(tau_ff + kp (q2_ref - q2) + kv (q2d_ref - q2d), -tau_max, tau_max)
The servo is evaluated continuously (inside every integrator stage), as an analog or
fast-inner-loop joint servo would be.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .trig import sincos

N_PLANT = 10


def plant_vector(params, tau_max=math.inf, viscous=0.0, coulomb=0.0, coulomb_eps=1e-3, coriolis=True):
    a, b, c, d, e = params.constants
    return np.array(
        [a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, 1.0 if coriolis else 0.0], dtype=np.float64
    )


@njit(cache=True, error_model="numpy", inline="always")
def servo_scalar(tau_max, tau_ff, q2_ref, q2d_ref, kp, kv, q2, qd2):
    """The joint servo's torque on scalars (see the module docstring)."""
    tau = tau_ff + kp * (q2_ref - q2) + kv * (q2d_ref - qd2)
    if tau > tau_max:
        tau = tau_max
    elif tau < -tau_max:
        tau = -tau_max
    return tau


@njit(cache=True, error_model="numpy", inline="always")
def servo_torque(plant, cmd, q2, qd2):
    return servo_scalar(plant[5], cmd[0], cmd[1], cmd[2], cmd[3], cmd[4], q2, qd2)


@njit(cache=True, error_model="numpy", inline="always")
def accel_terms(a, b, c, d, e, viscous, coulomb, coulomb_eps, coriolis, q1, q2, qd1, qd2, tau2):
    """(qdd1, qdd2) = M^-1 (tau - c - g) on scalars, waist friction subtracted from tau2.

    Called with a literal ``coulomb=0.0`` (the lane loop of the batch simulator), the Coulomb
    branch and its tanh, a libm call that would stop the loop from vectorising, compile out.
    sin(q1 + q2) comes from the angle sum, so a stage costs two
    :func:`~atlas_balance.model.trig.sincos` calls.
    """
    s1, c1 = sincos(q1)
    s2, c2 = sincos(q2)
    m11 = a + b + 2.0 * c * c2
    m12 = b + c * c2
    det = m11 * b - m12 * m12
    s12 = e * (s1 * c2 + c1 * s2)  # e sin(q1 + q2)
    tau = tau2 - viscous * qd2
    if coulomb != 0.0:
        tau -= coulomb * math.tanh(qd2 / coulomb_eps)
    r1 = coriolis * c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2) - (d * s1 + s12)
    r2 = tau - coriolis * c * s2 * qd1 * qd1 - s12
    inv_det = 1.0 / det  # one division per stage: a vector division is the slowest operation here
    return (b * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


@njit(cache=True, error_model="numpy", inline="always")
def accel(plant, q1, q2, qd1, qd2, tau2):
    """(qdd1, qdd2) = M^-1 (tau - c - g), with waist friction subtracted from tau2."""
    return accel_terms(plant[0], plant[1], plant[2], plant[3], plant[4], plant[6], plant[7], plant[8], plant[9],
                       q1, q2, qd1, qd2, tau2)


@njit(cache=True, error_model="numpy", inline="always")
def _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
           tau_ff, q2_ref, q2d_ref, kp, kv, q1, q2, qd1, qd2):
    tau = servo_scalar(tau_max, tau_ff, q2_ref, q2d_ref, kp, kv, q2, qd2)
    a1, a2 = accel_terms(a, b, c, d, e, viscous, coulomb, coulomb_eps, coriolis, q1, q2, qd1, qd2, tau)
    return a1, a2, tau


@njit(cache=True, error_model="numpy", inline="always")
def rk4_scalar(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
               tau_ff, q2_ref, q2d_ref, kp, kv, q1, q2, w1, w2, dt):
    """One classical RK4 step of (q1, q2, w1, w2) on scalars (plant constants and servo command
    unpacked). Returns the new state and the torque at
    the start of the step. The single loop (:func:`rk4_step`) and the lane loop of the batch
    simulator both call this, so they agree bit for bit."""
    k1a, k1b, tau0 = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
                            tau_ff, q2_ref, q2d_ref, kp, kv, q1, q2, w1, w2)
    h = 0.5 * dt
    k2a, k2b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
                         tau_ff, q2_ref, q2d_ref, kp, kv,
                         q1 + h * w1, q2 + h * w2, w1 + h * k1a, w2 + h * k1b)
    k3a, k3b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
                         tau_ff, q2_ref, q2d_ref, kp, kv,
                         q1 + h * (w1 + h * k1a), q2 + h * (w2 + h * k1b), w1 + h * k2a, w2 + h * k2b)
    k4a, k4b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis,
                         tau_ff, q2_ref, q2d_ref, kp, kv,
                         q1 + dt * (w1 + h * k2a), q2 + dt * (w2 + h * k2b), w1 + dt * k3a, w2 + dt * k3b)
    # positions: q + dt/6 (v1 + 2 v2 + 2 v3 + v4) with v_i the stage velocities
    v2a, v2b = w1 + h * k1a, w2 + h * k1b
    v3a, v3b = w1 + h * k2a, w2 + h * k2b
    v4a, v4b = w1 + dt * k3a, w2 + dt * k3b
    dt6 = dt / 6.0
    return (q1 + dt6 * (w1 + 2.0 * v2a + 2.0 * v3a + v4a),
            q2 + dt6 * (w2 + 2.0 * v2b + 2.0 * v3b + v4b),
            w1 + dt6 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
            w2 + dt6 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b),
            tau0)


@njit(cache=True, error_model="numpy", inline="always")
def rk4_step(plant, cmd, s, dt):
    """One classical RK4 step of the state s = (q1, q2, qd1, qd2) in place; returns the torque
    at the start of the step."""
    s[0], s[1], s[2], s[3], tau0 = rk4_scalar(
        plant[0], plant[1], plant[2], plant[3], plant[4], plant[5], plant[6], plant[7], plant[8], plant[9],
        cmd[0], cmd[1], cmd[2], cmd[3], cmd[4], s[0], s[1], s[2], s[3], dt)
    return tau0


@njit(cache=True, error_model="numpy", inline="always")
def advance(plant, cmd, s, dt, n_sub):
    """n_sub RK4 steps of size dt under a held servo command. Returns the largest |tau2| seen
    at the stage starts."""
    tmax = 0.0
    for _ in range(n_sub):
        tau = rk4_step(plant, cmd, s, dt)
        if abs(tau) > tmax:
            tmax = abs(tau)
    return tmax
