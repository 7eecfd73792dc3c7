"""The compiled closed loops: controller at the control rate (zero-order hold) over RK4 physics
with its own smaller step. :func:`run_one` runs one recorded or unrecorded run; :func:`run_lanes`
runs many, the physics of 16 at a time in one vectorised loop, bit-identical to run_one.
Any compiled controller law (a ``step``/``reset`` pair of C-callables, see
:mod:`atlas_balance.controllers.kernels`) is an argument: one compiled loop runs them all.

The tick (the same in run_one, run_lanes, the Python loop of :mod:`.loop` and the 3D Atlas
loop): status of the true state (:mod:`.status`), measurement (delay, then noise), controller
(reset at tick 0, then a step while the run goes on), the command guard
(:func:`~atlas_balance.model.kernels.guard_command`: a non-finite command is rejected and the
last one held, every entry bounded), command held over the control period.

Options vector ``so``: :mod:`.status`. Sensor vector ``sensor`` (float64[N_SENSOR]):
``SE_ANGLE_NOISE`` [rad std], ``SE_RATE_NOISE`` [rad/s std], ``SE_DELAY`` [control periods],
``SE_LEAN_BIAS`` [rad, added to the measured q1: measured = true + bias], then from ``SE_KF``
the state estimator's settings (estimation.kalman ``KF_*``; ``KF_ON`` 0: none).
With an estimator the tick is: measurement, the filter's step (its reset at tick 0), the
controller on the estimate; the filter's uncertainty of the fall goes to the controller's
model vector (``CM_P_*``, a copy per run) and the estimate to ``out[OUT_ESTIMATE:]``.
Result rows ``res``: :mod:`.status` (``R_*``).
"""

from __future__ import annotations


import numpy as np
from numba import njit, prange

from ..controllers.kernels import (
    CM_A, CM_B, CM_C, CM_D, CM_E, CM_P_HH, CM_P_QH, CM_P_QQ, N_CSTATE, N_OUT, OUT_ESTIMATE, OUT_SIGMA, kernel_reset,
    kernel_step,
)
from ..estimation.kalman import (
    KF_ON, N_ES, N_KF, kf_command, kf_forward, kf_outputs, kf_reset, kf_state, kf_step, mode_covariance,
)
from ..model.kernels import (
    CMD_WAIST, N_CMD, P_A, P_B, P_C, P_CORIOLIS, P_COULOMB, P_D, P_E, P_TAU_MAX, P_VISCOUS, P_ANKLE_TAU_MAX,
    S_KP, S_KV, S_QD_REF, S_Q_REF, S_TAU_FF, advance, guard_command, rk4_scalar, servo_torque,
)
from .status import (
    NO_FAULT, N_ACC, N_RES, R_HELD, SO_CONTROL_DT, SO_N_SUB, SO_PHYSICS_DT, SO_REACH_FRACTION, SO_SETTLE_HOLD,
    after_control, finish, note_torque, observe, start,
)

SE_ANGLE_NOISE, SE_RATE_NOISE, SE_DELAY, SE_LEAN_BIAS = 0, 1, 2, 3
SE_KF = 4
N_SENSOR = SE_KF + N_KF
MAX_DELAY = 63
LANES = 16  # states stepped together by run_lanes. A compile-time trip count that LLVM vectorises:
# with 8 it unrolled the loop fully instead and the kernel ran 3x slower (tests/test_lanes.py
# checks that the physics loop compiles to vector arithmetic); 32 is no faster than 16.
BLOCK = 256  # states per parallel task of run_batch

__all__ = ["run_one", "run_lanes", "run_batch", "run_batch_serial", "measure", "lanes_apply", "N_RES", "N_SENSOR"]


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


@njit(cache=True, error_model="numpy", inline="always")
def measure(buf, i, k, delay, noisy, sensor, q1, q2, w1, w2):
    """The measured state at tick k: the true state delayed by ``delay`` periods, then the lean
    bias on q1 (deterministic: also without ``noisy``, so run_lanes applies it) and noise."""
    if delay == 0:
        m0, m1, m2, m3 = q1, q2, w1, w2
    else:
        m0, m1, m2, m3 = _delayed(buf, i, k, delay, q1, q2, w1, w2)
    bias = sensor[SE_LEAN_BIAS]
    if bias != 0.0:  # no bias leaves q1 as it is (-0.0 + 0.0 would be +0.0)
        m0 += bias
    if noisy:
        m0 += sensor[SE_ANGLE_NOISE] * np.random.standard_normal()
        m1 += sensor[SE_ANGLE_NOISE] * np.random.standard_normal()
        m2 += sensor[SE_RATE_NOISE] * np.random.standard_normal()
        m3 += sensor[SE_RATE_NOISE] * np.random.standard_normal()
    return m0, m1, m2, m3


