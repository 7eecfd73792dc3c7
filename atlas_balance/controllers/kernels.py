"""Compiled control laws. Each controller object in this package is a thin wrapper over one of
these kernels, so the single-run simulator, the batch simulator and the 3D Atlas loop all run
the very same arithmetic.

Controller model vector ``cm`` (float64[7]): a, b, c, d, e, Kg1, Kg2 — the *controller's*
model, which may differ from the plant's (robustness studies).

Output ``out`` (float64[N_OUT]): the servo command (tau_ff, q2_ref, q2d_ref, kp, kv, see
:mod:`atlas_balance.model.kernels`) followed by internals:
    5 sigma  6 D  7 h  8 g  9 g_dot  10 u (commanded q2_ddot)  11 phase  12 b4
"""

from __future__ import annotations

import math

from numba import njit

KIND_NONE = 0
KIND_LQR = 1
KIND_SLIDING_TORQUE = 2
KIND_SLIDING_PD = 3
KIND_SWITCHING = 4
KIND_OPEN_LOOP = 5

N_OUT = 13
N_CSTATE = 8
INTERNAL_NAMES = ("sigma", "D", "h", "g", "g_dot", "u", "phase", "b4")

# switching phases (Fig 8)
PHASE_NAMES = ("lean", "freeze", "reverse", "freeze-2", "straighten", "catch")


@njit(cache=True, error_model="numpy")
def _transformed(cm, q1, q2, qd1, qd2, out):
    """Fill D, h, g, g_dot, b4 of eq. 12/15 into out; return (m11, m12, b4, a43)."""
    a, b, c = cm[0], cm[1], cm[2]
    Kg1, Kg2 = cm[5], cm[6]
    c2 = math.cos(q2)
    m11 = a + b + 2.0 * c * c2
    m12 = b + c * c2
    out[6] = m11 * q1 + m12 * q2  # D, eq. 10
    out[7] = m11 * qd1 + m12 * qd2  # h, eq. 5
    out[8] = Kg1 * q1 + Kg2 * q2  # g = -g(1), eq. 4/12
    out[9] = Kg1 * qd1 + Kg2 * qd2  # g_dot
    a43 = Kg1 / m11  # eq. 15
    b4 = Kg2 - Kg1 * m12 / m11  # eq. 15
    out[12] = b4
    return m11, m12, b4, a43


@njit(cache=True, error_model="numpy")
def computed_torque(cm, q1, q2, qd1, qd2, q2dd):
    """tau2 achieving q2_ddot = q2dd under the controller's model (eq. 8)."""
    a, b, c, d, e = cm[0], cm[1], cm[2], cm[3], cm[4]
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    m11 = a + b + 2.0 * c * c2
    m12 = b + c * c2
    det = m11 * b - m12 * m12
    cv1 = -c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2)
    cv2 = c * s2 * qd1 * qd1
    s12 = e * math.sin(q1 + q2)
    g1 = d * math.sin(q1) + s12
    g2 = s12
    minv21 = -m12 / det
    minv22 = m11 / det
    beta = minv21 * (-cv1 - g1) + minv22 * (-cv2 - g2)  # eq. 8 bias
    return (q2dd - beta) / minv22


