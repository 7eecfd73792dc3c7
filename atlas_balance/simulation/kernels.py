"""The compiled closed loop: controller at the control rate (zero-order hold) over RK4 physics
with its own smaller step. :func:`run_one` is the only loop; :func:`simulate` records with it
and :func:`simulate_batch` runs it over many initial states without recording.

Options vector ``so`` (float64[N_SO]):
    0 control_dt [s]  1 physics_dt [s]  2 n_sub (physics steps per control period)
    3 fall_bound [rad] on |q1|  4 q2_limit [rad]  5 q2d_limit [rad/s]
    6 settle angle tolerance [rad]  7 settle rate tolerance [rad/s]  8 settle hold [s]
    9 reach fraction (|sigma| <= frac |sigma(0)|)
Sensor vector ``sensor`` (float64[N_SENSOR]):
    0 angle noise std [rad]  1 rate noise std [rad/s]  2 delay [control periods, integer]
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..controllers.kernels import N_CSTATE, N_OUT, control_reset, control_step
from ..model.kernels import advance, servo_torque

N_SO = 10
N_SENSOR = 3
N_RES = 8
MAX_DELAY = 63

STATUS_UNSETTLED = 0
STATUS_BALANCED = 1
STATUS_FELL = 2
STATUS_JOINT_LIMIT = 3
STATUS_DIVERGED = 4
STATUS_NAMES = ("unsettled", "balanced", "fell", "joint_limit", "diverged")


@njit(cache=True, error_model="numpy")
def run_one(kind, cm, gains, plant, so, sensor, s, t0, n_steps, record, rec_t, rec_x, rec_tau, rec_out, seed, res):
    """Run one closed-loop simulation from state s (modified in place to the final state).

    res <- status, control steps done, settle_time, max|q2|, max|tau2|, reach_time, t_end.
    """
    dt = so[0]
    pdt = so[1]
    n_sub = int(so[2])
    fall = so[3]
    q2lim = so[4]
    q2dlim = so[5]
    tol_q = so[6]
    tol_w = so[7]
    hold = so[8]
    reach_frac = so[9]
    noisy = sensor[0] > 0.0 or sensor[1] > 0.0
    delay = int(sensor[2])
    if noisy:
        np.random.seed(seed)
    cs = np.zeros(N_CSTATE)
    out = np.zeros(N_OUT)
    cmd = np.zeros(5)
    buf = np.zeros((MAX_DELAY + 1, 4))
    for k in range(MAX_DELAY + 1):
        for j in range(4):
            buf[k, j] = s[j]
    m = np.zeros(4)
    status = -1
    last_out = t0
    max_q2 = abs(s[1])
    max_tau = 0.0
    sigma0 = math.nan
    reach = math.nan
    t = t0
    done = 0
    for k in range(n_steps + 1):
        t = t0 + k * dt
        # ---- checks on the true state ----
        if not (math.isfinite(s[0]) and math.isfinite(s[1]) and math.isfinite(s[2]) and math.isfinite(s[3])):
            status = 4
        elif abs(s[0]) >= fall:
            status = 2
        elif abs(s[1]) > q2lim or abs(s[3]) > q2dlim:
            status = 3
        if abs(s[1]) > max_q2 and math.isfinite(s[1]):
            max_q2 = abs(s[1])
        if not (abs(s[0]) <= tol_q and abs(s[1]) <= tol_q and abs(s[2]) <= tol_w and abs(s[3]) <= tol_w):
            last_out = t
        # ---- measurement: delay then noise ----
        if delay == 0:
            for j in range(4):
                m[j] = s[j]
        else:
            slot = k % (MAX_DELAY + 1)
            for j in range(4):
                buf[slot, j] = s[j]
            src = (k - delay) if k >= delay else 0
            src = src % (MAX_DELAY + 1)
            for j in range(4):
                m[j] = buf[src, j]
        if noisy:
            m[0] += sensor[0] * np.random.standard_normal()
            m[1] += sensor[0] * np.random.standard_normal()
            m[2] += sensor[1] * np.random.standard_normal()
            m[3] += sensor[1] * np.random.standard_normal()
        # ---- controller ----
        if k == 0:
            control_reset(kind, cm, gains, cs, t0, m[0], m[1], m[2], m[3])
        if status < 0 or record:
            control_step(kind, cm, gains, cs, t, dt, m[0], m[1], m[2], m[3], out)
        for j in range(5):
            cmd[j] = out[j]
        sig = out[5]
        if k == 0:
            sigma0 = abs(sig)
        if math.isnan(reach) and math.isfinite(sig) and abs(sig) <= reach_frac * sigma0:
            reach = t
        if record:
            rec_t[k] = t
            for j in range(4):
                rec_x[k, j] = s[j]
            rec_tau[k] = servo_torque(plant, cmd, s[1], s[3])
            for j in range(N_OUT):
                rec_out[k, j] = out[j]
        done = k
        if status >= 0 or k == n_steps:
            break
        # ---- physics over one control period ----
        tm = advance(plant, cmd, s, pdt, n_sub)
        if tm > max_tau:
            max_tau = tm
    if status < 0:
        if t - last_out >= hold and (t - t0) >= hold:
            status = 1
        else:
            status = 0
    res[0] = status
    res[1] = done
    res[2] = (last_out - t0) if status == 1 else math.nan
    res[3] = max_q2
    res[4] = max_tau
    res[5] = (reach - t0) if math.isfinite(reach) else math.nan
    res[6] = t - t0


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch(kind, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
    """run_one over every row of x0 (no recording), in parallel threads."""
    n = x0.shape[0]
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    for i in prange(n):
        s = x0[i].copy()
        r = np.zeros(8)
        run_one(kind, cm, gains, plant, so, sensor, s, 0.0, n_steps, False, dummy_t, dummy_x, dummy_t, dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(8):
            results[i, j] = r[j]


@njit(cache=True, error_model="numpy")
def run_batch_serial(kind, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
    """run_batch on the calling thread only (no numba thread pool): for worker processes and
    Dask worker threads, where a parallel kernel must not be launched concurrently."""
    n = x0.shape[0]
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    s = np.zeros(4)
    r = np.zeros(8)
    for i in range(n):
        for j in range(4):
            s[j] = x0[i, j]
        run_one(kind, cm, gains, plant, so, sensor, s, 0.0, n_steps, False, dummy_t, dummy_x, dummy_t, dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(8):
            results[i, j] = r[j]
