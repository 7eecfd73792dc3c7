"""The balance estimator, compiled: an extended Kalman filter on the acrobot's unactuated half,
run in the controller's tick by every loop (docs/estimation.md).

State x = (Q, h, beta):

* Q = q1 + Phi(q2), the reduced lean (model.kernels.reduced_lean_offset),
* h = M11 q1_dot + M12 q2_dot, the angular momentum about the stance ankle (eq. 5),
* beta, the lean offset, the model-error state: the measured lean is q1 + beta. A lean bias of
  the IMU, a horizontal offset of the centre of mass and a constant push all move the rest line
  alike, so beta stands for their sum, the combination the measurements observe
  (estimation.observability).

For any waist motion (the exact reduction of docs/limit-aware.md, eq. 6)

    dQ/dt = h / M11(q2),     dh/dt = -G1(Q - Phi(q2), q2) + w,    dbeta/dt = w_beta

with w an unmodelled torque about the ankle (white, density (accel_sd M11)^2) and w_beta the
offset's drift. The waist encoder's q2, q2_dot are inputs (between ticks q2 moves linearly):
the waist torque changes neither Q nor h directly, so the filter needs no servo or friction
model. Measured: z = (q1m + Phi(q2m), q1_dot_m) = (Q + beta, (h - M12 q2_dot) / M11) + v.

Extended: the mean goes through the nonlinear gravity torque by Heun's method over the
control period, the covariance through the Jacobian at the estimate (I + A dt + A^2 dt^2 / 2).
``KF_LINEARISED`` makes it the linearised filter instead (gravity, M11, M12 and Phi at upright),
the alternative docs/estimation.md measures it against.
A non-finite measurement is not used: the filter predicts only, holds the last encoder
reading and counts it (``ES_HELD``); an update that would leave a non-finite estimate is
rejected the same way, so the estimate is finite whenever the first measurement was.

Vectors (float64, index constants):

* settings ``kf`` [N_KF]: ``KF_ON`` (0: no filter), the measurement noise stds ``KF_LEAN_SD``
  [rad], ``KF_RATE_SD`` [rad/s], ``KF_Q2_SD`` [rad], ``KF_Q2D_SD`` [rad/s], the process noise
  ``KF_ACCEL_SD`` [rad/s^2/sqrt(Hz)], the offset's prior std ``KF_OFFSET_SD`` [rad] and drift
  ``KF_DRIFT_SD`` [rad/sqrt(s)], and where the offset is learned: ``KF_LEARN_Q2`` [rad],
  ``KF_LEARN_Q2D`` [rad/s] (|q2|, |q2_dot| at most these; elsewhere it is a consider state);
* state ``es`` [N_ES]: the mean ``ES_Q, ES_H, ES_BETA``, the covariance ``ES_P`` (3 x 3, row
  major), the last encoder reading ``ES_Q2, ES_Q2D``, the count of held measurements ``ES_HELD``,
  and the waist commands of the last ``MAX_LAG`` ticks (``ES_CMD``, ``ES_NCMD``).

Measurement delay (``KF_LAG`` control periods): the filter estimates the state of the measurement's
instant, then :func:`kf_forward` predicts it across the delay, through the acrobot model under the
waist commands sent since (the servo's PD law on the predicted waist), as the plant moved.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..controllers.kernels import ESTIMATE_NAMES
from ..model.kernels import inertia_terms, reduced_lean_offset, rk4_scalar

KF_LAYOUT = ("on", "lean_sd", "rate_sd", "q2_sd", "q2d_sd", "accel_sd", "offset_sd", "drift_sd", "learn_q2",
             "learn_q2d", "linearised", "lag")
(KF_ON, KF_LEAN_SD, KF_RATE_SD, KF_Q2_SD, KF_Q2D_SD, KF_ACCEL_SD, KF_OFFSET_SD, KF_DRIFT_SD, KF_LEARN_Q2,
 KF_LEARN_Q2D, KF_LINEARISED, KF_LAG) = range(len(KF_LAYOUT))
N_KF = len(KF_LAYOUT)

ES_Q, ES_H, ES_BETA = 0, 1, 2
ES_P = 3  # 9 entries: P[i, j] at ES_P + 3 i + j
ES_Q2, ES_Q2D, ES_HELD = 12, 13, 14
ES_NCMD = 15  # commands stored so far
MAX_LAG = 64  # control periods of measurement delay the filter predicts across (>= simulation's MAX_DELAY)
ES_CMD = 16  # the last MAX_LAG waist commands (tau_ff, q2_ref, q2d_ref, kp, kv), a ring
N_CMD_FIELDS = 5
N_ES = ES_CMD + MAX_LAG * N_CMD_FIELDS

#: what the estimate reports, in this order (the out vector's block, recorded runs, the ROS node's status)
N_ESTIMATE = len(ESTIMATE_NAMES)


@njit(cache=True, error_model="numpy", inline="always")
def _g1(kf, d, e, q1, q2):
    """G1 of eq. 1's gravity vector (the gravity torque about the ankle is -G1), and its
    -dG1/dq1; the linearised filter's (KF_LINEARISED): both at upright."""
    if kf[KF_LINEARISED] != 0.0:
        return (d + e) * q1 + e * q2, -(d + e)
    return d * math.sin(q1) + e * math.sin(q1 + q2), -(d * math.cos(q1) + e * math.cos(q1 + q2))


