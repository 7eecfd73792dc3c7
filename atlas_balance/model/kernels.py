"""Compiled scalar kernels of the acrobot plant, shared by the single-run and batch simulators.

These are the same equations as :mod:`atlas_balance.model.dynamics` written on scalars for
numba; ``tests/test_kernels.py`` pins them to the broadcasting reference functions.

Plant vector ``plant`` (float64[N_PLANT], see :func:`plant_vector`; read it through the index
constants ``P_*`` below, never by bare numbers):
    P_A..P_E         a, b, c, d, e, the note's constants (eqs. 1-3)
    P_TAU_MAX        waist torque limit [N m] (inf: none)
    P_VISCOUS        waist viscous damping [N m s/rad]
    P_COULOMB        waist Coulomb friction [N m]
    P_COULOMB_EPS    velocity scale of the smoothed Coulomb term [rad/s]
    P_CORIOLIS       1.0 to include Coriolis/centrifugal terms, 0.0 to drop them
    P_ANKLE_TAU_MAX  stance-ankle torque limit [N m]; 0 (the default): the ankle is passive,
                     as in the note, whatever the ankle command says

Servo command ``cmd`` (float64[N_CMD], the joint-level interface, held over a control period):
one block of ``SERVO_SIZE`` entries per actuated joint, the waist (joint 2) at ``CMD_WAIST`` and
the stance ankle (joint 1) at ``CMD_ANKLE``; inside a block, at offsets ``S_TAU_FF``, ``S_Q_REF``,
``S_QD_REF``, ``S_KP``, ``S_KV``:
    tau_j = clip(tau_ff + kp (q_ref - q_j) + kv (qd_ref - qd_j), -tau_max_j, tau_max_j)
The servo is evaluated continuously (inside every integrator stage), as an analog or
fast-inner-loop joint servo would be.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dynamics import inertia_terms as _inertia_terms
from .trig import sincos

#: M11, M12, det M of eq. 1 (model.dynamics.inertia_terms, compiled: one expression everywhere)
inertia_terms = njit(cache=True, error_model="numpy")(_inertia_terms)  # LLVM inlines it (see rk4_step)

@njit(cache=True, error_model="numpy", inline="always")
def reduced_lean_offset(a, b, c, q2):
    """Phi(q2) = integral_0^q2 M12/M11 ds, the waist's part of the reduced lean Q = q1 + Phi(q2)
    (dQ/dt = h / M11 for any waist motion: docs/limit-aware.md), in closed form (|q2| < pi):
    q2/2 + (b - a)/2 * 2/r atan(sqrt((A-B)/(A+B)) tan(q2/2)), A = a + b, B = 2c, r = sqrt(A^2 - B^2)."""
    A = a + b
    B = 2.0 * c
    r = math.sqrt(A * A - B * B)
    return 0.5 * q2 + (b - a) / r * math.atan(math.sqrt((A - B) / (A + B)) * math.tan(0.5 * q2))


# plant vector layout
P_A, P_B, P_C, P_D, P_E = 0, 1, 2, 3, 4
P_TAU_MAX = 5
P_VISCOUS = 6
P_COULOMB = 7
P_COULOMB_EPS = 8
P_CORIOLIS = 9
P_ANKLE_TAU_MAX = 10
N_PLANT = 11

# servo command layout: a block per actuated joint (build one with command_vector)
S_TAU_FF, S_Q_REF, S_QD_REF, S_KP, S_KV = 0, 1, 2, 3, 4
SERVO_SIZE = 5
SERVO_FIELDS = ("tau_ff", "q_ref", "qd_ref", "kp", "kv")
CMD_WAIST = 0
CMD_ANKLE = SERVO_SIZE
N_CMD = 2 * SERVO_SIZE


def command_vector(tau_ff=0.0, q2_ref=0.0, q2d_ref=0.0, kp=0.0, kv=0.0, ankle=(0.0, 0.0, 0.0, 0.0, 0.0)):
    """The servo command vector: the waist's (tau_ff, q2_ref, q2d_ref, kp, kv), then the ankle's."""
    v = np.zeros(N_CMD)
    v[CMD_WAIST:CMD_WAIST + SERVO_SIZE] = (tau_ff, q2_ref, q2d_ref, kp, kv)
    v[CMD_ANKLE:CMD_ANKLE + SERVO_SIZE] = ankle
    return v


def plant_vector(params, tau_max=math.inf, viscous=0.0, coulomb=0.0, coulomb_eps=1e-3, coriolis=True,
                 ankle_tau_max=0.0):
    a, b, c, d, e = params.constants
    v = np.zeros(N_PLANT)
    v[P_A], v[P_B], v[P_C], v[P_D], v[P_E] = a, b, c, d, e
    v[P_TAU_MAX] = tau_max
    v[P_VISCOUS] = viscous
    v[P_COULOMB] = coulomb
    v[P_COULOMB_EPS] = coulomb_eps
    v[P_CORIOLIS] = 1.0 if coriolis else 0.0
    v[P_ANKLE_TAU_MAX] = ankle_tau_max
    return v


@njit(cache=True, error_model="numpy", inline="always")
def servo_scalar(tau_max, tau_ff, q2_ref, q2d_ref, kp, kv, q2, qd2):
    """The joint servo's torque on scalars (see the module docstring). A non-finite torque
    (from a non-finite input) is no torque: a servo never outputs NaN or inf."""
    tau = tau_ff + kp * (q2_ref - q2) + kv * (q2d_ref - qd2)
    tau = tau if tau - tau == 0.0 else 0.0  # finite test as a select (keeps the lane loop vectorised)
    if tau > tau_max:
        tau = tau_max
    elif tau < -tau_max:
        tau = -tau_max
    return tau


#: command bounds of the guard (docs/conventions.md, "Command safety"): multiples of the model's
#: largest gravity torque G = |d| + |e| (the static torque about the ankle of the straight robot
#: lying flat: 19.6 N m for the note's example, about 2 kN m for Atlas v5)
COMMAND_TAU_PER_G = 100.0  # |tau_ff| <= 100 G (1962 N m for the example)
COMMAND_KP_PER_G = 1000.0  # 0 <= kp <= 1000 G per rad
COMMAND_KV_PER_G = 100.0  # 0 <= kv <= 100 G s per rad
COMMAND_Q_REF_MAX = math.pi  # |q_ref| <= pi rad
COMMAND_QD_REF_MAX = 1000.0  # |qd_ref| <= 1000 rad/s


@njit(cache=True, error_model="numpy", inline="always")
def guard_command(plant, cmd, last):
    """The one command guard of every loop, between a controller and the servo: a command with
    any non-finite entry is rejected and the last accepted command ``last`` held instead
    (returns 1, else 0); then every entry is bounded (COMMAND_* above: finite bounds from the
    model even when no torque limit is given). ``last`` becomes the command sent."""
    held = 0
    for j in range(N_CMD):
        if not math.isfinite(cmd[j]):
            held = 1
    if held == 1:
        for j in range(N_CMD):
            cmd[j] = last[j]
    g = abs(plant[P_D]) + abs(plant[P_E])
    tmax, kpmax, kvmax = COMMAND_TAU_PER_G * g, COMMAND_KP_PER_G * g, COMMAND_KV_PER_G * g
    for base in (CMD_WAIST, CMD_ANKLE):
        cmd[base + S_TAU_FF] = min(max(cmd[base + S_TAU_FF], -tmax), tmax)
        cmd[base + S_Q_REF] = min(max(cmd[base + S_Q_REF], -COMMAND_Q_REF_MAX), COMMAND_Q_REF_MAX)
        cmd[base + S_QD_REF] = min(max(cmd[base + S_QD_REF], -COMMAND_QD_REF_MAX), COMMAND_QD_REF_MAX)
        cmd[base + S_KP] = min(max(cmd[base + S_KP], 0.0), kpmax)
        cmd[base + S_KV] = min(max(cmd[base + S_KV], 0.0), kvmax)
    for j in range(N_CMD):
        last[j] = cmd[j]
    return held


@njit(cache=True, error_model="numpy", inline="always")
def servo_torque(plant, cmd, q2, qd2):
    """The waist servo's torque for the command vector ``cmd`` at (q2, q2_dot)."""
    w = CMD_WAIST
    return servo_scalar(plant[P_TAU_MAX], cmd[w + S_TAU_FF], cmd[w + S_Q_REF], cmd[w + S_QD_REF],
                        cmd[w + S_KP], cmd[w + S_KV], q2, qd2)