@njit(cache=True, error_model="numpy", inline="always")
def estimate(sensor, es, cm, k, dt, m0, m1, m2, m3):
    """The state the controller gets at tick k: the filter's estimate (reset at tick 0) with its
    uncertainty of the fall written into cm (CM_P_*), or the measurement without a filter."""
    if sensor[SE_KF + KF_ON] == 0.0:
        return m0, m1, m2, m3
    kf = sensor[SE_KF:SE_KF + N_KF]
    a, b, c, d, e = cm[CM_A], cm[CM_B], cm[CM_C], cm[CM_D], cm[CM_E]
    if k == 0:
        kf_reset(kf, es, a, b, c, d, e, m0, m1, m2, m3)
        e0, e1, e2, e3 = kf_state(kf, es, a, b, c)
    else:
        e0, e1, e2, e3 = kf_step(kf, es, a, b, c, d, e, dt, m0, m1, m2, m3)
    cm[CM_P_QQ], cm[CM_P_QH], cm[CM_P_HH] = mode_covariance(es)
    return kf_forward(kf, es, a, b, c, d, e, dt, e0, e1, e2, e3)


@njit(cache=True, error_model="numpy", inline="always")
def record_command(sensor, es, out):
    """The waist command the guard let through, for the estimator's prediction across a delay."""
    if sensor[SE_KF + KF_ON] != 0.0:
        kf_command(es, out[CMD_WAIST + S_TAU_FF], out[CMD_WAIST + S_Q_REF], out[CMD_WAIST + S_QD_REF],
                   out[CMD_WAIST + S_KP], out[CMD_WAIST + S_KV])


@njit(cache=True, error_model="numpy", inline="always")
def record_estimate(sensor, es, cm, out, e0, e1, e2):
    if sensor[SE_KF + KF_ON] != 0.0:
        kf_outputs(sensor[SE_KF:SE_KF + N_KF], es, cm[CM_A], cm[CM_B], cm[CM_C], e0, e1, e2, out, OUT_ESTIMATE)


@njit(cache=True, error_model="numpy")
def run_one(step, reset, cm, gains, plant, so, sensor, s, t0, n_steps, record, rec_t, rec_x, rec_tau, rec_out, seed, res):
    """Run one closed-loop simulation of the compiled law (step, reset) from state s (modified in
    place to the final state). res <- the result row (status.R_*). ``record``: 0 records
    nothing, N > 0 records every N-th control tick and the last one into rec_* (row j holds
    tick j N; the last row the final tick: :func:`recorded_rows`)."""
    dt = so[SO_CONTROL_DT]
    pdt = so[SO_PHYSICS_DT]
    n_sub = int(so[SO_N_SUB])
    hold = so[SO_SETTLE_HOLD]
    reach_frac = so[SO_REACH_FRACTION]
    noisy = sensor[SE_ANGLE_NOISE] > 0.0 or sensor[SE_RATE_NOISE] > 0.0
    delay = int(sensor[SE_DELAY])
    if noisy:
        np.random.seed(seed)
    cs = np.zeros(N_CSTATE)
    out = np.zeros(N_OUT)
    cmd = np.zeros(N_CMD)
    last = np.zeros(N_CMD)  # the last command the guard let through (none yet: passive)
    held = 0
    es = np.zeros(N_ES)
    cm = cm.copy()  # this run's: the estimator writes its uncertainty into it
    buf = np.zeros((1, MAX_DELAY + 1, 4))
    _fill_delay(buf, 0, s[0], s[1], s[2], s[3])
    acc = np.zeros((1, N_ACC))
    start(acc, 0, t0, s[1])
    for k in range(n_steps + 1):
        t = t0 + k * dt
        status = observe(acc, 0, so, t, s[0], s[1], s[2], s[3], NO_FAULT)
        m0, m1, m2, m3 = measure(buf, 0, k, delay, noisy, sensor, s[0], s[1], s[2], s[3])
        m0, m1, m2, m3 = estimate(sensor, es, cm, k, dt, m0, m1, m2, m3)
        if k == 0:
            kernel_reset(reset, cm, gains, cs, t0, m0, m1, m2, m3)
        last_tick = status >= 0 or k == n_steps
        keep = record > 0 and (k % record == 0 or last_tick)
        if status < 0 or keep:
            kernel_step(step, cm, gains, cs, t, dt, m0, m1, m2, m3, out)
            record_estimate(sensor, es, cm, out, m0, m1, m2)
            held += guard_command(plant, out, last)
            record_command(sensor, es, out)
        for j in range(N_CMD):
            cmd[j] = out[j]
        after_control(acc, 0, k, t, out[OUT_SIGMA], reach_frac)
        if keep:
            row = (k + record - 1) // record  # k / record, or the row after the last whole one
            rec_t[row] = t
            for j in range(4):
                rec_x[row, j] = s[j]
            rec_tau[row] = servo_torque(plant, cmd, s[1], s[3])
            for j in range(N_OUT):
                rec_out[row, j] = out[j]
        if last_tick:
            break
        # ---- physics over one control period ----
        note_torque(acc, 0, advance(plant, cmd, s, pdt, n_sub))
    r = finish(acc, 0, t0, hold)
    for j in range(7):
        res[j] = r[j]
    res[R_HELD] = held