@njit(cache=True, error_model="numpy")
def sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out):
    """Eqs. 19-26: u = u_nom - u_hat sat(sigma / sigma_lin) sign(b4). Returns u."""
    lam, uhat, slin, use_sgn, umax = gains[0], gains[1], gains[2], gains[3], gains[4]
    m11, m12, b4, a43 = _transformed(cm, q1, q2, qd1, qd2, out)
    c = cm[2]
    Kg1 = cm[5]
    s2 = math.sin(q2)
    D, h, g, gd = out[6], out[7], out[8], out[9]
    lam2 = lam * lam
    lam3 = lam2 * lam
    sigma = lam3 * D + 3.0 * lam2 * h + 3.0 * lam * g + gd  # eq. 20
    d1 = -c * s2 * (2.0 * q1 + q2) * qd2  # eq. 11/13
    c1 = -c * s2 * (2.0 * qd1 * qd2 + qd2 * qd2)
    d4 = -(Kg1 / m11) * c1  # eq. 16
    unom = -(lam3 * (h + d1) + (a43 + 3.0 * lam2) * g + 3.0 * lam * gd + d4) / b4  # eq. 24
    z = sigma / slin
    if use_sgn > 0.5:
        sat = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    else:
        sat = 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)
    sb = 1.0 if b4 > 0.0 else -1.0
    u = unom - uhat * sat * sb  # eq. 26 with the listing's sign(Svec*B)
    if u > umax:
        u = umax
    elif u < -umax:
        u = -umax
    out[5] = sigma
    out[10] = u
    return u


@njit(cache=True, error_model="numpy")
def _fast_move_F(cm, x):
    """F(x) = int_0^x M12/M11 dq2 in closed form (|x| < pi): the fast-move curve is
    q1 = const - F(q2), i.e. dq1/dq2 = -M12/M11 at constant angular momentum."""
    a, b, c = cm[0], cm[1], cm[2]
    A = a + b
    B = 2.0 * c
    r = math.sqrt(A * A - B * B)
    return 0.5 * x + (b - a) / r * math.atan(math.sqrt((A - B) / (A + B)) * math.tan(0.5 * x))


@njit(cache=True, error_model="numpy")
def _track(cm, gains_wn, gains_zeta, target, q1, q2, qd1, qd2):
    u = gains_wn * gains_wn * (target - q2) - 2.0 * gains_zeta * gains_wn * qd2
    return u, computed_torque(cm, q1, q2, qd1, qd2, u)


@njit(cache=True, error_model="numpy")
def _lqr_torque(gains, off, q1, q2, qd1, qd2):
    return -(gains[off] * q1 + gains[off + 1] * q2 + gains[off + 2] * qd1 + gains[off + 3] * qd2)


@njit(cache=True, error_model="numpy")
def switching_step(cm, gains, cs, q1, q2, qd1, qd2, out):
    """Fig 8 state machine. gains: q2a, q2b, wn, zeta, tol_q, tol_qd, K(4) of the catch LQR.
    cs: 0 phase, 1 fall sign, 2 target, 3 sign of qd1 on entering freeze-2."""
    q2b, wn, zeta, tol_q, tol_qd = gains[1], gains[2], gains[3], gains[4], gains[5]  # q2a: used at reset
    m11, m12, b4, a43 = _transformed(cm, q1, q2, qd1, qd2, out)
    phase = int(cs[0])
    sgn = cs[1]
    settled = abs(q2 - cs[2]) < tol_q and abs(qd2) < tol_qd
    if phase == 0 and settled:
        phase = 1
    if phase == 1:
        # Switching rule: reverse when, after an instantaneous move to q2b (constant h, along the
        # fast-move curve), the frozen-waist pendulum would coast to rest exactly at the pose
        # from which the final move to q2 = 0 lands upright.
        q2b_t = -sgn * q2b
        d, e = cm[3], cm[4]
        a, b, c = cm[0], cm[1], cm[2]
        m11b = a + b + 2.0 * c * math.cos(q2b_t)
        # the equivalent instantaneous move happens ~2/wn after the switch (the lag of a
        # critically damped tracking response): add the drift at the current momentum
        q1_3 = q1 - (_fast_move_F(cm, q2b_t) - _fast_move_F(cm, q2)) + out[7] / m11 * (2.0 / wn)
        w1_3 = out[7] / m11b
        q1_star = -_fast_move_F(cm, q2b_t)
        v3 = -d * math.cos(q1_3) - e * math.cos(q1_3 + q2b_t)
        vs = -d * math.cos(q1_star) - e * math.cos(q1_star + q2b_t)
        heading = w1_3 * (q1_star - q1_3) > 0.0
        if heading and 0.5 * m11b * w1_3 * w1_3 >= vs - v3:
            phase = 2
            cs[2] = q2b_t
    elif phase == 2 and settled:
        phase = 3
        cs[3] = 1.0 if qd1 > 0.0 else -1.0
    elif phase == 3 and qd1 * cs[3] <= 0.0:
        phase = 4
        cs[2] = 0.0
    elif phase == 4 and settled:
        phase = 5
    cs[0] = phase
    out[11] = phase
    if phase == 5:
        out[0] = _lqr_torque(gains, 6, q1, q2, qd1, qd2)
        out[10] = math.nan
    else:
        u, tau = _track(cm, wn, zeta, cs[2], q1, q2, qd1, qd2)
        out[0] = tau
        out[10] = u


