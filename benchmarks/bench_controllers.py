"""Controller call latency against the 10 us per-call target (1 kHz control loop).

For each controller it measures, after warm-up (JIT compilation excluded):

* ``controller(t, q, qd)``: the Python-level call returning a ``Command`` (what a Python
  control loop, e.g. the MuJoCo Atlas loop or the Python simulation loop, pays);
* the raw compiled law (its C entry point) called from Python through ctypes;
* ``kernel_step`` inside a compiled loop: the law through its function pointer, as the compiled
  simulators call it, as a mean per call.

States are taken from a recorded closed-loop run so the branches are realistic. Prints a table
of median and p99 in microseconds, the ratio to the 10 us target and the share of a 1 kHz
period; then each controller behind the state estimator (``estimation.Estimated``: the filter's
step, then the controller, as the 3D loop and the ROS node call it) against the 50 us target of
estimator + controller, and the filter's step alone inside a compiled loop (mean per call).
Never fails on speed.

    python benchmarks/bench_controllers.py [--calls 20000] [--estimator-only]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from atlas_balance import AcrobotParams, make_controller, simulate
from atlas_balance.controllers import kernels as CK

from atlas_balance.controllers import names
from atlas_balance.estimation.kalman import kf_step

CONTROLLERS = names()
TARGET_US = 10.0
ESTIMATOR_TARGET_US = 50.0  # estimator + controller, median per Python-level call
PERIOD_US = 1000.0  # 1 kHz


@njit(cache=True)
def _loop(step, cm, gains, cs, states, dt, reps, out):
    acc = 0.0
    n = states.shape[0]
    for r in range(reps):
        for i in range(n):
            CK.kernel_step(step, cm, gains, cs, i * dt, dt, states[i, 0], states[i, 1], states[i, 2], states[i, 3], out)
            acc += out[CK.OUT_TAU_FF] + out[CK.OUT_Q2_REF]
    return acc


def _stats(ns):
    us = np.asarray(ns, dtype=float) / 1e3
    return float(np.median(us)), float(np.percentile(us, 99))


def bench_one(name, params, states, calls):
    c = make_controller(name, params)
    dt = 1e-3
    c.reset(0.0, states[0, :2], states[0, 2:], dt)
    n = len(states)
    qs = [np.array(s[:2]) for s in states]
    qds = [np.array(s[2:]) for s in states]
    # warm-up (compiles or loads the kernel cache)
    for i in range(200):
        c(i * dt, qs[i % n], qds[i % n])
    clock = time.perf_counter_ns
    py = np.empty(calls, dtype=np.int64)
    for i in range(calls):
        q, qd = qs[i % n], qds[i % n]
        t0 = clock()
        c(i * dt, q, qd)
        py[i] = clock() - t0
    # the raw compiled law called from Python (its C entry point, through ctypes)
    _, c_step, _, (pcm, pgv, pcs, pout) = c._bound()
    rows = [tuple(float(v) for v in s) for s in states]
    for i in range(200):
        r = rows[i % n]
        c_step(pcm, pgv, pcs, i * dt, dt, r[0], r[1], r[2], r[3], pout)
    raw = np.empty(calls, dtype=np.int64)
    for i in range(calls):
        r = rows[i % n]
        t = i * dt
        t0 = clock()
        c_step(pcm, pgv, pcs, t, dt, r[0], r[1], r[2], r[3], pout)
        raw[i] = clock() - t0
    # inside a compiled loop (mean per call)
    law, cm, gv = c.kernel
    step = law.functions[0]
    cs, out = c.cstate, c.out
    st = np.ascontiguousarray(states, dtype=np.float64)
    _loop(step, cm, gv, cs, st, dt, 1, out)
    reps = max(1, calls // n)
    t0 = clock()
    _loop(step, cm, gv, cs, st, dt, reps, out)
    inner = (clock() - t0) / 1e3 / (reps * n)
    return _stats(py), _stats(raw), inner


@njit(cache=True)
def _filter_loop(kf, es, a, b, c, d, e, states, dt, reps):
    acc = 0.0
    for _ in range(reps):
        for i in range(states.shape[0]):
            q1, _, _, _ = kf_step(kf, es, a, b, c, d, e, dt, states[i, 0], states[i, 1], states[i, 2], states[i, 3])
            acc += q1
    return acc


def bench_estimated(name, params, states, calls):
    """(median, p99) us of Estimated(controller)(t, q, qd), and the filter's step in a compiled
    loop [us, mean]."""
    from atlas_balance.estimation import Estimated, KalmanSettings
    from atlas_balance.estimation import kalman as KF

    c = Estimated(make_controller(name, params), params, "kf", 1e-3, 1e-2)
    dt = 1e-3
    n = len(states)
    rng = np.random.default_rng(0)
    noisy = states + rng.normal(0.0, 1e-3, states.shape)
    qs = [np.array(s[:2]) for s in noisy]
    qds = [np.array(s[2:]) for s in noisy]
    c.reset(0.0, qs[0], qds[0], dt)
    for i in range(200):
        c(i * dt, qs[i % n], qds[i % n])
    clock = time.perf_counter_ns
    py = np.empty(calls, dtype=np.int64)
    for i in range(calls):
        q, qd = qs[i % n], qds[i % n]
        t0 = clock()
        c(i * dt, q, qd)
        py[i] = clock() - t0
        if len(c.rows) > 4096:
            c.rows.clear()  # the record is not what is timed
    kf = KalmanSettings().vector(1e-3, 1e-2)
    es = np.zeros(KF.N_ES)
    st = np.ascontiguousarray(noisy, dtype=np.float64)
    KF.kf_reset(kf, es, *params.constants, *st[0])
    _filter_loop(kf, es, *params.constants, st, dt, 1)
    reps = max(1, calls // n)
    t0 = clock()
    _filter_loop(kf, es, *params.constants, st, dt, reps)
    inner = (clock() - t0) / 1e3 / (reps * n)
    return _stats(py), inner


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="timed calls per controller and path")
    ap.add_argument("--estimator-only", action="store_true", help="only the rows behind the estimator")
    args = ap.parse_args(argv)
    params = AcrobotParams.seed_example()
    rec = simulate(params, make_controller("sliding-pd", params), [0.05, 0.0, 0.0, 0.0], 5.0)
    states = np.column_stack([rec.q, rec.qd])
    if not args.estimator_only:
        controller_table(params, states, args.calls)
    estimator_table(params, states, args.calls)


def estimator_table(params, states, calls):
    print(f"\nbehind the estimator (Estimated: filter step + controller), {calls} calls each; target "
          f"{ESTIMATOR_TARGET_US:g} us median")
    head = (f"{'controller':<15} | {'estimated call med/p99 us':>26} {'x target':>8} | "
            f"{'filter step in compiled loop us':>31}")
    print(head)
    print("-" * len(head))
    for name in CONTROLLERS:
        (pm, p99), inner = bench_estimated(name, params, states, calls)
        print(f"{name:<15} | {pm:>12.2f} / {p99:>11.2f} {pm / ESTIMATOR_TARGET_US:>8.2f} | {inner:>31.3f}")
    print("(x target = median / 50 us: below 1 meets the target)")


def controller_table(params, states, calls):
    args_calls = calls
    print(f"controller call latency, {args_calls} calls each after warm-up; target {TARGET_US:g} us, "
          f"1 kHz period {PERIOD_US:g} us")
    head = (f"{'controller':<15} | {'controller(t,q,qd) med/p99 us':>30} {'x target':>8} {'%1kHz':>6} | "
            f"{'raw law med/p99 us':>24} {'x target':>8} | {'in compiled loop us':>19}")
    print(head)
    print("-" * len(head))
    for name in CONTROLLERS:
        (pm, p99), (rm, r99), inner = bench_one(name, params, states, args_calls)
        print(f"{name:<15} | {pm:>14.2f} / {p99:>13.2f} {p99 / TARGET_US:>8.2f} {100 * p99 / PERIOD_US:>5.2f}% | "
              f"{rm:>11.2f} / {r99:>10.2f} {r99 / TARGET_US:>8.2f} | {inner:>19.3f}")
    print("(x target = p99 / 10 us: below 1 meets the target; %1kHz = p99 as a share of the period)")


if __name__ == "__main__":
    main()
