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
from ..model.kernels import advance, rk4_scalar, servo_torque

N_SO = 10
N_SENSOR = 3
N_RES = 8
N_ACC = 8
MAX_DELAY = 63
LANES = 16  # states stepped together by run_lanes. A compile-time trip count that LLVM vectorises:
# with 8 it unrolled the loop fully instead and the kernel ran 3x slower (tests/test_lanes.py
# checks that the physics loop compiles to vector arithmetic); 32 is no faster than 16.
BLOCK = 256  # states per parallel task of run_batch

STATUS_UNSETTLED = 0
STATUS_BALANCED = 1
STATUS_FELL = 2
STATUS_JOINT_LIMIT = 3
STATUS_DIVERGED = 4
STATUS_NAMES = ("unsettled", "balanced", "fell", "joint_limit", "diverged")


@njit(cache=True, error_model="numpy", inline="always")
def _start(acc, i, t0, q2):
    """Reset the accumulators acc[i] (float64[:, N_ACC], a row per run in progress): status,
    last time outside the settle band, max|q2|, max|tau2|, |sigma(0)|, reach time, time and
    index of the last control tick. (Rows of one 2-D array rather than row views: a view costs
    reference-count updates per use; indexing rows made a lane's tick about a third cheaper.)"""
    acc[i, 0] = -1.0
    acc[i, 1] = t0
    acc[i, 2] = abs(q2)
    acc[i, 3] = 0.0
    acc[i, 4] = math.nan
    acc[i, 5] = math.nan
    acc[i, 6] = t0
    acc[i, 7] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _observe(acc, i, so, t, q1, q2, w1, w2):
    """Checks on the true state at the control tick at time t; returns the status (-1: running)."""
    status = -1
    if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(w1) and math.isfinite(w2)):
        status = STATUS_DIVERGED
    elif abs(q1) >= so[3]:
        status = STATUS_FELL
    elif abs(q2) > so[4] or abs(w2) > so[5]:
        status = STATUS_JOINT_LIMIT
    if abs(q2) > acc[i, 2] and math.isfinite(q2):
        acc[i, 2] = abs(q2)
    tol_q = so[6]
    tol_w = so[7]
    if not (abs(q1) <= tol_q and abs(q2) <= tol_q and abs(w1) <= tol_w and abs(w2) <= tol_w):
        acc[i, 1] = t
    acc[i, 0] = status
    acc[i, 6] = t
    return status


@njit(cache=True, error_model="numpy", inline="always")
def _after_control(acc, i, k, t, sigma, reach_frac):
    """Reaching time: the first tick with |sigma| <= reach_frac |sigma(0)|."""
    if k == 0:
        acc[i, 4] = abs(sigma)
    if math.isnan(acc[i, 5]) and math.isfinite(sigma) and abs(sigma) <= reach_frac * acc[i, 4]:
        acc[i, 5] = t
    acc[i, 7] = k


@njit(cache=True, error_model="numpy", inline="always")
def _finish(acc, i, t0, hold):
    """(status, control steps done, settle_time, max|q2|, max|tau2|, reach_time, t_end) of run i."""
    status = int(acc[i, 0])
    t = acc[i, 6]
    if status < 0:
        if t - acc[i, 1] >= hold and (t - t0) >= hold:
            status = STATUS_BALANCED
        else:
            status = STATUS_UNSETTLED
    settle = (acc[i, 1] - t0) if status == STATUS_BALANCED else math.nan
    reach = (acc[i, 5] - t0) if math.isfinite(acc[i, 5]) else math.nan
    return float(status), acc[i, 7], settle, acc[i, 2], acc[i, 3], reach, t - t0


@njit(cache=True, error_model="numpy", inline="always")
def _fill_delay(buf, i, q1, q2, w1, w2):
    """Fill run i's measurement ring buffer buf[i] (float64[:, MAX_DELAY + 1, 4]) with the initial
    state: before the first delay periods the sensor reports where the run started."""
    for k in range(MAX_DELAY + 1):
        buf[i, k, 0] = q1
        buf[i, k, 1] = q2
        buf[i, k, 2] = w1
        buf[i, k, 3] = w2


@njit(cache=True, error_model="numpy", inline="always")
def _delayed(buf, i, k, delay, q1, q2, w1, w2):
    """Store the true state of tick k in run i's ring buffer; return the state of tick k - delay
    (of tick 0 while k < delay)."""
    slot = k % (MAX_DELAY + 1)
    buf[i, slot, 0] = q1
    buf[i, slot, 1] = q2
    buf[i, slot, 2] = w1
    buf[i, slot, 3] = w2
    src = ((k - delay) if k >= delay else 0) % (MAX_DELAY + 1)
    return buf[i, src, 0], buf[i, src, 1], buf[i, src, 2], buf[i, src, 3]