@njit(cache=True, error_model="numpy", inline="always")
def ankle_servo_torque(plant, cmd, q1, qd1):
    """The stance-ankle servo's torque (exactly 0 while the plant's ankle limit is 0)."""
    if plant[P_ANKLE_TAU_MAX] == 0.0:
        return 0.0
    n = CMD_ANKLE
    return servo_scalar(plant[P_ANKLE_TAU_MAX], cmd[n + S_TAU_FF], cmd[n + S_Q_REF], cmd[n + S_QD_REF],
                        cmd[n + S_KP], cmd[n + S_KV], q1, qd1)


@njit(cache=True, error_model="numpy", inline="always")
def accel_terms(a, b, c, d, e, viscous, coulomb, coulomb_eps, coriolis, q1, q2, qd1, qd2, tau2, tau1=0.0):
    """(qdd1, qdd2) = M^-1 (tau - c - g) on scalars, tau = (tau1, tau2), waist friction
    subtracted from tau2. tau1 (the stance ankle) is added only when non-zero, so the passive
    ankle of the note costs nothing and stays bit for bit what it was.

    Called with a literal ``coulomb=0.0`` (the lane loop of the batch simulator), the Coulomb
    branch and its tanh, a libm call that would stop the loop from vectorising, compile out.
    sin(q1 + q2) comes from the angle sum, so a stage costs two
    :func:`~atlas_balance.model.trig.sincos` calls.
    """
    s1, c1 = sincos(q1)
    s2, c2 = sincos(q2)
    m11, m12, det = inertia_terms(a, b, c, c2)
    s12 = e * (s1 * c2 + c1 * s2)  # e sin(q1 + q2)
    tau = tau2 - viscous * qd2
    if coulomb != 0.0:
        tau -= coulomb * math.tanh(qd2 / coulomb_eps)
    r1 = coriolis * c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2) - (d * s1 + s12)
    if tau1 != 0.0:
        r1 = r1 + tau1
    r2 = tau - coriolis * c * s2 * qd1 * qd1 - s12
    inv_det = 1.0 / det  # one division per stage: a vector division is the slowest operation here
    return (b * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


@njit(cache=True, error_model="numpy", inline="always")
def accel(plant, q1, q2, qd1, qd2, tau2, tau1=0.0):
    """(qdd1, qdd2) = M^-1 (tau - c - g), with waist friction subtracted from tau2."""
    return accel_terms(plant[P_A], plant[P_B], plant[P_C], plant[P_D], plant[P_E], plant[P_VISCOUS],
                       plant[P_COULOMB], plant[P_COULOMB_EPS], plant[P_CORIOLIS], q1, q2, qd1, qd2, tau2, tau1)


@njit(cache=True, error_model="numpy", inline="always")
def _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
           tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1, q1, q2, qd1, qd2):
    tau = servo_scalar(tau_max, tau_ff, q2_ref, q2d_ref, kp, kv, q2, qd2)
    tau1 = 0.0
    if ankle_tau_max != 0.0:  # a literal 0 (the lane loop) compiles the ankle out
        tau1 = servo_scalar(ankle_tau_max, tau1_ff, q1_ref, q1d_ref, kp1, kv1, q1, qd1)
    a1, a2 = accel_terms(a, b, c, d, e, viscous, coulomb, coulomb_eps, coriolis, q1, q2, qd1, qd2, tau, tau1)
    return a1, a2, tau


