"""Simulation speed as a multiple of real time against the 200x target.

One recorded ``simulate()`` run per controller: 5 s of simulated time from the note's initial
state (q1, q2) = (0.05, 0), control at 1 kHz, RK4 physics at 0.25 ms (4 steps per period).
A warm-up run first (JIT compilation / cache load excluded), then the median of ``--repeats``
timed runs. Runs that end early (a fall) are timed over the simulated time actually covered,
so the multiple stays a fair rate. Also prints the batch kernel's throughput over many initial
states (``--batch``), all threads. Prints figures and ratios; never fails on speed.

    python benchmarks/bench_simulation.py [--repeats 5] [--batch 64]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from atlas_balance import AcrobotParams, SimulationOptions, make_controller, simulate
from atlas_balance.simulation import kernels as SK
from atlas_balance.simulation.status import R_T_END

CONTROLLERS = ("none", "lqr", "sliding-torque", "sliding-pd", "switching")
TARGET_X = 200.0
DURATION = 5.0


def time_single(params, name, options, repeats):
    c = make_controller(name, params)
    simulate(params, c, [0.05, 0.0, 0.0, 0.0], DURATION, options)  # warm-up
    walls, sims, status = [], [], ""
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(params, c, [0.05, 0.0, 0.0, 0.0], DURATION, options)
        walls.append(time.perf_counter() - t0)
        sims.append(r.t[-1] - r.t[0])
        status = r.status
    i = int(np.argsort(walls)[len(walls) // 2])
    return walls[i], sims[i], status


def time_batch(params, name, options, n, repeats):
    c = make_controller(name, params)
    rng = np.random.default_rng(0)
    x0 = np.column_stack([rng.uniform(-0.06, 0.06, n), rng.uniform(-0.1, 0.1, n), np.zeros(n), np.zeros(n)])
    n_steps = int(round(DURATION * options.control_rate))
    law, cm, gains = c.kernel
    args = (*law.functions, cm, gains, options.plant(params), options.option_vector(), options.sensor_vector())
    final = np.zeros((n, 4))
    res = np.zeros((n, SK.N_RES))
    SK.run_batch(*args, x0.copy(), n_steps, 0, final, res)  # warm-up / compile
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        SK.run_batch(*args, x0.copy(), n_steps, 0, final, res)
        walls.append(time.perf_counter() - t0)
    sim_time = float(np.sum(res[:, R_T_END]))  # simulated seconds actually covered, all runs
    return float(np.median(walls)), sim_time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64, help="initial states in the batch run (0: skip)")
    args = ap.parse_args(argv)
    params = AcrobotParams.seed_example()
    options = SimulationOptions(control_rate=1000.0, physics_dt=0.25e-3)
    print(f"single recorded run: {DURATION:g} s simulated, 1 kHz control, physics dt 0.25 ms; "
          f"median of {args.repeats}; target {TARGET_X:g}x real time")
    head = f"{'controller':<15} {'status':<11} {'sim s':>6} {'wall ms':>9} {'x real time':>12} {'/ target':>9}"
    print(head)
    print("-" * len(head))
    for name in CONTROLLERS:
        wall, sim, status = time_single(params, name, options, args.repeats)
        x = sim / wall
        print(f"{name:<15} {status:<11} {sim:>6.3f} {1e3 * wall:>9.2f} {x:>12.0f} {x / TARGET_X:>9.1f}")
    if args.batch > 0:
        print()
        print(f"batch kernel (run_batch, no recording, {args.batch} initial states near upright, "
              f"{SK.run_batch.__name__}, all threads)")
        head = f"{'controller':<15} {'wall ms':>9} {'runs/s':>9} {'x real time (sum of runs)':>26}"
        print(head)
        print("-" * len(head))
        for name in CONTROLLERS:
            wall, sim = time_batch(params, name, options, args.batch, max(1, args.repeats // 2))
            print(f"{name:<15} {1e3 * wall:>9.1f} {args.batch / wall:>9.1f} {sim / wall:>26.0f}")


if __name__ == "__main__":
    main()