@njit(cache=True, error_model="numpy")
def run_one(kind, cm, gains, plant, so, sensor, s, t0, n_steps, record, rec_t, rec_x, rec_tau, rec_out, seed, res):
    """Run one closed-loop simulation from state s (modified in place to the final state).

    res <- status, control steps done, settle_time, max|q2|, max|tau2|, reach_time, t_end.
    """
    dt = so[0]
    pdt = so[1]
    n_sub = int(so[2])
    hold = so[8]
    reach_frac = so[9]
    noisy = sensor[0] > 0.0 or sensor[1] > 0.0
    delay = int(sensor[2])
    if noisy:
        np.random.seed(seed)
    cs = np.zeros(N_CSTATE)
    out = np.zeros(N_OUT)
    cmd = np.zeros(5)
    buf = np.zeros((1, MAX_DELAY + 1, 4))
    _fill_delay(buf, 0, s[0], s[1], s[2], s[3])
    m = np.zeros(4)
    acc = np.zeros((1, N_ACC))
    _start(acc, 0, t0, s[1])
    for k in range(n_steps + 1):
        t = t0 + k * dt
        status = _observe(acc, 0, so, t, s[0], s[1], s[2], s[3])
        # ---- measurement: delay then noise ----
        if delay == 0:
            for j in range(4):
                m[j] = s[j]
        else:
            m[0], m[1], m[2], m[3] = _delayed(buf, 0, k, delay, s[0], s[1], s[2], s[3])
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
        _after_control(acc, 0, k, t, out[5], reach_frac)
        if record:
            rec_t[k] = t
            for j in range(4):
                rec_x[k, j] = s[j]
            rec_tau[k] = servo_torque(plant, cmd, s[1], s[3])
            for j in range(N_OUT):
                rec_out[k, j] = out[j]
        if status >= 0 or k == n_steps:
            break
        # ---- physics over one control period ----
        tm = advance(plant, cmd, s, pdt, n_sub)
        if tm > acc[0, 3]:
            acc[0, 3] = tm
    res[0], res[1], res[2], res[3], res[4], res[5], res[6] = _finish(acc, 0, t0, hold)


@njit(cache=True, error_model="numpy", inline="always")
def lanes_apply(sensor, plant):
    """Whether :func:`run_lanes` can stand in for :func:`run_one`: not with sensor noise (run_one
    draws it from one random stream per run) or Coulomb friction (its tanh is a libm call)."""
    return sensor[0] == 0.0 and sensor[1] == 0.0 and plant[7] == 0.0