@njit(cache=True, error_model="numpy")
def control_step(kind, cm, gains, cs, t, dt, q1, q2, qd1, qd2, out):
    """One call of controller ``kind`` at time t on the measured state; fills ``out``."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    out[4] = 0.0
    out[5] = math.nan
    out[10] = math.nan
    out[11] = math.nan
    if kind == KIND_SLIDING_TORQUE:
        u = sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out)
        out[0] = computed_torque(cm, q1, q2, qd1, qd2, u)  # eq. 8
    elif kind == KIND_SLIDING_PD:
        u = sliding_mode_u(cm, gains, q1, q2, qd1, qd2, out)
        vmax = gains[5]
        qdc = cs[1] + u * dt  # eq. 27
        if qdc > vmax:
            qdc = vmax
        elif qdc < -vmax:
            qdc = -vmax
        cs[1] = qdc
        cs[0] = cs[0] + qdc * dt  # eq. 28
        out[1] = cs[0]
        out[2] = cs[1]
        out[3] = gains[6]
        out[4] = gains[7]
    elif kind == KIND_LQR:
        _transformed(cm, q1, q2, qd1, qd2, out)
        out[0] = _lqr_torque(gains, 0, q1, q2, qd1, qd2)
    elif kind == KIND_SWITCHING:
        switching_step(cm, gains, cs, q1, q2, qd1, qd2, out)
    elif kind == KIND_OPEN_LOOP:
        _transformed(cm, q1, q2, qd1, qd2, out)
        amp, half, kp, kd = gains[0], gains[1], gains[2], gains[3]
        # first segment half as long, so the waist velocity swings symmetrically about zero
        k = math.floor((t - cs[0]) / half + 0.5 + 1e-9)
        sq = 1.0 if (k % 2) == 0 else -1.0
        out[0] = amp * sq + kp * (0.0 - q2) - kd * qd2
    else:
        _transformed(cm, q1, q2, qd1, qd2, out)


@njit(cache=True, error_model="numpy")
def control_reset(kind, cm, gains, cs, t0, q1, q2, qd1, qd2):
    for i in range(cs.shape[0]):
        cs[i] = 0.0
    if kind == KIND_SLIDING_PD:
        cs[0] = q2  # q0 of eq. 28
        cs[1] = qd2  # q0_dot of eq. 27
    elif kind == KIND_SWITCHING:
        a, b, c = cm[0], cm[1], cm[2]
        c2 = math.cos(q2)
        m11 = a + b + 2.0 * c * c2
        m12 = b + c * c2
        D = m11 * q1 + m12 * q2
        h = m11 * qd1 + m12 * qd2
        omega = math.sqrt(cm[5] / m11)
        z = D + h / omega  # unstable mode: the direction of the fall
        cs[1] = 1.0 if z >= 0.0 else -1.0
        cs[2] = cs[1] * gains[0]  # lean into the fall
        cs[0] = 0.0
    elif kind == KIND_OPEN_LOOP:
        cs[0] = t0
