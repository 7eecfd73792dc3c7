"""Controller call latency against the 10 us per-call target (1 kHz control loop).

For each controller it measures, after warm-up (JIT compilation excluded):

* ``controller(t, q, qd)``: the Python-level call returning a ``Command`` (what a Python
  control loop, e.g. the MuJoCo Atlas loop or the Python simulation loop, pays);
* the raw compiled law (its C entry point) called from Python through ctypes;
* ``kernel_step`` inside a compiled loop: the law through its function pointer, as the compiled
  simulators call it, as a mean per call.

States are taken from a recorded closed-loop run so the branches are realistic. Prints a table
of median and p99 in microseconds, the ratio to the 10 us target and the share of a 1 kHz
period. Never fails on speed.

    python benchmarks/bench_controllers.py [--calls 20000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from atlas_balance import AcrobotParams, make_controller, simulate
from atlas_balance.controllers import kernels as CK

from atlas_balance.controllers import names

CONTROLLERS = names()
TARGET_US = 10.0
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="timed calls per controller and path")
    args = ap.parse_args(argv)
    params = AcrobotParams.seed_example()
    rec = simulate(params, make_controller("sliding-pd", params), [0.05, 0.0, 0.0, 0.0], 5.0)
    states = np.column_stack([rec.q, rec.qd])
    print(f"controller call latency, {args.calls} calls each after warm-up; target {TARGET_US:g} us, "
          f"1 kHz period {PERIOD_US:g} us")
    head = (f"{'controller':<15} | {'controller(t,q,qd) med/p99 us':>30} {'x target':>8} {'%1kHz':>6} | "
            f"{'raw law med/p99 us':>24} {'x target':>8} | {'in compiled loop us':>19}")
    print(head)
    print("-" * len(head))
    for name in CONTROLLERS:
        (pm, p99), (rm, r99), inner = bench_one(name, params, states, args.calls)
        print(f"{name:<15} | {pm:>14.2f} / {p99:>13.2f} {p99 / TARGET_US:>8.2f} {100 * p99 / PERIOD_US:>5.2f}% | "
              f"{rm:>11.2f} / {r99:>10.2f} {r99 / TARGET_US:>8.2f} | {inner:>19.3f}")
    print("(x target = p99 / 10 us: below 1 meets the target; %1kHz = p99 as a share of the period)")


if __name__ == "__main__":
    main()