@njit(cache=True, error_model="numpy")
def run_lanes(kind, cm, gains, plant, so, sensor, x0, n_steps, final, results):
    """:func:`run_one` (from t0 = 0, no recording) over every row of x0, LANES states at a time.

    The control ticks and checks run lane by lane in scalar code, exactly as in run_one; the
    physics of a control period then steps all lanes together in one loop that LLVM vectorises
    (:func:`~atlas_balance.model.kernels.rk4_scalar` is branch-free once the literal coulomb = 0
    compiles its term out). A lane whose run ends takes the next initial state at once, so lanes stay
    busy while runs end at different times. The arithmetic per state is run_one's, so the
    results are bit-identical. Measurement delay is supported; sensor noise and Coulomb friction
    are not (:func:`lanes_apply`), and run_batch falls back to run_one for them.
    """
    dt = so[0]
    pdt = so[1]
    n_sub = int(so[2])
    hold = so[8]
    reach_frac = so[9]
    a, b, c, d, e = plant[0], plant[1], plant[2], plant[3], plant[4]
    tau_max, viscous, coriolis = plant[5], plant[6], plant[9]
    delay = int(sensor[2])
    buf = np.zeros((LANES, MAX_DELAY + 1 if delay > 0 else 1, 4))
    n = x0.shape[0]
    q1 = np.zeros(LANES)
    q2 = np.zeros(LANES)
    w1 = np.zeros(LANES)
    w2 = np.zeros(LANES)
    tau_ff = np.zeros(LANES)
    q2_ref = np.zeros(LANES)
    q2d_ref = np.zeros(LANES)
    kp = np.zeros(LANES)
    kv = np.zeros(LANES)
    tmax = np.zeros(LANES)
    cs = np.zeros((LANES, N_CSTATE))  # controller state of each lane, copied to and from cs1
    cs1 = np.zeros(N_CSTATE)
    out = np.zeros(N_OUT)  # every entry is rewritten by each control_step
    sigma = np.zeros(LANES)  # the last sigma of each lane (run_one's out[5] when no step is taken)
    acc = np.zeros((LANES, N_ACC))
    run = np.full(LANES, -1, dtype=np.int64)  # the row of x0 in each lane, -1: idle
    kk = np.zeros(LANES, dtype=np.int64)
    nxt = 0
    while True:
        # ---- control ticks, lane by lane ----
        busy = 0
        for ln in range(LANES):
            while True:
                if run[ln] < 0:
                    if nxt >= n:
                        break
                    q1[ln], q2[ln], w1[ln], w2[ln] = x0[nxt, 0], x0[nxt, 1], x0[nxt, 2], x0[nxt, 3]
                    run[ln] = nxt
                    nxt += 1
                    kk[ln] = 0
                    if delay > 0:
                        _fill_delay(buf, ln, q1[ln], q2[ln], w1[ln], w2[ln])
                    _start(acc, ln, 0.0, q2[ln])
                    sigma[ln] = 0.0  # run_one's out starts at zero
                k = kk[ln]
                t = k * dt
                status = _observe(acc, ln, so, t, q1[ln], q2[ln], w1[ln], w2[ln])
                if delay == 0:
                    m0, m1, m2, m3 = q1[ln], q2[ln], w1[ln], w2[ln]
                else:
                    m0, m1, m2, m3 = _delayed(buf, ln, k, delay, q1[ln], q2[ln], w1[ln], w2[ln])
                if k == 0:
                    control_reset(kind, cm, gains, cs1, 0.0, m0, m1, m2, m3)
                else:
                    for j in range(N_CSTATE):
                        cs1[j] = cs[ln, j]
                if status < 0:
                    control_step(kind, cm, gains, cs1, t, dt, m0, m1, m2, m3, out)
                    tau_ff[ln], q2_ref[ln], q2d_ref[ln], kp[ln], kv[ln] = out[0], out[1], out[2], out[3], out[4]
                    sigma[ln] = out[5]
                for j in range(N_CSTATE):
                    cs[ln, j] = cs1[j]
                _after_control(acc, ln, k, t, sigma[ln], reach_frac)
                if status >= 0 or k == n_steps:
                    i = run[ln]
                    final[i, 0], final[i, 1], final[i, 2], final[i, 3] = q1[ln], q2[ln], w1[ln], w2[ln]
                    r = _finish(acc, ln, 0.0, hold)
                    for j in range(7):
                        results[i, j] = r[j]
                    results[i, 7] = 0.0
                    run[ln] = -1
                    q1[ln] = q2[ln] = w1[ln] = w2[ln] = 0.0  # an idle lane integrates rest
                    tau_ff[ln] = q2_ref[ln] = q2d_ref[ln] = kp[ln] = kv[ln] = 0.0
                    continue
                kk[ln] = k + 1
                busy += 1
                break
        if busy == 0:
            break
        # ---- physics over one control period, all lanes at once ----
        for ln in range(LANES):
            tmax[ln] = 0.0
        for _ in range(n_sub):
            for ln in range(LANES):
                n1, n2, n3, n4, tau = rk4_scalar(a, b, c, d, e, tau_max, viscous, 0.0, 1.0, coriolis,
                                                 tau_ff[ln], q2_ref[ln], q2d_ref[ln], kp[ln], kv[ln],
                                                 q1[ln], q2[ln], w1[ln], w2[ln], pdt)
                q1[ln] = n1
                q2[ln] = n2
                w1[ln] = n3
                w2[ln] = n4
                at = abs(tau)
                tmax[ln] = at if at > tmax[ln] else tmax[ln]
        for ln in range(LANES):
            if tmax[ln] > acc[ln, 3]:
                acc[ln, 3] = tmax[ln]


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch(kind, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
    """run_one over every row of x0 (no recording), in parallel threads: blocks of states
    through :func:`run_lanes` when it applies, else state by state (call it with
    ``numba.parallel_chunksize(1)``: runs end at different times)."""
    n = x0.shape[0]
    if lanes_apply(sensor, plant):
        # blocks of up to BLOCK states, at least 32 of them when n allows (work for 8 threads;
        # asking numba for the thread count here would make the function uncacheable)
        block = max(LANES, min(BLOCK, -(-n // 32)))
        n_blocks = (n + block - 1) // block
        for ib in prange(n_blocks):
            lo = ib * block
            hi = min(n, lo + block)
            run_lanes(kind, cm, gains, plant, so, sensor, x0[lo:hi], n_steps, final[lo:hi], results[lo:hi])
        return
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    for i in prange(n):
        s = x0[i].copy()
        r = np.zeros(N_RES)
        run_one(kind, cm, gains, plant, so, sensor, s, 0.0, n_steps, False, dummy_t, dummy_x, dummy_t, dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(N_RES):
            results[i, j] = r[j]


@njit(cache=True, error_model="numpy")
def run_batch_serial(kind, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
    """run_batch on the calling thread only (no numba thread pool): for worker processes and
    Dask worker threads, where a parallel kernel must not be launched concurrently."""
    if lanes_apply(sensor, plant):
        run_lanes(kind, cm, gains, plant, so, sensor, x0, n_steps, final, results)
        return
    n = x0.shape[0]
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    s = np.zeros(4)
    r = np.zeros(N_RES)
    for i in range(n):
        for j in range(4):
            s[j] = x0[i, j]
        run_one(kind, cm, gains, plant, so, sensor, s, 0.0, n_steps, False, dummy_t, dummy_x, dummy_t, dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(N_RES):
            results[i, j] = r[j]