@njit(cache=True, error_model="numpy", inline="always")
def rk4_scalar(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
               tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1, q1, q2, w1, w2, dt):
    """One classical RK4 step of (q1, q2, w1, w2) on scalars (plant constants in the order of
    the plant vector, then the waist and the ankle servo commands, unpacked). Returns the new
    state and the waist torque at the start of the step. The single loop (:func:`rk4_step`)
    and the lane loop of the batch simulator both call this, so they agree bit for bit."""
    k1a, k1b, tau0 = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
                            tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1, q1, q2, w1, w2)
    h = 0.5 * dt
    k2a, k2b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
                         tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1,
                         q1 + h * w1, q2 + h * w2, w1 + h * k1a, w2 + h * k1b)
    k3a, k3b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
                         tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1,
                         q1 + h * (w1 + h * k1a), q2 + h * (w2 + h * k1b), w1 + h * k2a, w2 + h * k2b)
    k4a, k4b, _ = _deriv(a, b, c, d, e, tau_max, viscous, coulomb, coulomb_eps, coriolis, ankle_tau_max,
                         tau_ff, q2_ref, q2d_ref, kp, kv, tau1_ff, q1_ref, q1d_ref, kp1, kv1,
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


# not inline="always" (nor sincos and inertia_terms): numba's inline="always" works on its own IR
# by copying the callee's whole IR at every call site, and rk4_scalar's four stages of nested
# copies were most of a cold compile (about 120 s for the loops, 55 s without these three; LLVM
# still inlines the small ones, and a call per RK4 step of run_one costs nothing measurable).
# What stays inline="always" is what the lane loop must see whole to vectorise (tests/test_lanes.py).
@njit(cache=True, error_model="numpy")
def rk4_step(plant, cmd, s, dt):
    """One classical RK4 step of the state s = (q1, q2, qd1, qd2) in place; returns the torque
    at the start of the step."""
    w, n = CMD_WAIST, CMD_ANKLE
    s[0], s[1], s[2], s[3], tau0 = rk4_scalar(
        plant[P_A], plant[P_B], plant[P_C], plant[P_D], plant[P_E], plant[P_TAU_MAX], plant[P_VISCOUS],
        plant[P_COULOMB], plant[P_COULOMB_EPS], plant[P_CORIOLIS], plant[P_ANKLE_TAU_MAX],
        cmd[w + S_TAU_FF], cmd[w + S_Q_REF], cmd[w + S_QD_REF], cmd[w + S_KP], cmd[w + S_KV],
        cmd[n + S_TAU_FF], cmd[n + S_Q_REF], cmd[n + S_QD_REF], cmd[n + S_KP], cmd[n + S_KV],
        s[0], s[1], s[2], s[3], dt)
    return tau0


@njit(cache=True, error_model="numpy", inline="always")
def advance(plant, cmd, s, dt, n_sub):
    """n_sub RK4 steps of size dt under a held servo command. Returns the largest |tau2| seen
    at the step starts (NaN once a NaN torque was seen)."""
    tmax = 0.0
    for _ in range(n_sub):
        tau = abs(rk4_step(plant, cmd, s, dt))
        if tau > tmax or tau != tau:  # a NaN torque is kept: reported, never hidden
            tmax = tau
    return tmax