@njit(cache=True, error_model="numpy", inline="always")
def _inertia(kf, a, b, c, q2):
    """(M11, M12, Phi(q2)); the linearised filter's: M11, M12 at upright, Phi = M12/M11 q2."""
    if kf[KF_LINEARISED] != 0.0:
        m11, m12, _ = inertia_terms(a, b, c, 1.0)
        return m11, m12, m12 / m11 * q2
    m11, m12, _ = inertia_terms(a, b, c, math.cos(q2))
    return m11, m12, reduced_lean_offset(a, b, c, q2)


@njit(cache=True, error_model="numpy", inline="always")
def _finite4(m0, m1, m2, m3):
    return math.isfinite(m0) and math.isfinite(m1) and math.isfinite(m2) and math.isfinite(m3)


@njit(cache=True, error_model="numpy", inline="always")
def _measurement_var(kf, m11, m12):
    """(R00, R11): the lean's and its rate's noise variance in the reduced coordinates, the
    encoder's noise carried in through Phi(q2) and M12 q2_dot."""
    r = m12 / m11
    r00 = kf[KF_LEAN_SD] ** 2 + (r * kf[KF_Q2_SD]) ** 2
    r11 = kf[KF_RATE_SD] ** 2 + (r * kf[KF_Q2D_SD]) ** 2
    return r00, r11


@njit(cache=True, error_model="numpy")
def kf_reset(kf, es, a, b, c, d, e, q1m, q2m, q1dm, q2dm):
    """Start the filter on the first measurement (beta = 0 with its prior std; Q, h from the
    measured state). Non-finite entries count as held and start at 0."""
    for i in range(N_ES):
        es[i] = 0.0
    if not _finite4(q1m, q2m, q1dm, q2dm):
        es[ES_HELD] = 1.0
        q1m = q1m if math.isfinite(q1m) else 0.0
        q2m = q2m if math.isfinite(q2m) else 0.0
        q1dm = q1dm if math.isfinite(q1dm) else 0.0
        q2dm = q2dm if math.isfinite(q2dm) else 0.0
    m11, m12, phi = _inertia(kf, a, b, c, q2m)
    r00, r11 = _measurement_var(kf, m11, m12)
    sb2 = kf[KF_OFFSET_SD] ** 2
    es[ES_Q] = q1m + phi
    es[ES_H] = m11 * q1dm + m12 * q2dm
    es[ES_BETA] = 0.0
    es[ES_P + 0] = r00 + sb2
    es[ES_P + 2] = es[ES_P + 6] = -sb2
    es[ES_P + 4] = m11 * m11 * r11
    es[ES_P + 8] = sb2
    es[ES_Q2] = q2m
    es[ES_Q2D] = q2dm