def recorded_rows(n_ticks: int, record: int) -> int:
    """Rows that run_one fills when recording every ``record``-th of ``n_ticks`` ticks (0..n-1)."""
    last = n_ticks - 1
    return last // record + 1 + (1 if last % record else 0)


@njit(cache=True, error_model="numpy", inline="always")
def lanes_apply(sensor, plant):
    """Whether :func:`run_lanes` can stand in for :func:`run_one`: not with sensor noise (run_one
    draws it from one random stream per run), Coulomb friction (its tanh is a libm call), an
    actuated ankle (the lane loop compiles the passive ankle only) or a state estimator."""
    return (sensor[SE_ANGLE_NOISE] == 0.0 and sensor[SE_RATE_NOISE] == 0.0 and plant[P_COULOMB] == 0.0
            and plant[P_ANKLE_TAU_MAX] == 0.0 and sensor[SE_KF + KF_ON] == 0.0)


@njit(cache=True, error_model="numpy")
def run_lanes(step, reset, cm, gains, plant, so, sensor, x0, n_steps, final, results):
    """:func:`run_one` (from t0 = 0, no recording) over every row of x0, LANES states at a time.

    The control ticks and checks run lane by lane in scalar code, exactly as in run_one; the
    physics of a control period then steps all lanes together in one loop that LLVM vectorises
    (:func:`~atlas_balance.model.kernels.rk4_scalar` is branch-free once the literal coulomb = 0
    and ankle limit 0 compile their terms out). A lane whose run ends takes the next initial
    state at once, so lanes stay busy while runs end at different times. The arithmetic per
    state is run_one's, so the results are bit-identical. Measurement delay and lean bias are
    supported; sensor noise, Coulomb friction and an actuated ankle are not (:func:`lanes_apply`), and run_batch
    falls back to run_one for them.
    """
    dt = so[SO_CONTROL_DT]
    pdt = so[SO_PHYSICS_DT]
    n_sub = int(so[SO_N_SUB])
    hold = so[SO_SETTLE_HOLD]
    reach_frac = so[SO_REACH_FRACTION]
    a, b, c, d, e = plant[P_A], plant[P_B], plant[P_C], plant[P_D], plant[P_E]
    tau_max, viscous, coriolis = plant[P_TAU_MAX], plant[P_VISCOUS], plant[P_CORIOLIS]
    delay = int(sensor[SE_DELAY])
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
    out = np.zeros(N_OUT)  # every entry is rewritten by each kernel_step
    last = np.zeros(N_CMD)  # a lane's last accepted command, for the guard (the ankle stays passive)
    held = np.zeros(LANES)
    sigma = np.zeros(LANES)  # the last sigma of each lane (run_one's out[OUT_SIGMA] when no step is taken)
    acc = np.zeros((LANES, N_ACC))
    run = np.full(LANES, -1, dtype=np.int64)  # the row of x0 in each lane, -1: idle
    kk = np.zeros(LANES, dtype=np.int64)
    w = CMD_WAIST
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
                    start(acc, ln, 0.0, q2[ln])
                    sigma[ln] = 0.0  # run_one's out starts at zero
                    held[ln] = 0.0
                k = kk[ln]
                t = k * dt
                status = observe(acc, ln, so, t, q1[ln], q2[ln], w1[ln], w2[ln], NO_FAULT)
                m0, m1, m2, m3 = measure(buf, ln, k, delay, False, sensor, q1[ln], q2[ln], w1[ln], w2[ln])
                if k == 0:
                    kernel_reset(reset, cm, gains, cs1, 0.0, m0, m1, m2, m3)
                else:
                    for j in range(N_CSTATE):
                        cs1[j] = cs[ln, j]
                if status < 0:
                    kernel_step(step, cm, gains, cs1, t, dt, m0, m1, m2, m3, out)
                    last[w + S_TAU_FF], last[w + S_Q_REF], last[w + S_QD_REF] = tau_ff[ln], q2_ref[ln], q2d_ref[ln]
                    last[w + S_KP], last[w + S_KV] = kp[ln], kv[ln]
                    held[ln] += guard_command(plant, out, last)
                    tau_ff[ln], q2_ref[ln], q2d_ref[ln] = out[w + S_TAU_FF], out[w + S_Q_REF], out[w + S_QD_REF]
                    kp[ln], kv[ln] = out[w + S_KP], out[w + S_KV]
                    sigma[ln] = out[OUT_SIGMA]
                for j in range(N_CSTATE):
                    cs[ln, j] = cs1[j]
                after_control(acc, ln, k, t, sigma[ln], reach_frac)
                if status >= 0 or k == n_steps:
                    i = run[ln]
                    final[i, 0], final[i, 1], final[i, 2], final[i, 3] = q1[ln], q2[ln], w1[ln], w2[ln]
                    r = finish(acc, ln, 0.0, hold)
                    for j in range(7):
                        results[i, j] = r[j]
                    results[i, R_HELD] = held[ln]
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
                n1, n2, n3, n4, tau = rk4_scalar(a, b, c, d, e, tau_max, viscous, 0.0, 1.0, coriolis, 0.0,
                                                 tau_ff[ln], q2_ref[ln], q2d_ref[ln], kp[ln], kv[ln],
                                                 0.0, 0.0, 0.0, 0.0, 0.0,
                                                 q1[ln], q2[ln], w1[ln], w2[ln], pdt)
                q1[ln] = n1
                q2[ln] = n2
                w1[ln] = n3
                w2[ln] = n4
                at = abs(tau)
                tmax[ln] = at if (at > tmax[ln] or at != at) else tmax[ln]
        for ln in range(LANES):
            note_torque(acc, ln, tmax[ln])


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch(step, reset, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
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
            run_lanes(step, reset, cm, gains, plant, so, sensor, x0[lo:hi], n_steps, final[lo:hi], results[lo:hi])
        return
    no_record = n_steps * 0  # an int64, not the literal 0: the run_one that simulate() compiles, not a second one
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    for i in prange(n):
        s = x0[i].copy()
        r = np.zeros(N_RES)
        run_one(step, reset, cm, gains, plant, so, sensor, s, 0.0, n_steps, no_record, dummy_t, dummy_x, dummy_t,
                dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(N_RES):
            results[i, j] = r[j]


@njit(cache=True, error_model="numpy")
def run_batch_serial(step, reset, cm, gains, plant, so, sensor, x0, n_steps, seed, final, results):
    """run_batch on the calling thread only (no numba thread pool): for worker processes and
    Dask worker threads, where a parallel kernel must not be launched concurrently."""
    if lanes_apply(sensor, plant):
        run_lanes(step, reset, cm, gains, plant, so, sensor, x0, n_steps, final, results)
        return
    n = x0.shape[0]
    no_record = n_steps * 0  # an int64, not the literal 0: the run_one that simulate() compiles, not a second one
    dummy_t = np.zeros(1)
    dummy_x = np.zeros((1, 4))
    dummy_o = np.zeros((1, N_OUT))
    s = np.zeros(4)
    r = np.zeros(N_RES)
    for i in range(n):
        for j in range(4):
            s[j] = x0[i, j]
        run_one(step, reset, cm, gains, plant, so, sensor, s, 0.0, n_steps, no_record, dummy_t, dummy_x, dummy_t,
                dummy_o, seed + i, r)
        for j in range(4):
            final[i, j] = s[j]
        for j in range(N_RES):
            results[i, j] = r[j]