@njit(cache=True, error_model="numpy")
def kf_step(kf, es, a, b, c, d, e, dt, q1m, q2m, q1dm, q2dm):
    """One control period: predict from the last tick, update with this tick's measurement.
    Returns the state the controller gets: (q1_hat, q2, q1_dot_hat, q2_dot), the waist from the
    encoder (its last finite reading if this one is not)."""
    ok = _finite4(q1m, q2m, q1dm, q2dm)
    q2a, w2a = es[ES_Q2], es[ES_Q2D]
    q2b, w2b = (q2m, q2dm) if ok else (q2a, w2a)
    Q, h, beta = es[ES_Q], es[ES_H], es[ES_BETA]
    m11a, m12a, phia = _inertia(kf, a, b, c, q2a)
    m11b, m12b, phib = _inertia(kf, a, b, c, q2b)
    # mean: Heun over the period
    q1a = Q - phia
    g1a, k = _g1(kf, d, e, q1a, q2a)  # k = -dG1/dq1: A = [[0, 1/M11], [k, 0]] on (Q, h)
    fq0 = h / m11a
    fh0 = -g1a
    Qp = Q + dt * fq0
    hp = h + dt * fh0
    Qn = Q + 0.5 * dt * (fq0 + hp / m11b)
    hn = h + 0.5 * dt * (fh0 - _g1(kf, d, e, Qp - phib, q2b)[0])
    # covariance: F = I + A dt + A^2 dt^2 / 2
    mm = 0.5 * (m11a + m11b)
    f00 = 1.0 + 0.5 * k * dt * dt / mm
    f01 = dt / mm
    f10 = k * dt
    p = es[ES_P:ES_P + 9]
    p00, p01, p02, p11, p12, p22 = p[0], p[1], p[2], p[4], p[5], p[8]
    # F P F^T on the (Q, h) block, F P on the cross terms with beta
    a00 = f00 * p00 + f01 * p01
    a01 = f00 * p01 + f01 * p11
    a10 = f10 * p00 + f00 * p01
    a11 = f10 * p01 + f00 * p11
    n00 = a00 * f00 + a01 * f01
    n01 = a00 * f10 + a01 * f00
    n11 = a10 * f10 + a11 * f00
    n02 = f00 * p02 + f01 * p12
    n12 = f10 * p02 + f00 * p12
    n22 = p22
    s_tau = (kf[KF_ACCEL_SD] * mm) ** 2  # density of the unmodelled ankle torque
    n00 += s_tau * dt * dt * dt / (3.0 * mm * mm)
    n01 += s_tau * dt * dt / (2.0 * mm)
    n11 += s_tau * dt
    n22 += kf[KF_DRIFT_SD] ** 2 * dt
    # the encoder's noise on the gravity torque the period integrates: d(-G1)/dq2 at fixed Q
    gq2 = -k * m12a / m11a - e * (1.0 if kf[KF_LINEARISED] != 0.0 else math.cos(q1a + q2a))
    n11 += (dt * gq2 * kf[KF_Q2_SD]) ** 2
    if ok:
        r00, r11 = _measurement_var(kf, m11b, m12b)
        y0 = q1m + phib - (Qn + beta)
        y1 = q1dm - (hn - m12b * q2dm) / m11b
        # P H^T with H = [[1, 0, 1], [0, 1/M11, 0]]
        g00, g10, g20 = n00 + n02, n01 + n12, n02 + n22
        g01, g11, g21 = n01 / m11b, n11 / m11b, n12 / m11b
        s00 = g00 + g20 + r00
        s01 = g01 + g21
        s11 = g11 / m11b + r11
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        k00, k01 = g00 * i00 + g01 * i01, g00 * i01 + g01 * i11
        k10, k11 = g10 * i00 + g11 * i01, g10 * i01 + g11 * i11
        k20, k21 = g20 * i00 + g21 * i01, g20 * i01 + g21 * i11
        Qu = Qn + k00 * y0 + k01 * y1
        hu = hn + k10 * y0 + k11 * y1
        bu = beta + k20 * y0 + k21 * y1
        # P - K (P H^T)^T
        u00 = n00 - (k00 * g00 + k01 * g01)
        u01 = n01 - (k00 * g10 + k01 * g11)
        u02 = n02 - (k00 * g20 + k01 * g21)
        u11 = n11 - (k10 * g10 + k11 * g11)
        u12 = n12 - (k10 * g20 + k11 * g21)
        u22 = n22 - (k20 * g20 + k21 * g21)
        if not (abs(q2b) <= kf[KF_LEARN_Q2] and abs(w2b) <= kf[KF_LEARN_Q2D]):
            # away from the balanced pose the offset is a consider state (Schmidt): held, its
            # variance kept, its correlations updated, so the acrobot model's error at a bent
            # waist is not learned as an offset
            bu = beta
            u22 = n22
    else:
        Qu, hu, bu = Qn, hn, beta
        u00, u01, u02, u11, u12, u22 = n00, n01, n02, n11, n12, n22
    total = Qu + hu + bu + u00 + u01 + u02 + u11 + u12 + u22
    if math.isfinite(total) and u00 > 0.0 and u11 > 0.0 and u22 > 0.0:
        es[ES_Q], es[ES_H], es[ES_BETA] = Qu, hu, bu
        es[ES_P + 0], es[ES_P + 1], es[ES_P + 2] = u00, u01, u02
        es[ES_P + 3], es[ES_P + 4], es[ES_P + 5] = u01, u11, u12
        es[ES_P + 6], es[ES_P + 7], es[ES_P + 8] = u02, u12, u22
        es[ES_Q2], es[ES_Q2D] = q2b, w2b
    else:  # the last estimate is kept (and the encoder reading it was made with)
        ok = False
        q2b, w2b = q2a, w2a
        m11b, m12b, phib = m11a, m12a, phia
    if not ok:
        es[ES_HELD] += 1.0
    q1_hat = es[ES_Q] - phib
    q1d_hat = (es[ES_H] - m12b * w2b) / m11b
    return q1_hat, q2b, q1d_hat, w2b


@njit(cache=True, error_model="numpy", inline="always")
def kf_state(kf, es, a, b, c):
    """(q1_hat, q2, q1_dot_hat, q2_dot) of the filter's state and its last encoder reading."""
    q2, w2 = es[ES_Q2], es[ES_Q2D]
    m11, m12, phi = _inertia(kf, a, b, c, q2)
    return es[ES_Q] - phi, q2, (es[ES_H] - m12 * w2) / m11, w2


@njit(cache=True, error_model="numpy", inline="always")
def kf_outputs(kf, es, a, b, c, q1_hat, q2, q1d_hat, out, at):
    """Write the estimate (ESTIMATE_NAMES: the estimate, its stds, then the covariance of (Q, h,
    beta), upper triangle) into out[at:at + N_ESTIMATE]."""
    m11, m12, _ = _inertia(kf, a, b, c, q2)
    r = m12 / m11  # q1 = Q - Phi(q2), q1_dot = (h - M12 q2_dot) / M11: the encoder's noise adds
    out[at] = q1_hat
    out[at + 1] = q1d_hat
    out[at + 2] = es[ES_BETA]
    out[at + 3] = math.sqrt(es[ES_P] + (r * kf[KF_Q2_SD]) ** 2)
    out[at + 4] = math.sqrt(es[ES_P + 4] / (m11 * m11) + (r * kf[KF_Q2D_SD]) ** 2)
    out[at + 5] = math.sqrt(es[ES_P + 8])
    for k, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        out[at + 6 + k] = es[ES_P + 3 * i + j]


@njit(cache=True, error_model="numpy", inline="always")
def mode_covariance(es):
    """The covariance of (Q, h) with the offset taken as known (the Schur complement of beta):
    what noise leaves uncertain about the fall, for a capture that noise must not trigger
    (controllers.limit_aware's confidence). The offset's own uncertainty is left out: it
    moves slowly, and counting it would delay the stroke of a real fall."""
    p00, p01, p02, p11, p12, p22 = es[ES_P], es[ES_P + 1], es[ES_P + 2], es[ES_P + 4], es[ES_P + 5], es[ES_P + 8]
    if p22 > 0.0:
        return p00 - p02 * p02 / p22, p01 - p02 * p12 / p22, p11 - p12 * p12 / p22
    return p00, p01, p11


@njit(cache=True, error_model="numpy", inline="always")
def kf_command(es, tau_ff, q2_ref, q2d_ref, kp, kv):
    """Store the waist command sent at this tick (for the prediction across a delay)."""
    n = int(es[ES_NCMD])
    j = ES_CMD + (n % MAX_LAG) * N_CMD_FIELDS
    es[j], es[j + 1], es[j + 2], es[j + 3], es[j + 4] = tau_ff, q2_ref, q2d_ref, kp, kv
    es[ES_NCMD] = n + 1


#: RK4 steps per control period of the prediction across a delay
FORWARD_SUBSTEPS = 2


@njit(cache=True, error_model="numpy")
def kf_forward(kf, es, a, b, c, d, e, dt, q1, q2, w1, w2):
    """The estimate of the measurement's instant predicted across the delay (KF_LAG periods, at
    most the commands stored): the acrobot under the stored waist commands, the servo's PD law
    on the predicted waist (no torque limit, no friction), FORWARD_SUBSTEPS RK4 steps per period.
    A non-finite prediction returns the estimate as it was."""
    lag = int(kf[KF_LAG])
    n = int(es[ES_NCMD])
    m = lag if lag < n else n
    if m <= 0:
        return q1, q2, w1, w2
    h = dt / FORWARD_SUBSTEPS
    p1, p2, v1, v2 = q1, q2, w1, w2
    for i in range(n - m, n):
        j = ES_CMD + (i % MAX_LAG) * N_CMD_FIELDS
        for _ in range(FORWARD_SUBSTEPS):
            p1, p2, v1, v2, _ = rk4_scalar(a, b, c, d, e, math.inf, 0.0, 0.0, 1e-3, 1.0, 0.0,
                                           es[j], es[j + 1], es[j + 2], es[j + 3], es[j + 4],
                                           0.0, 0.0, 0.0, 0.0, 0.0, p1, p2, v1, v2, h)
    if math.isfinite(p1 + p2 + v1 + v2):
        return p1, p2, v1, v2
    return q1, q2, w1, w2


def covariance(es: np.ndarray) -> np.ndarray:
    """The filter's 3 x 3 covariance of (Q, h, beta)."""
    return np.asarray(es[ES_P:ES_P + 9]).reshape(3, 3).copy()
